#!/usr/bin/env python3
"""Check a Hive run directory with TensorBoard's own reader.

Loads the run's event file with `tensorboard`'s EventAccumulator and asserts that every scalar of
`metrics.csv` is there, at the same steps, with the same values (as float32, TensorBoard's type).
Not run by CI (CI has no Python packages); run it by hand after changing the event writer:

    pip install tensorboard
    cargo run -p hive-common --release --example fake_run -- /tmp/tbcheck/demo-run
    python3 scripts/check_tensorboard.py /tmp/tbcheck/demo-run

Exits 0 and prints a summary when everything matches, 1 with the first mismatch otherwise.
"""

import csv
import math
import struct
import sys
from pathlib import Path

from tensorboard.backend.event_processing.event_accumulator import EventAccumulator


def as_f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def main() -> int:
    if len(sys.argv) != 2:
        print(__doc__)
        return 2
    run_dir = Path(sys.argv[1])
    events = sorted(run_dir.glob("events.out.tfevents.*"))
    if len(events) != 1:
        print(f"expected one event file in {run_dir}, found {len(events)}")
        return 1

    # size_guidance 0: keep every scalar (the default samples 10,000 per tag, which could hide a gap).
    acc = EventAccumulator(str(events[0]), size_guidance={"scalars": 0})
    acc.Reload()
    tags = set(acc.Tags()["scalars"])

    with open(run_dir / "metrics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    columns = [c for c in rows[0].keys() if c not in ("env_steps", "wall_s")]

    checked = 0
    for column in columns:
        if column not in tags:
            print(f"tag {column!r} missing; TensorBoard sees {sorted(tags)}")
            return 1
        got = {e.step: e.value for e in acc.Scalars(column)}
        for row in rows:
            if row[column] == "":
                continue
            step, want = int(row["env_steps"]), as_f32(float(row[column]))
            if step not in got:
                print(f"{column}: no value at step {step}")
                return 1
            if not (got[step] == want or (math.isnan(got[step]) and math.isnan(want))):
                print(f"{column} at step {step}: TensorBoard has {got[step]}, metrics.csv {want}")
                return 1
            checked += 1
    print(f"ok: {events[0].name}: {len(columns)} tags, {checked} scalars match metrics.csv")
    for column in columns:
        s = acc.Scalars(column)
        print(f"  {column}: {len(s)} points, steps {s[0].step}..{s[-1].step}, last {s[-1].value:.6g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
