//! `hive doctor CONFIG`: seed 000's checklist of RL pitfalls (Hämäläinen's lecture notes, "Checklist for
//! avoiding common pitfalls"), checked on a short random rollout before anything trains.
//!
//! The rollout plays the config's env (with its `[fps]` / `[double_pendulum]` / `[drone]` keys) with
//! uniformly random actions and records per-step rewards (times `ppo.reward_scale` for PPO), episode
//! lengths and how they ended, and, for `f32` observations, each dimension's mean and spread. Each
//! [`Finding`] names the checklist item it breaks, what was seen, and the config key to change.
//!
//! What it checks, by the seed's item numbers:
//! - **2** iteration budget: an update that sees less than one random episode (PPO: `n_steps` per env
//!   times envs and actors), a replay that holds fewer than 10 episodes (DQN `buffer_size`), episodes that
//!   end within a few steps;
//! - **4** reward range: per-step rewards far from ±1 (99th percentile of |r| above 10 or below 0.01),
//!   unless `ppo.norm_reward` rescales them (DQN: only with the MSE loss; Huber bounds the gradient);
//! - **5** terminal states: episodes that end in a failure (not at the time limit, with no reward of
//!   their own at the end) after negative per-step rewards, so that dying early raises the return;
//! - **6** rewards that guide learning: every step of every episode got the same reward and no
//!   episode ended early, so no iteration can tell one behaviour from another;
//! - **7** initial policy: a Gaussian policy whose initial std (`ppo.log_std_init`) is under a tenth of
//!   the action range (it rarely tries the bounds) or over three times it (most actions are clipped);
//! - **10** network for the observations: pixels into an MLP (`ppo.network`), and — Hive's addition to
//!   the same item — `f32` observations far from unit scale without `ppo.norm_obs`.
//!
//! Items 1, 3, 8, 9, 11 and 12 (a Markov state, the initial-state distribution, the action
//! parameterisation and frequency, reference data, "you get what you reward") need a person's judgement:
//! the report lists them as not checked. The rollout uses its own generators, so running the doctor
//! before `hive train` changes nothing in the run.

use hive_common::config::Config;
use hive_common::env::{Action, Env, ObsDtype, Space, registry};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Env steps of the random rollout that `hive train` runs before it trains (the doctor's default is
/// larger: [`DEFAULT_STEPS`]).
pub const TRAIN_STEPS: usize = 4096;
/// Env steps of `hive doctor`'s rollout unless `--steps` says otherwise.
pub const DEFAULT_STEPS: u64 = 20_000;

/// `hive doctor CONFIG [--set KEY=VALUE] [--steps N] [--json]`.
#[derive(clap::Args, Debug)]
pub struct DoctorArgs {
    /// Experiment file (TOML), as for `hive train`; none: the built-in default.
    pub config: Option<std::path::PathBuf>,
    /// Override a config key: `--set ppo.reward_scale=0.1` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Env steps of the random rollout.
    #[arg(long, default_value_t = DEFAULT_STEPS, value_parser = clap::value_parser!(u64).range(1..=100_000_000))]
    pub steps: u64,
    /// Print one JSON line instead of the report.
    #[arg(long)]
    pub json: bool,
}

/// One pitfall found: which checklist item, what was seen, what to change.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Finding {
    /// The seed's item number (1-12).
    pub item: u8,
    /// The item, shortened.
    pub check: &'static str,
    /// What the rollout showed.
    pub detail: String,
    /// The config key (or keys) that change it.
    pub key: String,
}

/// How one episode of the rollout ended.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Episode {
    length: usize,
    /// Mean reward of every step but the last.
    mean_before_last: f64,
    last_reward: f64,
    terminated: bool,
    success: Option<bool>,
}

/// What the random rollout saw.
#[derive(Debug, Clone, PartialEq)]
pub struct Rollout {
    pub steps: usize,
    /// Per-step rewards as the learner sees them (`ppo.reward_scale` applied for PPO).
    rewards: Vec<f64>,
    episodes: Vec<Episode>,
    /// Per `f32` observation dimension: mean and standard deviation (empty for pixels).
    obs_moments: Vec<(f64, f64)>,
    obs_dtype: ObsDtype,
    obs_shape: Vec<usize>,
    action_space: Space,
    max_episode_steps: Option<usize>,
}

