//! `hive bench`: actors step envs with a fixed random policy and stream rollouts through shared memory
//! to a learner that consumes them; reports throughput, latency, losses and RSS. `--baseline` first
//! runs the same actors as threads in one process without IPC, so the transport efficiency is measured
//! in the same invocation.

use crate::progress::Progress;
use crate::supervisor::{Plan, RestartPolicy, StopReason, SupervisorReport, Tick, supervise_with};
use hive_actor::random_policy::RandomPolicyActor;
use hive_common::shm::resources::check_shm_space;
use hive_common::shm::{OwnedRollout, Qos, RunId};
use serde_json::{Value, json};
use std::time::{Duration, Instant};

#[derive(clap::Args, Debug, Clone)]
pub struct BenchArgs {
    /// Actor processes.
    #[arg(long, default_value_t = 2, allow_negative_numbers = true, value_parser = clap::value_parser!(u32).range(1..=64))]
    pub actors: u32,
    /// Environments stepped by each actor.
    #[arg(long, default_value_t = 8, allow_negative_numbers = true, value_parser = clap::value_parser!(u32).range(1..=4096))]
    pub envs_per_actor: u32,
    /// Environment id.
    #[arg(long, default_value = "CartPole-v1")]
    pub env: String,
    /// Seconds to stream (after every actor connected).
    #[arg(long, default_value_t = 5.0, allow_negative_numbers = true)]
    pub duration: f64,
    /// Steps per env in one rollout batch.
    #[arg(long, default_value_t = 128, value_parser = clap::value_parser!(u32).range(1..))]
    pub steps_per_batch: u32,
    /// Batches in flight per actor.
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u32).range(1..=64))]
    pub credits: u32,
    /// Length of the weights vector the learner publishes (f32).
    #[arg(long, default_value_t = 4610)]
    pub weights_params: u32,
    /// Drop batches acted with weights more than this many versions old (counted as stale).
    #[arg(long)]
    pub max_policy_lag: Option<u64>,
    /// Also run the in-process baseline (same actors as threads, no IPC) and report the efficiency.
    #[arg(long)]
    pub baseline: bool,
    /// Run only the in-process baseline (no processes, no shared memory).
    #[arg(long)]
    pub baseline_only: bool,
    /// Print one JSON line instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Heartbeat deadline, ms: an actor silent for longer is killed and restarted.
    #[arg(long, default_value_t = 2000)]
    pub heartbeat_timeout_ms: u64,
    /// Restarts allowed per actor.
    #[arg(long, default_value_t = 5)]
    pub max_restarts: u32,
    /// Pace every actor to at most one batch per this many ms (a soak at low, steady cost).
    #[arg(long)]
    pub batch_interval_ms: Option<u64>,
    /// Seconds after start of the middle RSS sample (default: half the duration, at most 10 s).
    #[arg(long)]
    pub rss_mark_s: Option<f64>,
    /// Fault injection (tests): actor N's first incarnation hangs after --hang-after-ms.
    #[arg(long, hide = true)]
    pub hang_actor: Option<u32>,
    #[arg(long, hide = true, default_value_t = 1000)]
    pub hang_after_ms: u64,
}

