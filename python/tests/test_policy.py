"""hive_rl.load: a checkpoint trained by `hive train` acts from Python as `hive eval` acts with it (the
same returns, episode for episode), its normaliser applied; a bad checkpoint is the CLI's message."""

import json
import os
import pathlib
import shutil
import subprocess

import numpy as np
import pytest

import hive_rl

REPO = pathlib.Path(__file__).resolve().parents[2]


def hive_bin():
    for candidate in [os.environ.get("HIVE_BIN"), REPO / "target" / "release" / "hive", shutil.which("hive")]:
        if candidate and pathlib.Path(candidate).is_file():
            return str(candidate)
    pytest.skip("no hive binary (cargo build --release, or set HIVE_BIN)")


def run_hive(*args):
    out = subprocess.run([hive_bin(), *args], capture_output=True, text=True, cwd=REPO)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module", params=["cartpole-ppo", "pendulum-ppo", "cartpole-dqn"])
def run_dir(request, tmp_path_factory):
    config = request.param
    run = tmp_path_factory.mktemp(config) / "run"
    sets = ["--set", "ppo.norm_obs=true"] if config.endswith("ppo") else []
    run_hive("train", f"configs/{config}.toml", "--steps", "4096", "--quiet", "--run-dir", str(run), *sets)
    return run


def test_policy_acts_as_hive_eval(run_dir):
    seed, episodes = 7, 3
    want = run_hive("eval", str(run_dir), "--episodes", str(episodes), "--seed", str(seed), "--quiet")
    policy = hive_rl.load(run_dir)
    assert policy.env_id == want["env"] and policy.trained_env_steps == want["trained_env_steps"]
    env = hive_rl.make(policy.env_id)
    returns = []
    obs, _ = env.reset(seed=seed)
    for _ in range(episodes):
        ret, done = 0.0, False
        while not done:
            obs, r, term, trunc, _ = env.step(policy.act(obs))
            ret += r
            done = term or trunc
        returns.append(ret)
        obs, _ = env.reset()
    assert returns == want["returns"]


def test_a_batch_is_acted_on_row_by_row(run_dir):
    policy = hive_rl.load(run_dir)
    envs = hive_rl.make_vec(policy.env_id, 8)
    obs, _ = envs.reset(seed=3)
    batch = policy.act(obs)
    assert len(batch) == 8
    for i in range(8):
        # Equal up to rounding: a batch's matrix products sum in another order than one row's.
        one = np.asarray(policy.act(obs[i]))
        assert np.allclose(one, batch[i], rtol=1e-5, atol=1e-6) if one.dtype == np.float32 else one == batch[i]
    sampled = policy.act(obs, deterministic=False)
    assert np.shape(sampled) == np.shape(batch)
    with pytest.raises(hive_rl.HiveError, match="observations of shape"):
        policy.act(np.zeros((2, 99), dtype=np.float32))


def test_a_bad_checkpoint_raises_the_cli_message(tmp_path):
    bad = tmp_path / "bad.ckpt"
    bad.write_bytes(b"not a checkpoint at all")
    cli = subprocess.run([hive_bin(), "eval", str(bad), "--quiet"], capture_output=True, text=True)
    assert cli.returncode != 0
    with pytest.raises(hive_rl.HiveError) as e:
        hive_rl.load(bad)
    assert str(e.value) in cli.stderr
    with pytest.raises(hive_rl.HiveError):
        hive_rl.load(tmp_path / "missing")