/// Play `steps` env steps of `cfg`'s env with uniformly random actions (seeded from `cfg.run.seed`).
pub fn rollout(cfg: &Config, steps: usize) -> Result<Rollout, String> {
    let mut env = registry::make(&cfg.run.env, &cfg.env_params()).map_err(|e| e.to_string())?;
    let obs_space = env.observation_space();
    let action_space = env.action_space();
    let obs_shape = match &obs_space {
        Space::Box { shape, .. } => shape.clone(),
        other => vec![other.flat_len()],
    };
    let dtype = env.obs_dtype();
    let n = obs_space.flat_len();
    let scale = if matches!(cfg.run.algo.as_str(), "ppo" | "ppo_cma") {
        cfg.ppo.reward_scale
    } else {
        1.0
    };
    // Its own generator: the doctor must not touch anything the run draws from.
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.run.seed ^ 0xd0c7_0d0c_7000);
    let mut obs_f = vec![0f32; if dtype == ObsDtype::F32 { n } else { 0 }];
    let mut obs_u = vec![0u8; if dtype == ObsDtype::U8 { n } else { 0 }];
    let mut sums = vec![(0f64, 0f64); obs_f.len()];
    let observe = |obs: &[f32], sums: &mut Vec<(f64, f64)>| {
        for (s, &x) in sums.iter_mut().zip(obs) {
            s.0 += x as f64;
            s.1 += (x as f64) * (x as f64);
        }
    };
    let reset = |env: &mut Box<dyn Env>, seed, f: &mut [f32], u: &mut [u8]| match dtype {
        ObsDtype::F32 => env.reset(seed, f),
        ObsDtype::U8 => env.reset_u8(seed, u),
    };
    reset(&mut env, Some(cfg.run.seed), &mut obs_f, &mut obs_u);
    let mut observed = 0usize;
    if dtype == ObsDtype::F32 {
        observe(&obs_f, &mut sums);
        observed += 1;
    }
    let mut act_f = vec![0f32; action_space.flat_len()];
    let mut act_m = vec![0usize; action_space.flat_len()];
    let mut rewards = Vec::with_capacity(steps);
    let mut episodes = Vec::new();
    let mut episode_start = 0usize;
    for _ in 0..steps {
        let action = match &action_space {
            Space::Discrete(k) => Action::Discrete(rng.random_range(0..*k)),
            Space::Box { low, high, .. } => {
                for ((a, &l), &h) in act_f.iter_mut().zip(low).zip(high) {
                    *a = if l.is_finite() && h.is_finite() && l < h {
                        rng.random_range(l..h)
                    } else {
                        rng.random_range(-1.0..1.0)
                    };
                }
                Action::Continuous(&act_f)
            }
            Space::MultiDiscrete(ks) => {
                for (a, &k) in act_m.iter_mut().zip(ks) {
                    *a = rng.random_range(0..k.max(1));
                }
                Action::MultiDiscrete(&act_m)
            }
        };
        let step = match dtype {
            ObsDtype::F32 => env.step(action, &mut obs_f),
            ObsDtype::U8 => env.step_u8(action, &mut obs_u),
        };
        rewards.push(step.reward * scale);
        if step.terminated || step.truncated {
            let ep = &rewards[episode_start..];
            let (last, before) = ep.split_last().expect("an episode has at least its last step");
            episodes.push(Episode {
                length: ep.len(),
                mean_before_last: if before.is_empty() {
                    0.0
                } else {
                    before.iter().sum::<f64>() / before.len() as f64
                },
                last_reward: *last,
                terminated: step.terminated,
                success: env.success(),
            });
            episode_start = rewards.len();
            reset(&mut env, None, &mut obs_f, &mut obs_u);
        }
        if dtype == ObsDtype::F32 {
            observe(&obs_f, &mut sums);
            observed += 1;
        }
    }
    let obs_moments = sums
        .iter()
        .map(|&(s, s2)| {
            let mean = s / observed as f64;
            (mean, (s2 / observed as f64 - mean * mean).max(0.0).sqrt())
        })
        .collect();
    Ok(Rollout {
        steps,
        rewards,
        episodes,
        obs_moments,
        obs_dtype: dtype,
        obs_shape,
        action_space,
        max_episode_steps: env.max_episode_steps(),
    })
}

/// The `q`-quantile (0..=1) of `xs`, nearest rank.
fn quantile(mut xs: Vec<f64>, q: f64) -> f64 {
    if xs.is_empty() {
        return 0.0;
    }
    xs.sort_by(f64::total_cmp);
    xs[((xs.len() - 1) as f64 * q).round() as usize]
}

/// `x` to 3 significant digits, for the report.
fn sig(x: f64) -> String {
    if x == 0.0 || !x.is_finite() {
        return format!("{x}");
    }
    let digits = (2 - x.abs().log10().floor() as i32).max(0) as usize;
    format!("{x:.digits$}")
}