/// The in-process baseline: `actors` threads, each the same random-policy actor writing the same
/// layout into an ordinary buffer and reading it back like the learner does. Returns env steps per
/// wall-clock second and per CPU second.
pub fn baseline(a: &BenchArgs) -> Result<(f64, f64), String> {
    let (k, t) = (a.envs_per_actor as usize, a.steps_per_batch as usize);
    let warmup = warmup(a);
    let run_for = Duration::from_secs_f64(a.duration);
    let results: Vec<Result<(u64, f64, f64), String>> = std::thread::scope(|s| {
        let hs: Vec<_> = (0..a.actors)
            .map(|i| {
                s.spawn(move || {
                    let mut p = RandomPolicyActor::new(&a.env, k, i as u64).map_err(|e| e.to_string())?;
                    let layout = p.layout(t);
                    let mut r = OwnedRollout::new(&layout);
                    let t0 = Instant::now();
                    let (mut steps, mut acc) = (0u64, 0.0);
                    let mut t_start: Option<(Instant, f64)> = None;
                    while t0.elapsed() < warmup + run_for {
                        p.fill(&mut r.writer(&layout), t);
                        acc += hive_learner::bench::touch(&r.view().map_err(|e| e.to_string())?);
                        if t0.elapsed() >= warmup {
                            if t_start.is_none() {
                                t_start = Some((Instant::now(), thread_cpu_s()));
                            } else {
                                steps += (k * t) as u64; // batches completed inside the window
                            }
                        }
                    }
                    std::hint::black_box(acc);
                    let (w, c) = t_start.map_or((0.0, 0.0), |(s, c)| {
                        (s.elapsed().as_secs_f64(), thread_cpu_s() - c)
                    });
                    Ok((steps, w, c))
                })
            })
            .collect();
        hs.into_iter()
            .map(|h| {
                h.join()
                    .unwrap_or_else(|_| Err("baseline thread panicked".into()))
            })
            .collect()
    });
    let (mut total, mut steps_all, mut cpu_all) = (0.0, 0.0, 0.0);
    for r in results {
        let (steps, secs, cpu) = r?;
        total += steps as f64 / secs.max(1e-9);
        steps_all += steps as f64;
        cpu_all += cpu;
    }
    Ok((total, steps_all / cpu_all.max(1e-9)))
}

fn thread_cpu_s() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: valid out-pointer.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

fn warmup(a: &BenchArgs) -> Duration {
    Duration::from_secs_f64((a.duration / 5.0).min(1.0))
}

/// Outcome of `hive bench`: the report to print and the exit status.
pub struct BenchOutcome {
    pub json: Value,
    pub exit_code: i32,
}

fn check(a: &BenchArgs) -> Result<(usize, Qos), String> {
    if !(a.duration > 0.0 && a.duration.is_finite()) {
        return Err(format!(
            "--duration {}: expected a positive number of seconds",
            a.duration
        ));
    }
    let p =
        RandomPolicyActor::new(&a.env, a.envs_per_actor as usize, 0).map_err(|e| format!("--env: {e}"))?;
    let payload = p.layout(a.steps_per_batch as usize).payload_bytes();
    let qos = Qos {
        actors: a.actors as usize,
        credits: a.credits as usize,
        max_held: 2,
    };
    let planned = qos.planned_bytes(payload, a.weights_params as usize);
    let what = format!(
        "{} actors × ({} credits + 2 held + 1 loaned) × {:.1} MiB rollouts",
        a.actors,
        a.credits,
        payload as f64 / 1048576.0
    );
    check_shm_space(planned, &what).map_err(|e| e.to_string())?;
    Ok((payload, qos))
}

