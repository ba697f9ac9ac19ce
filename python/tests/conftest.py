import pathlib

import pytest

FIXTURES = pathlib.Path(__file__).resolve().parents[2] / "tests" / "fixtures" / "gym"


@pytest.fixture
def fixtures() -> pathlib.Path:
    """The Gymnasium fixtures the Rust tests use (tests/tests/gymnasium_exact.rs): their resets and
    actions are replayed here on Gymnasium itself and on Hive, live."""
    return FIXTURES
