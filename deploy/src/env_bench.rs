//! `hive env bench ID`: how fast one env steps on one core, with random actions and every observation
//! written (for a pixel env, every frame rendered), auto-resetting finished episodes. One JSON line with
//! `--json`: `env`, `steps_per_s`, and for pixel envs `frames_per_s` (one frame per step: with
//! `fps.frame_skip = k` each step runs k tics but renders one frame).

use std::time::Instant;

use hive_common::config;
use hive_common::env::{Action, ObsDtype, Space, registry};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::json;

/// What one bench measured.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvBench {
    pub env: String,
    pub steps: u64,
    pub seconds: f64,
    pub episodes: u64,
    /// Whether the observation is an image (then a step renders a frame).
    pub pixels: bool,
}

impl EnvBench {
    pub fn steps_per_s(&self) -> f64 {
        self.steps as f64 / self.seconds.max(1e-9)
    }

    /// The JSON line `--json` prints.
    pub fn json(&self) -> serde_json::Value {
        let mut v = json!({
            "env": self.env,
            "steps_per_s": self.steps_per_s().round(),
            "steps": self.steps,
            "episodes": self.episodes,
            "seconds": self.seconds,
        });
        if self.pixels {
            v["frames_per_s"] = json!(self.steps_per_s().round());
        }
        v
    }
}

/// Step `id` (built from the defaults with `sets` applied, e.g. `fps.frame_skip=4`) for `seconds`.
pub fn bench(id: &str, seconds: f64, seed: u64, sets: &[String]) -> Result<EnvBench, String> {
    let cfg = config::from_str("", "--set", sets).map_err(|e| e.to_string())?;
    let mut env = registry::make(id, &cfg.env_params()).map_err(|e| e.to_string())?;
    let pixels = registry::entry(id).is_some_and(|e| e.observation.ends_with("image"));
    let space = env.action_space();
    let len = env.observation_space().flat_len();
    let (mut f32_obs, mut u8_obs) = (Vec::new(), Vec::new());
    let u8 = env.obs_dtype() == ObsDtype::U8;
    if u8 {
        u8_obs.resize(len, 0);
        env.reset_u8(Some(seed), &mut u8_obs);
    } else {
        f32_obs.resize(len, 0.0);
        env.reset(Some(seed), &mut f32_obs);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut continuous = vec![
        0.0f32;
        if let Space::Box { low, .. } = &space {
            low.len()
        } else {
            0
        }
    ];
    let mut multi = vec![
        0usize;
        if let Space::MultiDiscrete(n) = &space {
            n.len()
        } else {
            0
        }
    ];
    let (mut steps, mut episodes) = (0u64, 0u64);
    let start = Instant::now();
    loop {
        // The clock is read every 256 steps, so it costs nothing next to the steps.
        for _ in 0..256 {
            let action = match &space {
                Space::Discrete(n) => Action::Discrete(rng.random_range(0..*n)),
                Space::Box { low, high, .. } => {
                    for ((a, l), h) in continuous.iter_mut().zip(low).zip(high) {
                        *a = rng.random_range(l.max(-1e6)..=h.min(1e6));
                    }
                    Action::Continuous(&continuous)
                }
                Space::MultiDiscrete(n) => {
                    for (a, n) in multi.iter_mut().zip(n) {
                        *a = rng.random_range(0..*n);
                    }
                    Action::MultiDiscrete(&multi)
                }
            };
            let s = if u8 {
                env.step_u8(action, &mut u8_obs)
            } else {
                env.step(action, &mut f32_obs)
            };
            steps += 1;
            if s.terminated || s.truncated {
                episodes += 1;
                if u8 {
                    env.reset_u8(None, &mut u8_obs);
                } else {
                    env.reset(None, &mut f32_obs);
                }
            }
        }
        let elapsed = start.elapsed().as_secs_f64();
        if elapsed >= seconds {
            return Ok(EnvBench {
                env: id.to_string(),
                steps,
                seconds: elapsed,
                episodes,
                pixels,
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_env_benches_and_pixel_envs_report_frames() {
        for id in registry::ids() {
            let b = bench(id, 0.0, 1, &[]).unwrap_or_else(|e| panic!("{id}: {e}"));
            assert!(b.steps >= 256, "{id}");
            let j = b.json();
            assert_eq!(j["env"], id);
            assert!(j["steps_per_s"].as_f64().is_some_and(|s| s > 0.0), "{j}");
            assert_eq!(j.get("frames_per_s").is_some(), b.pixels, "{j}");
        }
        assert!(bench("Fps-Basic-v0", 0.0, 1, &[]).unwrap().pixels);
        assert!(!bench("CartPole-v1", 0.0, 1, &[]).unwrap().pixels);
        let e = bench("Nope-v0", 0.0, 1, &[]).unwrap_err();
        assert!(e.contains("unknown environment"), "{e}");
        let e = bench(
            "Fps-DeadlyCorridor-v0",
            0.0,
            1,
            &["fps.difficulty=extreme".into()],
        )
        .unwrap_err();
        assert!(
            e.contains("fps.difficulty") && e.contains("easy, medium, hard"),
            "{e}"
        );
    }
}