pub fn bench(a: &BenchArgs, stop: &dyn Fn() -> bool) -> Result<BenchOutcome, String> {
    hive_common::shm::resources::quiet_iceoryx2_logging();
    let (payload_bytes, qos) = check(a)?;
    let baseline_sps = if a.baseline || a.baseline_only {
        Some(baseline(a)?)
    } else {
        None
    };
    if let (true, Some((b, b_cpu))) = (a.baseline_only, baseline_sps) {
        let j = json!({"env": a.env, "actors": a.actors, "envs_per_actor": a.envs_per_actor,
            "steps_per_batch": a.steps_per_batch, "baseline_env_steps_per_s": b,
            "baseline_env_steps_per_cpu_s": b_cpu});
        return Ok(BenchOutcome {
            json: j,
            exit_code: 0,
        });
    }
    let run = RunId::generate();
    let s = |v: &dyn ToString| v.to_string();
    let learner_args = vec![
        "learner".into(),
        "--run".into(),
        s(&run),
        "--actors".into(),
        s(&a.actors),
        "--credits".into(),
        s(&a.credits),
        "--max-held".into(),
        s(&qos.max_held),
        "--weights-params".into(),
        s(&a.weights_params),
        "--warmup-ms".into(),
        s(&warmup(a).as_millis()),
    ];
    let mut learner_args = learner_args;
    if let Some(lag) = a.max_policy_lag {
        learner_args.extend(["--max-policy-lag".into(), lag.to_string()]);
    }
    let (run2, env, envs, steps, credits) = (
        run.clone(),
        a.env.clone(),
        a.envs_per_actor,
        a.steps_per_batch,
        a.credits,
    );
    let (hang_actor, hang_after, pace) = (a.hang_actor, a.hang_after_ms, a.batch_interval_ms);
    // The bench's learner is never restarted: its generation stays 0.
    let actor_args = Box::new(move |id: u32, incarnation: u64, _generation: u32| {
        let mut v: Vec<String> = vec![
            "actor".into(),
            "--run".into(),
            run2.to_string(),
            "--id".into(),
            id.to_string(),
            "--incarnation".into(),
            incarnation.to_string(),
            "--env".into(),
            env.clone(),
            "--envs".into(),
            envs.to_string(),
            "--steps".into(),
            steps.to_string(),
            "--credits".into(),
            credits.to_string(),
            "--seed".into(),
            (id as u64 * 7919 + incarnation).to_string(),
        ];
        if let Some(p) = pace {
            v.extend(["--pace-ms".into(), p.to_string()]);
        }
        if hang_actor == Some(id) && incarnation == 0 {
            v.extend(["--hang-after-ms".into(), hang_after.to_string()]);
        }
        v
    });
    let plan = Plan {
        run: run.clone(),
        learner_args,
        actor_args,
        actors: a.actors,
        restart: RestartPolicy {
            max_restarts: a.max_restarts,
            initial_backoff: Duration::from_millis(100),
            max_backoff: Duration::from_secs(5),
        },
        heartbeat_timeout: Duration::from_millis(a.heartbeat_timeout_ms),
        connect_timeout: Duration::from_secs(10),
        run_for: Duration::from_secs_f64(a.duration),
        learner_finishes: false,
        rss_mark: Duration::from_secs_f64(a.rss_mark_s.unwrap_or((a.duration / 2.0).min(10.0))),
        cpu_from: warmup(a),
        // The bench's learner writes no checkpoint.
        learner_grace: Duration::from_millis(1500),
        learner_restart: None,
        chaos: None,
    };
    // Progress is drawn from the supervisor's own loop, never from a thread: the supervisor forks
    // restarted actors, and a second thread holding the allocator or stderr lock at fork time deadlocks
    // the child before exec (measured: restarts hung). Hence `polled`, which has no ticker thread.
    let total_ms = (a.duration * 1000.0) as u64;
    let mut progress = Progress::polled(total_ms, "bench");
    let rep = supervise_with(plan, stop, &mut |t| {
        let (pos, msg) = progress_message(t);
        progress.set(pos, &msg);
    })?;
    let streamed_ms = ((rep.run_s * 1000.0) as u64).min(total_ms);
    progress.finish_at(
        streamed_ms,
        &format!(
            "{:.1} s streamed, {} restarts, stopped in {:.2} s",
            rep.run_s, rep.restarts, rep.shutdown_s
        ),
    );
    Ok(report(a, &run, payload_bytes, baseline_sps, &rep))
}

/// Position (ms streamed) and status text of the bench's progress at a supervisor tick.
fn progress_message(t: &Tick) -> (u64, String) {
    let faults = if t.restarts + t.hung_killed + t.crashed > 0 {
        format!(
            ", {} restarts ({} crashed, {} hung)",
            t.restarts, t.crashed, t.hung_killed
        )
    } else {
        String::new()
    };
    match t.running {
        None => (
            0,
            format!("connecting: {}/{} actors ready{faults}", t.ready, t.actors),
        ),
        Some(r) => {
            let r = r.min(t.run_for);
            (
                r.as_millis() as u64,
                format!(
                    "{:.1} of {:.1} s streamed, {}/{} actors alive{faults}",
                    r.as_secs_f64(),
                    t.run_for.as_secs_f64(),
                    t.alive,
                    t.actors
                ),
            )
        }
    }
}

