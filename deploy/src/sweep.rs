//! `hive sweep`: the thesis's iterative adaptive hyper-parameter search (section 3.2.5, Figure 3.7).
//!
//! Round 1 tries, for every parameter, its two limits plus `attempts − 2` more values inside (equally
//! spaced for `--search grid`, uniform for `random`; `attempts = 0` tries only the middle), and trains one
//! run per combination (the Cartesian product). Each later round narrows every parameter to its *best
//! region* — the interval between the two neighbours of its best value so far among the values tried
//! in the current region — and tries 2 new values inside it (at 1/3 and 2/3 for grid, uniform for
//! random), again over all combinations. A value's score is the best score of the trials that used it.
//! (The thesis says "the best region" without defining it; the bracket around the best value is the
//! reading that never loses the optimum of a unimodal score. Grid narrows it to ≤ 2/3 per round.)
//!
//! Each trial is a separate `hive train CONFIG --set key=value … --quiet --run-dir DIR` child process,
//! `--parallel` at a time, its output in `DIR/trial-NNN.log`, and a progress display counts the trials
//! done of those planned (at most 2 per parameter in each later round); its score is a field of the JSON summary line (`--metric`, default
//! `mean_reward_per_step` for drone configs, as the thesis's Figure 5.1, else `eval_return_mean`). The results table is printed and written
//! with the best setting to `DIR/sweep.md` and `DIR/best.toml`.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use hive_common::algorithm::Algorithm;
use hive_common::config::{self, all_keys};

use crate::progress::Progress;

/// A parameter and its limits: `gamma=0.5..0.99`.
#[derive(Debug, Clone, PartialEq)]
pub struct Param {
    /// The full config key (`dqn.gamma`).
    pub key: String,
    pub lo: f64,
    pub hi: f64,
    /// Whether the key takes integers (values are rounded).
    pub integer: bool,
}

/// How new values are placed inside a region.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Search {
    Grid,
    Random,
}

/// The state of the search: every trial so far (values in parameter order, score).
#[derive(Debug, Clone, Default)]
pub struct SearchState {
    pub trials: Vec<(Vec<f64>, f64)>,
}

/// Parse `name=lo..hi`; a bare name (`gamma`) is resolved to the key of that leaf, preferring the
/// section of `algorithm` (`dqn.gamma` for a DQN config) when several sections have it.
pub fn parse_param(arg: &str, algorithm: Algorithm) -> Result<Param, String> {
    let (name, range) = arg
        .split_once('=')
        .ok_or_else(|| format!("--param {arg}: expected NAME=LO..HI, e.g. gamma=0.5..0.99"))?;
    let (lo, hi) = range
        .split_once("..")
        .ok_or_else(|| format!("--param {arg}: expected a range LO..HI"))?;
    let num = |s: &str| {
        s.trim()
            .parse::<f64>()
            .map_err(|_| format!("--param {arg}: `{s}` is not a number"))
    };
    let (lo, hi) = (num(lo)?, num(hi)?);
    if lo >= hi || lo.is_nan() || hi.is_nan() {
        return Err(format!("--param {arg}: the low limit must be below the high one"));
    }
    let keys = all_keys();
    let name = name.trim();
    let matches: Vec<_> = keys
        .iter()
        .filter(|k| k.name == name || k.name.rsplit('.').next() == Some(name))
        .collect();
    let key = match matches.as_slice() {
        [] => {
            return Err(format!(
                "--param {arg}: no config key `{name}` (see `hive config keys`)"
            ));
        }
        [one] => *one,
        many => many
            .iter()
            .find(|k| k.name == name || k.name.starts_with(&format!("{}.", algorithm.name())))
            .copied()
            .ok_or_else(|| {
                let names: Vec<_> = many.iter().map(|k| k.name.as_str()).collect();
                format!(
                    "--param {arg}: `{name}` is ambiguous; use one of {}",
                    names.join(", ")
                )
            })?,
    };
    if key.kind != "float" && key.kind != "integer" {
        return Err(format!(
            "--param {arg}: `{}` is a {}, not a number",
            key.name, key.kind
        ));
    }
    Ok(Param {
        key: key.name.clone(),
        lo,
        hi,
        integer: key.kind == "integer",
    })
}

fn round(p: &Param, x: f64) -> f64 {
    if p.integer { x.round() } else { x }
}

