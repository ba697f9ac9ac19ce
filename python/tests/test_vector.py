"""hive_rl.make_vec against Gymnasium's SyncVectorEnv (next-step autoreset) with
RecordEpisodeStatistics, bit for bit, over the actions of the Rust tests' vector fixture."""

import json

import gymnasium
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from gymnasium.wrappers.vector import RecordEpisodeStatistics

import hive_rl


def bits(a, dtype):
    return np.ascontiguousarray(a, dtype=dtype).view(np.uint32 if dtype == np.float32 else np.uint64)


def fixture_runs(fixtures):
    """(env_id, seed, [actions per step]) for each run of vector_same_step.jsonl."""
    runs = []
    for line in (fixtures / "vector_same_step.jsonl").read_text().splitlines():
        v = json.loads(line)
        if "reset" in v:
            runs.append((v["env"], v["reset"], []))
        else:
            runs[-1][2].append(v["actions"])
    return runs


def test_make_vec_equals_sync_vector_env_with_episode_statistics(fixtures):
    runs = fixture_runs(fixtures)
    assert {r[0] for r in runs} == {"CartPole-v1", "Pendulum-v1"}
    for env_id, seed, actions in runs:
        k = len(actions[0])
        want_env = RecordEpisodeStatistics(gymnasium.make_vec(env_id, num_envs=k, vectorization_mode="sync"))
        got_env = hive_rl.make_vec(env_id, k)
        assert got_env.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
        assert got_env.single_observation_space == want_env.single_observation_space
        assert got_env.single_action_space == want_env.single_action_space
        want, _ = want_env.reset(seed=seed)
        got, _ = got_env.reset(seed=seed)
        assert (bits(got, np.float32) == bits(want, np.float32)).all()
        episodes = 0
        for t, a in enumerate(actions):
            if env_id == "Pendulum-v1":
                a = np.array(a, dtype=np.uint32).view(np.float32).reshape(k, 1)
            else:
                a = np.array(a)
            w = want_env.step(a)
            g = got_env.step(a)
            assert g[0].shape == (k, *got_env.single_observation_space.shape)
            assert (bits(g[0], np.float32) == bits(w[0], np.float32)).all(), f"{env_id} step {t}: obs"
            assert g[1].dtype == np.float64 and (bits(g[1], np.float64) == bits(w[1], np.float64)).all()
            assert (g[2] == w[2]).all() and (g[3] == w[3]).all(), f"{env_id} step {t}: flags"
            assert ("episode" in g[4]) == ("episode" in w[4]), f"{env_id} step {t}"
            if "episode" in w[4]:
                assert (g[4]["_episode"] == w[4]["_episode"]).all()
                assert (bits(g[4]["episode"]["r"], np.float64) == bits(w[4]["episode"]["r"], np.float64)).all()
                assert (g[4]["episode"]["l"] == w[4]["episode"]["l"]).all()
                assert g[4]["episode"]["t"].shape == (k,)
                episodes += int(w[4]["_episode"].sum())
        assert episodes >= k, f"{env_id}: the fixture ends episodes"


def test_gymnasium_make_vec_uses_the_vector_entry_point():
    envs = gymnasium.make_vec("hive/CartPole-v1", num_envs=4, vectorization_mode="vector_entry_point")
    assert isinstance(envs.unwrapped, hive_rl.HiveVectorEnv)
    obs, _ = envs.reset(seed=0)
    assert obs.shape == (4, 4) and obs.dtype == np.float32


@pytest.mark.parametrize("env_id", ["Fps-Basic-v0", "DotCenter-v0", "Drone-v0"])
def test_pixel_and_image_envs_step_as_one_array(env_id):
    envs = hive_rl.make_vec(env_id, 3)
    obs, _ = envs.reset(seed=2)
    assert obs.dtype == envs.single_observation_space.dtype
    assert obs.shape == (3, *envs.single_observation_space.shape)
    for _ in range(5):
        obs, r, term, trunc, _ = envs.step(envs.action_space.sample())
        assert obs in envs.observation_space and r.shape == (3,)


def test_wrong_actions_are_refused_with_the_env_message():
    envs = hive_rl.make_vec("CartPole-v1", 2)
    envs.reset(seed=0)
    with pytest.raises(hive_rl.HiveError, match=r"env 1: action .* is not in the action space Discrete\(2\)"):
        envs.step(np.array([0, 5]))
    with pytest.raises(hive_rl.HiveError, match="expected 2 action values"):
        envs.step(np.array([0, 1, 1]))
    with pytest.raises(hive_rl.HiveError, match="num_envs must be at least 1"):
        hive_rl.make_vec("CartPole-v1", 0)