fn report(
    a: &BenchArgs,
    run: &RunId,
    payload_bytes: usize,
    baseline_sps: Option<(f64, f64)>,
    rep: &SupervisorReport,
) -> BenchOutcome {
    let learner: Value = rep
        .learner_stdout
        .lines()
        .last()
        .and_then(|l| serde_json::from_str(l).ok())
        .unwrap_or(Value::Null);
    let f = |k: &str| learner.get(k).and_then(Value::as_f64).unwrap_or(0.0);
    let window = f("window_s").max(1e-9);
    let sps = f("env_steps") / window;
    let lost: u64 = learner.get("actors").and_then(Value::as_array).map_or(0, |v| {
        v.iter()
            .filter_map(|x| x.get("lost").and_then(Value::as_u64))
            .sum()
    });
    let sum = |k: fn(&crate::supervisor::ProcReport) -> u64| rep.processes.iter().map(k).sum::<u64>();
    let processes: Vec<Value> = rep
        .processes
        .iter()
        .map(|p| {
            json!({"role": p.role, "id": p.id, "incarnation": p.incarnation, "pid": p.pid,
                   "rss_start_kb": p.rss_start_kb, "rss_mark_kb": p.rss_mark_kb, "rss_end_kb": p.rss_end_kb,
                   "exit": p.exit})
        })
        .collect();
    let (reason, code) = match &rep.reason {
        StopReason::Finished => ("finished".to_string(), 0),
        StopReason::Signal => ("signal".to_string(), crate::signals::exit_code()),
        StopReason::Fatal(e) => (format!("error: {e}"), 1),
    };
    let code = if learner.is_null() && code == 0 && rep.reason == StopReason::Finished {
        1
    } else {
        code
    };
    let mut j = json!({
        "run": run.as_str(), "env": a.env, "actors": a.actors, "envs_per_actor": a.envs_per_actor,
        "steps_per_batch": a.steps_per_batch, "credits": a.credits, "payload_bytes": payload_bytes,
        "duration_s": rep.run_s, "window_s": f("window_s"),
        "env_steps_per_s": sps, "batches_per_s": f("batches") / window, "mb_per_s": f("bytes") / window / 1e6,
        "latency_p50_us": f("latency_p50_us"), "latency_p99_us": f("latency_p99_us"),
        "lost_batches": lost, "per_actor": learner.get("actors").cloned().unwrap_or(Value::Null),
        "foreign": learner.get("foreign").cloned().unwrap_or(Value::Null),
        "first_error": learner.get("first_error").cloned().unwrap_or(Value::Null),
        "weights_versions": f("weights_versions"),
        "rss_start_kb": sum(|p| p.rss_start_kb), "rss_end_kb": sum(|p| p.rss_end_kb), "processes": processes,
        "restarts": rep.restarts, "hung_killed": rep.hung_killed, "crashed": rep.crashed,
        "stale_nodes_cleaned": rep.stale_cleanup.dead_nodes_removed, "files_left": rep.files_left,
        "shutdown_s": rep.shutdown_s, "stop": reason,
    });
    // steps per CPU second: robust to other load on the host (wall-clock rates are not)
    let cores_busy = rep.cpu_s / rep.cpu_window_s.max(1e-9);
    let sp_cpu = if rep.cpu_s > 0.0 { sps / cores_busy } else { 0.0 };
    j["cpu_cores_busy"] = json!(cores_busy);
    j["env_steps_per_cpu_s"] = json!(sp_cpu);
    if let Some((b, b_cpu)) = baseline_sps {
        j["baseline_env_steps_per_s"] = json!(b);
        j["baseline_env_steps_per_cpu_s"] = json!(b_cpu);
        j["efficiency"] = json!(sps / b);
        j["cpu_efficiency"] = json!(sp_cpu / b_cpu);
    }
    if let StopReason::Fatal(e) = &rep.reason {
        eprintln!("hive bench: {e}");
    } else if learner.is_null() {
        eprintln!("hive bench: the learner printed no report");
    }
    BenchOutcome {
        json: j,
        exit_code: code,
    }
}