/// The values of round 1 for one parameter.
pub fn first_values(p: &Param, attempts: usize, search: Search, rng: &mut ChaCha8Rng) -> Vec<f64> {
    let mut v = match attempts {
        0 | 1 => vec![(p.lo + p.hi) / 2.0],
        a => {
            let mut v = vec![p.lo, p.hi];
            for i in 1..a - 1 {
                v.push(match search {
                    Search::Grid => p.lo + (p.hi - p.lo) * i as f64 / (a - 1) as f64,
                    Search::Random => p.lo + (p.hi - p.lo) * rng.random::<f64>(),
                });
            }
            v
        }
    };
    v.iter_mut().for_each(|x| *x = round(p, *x));
    v.sort_by(f64::total_cmp);
    v.dedup();
    v
}

/// The best region of parameter `j` after `state`'s trials: the interval between the two neighbours of
/// its best value among the values tried inside the current region (the best value itself where it is
/// an end), which brackets the optimum when the score is unimodal in that parameter.
pub fn best_region(state: &SearchState, j: usize, region: (f64, f64)) -> (f64, f64) {
    let mut scored: Vec<(f64, f64)> = Vec::new();
    for (values, score) in &state.trials {
        let x = values[j];
        if x < region.0 || x > region.1 {
            continue;
        }
        match scored.iter_mut().find(|(v, _)| *v == x) {
            Some(e) => e.1 = e.1.max(*score),
            None => scored.push((x, *score)),
        }
    }
    scored.sort_by(|a, b| a.0.total_cmp(&b.0));
    if scored.len() < 2 {
        return region;
    }
    let b = (0..scored.len())
        .max_by(|&a, &b| scored[a].1.total_cmp(&scored[b].1).then(b.cmp(&a)))
        .unwrap_or(0);
    // The neighbours of the best value bracket the optimum of a unimodal score.
    let a = b
        .checked_sub(1)
        .map(|i| scored[i].0)
        .unwrap_or(scored[b].0)
        .max(region.0);
    let c = scored
        .get(b + 1)
        .map(|s| s.0)
        .unwrap_or(scored[b].0)
        .min(region.1);
    (a, c)
}

/// Two new values inside a region.
pub fn region_values(p: &Param, region: (f64, f64), search: Search, rng: &mut ChaCha8Rng) -> Vec<f64> {
    let (a, b) = region;
    let mut v: Vec<f64> = match search {
        Search::Grid => vec![a + (b - a) / 3.0, a + 2.0 * (b - a) / 3.0],
        Search::Random => (0..2).map(|_| a + (b - a) * rng.random::<f64>()).collect(),
    };
    v.iter_mut().for_each(|x| *x = round(p, *x));
    v.dedup();
    v
}

/// Every combination of one value per parameter.
pub fn product(values: &[Vec<f64>]) -> Vec<Vec<f64>> {
    let mut out = vec![Vec::new()];
    for vs in values {
        out = out
            .into_iter()
            .flat_map(|prefix| {
                vs.iter().map(move |&v| {
                    let mut p = prefix.clone();
                    p.push(v);
                    p
                })
            })
            .collect();
    }
    out
}

/// Scores a round's settings: `(round, settings) -> one score per setting`.
pub type Objective<'a> = dyn FnMut(usize, &[Vec<f64>]) -> Result<Vec<f64>, String> + 'a;

/// Run the search with `objective` scoring a batch of settings (in the command: training runs; in the
/// tests: a function). Returns every trial.
pub fn search(
    params: &[Param],
    rounds: usize,
    attempts: usize,
    kind: Search,
    seed: u64,
    objective: &mut Objective<'_>,
) -> Result<SearchState, String> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut state = SearchState::default();
    let mut regions: Vec<(f64, f64)> = params.iter().map(|p| (p.lo, p.hi)).collect();
    for round in 0..rounds.max(1) {
        let values: Vec<Vec<f64>> = if round == 0 {
            params
                .iter()
                .map(|p| first_values(p, attempts, kind, &mut rng))
                .collect()
        } else {
            params
                .iter()
                .enumerate()
                .map(|(j, p)| {
                    regions[j] = best_region(&state, j, regions[j]);
                    region_values(p, regions[j], kind, &mut rng)
                })
                .collect()
        };
        let combos = product(&values);
        let scores = objective(round + 1, &combos)?;
        state.trials.extend(combos.into_iter().zip(scores));
    }
    Ok(state)
}

