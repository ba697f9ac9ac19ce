//! `hive learner` for the bench: consume rollouts (read every used byte once), publish weights now
//! and then, and report throughput, latency and the transport accounting.

use crate::latency::LatencyHistogram;
use crate::transport::{RolloutSource, SourceConfig, TransportStats};
use hive_common::shm::{ColumnKind, RolloutView};
use std::time::{Duration, Instant};

/// What a learner does with a batch in the bench: read every used column once (as training would).
pub fn touch(view: &RolloutView<'_>) -> f64 {
    let mut acc = 0.0f64;
    for kind in ColumnKind::ALL {
        let Some(c) = view.column(kind) else { continue };
        acc += match c.dtype {
            1 => view.f32s(kind).map_or(0.0, |v| v.iter().sum::<f32>() as f64),
            2 => view
                .u8s(kind)
                .map_or(0.0, |v| v.iter().map(|&x| x as u32).sum::<u32>() as f64),
            _ => view
                .u32s(kind)
                .map_or(0.0, |v| v.iter().map(|&x| x as u64).sum::<u64>() as f64),
        };
    }
    acc
}

#[derive(Debug, Clone)]
pub struct BenchLearnerConfig {
    pub source: SourceConfig,
    pub weights_every: Duration,
    /// Batches received in the first `warmup` after the first batch are not timed.
    pub warmup: Duration,
}

#[derive(Debug, Clone)]
pub struct BenchLearnerReport {
    pub stats: TransportStats,
    pub batches: u64,
    pub env_steps: u64,
    pub bytes: u64,
    /// Length of the timed window (first batch + warmup → last batch).
    pub window_s: f64,
    pub latency_p50_us: f64,
    pub latency_p99_us: f64,
    pub weights_versions: u64,
    pub checksum: f64,
}

pub fn run(cfg: BenchLearnerConfig, stop: &dyn Fn() -> bool) -> Result<BenchLearnerReport, String> {
    let mut src = RolloutSource::create(cfg.source.clone()).map_err(|e| e.to_string())?;
    let mut params: Vec<f32> = (0..cfg.source.weights_params).map(|i| i as f32 * 1e-3).collect();
    src.publish_weights(&params, 0).map_err(|e| e.to_string())?;
    let mut last_weights = Instant::now();
    let mut hist = LatencyHistogram::default();
    let (mut batches, mut steps, mut bytes, mut checksum) = (0u64, 0u64, 0u64, 0.0);
    let mut t_first: Option<Instant> = None;
    let mut t_last = Instant::now();
    let mut consume = |b: crate::transport::Batch, hist: &mut LatencyHistogram| -> Result<(), String> {
        let v = b.view().map_err(|e| e.to_string())?;
        checksum += touch(&v);
        let now = Instant::now();
        let t0 = *t_first.get_or_insert(now);
        if now.duration_since(t0) >= cfg.warmup {
            batches += 1;
            steps += v.header().n_steps as u64 * v.header().n_envs as u64;
            bytes += v.used_bytes();
            hist.record(b.latency_ns);
            t_last = now;
        }
        Ok(())
    };
    while !stop() {
        if let Some(b) = src
            .recv(Duration::from_millis(100), stop)
            .map_err(|e| e.to_string())?
        {
            consume(b, &mut hist)?;
        }
        if last_weights.elapsed() >= cfg.weights_every {
            params.iter_mut().for_each(|p| *p += 1e-3);
            src.publish_weights(&params, 0).map_err(|e| e.to_string())?;
            last_weights = Instant::now();
        }
    }
    // the supervisor stops actors before the learner: drain whatever is still queued, answer goodbyes
    let never = || false;
    while let Some(b) = src
        .recv(Duration::from_millis(100), &never)
        .map_err(|e| e.to_string())?
    {
        consume(b, &mut hist)?;
    }
    let window_s = t_first
        .map_or(0.0, |t0| t_last.duration_since(t0 + cfg.warmup).as_secs_f64())
        .max(0.0);
    Ok(BenchLearnerReport {
        stats: hive_common::transport::BatchSource::final_stats(&mut src, Duration::from_millis(100)),
        batches,
        env_steps: steps,
        bytes,
        window_s,
        latency_p50_us: hist.quantile(0.5) as f64 / 1e3,
        latency_p99_us: hist.quantile(0.99) as f64 / 1e3,
        weights_versions: src.weights_version(),
        checksum,
    })
}
