"""hive_rl.make: Gymnasium's checker on every env, the classic-control envs equal to Gymnasium's own bit
for bit, options and refusals in the `hive` command's words, rendering."""

import json

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import hive_rl

CLASSIC = ["CartPole-v1", "Acrobot-v1", "Pendulum-v1", "MountainCarContinuous-v0"]


@pytest.mark.parametrize("env_id", hive_rl.ids())
def test_check_env_passes_for_every_env(env_id):
    env = hive_rl.make(env_id)
    check_env(env, skip_render_check=True)
    obs, _ = env.reset(seed=3)
    assert obs.dtype == env.observation_space.dtype
    assert obs in env.observation_space


@pytest.mark.parametrize("env_id", hive_rl.ids())
def test_every_id_is_registered_with_gymnasium(env_id):
    env = gymnasium.make(f"hive/{env_id}")
    obs, _ = env.reset(seed=1)
    assert obs in env.observation_space
    env.step(env.action_space.sample())
    assert env.unwrapped.hive_id == env_id


def f32_bits(a):
    return np.asarray(a, dtype=np.float32).view(np.uint32).tolist()


def f64_bits(x):
    return int(np.float64(x).view(np.uint64))


@pytest.mark.parametrize("env_id", CLASSIC)
def test_classic_control_equals_gymnasium_bit_for_bit(env_id, fixtures):
    gym_env = gymnasium.make(env_id)
    hive_env = hive_rl.make(env_id)
    discrete = isinstance(gym_env.action_space, gymnasium.spaces.Discrete)
    steps = resets = 0
    for n, line in enumerate((fixtures / f"{env_id}.jsonl").read_text().splitlines(), 1):
        v = json.loads(line)
        if "reset" in v:
            want, _ = gym_env.reset(seed=v["reset"])
            got, _ = hive_env.reset(seed=v["reset"])
            assert got.dtype == want.dtype == np.float32
            assert f32_bits(got) == f32_bits(want), f"{env_id} line {n}: reset"
            resets += 1
            continue
        a = v["a"] if discrete else np.array([v["a"]], dtype=np.uint32).view(np.float32)
        want = gym_env.step(a)
        got = hive_env.step(a)
        assert f32_bits(got[0]) == f32_bits(want[0]), f"{env_id} line {n}: obs"
        assert f64_bits(got[1]) == f64_bits(want[1]), f"{env_id} line {n}: reward {got[1]} != {want[1]}"
        assert (got[2], got[3]) == (bool(want[2]), bool(want[3])), f"{env_id} line {n}: flags"
        steps += 1
    assert steps > 1000 and resets > 400


def test_options_are_the_config_keys():
    small = hive_rl.make("Drone-v0", grid=8, drones=2, targets=2)
    default = hive_rl.make("Drone-v0")
    assert small.observation_space.shape != default.observation_space.shape
    dotted = hive_rl.make("Drone-v0", **{"drone.grid": 8, "drone.drones": 2, "drone.targets": 2})
    assert dotted.observation_space == small.observation_space
    stacked = hive_rl.make("Fps-Basic-v0", frame_stack=2)
    assert stacked.observation_space.shape == (100, 160, 2)
    assert stacked.observation_space.dtype == np.uint8


def test_refusals_carry_the_cli_message():
    with pytest.raises(hive_rl.HiveError, match=r"unknown environment `CartPole-v0` \(did you mean `CartPole-v1`\?\)"):
        hive_rl.make("CartPole-v0")
    with pytest.raises(hive_rl.HiveError, match=r"unknown config key `fps.frame_skp` \(did you mean `fps.frame_skip`\?\)"):
        hive_rl.make("Fps-Basic-v0", frame_skp=4)
    with pytest.raises(hive_rl.HiveError, match=r"config key `fps.frame_skip` = \"four\": expected"):
        hive_rl.make("Fps-Basic-v0", frame_skip="four")
    with pytest.raises(hive_rl.HiveError, match="`CartPole-v1` has no options"):
        hive_rl.make("CartPole-v1", gravity=3.0)
    with pytest.raises(hive_rl.HiveError, match="`ppo.learning_rate` is not an option of `Drone-v0`"):
        hive_rl.make("Drone-v0", **{"ppo.learning_rate": 0.1})
    assert issubclass(hive_rl.HiveError, ValueError)


def test_an_action_outside_the_space_is_an_exception_not_a_crash():
    env = hive_rl.make("CartPole-v1")
    env.reset(seed=0)
    with pytest.raises(hive_rl.HiveError, match=r"is not in the action space Discrete\(2\)"):
        env.step(2)
    with pytest.raises(hive_rl.HiveError, match="not in the action space"):
        env.step(-1)
    env.step(1)


@pytest.mark.parametrize("env_id", CLASSIC)
def test_render_draws_rgb_frames(env_id):
    env = hive_rl.make(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    env.step(env.action_space.sample())
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.min() < frame.max()
    with pytest.raises(hive_rl.HiveError, match="does not draw"):
        hive_rl.make("Fps-Basic-v0", render_mode="rgb_array")
