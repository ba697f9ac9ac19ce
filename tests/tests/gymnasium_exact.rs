//! Hive's classic-control envs against Gymnasium's own numbers, bit for bit.
//!
//! The fixtures are written by `tests/fixtures/gen_gym_fixtures.py` (Gymnasium 1.x, NumPy 2); this test
//! needs no Python. Every reset observation, every step's observation, reward and flags must be equal
//! as bit patterns, across seeded resets, unseeded resets after episode ends, terminations,
//! truncations and clipped continuous actions; and `VecEnv` against Gymnasium's `SyncVectorEnv` with
//! same-step autoreset.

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

fn bits_rows(v: &Value) -> Vec<Vec<u32>> {
    v.as_array()
        .expect("array of rows")
        .iter()
        .map(|row| {
            row.as_array()
                .expect("row")
                .iter()
                .map(|b| b.as_u64().expect("bits") as u32)
                .collect()
        })
        .collect()
}

/// Hive's `VecEnv` against Gymnasium's `SyncVectorEnv` with `AutoresetMode.SAME_STEP`: the seeds
/// (`seed + i`), the returned observations (a finished env's being its next episode's first), the
/// final observations, rewards and flags, and the episode statistics.
#[test]
fn vec_env_matches_gymnasium_same_step_autoreset() {
    use hive_common::env::VecEnv;
    let text = fixture("vector_same_step");
    let mut vec: Option<VecEnv> = None;
    let (mut ret, mut len) = (Vec::new(), Vec::new());
    let (mut finals, mut episodes) = (0, 0);
    for (n, line) in text.lines().enumerate() {
        let line_no = n + 1;
        let v: Value = serde_json::from_str(line).unwrap_or_else(|e| panic!("line {line_no}: {e}"));
        if let Some(id) = v.get("env") {
            let v_env = VecEnv::new(
                id.as_str().unwrap(),
                bits_rows(&v["obs"]).len(),
                v["reset"].as_u64().unwrap(),
            )
            .unwrap();
            ret = vec![0.0f64; v_env.num_envs()];
            len = vec![0usize; v_env.num_envs()];
            vec = Some(v_env);
        } else {
            let env = vec.as_mut().expect("a reset line first");
            let actions = v["actions"].as_array().unwrap();
            if matches!(env.action_space(), hive_common::env::Space::Discrete(_)) {
                let a: Vec<usize> = actions.iter().map(|a| a.as_u64().unwrap() as usize).collect();
                env.step_discrete(&a).unwrap();
            } else {
                let a: Vec<f32> = actions
                    .iter()
                    .map(|a| f32::from_bits(a.as_u64().unwrap() as u32))
                    .collect();
                env.step_continuous(&a).unwrap();
            }
            let mut want_finished = Vec::new();
            for i in 0..env.num_envs() {
                let r = f64::from_bits(v["r"][i].as_u64().unwrap());
                assert_eq!(env.rewards()[i], r as f32, "line {line_no} env {i}: reward");
                assert_eq!(
                    env.terminated()[i],
                    v["term"][i] == 1,
                    "line {line_no} env {i}: terminated"
                );
                assert_eq!(
                    env.truncated()[i],
                    v["trunc"][i] == 1,
                    "line {line_no} env {i}: truncated"
                );
                ret[i] += r;
                len[i] += 1;
                let want_final = &v["final_obs"][i];
                let got_final = env
                    .final_obs(i)
                    .map(|o| o.iter().map(|x| x.to_bits()).collect::<Vec<_>>());
                if want_final.is_null() {
                    assert_eq!(got_final, None, "line {line_no} env {i}: final obs");
                } else {
                    let want: Vec<u32> = want_final
                        .as_array()
                        .unwrap()
                        .iter()
                        .map(|b| b.as_u64().unwrap() as u32)
                        .collect();
                    assert_eq!(got_final, Some(want), "line {line_no} env {i}: final obs");
                    finals += 1;
                    want_finished.push((ret[i], len[i]));
                    (ret[i], len[i]) = (0.0, 0);
                }
            }
            let got_finished: Vec<(f64, usize)> =
                env.finished_episodes().iter().map(|e| (e.ret, e.len)).collect();
            assert_eq!(got_finished, want_finished, "line {line_no}: finished episodes");
            episodes += got_finished.len();
        }
        let env = vec.as_ref().unwrap();
        let got: Vec<u32> = env.obs().iter().map(|x| x.to_bits()).collect();
        let want: Vec<u32> = bits_rows(&v["obs"]).concat();
        assert_eq!(got, want, "line {line_no}: obs");
    }
    assert!(
        finals >= 10 && episodes == finals,
        "the fixture should end many episodes ({finals})"
    );
}
