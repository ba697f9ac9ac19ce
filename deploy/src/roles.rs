//! `hive actor …` and `hive learner …`: the roles the launcher spawns from its own executable.
//! Internal sub-commands (hidden from `--help`); their arguments are written by the supervisor.

use hive_actor::bench::BenchActorConfig;
use hive_actor::transport::SinkConfig;
use hive_common::shm::{Qos, RunId};
use hive_learner::bench::BenchLearnerConfig;
use hive_learner::transport::SourceConfig;
use std::time::Duration;

#[derive(clap::Args, Debug, Clone)]
pub struct ActorArgs {
    #[arg(long)]
    pub run: String,
    #[arg(long)]
    pub id: u32,
    #[arg(long, default_value_t = 0)]
    pub incarnation: u64,
    #[arg(long)]
    pub env: String,
    #[arg(long)]
    pub envs: usize,
    #[arg(long)]
    pub steps: usize,
    #[arg(long)]
    pub credits: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long, default_value_t = 100)]
    pub heartbeat_ms: u64,
    #[arg(long, default_value_t = 10_000)]
    pub connect_timeout_ms: u64,
    /// Fault injection (tests): hang after this many ms.
    #[arg(long)]
    pub hang_after_ms: Option<u64>,
    /// At most one batch per this many ms.
    #[arg(long)]
    pub pace_ms: Option<u64>,
}

#[derive(clap::Args, Debug, Clone)]
pub struct LearnerArgs {
    #[arg(long)]
    pub run: String,
    #[arg(long)]
    pub actors: usize,
    #[arg(long)]
    pub credits: usize,
    #[arg(long)]
    pub max_held: usize,
    #[arg(long)]
    pub weights_params: usize,
    #[arg(long, default_value_t = 100)]
    pub weights_every_ms: u64,
    #[arg(long, default_value_t = 1000)]
    pub warmup_ms: u64,
    #[arg(long)]
    pub max_policy_lag: Option<u64>,
}

pub(crate) fn prologue() -> Result<(), String> {
    hive_common::shm::resources::quiet_iceoryx2_logging();
    crate::signals::install().map_err(|e| format!("installing signal handlers: {e}"))
}

/// Run an actor; returns the exit status.
pub fn actor(a: ActorArgs) -> i32 {
    let res = (|| -> Result<(), String> {
        prologue()?;
        let run = RunId::new(&a.run).map_err(|e| e.to_string())?;
        let cfg = BenchActorConfig {
            sink: SinkConfig {
                run,
                actor_id: a.id,
                incarnation: a.incarnation,
                credits: a.credits,
                connect_timeout: Duration::from_millis(a.connect_timeout_ms),
                heartbeat_every: Duration::from_millis(a.heartbeat_ms),
                spec_hash: 0,
            },
            env: a.env.clone(),
            envs: a.envs,
            steps: a.steps,
            seed: a.seed,
            hang_after: a.hang_after_ms.map(Duration::from_millis),
            pace: a.pace_ms.map(Duration::from_millis),
        };
        let r = hive_actor::bench::run(cfg, &crate::signals::stop_requested)?;
        if !r.goodbye.acked {
            eprintln!(
                "hive actor {}: the learner did not acknowledge the goodbye ({} sent, {} released)",
                a.id, r.goodbye.sent, r.goodbye.consumed
            );
        }
        Ok(())
    })();
    match res {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("hive actor {}: error: {e}", a.id);
            1
        }
    }
}

/// Run the bench learner; prints one JSON line (its report) on stdout.
pub fn learner(a: LearnerArgs) -> i32 {
    let res = (|| -> Result<(), String> {
        prologue()?;
        let run = RunId::new(&a.run).map_err(|e| e.to_string())?;
        let cfg = BenchLearnerConfig {
            source: SourceConfig {
                run,
                qos: Qos {
                    actors: a.actors,
                    credits: a.credits,
                    max_held: a.max_held,
                },
                weights_params: a.weights_params,
                max_policy_lag: a.max_policy_lag,
            },
            weights_every: Duration::from_millis(a.weights_every_ms),
            warmup: Duration::from_millis(a.warmup_ms),
        };
        let r = hive_learner::bench::run(cfg, &crate::signals::stop_requested)?;
        let actors: Vec<_> = r
            .stats
            .actors
            .iter()
            .map(|s| {
                serde_json::json!({
                    "id": s.actor_id, "received": s.received, "lost": s.lost, "duplicated": s.duplicated,
                    "stale": s.stale, "refused": s.refused, "incarnations": s.incarnations, "goodbyes": s.goodbyes,
                })
            })
            .collect();
        let j = serde_json::json!({
            "batches": r.batches, "env_steps": r.env_steps, "bytes": r.bytes, "window_s": r.window_s,
            "latency_p50_us": r.latency_p50_us, "latency_p99_us": r.latency_p99_us,
            "weights_versions": r.weights_versions, "foreign": r.stats.foreign,
            "first_error": r.stats.first_error, "actors": actors, "checksum": r.checksum,
        });
        println!("{j}");
        Ok(())
    })();
    match res {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("hive learner: error: {e}");
            1
        }
    }
}