/// The human-readable table.
pub fn print_table(j: &Value) {
    let g = |k: &str| j.get(k).and_then(Value::as_f64).unwrap_or(0.0);
    println!(
        "hive bench: {} actors x {} envs of {}, {} steps/batch ({:.1} KiB), {:.1} s",
        j["actors"],
        j["envs_per_actor"],
        j["env"].as_str().unwrap_or(""),
        j["steps_per_batch"],
        g("payload_bytes") / 1024.0,
        g("duration_s")
    );
    println!("  env steps/s        {:>14.0}", g("env_steps_per_s"));
    println!(
        "  env steps/CPU-s    {:>14.0}   ({:.2} cores busy)",
        g("env_steps_per_cpu_s"),
        g("cpu_cores_busy")
    );
    if let Some(b) = j.get("baseline_env_steps_per_s").and_then(Value::as_f64) {
        println!(
            "  in-process         {:>14.0}   efficiency {:.1}% (wall clock)",
            b,
            100.0 * g("efficiency")
        );
        println!(
            "  in-process /CPU-s  {:>14.0}   efficiency {:.1}% (per CPU second)",
            g("baseline_env_steps_per_cpu_s"),
            100.0 * g("cpu_efficiency")
        );
    }
    println!("  batches/s          {:>14.0}", g("batches_per_s"));
    println!("  MB/s through shm   {:>14.1}", g("mb_per_s"));
    println!(
        "  latency p50 / p99  {:>8.1} / {:.1} us",
        g("latency_p50_us"),
        g("latency_p99_us")
    );
    println!(
        "  lost batches       {:>14}   restarts {}, hung killed {}, crashed {}",
        j["lost_batches"], j["restarts"], j["hung_killed"], j["crashed"]
    );
    if let Some(ps) = j["processes"].as_array() {
        for p in ps {
            println!(
                "  {:<8} {:>2} (pid {:>7}) RSS {:>7} -> {:>7} kB   {}",
                p["role"].as_str().unwrap_or(""),
                p["id"],
                p["pid"],
                p["rss_start_kb"],
                p["rss_end_kb"],
                p["exit"].as_str().unwrap_or("")
            );
        }
    }
    println!(
        "  stop: {}, shutdown {:.2} s, files left {}",
        j["stop"].as_str().unwrap_or(""),
        g("shutdown_s"),
        j["files_left"]
    );
}

/// `hive bench`: install signal flags, run, print (table or one JSON line); returns the exit status.
pub fn run_cli(a: &BenchArgs) -> i32 {
    if let Err(e) = crate::signals::install() {
        eprintln!("hive bench: installing signal handlers: {e}");
        return 1;
    }
    match bench(a, &crate::signals::stop_requested) {
        Ok(o) => {
            if a.json {
                println!("{}", o.json);
            } else {
                print_table(&o.json);
            }
            o.exit_code
        }
        Err(e) => {
            eprintln!("hive bench: error: {e}");
            1
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tick(running: Option<f64>, alive: u32, restarts: u32) -> Tick {
        Tick {
            running: running.map(Duration::from_secs_f64),
            run_for: Duration::from_secs(5),
            actors: 2,
            alive,
            ready: alive,
            restarts,
            hung_killed: 0,
            crashed: restarts,
            learner_restarts: 0,
        }
    }

    #[test]
    fn progress_says_connecting_then_time_streamed_and_actors_alive() {
        assert_eq!(
            progress_message(&tick(None, 1, 0)),
            (0, "connecting: 1/2 actors ready".to_string())
        );
        assert_eq!(
            progress_message(&tick(Some(1.25), 2, 0)),
            (1250, "1.2 of 5.0 s streamed, 2/2 actors alive".to_string())
        );
        // past the end (the stop takes a moment) the position stays at the total; faults are named
        let (pos, msg) = progress_message(&tick(Some(6.0), 1, 1));
        assert_eq!(pos, 5000);
        assert!(
            msg.ends_with("1/2 actors alive, 1 restarts (1 crashed, 0 hung)"),
            "{msg}"
        );
    }
}
