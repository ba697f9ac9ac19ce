//! `hive drone-eval`: test a trained drone model (a run directory of `hive train` on a drone env) on its
//! own world or on others (other drone and target counts: the generalisation tables), and the look-ahead
//! heuristic on the same episodes.
//!
//! A drone run directory holds `config.toml` (the resolved config) and `model.f32` (the Q-network's flat
//! parameters, little-endian f32, over the spec the config implies).

use crate::progress::Progress;
use std::path::{Path, PathBuf};

use hive_common::config;
use hive_learner::drone::{self, DroneEval, Policy};

/// Write the model's parameters as `dir/model.f32`.
pub fn save_model(dir: &Path, params: &[f32]) -> Result<(), String> {
    let bytes: Vec<u8> = params.iter().flat_map(|x| x.to_le_bytes()).collect();
    let path = dir.join("model.f32");
    std::fs::write(&path, bytes).map_err(|e| format!("cannot write {}: {e}", path.display()))
}

/// Read `model.f32`.
pub fn load_model(path: &Path) -> Result<Vec<f32>, String> {
    let bytes = std::fs::read(path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    if bytes.len() % 4 != 0 {
        return Err(format!(
            "{}: {} bytes is not a whole number of f32 values",
            path.display(),
            bytes.len()
        ));
    }
    Ok(bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect())
}

/// The command line of `hive drone-eval`.
#[derive(Debug, Clone, clap::Args)]
pub struct DroneEvalArgs {
    /// A drone run directory (config.toml + model.f32), or a config file (then only --lookahead runs).
    pub target: PathBuf,
    /// Override keys of the world it is tested on: `--set drone.targets=3`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Test episodes per setting.
    #[arg(long, default_value_t = 200)]
    pub episodes: usize,
    /// Drone counts of a generalisation table, e.g. `1,2,3,4` (with --targets).
    #[arg(long, value_delimiter = ',')]
    pub drones: Vec<usize>,
    /// Target counts of a generalisation table, e.g. `1,2,3,4`.
    #[arg(long, value_delimiter = ',')]
    pub targets: Vec<usize>,
    /// Test the model epsilon-greedily with this epsilon (0: greedy).
    #[arg(long, default_value_t = 0.0)]
    pub epsilon: f64,
    /// Also run the look-ahead heuristic with these horizons, e.g. `1,2,3,4,5`.
    #[arg(long, value_delimiter = ',')]
    pub lookahead: Vec<usize>,
}

/// One test as printed.
fn line(what: &str, drones: usize, targets: usize, e: &DroneEval) -> serde_json::Value {
    serde_json::json!({
        "policy": what,
        "drones": drones,
        "targets": targets,
        "episodes": e.episodes,
        "success_rate": e.success_rate,
        "reached_rate": e.reached_rate,
        "mean_reward_per_step": (e.mean_reward_per_step * 1e4).round() / 1e4,
        "us_per_decision": (e.us_per_decision * 100.0).round() / 100.0,
    })
}

/// Run `hive drone-eval`; returns the text it printed (JSON lines, then a markdown table for a grid).
pub fn run(args: &DroneEvalArgs) -> Result<String, String> {
    let is_run = args.target.is_dir();
    let cfg_path = if is_run {
        args.target.join("config.toml")
    } else {
        args.target.clone()
    };
    let base = config::load(&cfg_path, &args.sets).map_err(|e| e.to_string())?;
    if !drone::is_drone_env(&base.run.env) {
        return Err(format!(
            "{} is not a drone config (env = {})",
            cfg_path.display(),
            base.run.env
        ));
    }
    let model = if is_run {
        Some(load_model(&args.target.join("model.f32"))?)
    } else {
        None
    };
    let drones = if args.drones.is_empty() {
        vec![base.drone.drones]
    } else {
        args.drones.clone()
    };
    let targets = if args.targets.is_empty() {
        vec![base.drone.targets]
    } else {
        args.targets.clone()
    };
    let mut out = String::new();
    let mut table = Vec::new();
    // One step per evaluation (a world x a policy): a grid with look-ahead can run for minutes.
    let per_world = usize::from(model.is_some()) + args.lookahead.len();
    let mut progress = Progress::new((drones.len() * targets.len() * per_world) as u64, "drone-eval");
    let mut done = 0u64;
    for &n in &drones {
        for &k in &targets {
            let mut sets = args.sets.clone();
            sets.push(format!("drone.drones={n}"));
            sets.push(format!("drone.targets={k}"));
            // Fixed layouts belong to one drone/target count; a grid over counts places at random.
            if !args.drones.is_empty() || !args.targets.is_empty() {
                sets.push("drone.fixed_starts=[]".into());
                sets.push("drone.fixed_targets=[]".into());
            }
            let cfg = config::load(&cfg_path, &sets).map_err(|e| e.to_string())?;
            let view = drone::view_of(&cfg).map_err(|e| e.to_string())?;
            let seed = cfg.run.seed + 100_000;
            if let Some(params) = &model {
                // The network of the *trained* world (a distributed one fits every drone count).
                let spec = drone::network_for(&base).map_err(|e| e.to_string())?;
                let (policy, name) = if args.epsilon > 0.0 {
                    (
                        Policy::EpsGreedy(&spec, params, args.epsilon),
                        format!("dqn-eps{}", args.epsilon),
                    )
                } else {
                    (Policy::Greedy(&spec, params), "dqn".to_string())
                };
                let e = drone::evaluate(&cfg.drone_params(), view, policy, args.episodes, seed)
                    .map_err(|e| e.to_string())?;
                out.push_str(&format!("{}\n", line(&name, n, k, &e)));
                table.push((n, k, e.success_rate));
                done += 1;
                let msg = format!(
                    "{n} drones, {k} targets, {name}: {:.1}% success",
                    100.0 * e.success_rate
                );
                progress.set(done, &msg);
            }
            for &t in &args.lookahead {
                let e = drone::evaluate(
                    &cfg.drone_params(),
                    view,
                    Policy::Lookahead(t),
                    args.episodes,
                    seed,
                )
                .map_err(|e| e.to_string())?;
                out.push_str(&format!("{}\n", line(&format!("lookahead-{t}"), n, k, &e)));
                done += 1;
                let msg = format!(
                    "{n} drones, {k} targets, lookahead {t}: {:.1}% success",
                    100.0 * e.success_rate
                );
                progress.set(done, &msg);
            }
        }
    }
    progress.finish(&format!("{done} evaluations of {} episodes", args.episodes));
    if table.len() > 1 {
        out.push_str("\n| drones \\ targets |");
        for k in &targets {
            out.push_str(&format!(" {k} |"));
        }
        out.push_str("\n|---|");
        out.push_str(&"---|".repeat(targets.len()));
        for &n in &drones {
            out.push_str(&format!("\n| {n} |"));
            for &k in &targets {
                let s = table
                    .iter()
                    .find(|(a, b, _)| *a == n && *b == k)
                    .map(|t| t.2)
                    .unwrap_or(f64::NAN);
                out.push_str(&format!(" {:.1}% |", 100.0 * s));
            }
        }
        out.push('\n');
    }
    Ok(out)
}