/// The command line of `hive sweep`.
#[derive(Debug, Clone, clap::Args)]
pub struct SweepArgs {
    pub config: PathBuf,
    /// A parameter and its limits, `NAME=LO..HI` (repeatable); NAME is a key or its last part.
    #[arg(long = "param", required = true)]
    pub params: Vec<String>,
    #[arg(long, default_value_t = 3)]
    pub rounds: usize,
    /// Values per parameter in round 1 (limits included); later rounds try 2 per parameter.
    #[arg(long, default_value_t = 2)]
    pub attempts: usize,
    /// Trials run at once.
    #[arg(long, default_value_t = 1)]
    pub parallel: usize,
    #[arg(long, value_enum, default_value_t = Search::Grid)]
    pub search: Search,
    /// Summary field to maximise (default: mean_reward_per_step for drone configs, else eval_return_mean).
    #[arg(long)]
    pub metric: Option<String>,
    /// More `--set` overrides for every trial (e.g. a smaller budget for the search, as the thesis did).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Where the trials' run directories and the results go (default runs/sweep-<name>-<time>).
    #[arg(long)]
    pub dir: Option<PathBuf>,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

fn fmt_value(p: &Param, x: f64) -> String {
    if p.integer {
        format!("{}", x as i64)
    } else {
        format!("{x:.6}")
            .trim_end_matches('0')
            .trim_end_matches('.')
            .to_string()
    }
}

/// Run `hive sweep`: returns the results table it printed.
pub fn run(args: &SweepArgs) -> Result<String, String> {
    let base = config::load(&args.config, &args.sets).map_err(|e| e.to_string())?;
    let algorithm = Algorithm::of(&base).map_err(|e| e.to_string())?;
    let params: Vec<Param> = args
        .params
        .iter()
        .map(|a| parse_param(a, algorithm))
        .collect::<Result<_, _>>()?;
    // The drone DQN's summary carries its drone test; every run's has the test episodes' return.
    let metric = args.metric.clone().unwrap_or_else(|| match algorithm {
        Algorithm::DroneDqn => "mean_reward_per_step".into(),
        Algorithm::Ppo | Algorithm::Dqn | Algorithm::PpoCma | Algorithm::CmaEs => "eval_return_mean".into(),
    });
    let dir = match &args.dir {
        Some(d) => d.clone(),
        None => {
            crate::run_dir::create(None, &format!("sweep-{}", base.run.name)).map_err(|e| e.to_string())?
        }
    };
    std::fs::create_dir_all(&dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    let exe = std::env::current_exe().map_err(|e| format!("cannot find the hive binary: {e}"))?;
    let mut trial_no = 0usize;
    let mut rows = Vec::new();
    // Overall progress: trials done of (at most) the planned ones, the trials running, the best so far.
    let mut progress = Progress::new(0, "sweep");
    let rounds = args.rounds.max(1);
    let mut best: Option<(usize, f64)> = None;
    let mut objective = |round: usize, combos: &[Vec<f64>]| -> Result<Vec<f64>, String> {
        // This round's trials are known now; each later round tries at most 2 values per parameter.
        let later = 2u64.saturating_pow(params.len() as u32) * (rounds - round) as u64;
        progress.set_total((trial_no + combos.len()) as u64 + later);
        let mut scores = vec![f64::NAN; combos.len()];
        for chunk_start in (0..combos.len()).step_by(args.parallel.max(1)) {
            let chunk_end = (chunk_start + args.parallel.max(1)).min(combos.len());
            let mut running = Vec::new();
            for (c, combo) in combos.iter().enumerate().take(chunk_end).skip(chunk_start) {
                trial_no += 1;
                let run_dir = dir.join(format!("trial-{trial_no:03}"));
                let mut cmd = Command::new(&exe);
                cmd.arg("train")
                    .arg(&args.config)
                    .arg("--quiet")
                    .arg("--run-dir")
                    .arg(&run_dir);
                for s in &args.sets {
                    cmd.arg("--set").arg(s);
                }
                for (p, x) in params.iter().zip(combo) {
                    cmd.arg("--set").arg(format!("{}={}", p.key, fmt_value(p, *x)));
                }
                // The trial's output goes to a file, not a pipe: this loop polls instead of reading,
                // and the log stays for a trial that failed.
                let log_path = dir.join(format!("trial-{trial_no:03}.log"));
                let log = std::fs::File::create(&log_path)
                    .map_err(|e| format!("cannot create {}: {e}", log_path.display()))?;
                let log2 = log
                    .try_clone()
                    .map_err(|e| format!("cannot create {}: {e}", log_path.display()))?;
                let child = cmd
                    .stdin(Stdio::null())
                    .stdout(log)
                    .stderr(log2)
                    .spawn()
                    .map_err(|e| format!("cannot start {}: {e}", exe.display()))?;
                running.push((c, trial_no, child, log_path));
            }
            // Wait for the chunk, updating the display a few times a second.
            while !running.is_empty() {
                let mut i = 0;
                while i < running.len() {
                    let no = running[i].1;
                    if running[i]
                        .2
                        .try_wait()
                        .map_err(|e| format!("trial {no}: {e}"))?
                        .is_none()
                    {
                        i += 1;
                        continue;
                    }
                    let (c, no, _, log_path) = running.remove(i);
                    let text = std::fs::read_to_string(&log_path).unwrap_or_default();
                    let score = text
                        .lines()
                        .rev()
                        .find_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
                        .and_then(|v| v.get(&metric).and_then(|m| m.as_f64()));
                    let score = match score {
                        Some(s) => s,
                        None => {
                            let tail: Vec<&str> = text.lines().rev().take(5).collect();
                            let tail: Vec<&str> = tail.into_iter().rev().collect();
                            progress.println(&format!(
                                "sweep: trial {no} gave no `{metric}` ({}; log {}); scored -inf",
                                tail.join(" / ").trim(),
                                log_path.display()
                            ));
                            f64::NEG_INFINITY
                        }
                    };
                    scores[c] = score;
                    if best.is_none_or(|(_, b)| score > b) {
                        best = Some((no, score));
                    }
                    rows.push((round, no, combos[c].clone(), score));
                    let setting: Vec<String> = (params.iter().zip(&combos[c]))
                        .map(|(p, x)| format!("{}={}", p.key, fmt_value(p, *x)))
                        .collect();
                    progress.println(&format!(
                        "sweep: round {round} trial {no} {} -> {metric} {score}",
                        setting.join(" ")
                    ));
                }
                let done = rows.len() as u64;
                progress.set(done, &status(round, rounds, &running, best, &metric));
                if !running.is_empty() {
                    std::thread::sleep(Duration::from_millis(200));
                }
            }
        }
        Ok(scores)
    };
    let state = search(
        &params,
        args.rounds,
        args.attempts,
        args.search,
        args.seed,
        &mut objective,
    )?;
    let done = rows.len() as u64;
    progress.set_total(done); // later rounds may have tried fewer than the most planned
    progress.finish_at(
        done,
        &best.map_or(String::new(), |(no, b)| {
            format!("best {metric} {b:.4} (trial {no})")
        }),
    );
    rows.sort_by_key(|r| r.1); // trials finish out of order when run in parallel
    let mut table = format!(
        "| round | trial | {} | {metric} |\n|---|---|",
        params
            .iter()
            .map(|p| p.key.as_str())
            .collect::<Vec<_>>()
            .join(" | ")
    );
    table.push_str(&"---|".repeat(params.len() + 1));
    table.push('\n');
    for (round, no, values, score) in &rows {
        let vals: Vec<String> = params.iter().zip(values).map(|(p, x)| fmt_value(p, *x)).collect();
        table.push_str(&format!(
            "| {round} | {no} | {} | {score:.4} |\n",
            vals.join(" | ")
        ));
    }
    let best = state
        .trials
        .iter()
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .ok_or("the sweep ran no trial")?;
    let mut best_toml = format!(
        "# best of {} trials of {} by {metric} = {}\n",
        state.trials.len(),
        args.config.display(),
        best.1
    );
    for (p, x) in params.iter().zip(&best.0) {
        best_toml.push_str(&format!("{} = {}\n", p.key, fmt_value(p, *x)));
    }
    table.push_str(&format!("\nbest ({metric} = {:.4}):\n{best_toml}", best.1));
    write(&dir.join("sweep.md"), &table)?;
    write(&dir.join("best.toml"), &best_toml)?;
    Ok(format!(
        "{table}\nwritten: {} and {}\n",
        dir.join("sweep.md").display(),
        dir.join("best.toml").display()
    ))
}

/// The sweep's status text: the round, the trials running, the best score so far.
fn status<T>(
    round: usize,
    rounds: usize,
    running: &[(usize, usize, T, PathBuf)],
    best: Option<(usize, f64)>,
    metric: &str,
) -> String {
    let nos: Vec<String> = running.iter().map(|r| r.1.to_string()).collect();
    let mut s = format!("round {round}/{rounds}");
    if !nos.is_empty() {
        s.push_str(&format!(", running trial {}", nos.join(", ")));
    }
    if let Some((no, b)) = best {
        s.push_str(&format!(", best {metric} {b:.4} (trial {no})"));
    }
    s
}

fn write(path: &Path, text: &str) -> Result<(), String> {
    std::fs::write(path, text).map_err(|e| format!("cannot write {}: {e}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parameters_resolve_to_keys() {
        let p = parse_param("gamma=0.5..0.99", Algorithm::Dqn).unwrap();
        assert_eq!(
            (p.key.as_str(), p.lo, p.hi, p.integer),
            ("dqn.gamma", 0.5, 0.99, false)
        );
        assert_eq!(
            parse_param("overlap_malus=-1..0", Algorithm::Dqn).unwrap().key,
            "drone.overlap_malus"
        );
        assert!(parse_param("batch_size=16..64", Algorithm::Dqn).unwrap().integer);
        assert!(
            parse_param("gamma=0.9..0.5", Algorithm::Dqn)
                .unwrap_err()
                .contains("below")
        );
        assert!(
            parse_param("gamm=0..1", Algorithm::Dqn)
                .unwrap_err()
                .contains("no config key")
        );
        assert!(
            parse_param("env=0..1", Algorithm::Dqn)
                .unwrap_err()
                .contains("not a number")
        );
    }

    #[test]
    fn round_one_tries_limits_and_equally_spaced_points() {
        let p = Param {
            key: "x".into(),
            lo: 0.0,
            hi: 1.0,
            integer: false,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        assert_eq!(first_values(&p, 0, Search::Grid, &mut rng), vec![0.5]);
        assert_eq!(first_values(&p, 2, Search::Grid, &mut rng), vec![0.0, 1.0]);
        assert_eq!(
            first_values(&p, 5, Search::Grid, &mut rng),
            vec![0.0, 0.25, 0.5, 0.75, 1.0]
        );
        let r = first_values(&p, 4, Search::Random, &mut rng);
        assert_eq!(r.len(), 4);
        assert!(r.iter().all(|x| (0.0..=1.0).contains(x)));
        assert_eq!(product(&[vec![1.0, 2.0], vec![3.0, 4.0, 5.0]]).len(), 6);
    }

    /// A smooth toy objective with its optimum at (0.3, -0.7): the regions must close in on it, and
    /// every round must stay inside the previous region.
    #[test]
    fn regions_narrow_onto_the_optimum_of_a_toy_objective() {
        let params = vec![
            Param {
                key: "a".into(),
                lo: 0.0,
                hi: 1.0,
                integer: false,
            },
            Param {
                key: "b".into(),
                lo: -1.0,
                hi: 0.0,
                integer: false,
            },
        ];
        let f = |v: &[f64]| -((v[0] - 0.3).powi(2) + (v[1] + 0.7).powi(2));
        for kind in [Search::Grid, Search::Random] {
            let mut calls = Vec::new();
            let state = search(&params, 8, 3, kind, 4, &mut |round, combos| {
                calls.push((round, combos.len()));
                Ok(combos.iter().map(|c| f(c)).collect())
            })
            .unwrap();
            assert_eq!(calls[0], (1, 9), "3 values x 3 values in round 1");
            assert!(calls[1..].iter().all(|c| c.1 <= 4), "2 x 2 later: {calls:?}");
            let best = state.trials.iter().max_by(|a, b| a.1.total_cmp(&b.1)).unwrap();
            assert!(
                (best.0[0] - 0.3).abs() < 0.05 && (best.0[1] + 0.7).abs() < 0.05,
                "{kind:?}: {:?}",
                best.0
            );
            // The last round's values lie in a region much narrower than the limits.
            let last: Vec<_> = state.trials.iter().rev().take(4).map(|t| t.0[0]).collect();
            let spread =
                last.iter().cloned().fold(f64::MIN, f64::max) - last.iter().cloned().fold(f64::MAX, f64::min);
            assert!(spread < 0.1, "{kind:?}: last round spans {spread}");
        }
    }
}
