//! `hive actor` for the bench: a random-policy actor streaming rollouts through a [`RolloutSink`].

use crate::random_policy::RandomPolicyActor;
use crate::transport::{Goodbye, RolloutSink, SinkConfig};
use std::time::{Duration, Instant};

#[derive(Debug, Clone)]
pub struct BenchActorConfig {
    pub sink: SinkConfig,
    pub env: String,
    pub envs: usize,
    pub steps: usize,
    pub seed: u64,
    /// Fault injection for the supervisor's tests: stop heartbeating (hang) after this long.
    pub hang_after: Option<Duration>,
    /// At most one batch per this interval (soak tests at a low, steady cost); `None`: flat out.
    pub pace: Option<Duration>,
}

#[derive(Debug, Clone, Copy)]
pub struct BenchActorReport {
    pub goodbye: Goodbye,
    pub undelivered: u64,
    pub env_steps: u64,
}

/// Run until `stop()`; then say goodbye so no batch in flight is lost.
pub fn run(cfg: BenchActorConfig, stop: &dyn Fn() -> bool) -> Result<BenchActorReport, String> {
    let mut policy = RandomPolicyActor::new(&cfg.env, cfg.envs, cfg.seed).map_err(|e| e.to_string())?;
    let layout = policy.layout(cfg.steps);
    let mut sink = RolloutSink::connect(cfg.sink.clone(), layout, stop).map_err(|e| e.to_string())?;
    let t0 = Instant::now();
    while !stop() {
        if cfg.hang_after.is_some_and(|h| t0.elapsed() > h) {
            // a hung actor: no heartbeats, no progress, deaf to SIGTERM; the supervisor must kill it
            loop {
                std::thread::sleep(Duration::from_secs(1));
            }
        }
        // the random policy ignores the weights, but takes the newest version like a real actor would
        let version = sink.weights().map_err(|e| e.to_string())?.map_or(0, |(v, _)| v);
        let Some(mut r) = sink.loan(stop).map_err(|e| e.to_string())? else {
            break;
        };
        let mut beat_error = None;
        policy.fill_with(&mut r.writer(), cfg.steps, &mut || {
            if let Err(e) = sink.beat_if_due() {
                beat_error.get_or_insert(e);
            }
        });
        if let Some(e) = beat_error {
            return Err(e.to_string());
        }
        sink.send(r, version).map_err(|e| e.to_string())?;
        if let Some(pace) = cfg.pace {
            let next = Instant::now() + pace;
            while !stop() && Instant::now() < next {
                sink.beat_if_due().map_err(|e| e.to_string())?;
                std::thread::sleep((next - Instant::now()).min(Duration::from_millis(20)));
            }
        }
    }
    let undelivered = sink.undelivered;
    let goodbye = sink.goodbye(Duration::from_secs(2)).map_err(|e| e.to_string())?;
    Ok(BenchActorReport {
        goodbye,
        undelivered,
        env_steps: policy.steps,
    })
}
