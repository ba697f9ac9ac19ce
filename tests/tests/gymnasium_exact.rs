//! Hive's classic-control envs against Gymnasium's own numbers, bit for bit.
//!
//! The fixtures are written by `tests/fixtures/gen_gym_fixtures.py` (Gymnasium 1.x, NumPy 2); this test
//! needs no Python. Every reset observation, every step's observation, reward and flags must be equal
//! as bit patterns, across seeded resets, unseeded resets after episode ends, terminations,
//! truncations and clipped continuous actions.

use std::path::PathBuf;

use hive_common::env::{Action, ENV_IDS, make};
use serde_json::Value;

fn fixture(id: &str) -> String {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures/gym")
        .join(format!("{id}.jsonl"));
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()))
}

fn u64_of(v: &Value, key: &str, line: usize) -> u64 {
    v[key]
        .as_u64()
        .unwrap_or_else(|| panic!("line {line}: `{key}` is not an unsigned integer"))
}

fn obs_bits(v: &Value, line: usize) -> Vec<u32> {
    v["obs"]
        .as_array()
        .unwrap_or_else(|| panic!("line {line}: no `obs` array"))
        .iter()
        .map(|b| b.as_u64().expect("obs bits") as u32)
        .collect()
}

/// What one fixture file covered, so the test can insist the data exercises what it claims to.
#[derive(Default, Debug)]
struct Coverage {
    steps: usize,
    seeded_resets: usize,
    unseeded_resets: usize,
    terminated: usize,
    truncated: usize,
}

fn replay(id: &str) -> Coverage {
    let mut env = make(id).expect("known id");
    let obs_len = env.observation_space().flat_len();
    let discrete = matches!(env.action_space(), hive_common::env::Space::Discrete(_));
    let mut obs = vec![0.0f32; obs_len];
    let mut cov = Coverage::default();
    let text = fixture(id);
    for (n, line) in text.lines().enumerate() {
        let line_no = n + 1;
        let v: Value = serde_json::from_str(line).unwrap_or_else(|e| panic!("{id} line {line_no}: {e}"));
        if let Some(reset) = v.get("reset") {
            let seed = reset.as_u64();
            if seed.is_some() {
                cov.seeded_resets += 1;
            } else {
                cov.unseeded_resets += 1;
            }
            env.reset(seed, &mut obs);
        } else {
            let a = &v["a"];
            let step = if discrete {
                env.step(
                    Action::Discrete(a.as_u64().expect("discrete action") as usize),
                    &mut obs,
                )
            } else {
                let u = [f32::from_bits(a.as_u64().expect("action bits") as u32)];
                env.step(Action::Continuous(&u), &mut obs)
            };
            let want_r = f64::from_bits(u64_of(&v, "r", line_no));
            assert_eq!(
                step.reward.to_bits(),
                want_r.to_bits(),
                "{id} line {line_no}: reward {} != Gymnasium's {want_r}",
                step.reward
            );
            assert_eq!(
                step.terminated,
                u64_of(&v, "term", line_no) == 1,
                "{id} line {line_no}: terminated"
            );
            assert_eq!(
                step.truncated,
                u64_of(&v, "trunc", line_no) == 1,
                "{id} line {line_no}: truncated"
            );
            cov.steps += 1;
            cov.terminated += step.terminated as usize;
            cov.truncated += step.truncated as usize;
        }
        let got: Vec<u32> = obs.iter().map(|x| x.to_bits()).collect();
        let want = obs_bits(&v, line_no);
        assert_eq!(
            got,
            want,
            "{id} line {line_no}: obs {:?} != Gymnasium's {:?}",
            obs,
            want.iter().map(|b| f32::from_bits(*b)).collect::<Vec<_>>()
        );
    }
    cov
}

fn check(id: &str, terminations: bool) {
    let cov = replay(id);
    assert!(cov.steps >= 3000, "{id}: only {} steps in the fixture", cov.steps);
    assert!(
        cov.seeded_resets >= 3 && cov.unseeded_resets >= 3,
        "{id}: {cov:?}"
    );
    assert!(cov.truncated >= 1, "{id}: no truncation covered: {cov:?}");
    if terminations {
        assert!(cov.terminated >= 1, "{id}: no termination covered: {cov:?}");
    }
}

#[test]
fn cartpole_matches_gymnasium() {
    check("CartPole-v1", true);
}

#[test]
fn acrobot_matches_gymnasium() {
    check("Acrobot-v1", true);
}

#[test]
fn pendulum_matches_gymnasium() {
    check("Pendulum-v1", false);
}

#[test]
fn mountain_car_continuous_matches_gymnasium() {
    check("MountainCarContinuous-v0", true);
}

#[test]
fn every_registered_env_has_a_fixture() {
    for id in ENV_IDS {
        assert!(!fixture(id).is_empty(), "{id}");
    }
}