/// The config keys that shape an env's reward, for findings about it.
fn reward_keys(env: &str) -> &'static str {
    if env.starts_with("CartDoublePendulum") {
        "double_pendulum.alive_bonus (or the other double_pendulum reward coefficients)"
    } else if env.starts_with("Fps-DeadlyCorridor") {
        "fps.corridor_* (the shaped reward coefficients)"
    } else if env.starts_with("Drone") {
        "the drone reward keys (drone.*)"
    } else {
        "none: this env's rewards are fixed (Gymnasium's); change the env or the algorithm's reward keys"
    }
}

/// The pitfalls that `r` shows for `cfg`.
pub fn findings(cfg: &Config, r: &Rollout) -> Vec<Finding> {
    let mut out = Vec::new();
    // PPO-CMA collects and scales rewards with PPO's keys; its initial std is its own (item 7: PPO only).
    let ppo = matches!(cfg.run.algo.as_str(), "ppo" | "ppo_cma");
    let episodes = &r.episodes;
    let mean_len = if episodes.is_empty() {
        // No episode ended: at least as long as the rollout.
        r.steps as f64
    } else {
        episodes.iter().map(|e| e.length as f64).sum::<f64>() / episodes.len() as f64
    };
    let len_text = if episodes.is_empty() {
        format!("no random episode ended within {} steps", r.steps)
    } else {
        format!(
            "a random episode lasts {mean_len:.1} steps on average ({} episodes)",
            episodes.len()
        )
    };

    // 2: the iteration budget against the episodes.
    if ppo {
        let per_update = cfg.ppo.n_steps * cfg.run.num_envs * cfg.run.actors;
        if mean_len > per_update as f64 {
            out.push(Finding {
                item: 2,
                check: "iteration simulation budget",
                detail: format!(
                    "an update collects {per_update} steps (n_steps {} x {} envs x {} actors) but {len_text}: \
                     fewer than one episode per update",
                    cfg.ppo.n_steps, cfg.run.num_envs, cfg.run.actors
                ),
                key: "ppo.n_steps (or num_envs)".into(),
            });
        }
    } else if cfg.run.algo == "dqn" && (cfg.dqn.buffer_size as f64) < 10.0 * mean_len {
        out.push(Finding {
            item: 2,
            check: "experience replay buffer",
            detail: format!(
                "the replay holds {} transitions but {len_text}: fewer than 10 episodes",
                cfg.dqn.buffer_size
            ),
            key: "dqn.buffer_size".into(),
        });
    }
    if !episodes.is_empty() && mean_len < 3.0 {
        out.push(Finding {
            item: 2,
            check: "iteration simulation budget",
            detail: format!("{len_text}: episodes end before a policy can act on what it sees"),
            key: format!("the env's episode end ({})", reward_keys(&cfg.run.env)),
        });
    }

    // 4: the reward range, as the learner sees it.
    let normalised = ppo && cfg.ppo.norm_reward;
    let bounded = cfg.run.algo == "dqn" && cfg.dqn.loss == "huber";
    // CMA-ES uses only the ranks of its fitnesses: the rewards' scale does not reach it.
    let ranked = cfg.run.algo == "cmaes";
    let abs: Vec<f64> = r.rewards.iter().map(|x| x.abs()).collect();
    let p99 = quantile(abs, 0.99);
    if !normalised && !bounded && !ranked && (p99 > 10.0 || (p99 > 0.0 && p99 < 0.01)) {
        out.push(Finding {
            item: 4,
            check: "rewards in a reasonable range, e.g. -1...1",
            detail: format!(
                "99% of per-step rewards{} are within +-{}: far from +-1",
                if ppo { " (times ppo.reward_scale)" } else { "" },
                sig(p99)
            ),
            key: if ppo {
                format!(
                    "ppo.reward_scale (e.g. {}) or ppo.norm_reward = true",
                    sig(1.0 / p99)
                )
            } else {
                "dqn.loss = \"huber\"".into()
            },
        });
    }

    // 5: failures that end a stream of negative rewards.
    let failures: Vec<&Episode> = episodes
        .iter()
        .filter(|e| {
            e.terminated && e.success != Some(true) && e.length > 1 && e.last_reward <= e.mean_before_last
        })
        .collect();
    if !failures.is_empty() {
        let living = failures.iter().map(|e| e.mean_before_last).sum::<f64>() / failures.len() as f64;
        if living < 0.0 {
            out.push(Finding {
                item: 5,
                check: "terminating at failures needs rewards that are never negative",
                detail: format!(
                    "{} of {} random episodes ended in a failure after {} reward per step: \
                     ending sooner raises the return",
                    failures.len(),
                    episodes.len(),
                    sig(living)
                ),
                key: reward_keys(&cfg.run.env).into(),
            });
        }
    }

    // 6: no reward signal at all.
    let constant = r.rewards.windows(2).all(|w| w[0] == w[1]);
    if constant && !episodes.iter().any(|e| e.terminated) {
        out.push(Finding {
            item: 6,
            check: "each iteration must discover rewards that guide learning",
            detail: format!(
                "every random step got the reward {} and no episode ended early: nothing to learn from",
                r.rewards.first().copied().unwrap_or(0.0)
            ),
            key: reward_keys(&cfg.run.env).into(),
        });
    }

    // 7: the initial Gaussian against the action bounds.
    if let (true, Space::Box { low, high, .. }) = (cfg.run.algo == "ppo", &r.action_space) {
        let std = cfg.ppo.log_std_init.exp();
        let half: Vec<f64> = low
            .iter()
            .zip(high)
            .filter(|(l, h)| l.is_finite() && h.is_finite())
            .map(|(&l, &h)| (h as f64 - l as f64) / 2.0)
            .collect();
        if let Some(&widest) = half.iter().max_by(|a, b| a.total_cmp(b)) {
            let narrowest = half.iter().copied().fold(f64::INFINITY, f64::min);
            if std < widest / 10.0 || std > 3.0 * narrowest {
                out.push(Finding {
                    item: 7,
                    check: "the initial policy must be able to generate all actions of interest",
                    detail: format!(
                        "the initial std is {} (ppo.log_std_init {}) against actions within +-{}: {}",
                        sig(std),
                        cfg.ppo.log_std_init,
                        sig(widest),
                        if std < widest / 10.0 {
                            "it will rarely try the bounds"
                        } else {
                            "most actions fall outside the bounds and are clipped"
                        }
                    ),
                    key: format!("ppo.log_std_init (e.g. {:.2})", (widest / 2.0).ln()),
                });
            }
        }
    }

    // 10: the network for the observations.
    let pixels = r.obs_dtype == ObsDtype::U8 && r.obs_shape.len() == 3;
    if ppo && pixels && cfg.ppo.network == "mlp" {
        out.push(Finding {
            item: 10,
            check: "the network architecture for the observations",
            detail: format!(
                "observations are {:?} pixels but ppo.network is an MLP",
                r.obs_shape
            ),
            key: "ppo.network = \"nature_cnn\"".into(),
        });
    }
    if ppo && !cfg.ppo.norm_obs {
        let off: Vec<String> = r
            .obs_moments
            .iter()
            .enumerate()
            .filter(|(_, (m, s))| {
                let scale = (m * m + s * s).sqrt();
                *s > 0.0 && !(0.05..=5.0).contains(&scale)
            })
            .map(|(i, (m, s))| format!("{i} (mean {}, std {})", sig(*m), sig(*s)))
            .collect();
        if !off.is_empty() {
            out.push(Finding {
                item: 10,
                check: "the network architecture for the observations (input scale)",
                detail: format!(
                    "observation dimensions far from unit scale under a random policy: {}",
                    off.join(", ")
                ),
                key: "ppo.norm_obs = true".into(),
            });
        }
    }
    out
}

