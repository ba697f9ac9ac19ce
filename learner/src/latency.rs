//! A log-linear latency histogram: 16 sub-buckets per power of two (≤ 6% relative error), fixed size,
//! so a soak run records every batch without growing.

const SUB: usize = 16;
const POWERS: usize = 40;

#[derive(Debug, Clone)]
pub struct LatencyHistogram {
    counts: Vec<u64>,
    total: u64,
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        LatencyHistogram {
            counts: vec![0; SUB * POWERS],
            total: 0,
        }
    }
}

fn bucket(ns: u64) -> usize {
    if ns < SUB as u64 {
        return ns as usize;
    }
    let p = 63 - ns.leading_zeros() as usize; // ns in [2^p, 2^(p+1))
    let sub = ((ns >> (p - 4)) & (SUB as u64 - 1)) as usize;
    ((p - 3) * SUB + sub).min(SUB * POWERS - 1)
}

fn lower_bound(b: usize) -> u64 {
    if b < SUB {
        return b as u64;
    }
    let p = b / SUB + 3;
    let sub = (b % SUB) as u64;
    (1u64 << p) + (sub << (p - 4))
}

impl LatencyHistogram {
    pub fn record(&mut self, ns: u64) {
        self.counts[bucket(ns)] += 1;
        self.total += 1;
    }

    pub fn count(&self) -> u64 {
        self.total
    }

    /// The `q` quantile (0..=1) in ns (lower edge of its bucket); 0 when empty.
    pub fn quantile(&self, q: f64) -> u64 {
        if self.total == 0 {
            return 0;
        }
        let target = ((self.total as f64 * q).ceil() as u64).clamp(1, self.total);
        let mut seen = 0;
        for (b, &c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= target {
                return lower_bound(b);
            }
        }
        lower_bound(self.counts.len() - 1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_are_within_the_bucket_error() {
        let mut h = LatencyHistogram::default();
        for v in 1..=10_000u64 {
            h.record(v * 1000);
        }
        let p50 = h.quantile(0.5) as f64;
        let p99 = h.quantile(0.99) as f64;
        assert!((p50 / 5_000_000.0 - 1.0).abs() < 0.07, "{p50}");
        assert!((p99 / 9_900_000.0 - 1.0).abs() < 0.07, "{p99}");
        assert_eq!(LatencyHistogram::default().quantile(0.5), 0);
        for v in [0u64, 1, 15, 16, 17, 1 << 20, u64::MAX] {
            let b = bucket(v);
            assert!(lower_bound(b) <= v, "{v}");
        }
    }
}