/// The items a person has to judge.
pub const NOT_CHECKED: &str = "not checked (need a person): 1 Markov state, 3 initial states, \
    8 action parameterisation, 9 action frequency, 11 reference data, 12 you get what you reward";

/// One line for `hive train`'s start: "doctor: no findings" or the items and keys.
pub fn summary_line(found: &[Finding]) -> String {
    if found.is_empty() {
        return "doctor: no findings in a short random rollout".into();
    }
    let items: Vec<String> = found
        .iter()
        .map(|f| format!("{} {} ({})", f.item, f.check, f.key))
        .collect();
    format!(
        "doctor: {} finding{}: {}; details: hive doctor CONFIG",
        found.len(),
        if found.len() == 1 { "" } else { "s" },
        items.join("; ")
    )
}

/// `hive doctor`: the report (or JSON line) for `cfg`, resolved from `args` as `hive train` does.
pub fn run(cfg: &Config, args: &DoctorArgs) -> Result<String, String> {
    let r = rollout(cfg, args.steps as usize)?;
    let found = findings(cfg, &r);
    if args.json {
        return Ok(serde_json::json!({
            "env": cfg.run.env,
            "algo": cfg.run.algo,
            "steps": r.steps,
            "episodes": r.episodes.len(),
            "findings": found,
        })
        .to_string());
    }
    let mut text = format!(
        "hive doctor: {} on {}, {} random steps, {} episodes (seed 000's checklist)\n",
        cfg.run.algo,
        cfg.run.env,
        r.steps,
        r.episodes.len()
    );
    if found.is_empty() {
        text.push_str("no findings\n");
    }
    for f in &found {
        text.push_str(&format!(
            "- item {}, {}: {}\n  change: {}\n",
            f.item, f.check, f.detail, f.key
        ));
    }
    text.push_str(NOT_CHECKED);
    text.push('\n');
    if let Some(limit) = r.max_episode_steps {
        text.push_str(&format!("(time limit {limit} steps)\n"));
    }
    Ok(text)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(text: &str) -> Config {
        hive_common::config::from_str(text, "t.toml", &[]).unwrap()
    }

    fn items(text: &str) -> Vec<u8> {
        let c = cfg(text);
        findings(&c, &rollout(&c, 5000).unwrap())
            .iter()
            .map(|f| f.item)
            .collect()
    }

    #[test]
    fn the_default_cartpole_ppo_is_clean() {
        assert_eq!(items(""), Vec::<u8>::new());
    }

    #[test]
    fn pendulum_rewards_far_from_one_are_found_and_scaling_them_fixes_it() {
        // Pendulum's rewards reach -16 a step.
        let raw = items("env = \"Pendulum-v1\"\n[ppo]\nn_steps = 1024\n");
        assert!(raw.contains(&4), "{raw:?}");
        let scaled = items("env = \"Pendulum-v1\"\n[ppo]\nn_steps = 1024\nreward_scale = 0.1\n");
        assert!(!scaled.contains(&4), "{scaled:?}");
        let normalised = items("env = \"Pendulum-v1\"\n[ppo]\nn_steps = 1024\nnorm_reward = true\n");
        assert!(!normalised.contains(&4), "{normalised:?}");
    }

    #[test]
    fn an_update_shorter_than_an_episode_is_found() {
        // Pendulum's episodes last 200 steps; 8 envs x 16 steps is 128.
        let found = items("env = \"Pendulum-v1\"\n[ppo]\nn_steps = 16\nreward_scale = 0.1\n");
        assert!(found.contains(&2), "{found:?}");
    }

    #[test]
    fn a_tiny_initial_std_is_found() {
        let found =
            items("env = \"Pendulum-v1\"\n[ppo]\nn_steps = 1024\nreward_scale = 0.1\nlog_std_init = -5\n");
        assert!(found.contains(&7), "{found:?}");
        let fine = items("env = \"Pendulum-v1\"\n[ppo]\nn_steps = 1024\nreward_scale = 0.1\n");
        assert!(!fine.contains(&7), "{fine:?}");
    }

    #[test]
    fn pixels_into_an_mlp_are_found() {
        let found = items("env = \"DotCenter-v0\"\n");
        assert!(found.contains(&10), "{found:?}");
        let cnn = items("env = \"DotCenter-v0\"\n[ppo]\nnetwork = \"nature_cnn\"\n");
        assert!(!cnn.contains(&10), "{cnn:?}");
    }

    #[test]
    fn the_swing_up_without_an_alive_bonus_teaches_leaving_the_rail() {
        // Hanging costs reward every step and leaving the rail ends the episode: the first swing-up run
        // learned exactly that (docs/continuous.md).
        let base = "env = \"CartDoublePendulum-v0\"\n[ppo]\nn_steps = 1024\n[double_pendulum]\ntask = \"swing_up\"\n";
        let found = items(&format!("{base}alive_bonus = 0\n"));
        assert!(found.contains(&5), "{found:?}");
        let fixed = items(&format!("{base}alive_bonus = 2\n"));
        assert!(!fixed.contains(&5), "{fixed:?}");
    }

    #[test]
    fn acrobot_s_goal_is_not_a_failure() {
        // -1 a step until the goal ends the episode with 0: reaching it sooner is the point.
        assert!(!items("env = \"Acrobot-v1\"\n[ppo]\nn_steps = 512\n").contains(&5));
    }

    #[test]
    fn the_summary_line_names_items_and_keys() {
        let c = cfg("env = \"Pendulum-v1\"\n[ppo]\nn_steps = 16\n");
        let line = summary_line(&findings(&c, &rollout(&c, 2000).unwrap()));
        assert!(line.starts_with("doctor: "), "{line}");
        assert!(
            line.contains("ppo.n_steps") && line.contains("ppo.reward_scale"),
            "{line}"
        );
        assert_eq!(summary_line(&[]), "doctor: no findings in a short random rollout");
    }
}
