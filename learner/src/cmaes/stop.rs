//! The termination criteria of a CMA-ES run, as pycma names them and with its default tolerances: what
//! ends a run, or with IPOP restarts it.

use super::{CmaEs, HISTORY};

/// A termination criterion, named as pycma names it (its default tolerances).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stop {
    /// The fitness range of this generation and of the last 10 + ⌈30n/λ⌉ generations' bests < 1e-11.
    TolFun,
    /// Every σ √C_ii and σ p_c,i below 1e-11 σ0.
    TolX,
    /// No progress of the best nor the median fitness (Hansen's IPOP on BBOB): over the last
    /// max(120 + 30n/λ, 0.2 g) generations, the median of the newest 30% not below that of the oldest.
    TolStagnation,
    /// The condition number of C above 1e14.
    TolConditionCov,
    /// Adding 0.1 σ along a principal axis leaves the mean unchanged (the axis cycles per generation).
    NoEffectAxis,
    /// Adding 0.2 σ √C_ii to a coordinate of the mean leaves it unchanged.
    NoEffectCoord,
    /// The best and the ⌊0.75 λ⌋-th fitness were equal in more than one generation in a row.
    TolFlatFitness,
}

impl Stop {
    pub fn name(self) -> &'static str {
        match self {
            Stop::TolFun => "tolfun",
            Stop::TolX => "tolx",
            Stop::TolStagnation => "tolstagnation",
            Stop::TolConditionCov => "tolconditioncov",
            Stop::NoEffectAxis => "noeffectaxis",
            Stop::NoEffectCoord => "noeffectcoord",
            Stop::TolFlatFitness => "tolflatfitness",
        }
    }
}

impl CmaEs {
    /// The first termination criterion that holds after a generation with these sorted fitnesses.
    pub(super) fn stop(&self, sorted: &[f64]) -> Option<Stop> {
        let (p, s) = (&self.p, &self.s);
        let n = p.n;
        let lam = s.lambda as f64;
        let tol_fun = 1e-11;
        let fun_window = 10 + (30.0 * n as f64 / lam).ceil() as usize;
        if s.history.len() >= fun_window && sorted[sorted.len() - 1] - sorted[0] < tol_fun {
            let bests = s.history[s.history.len() - fun_window..].iter().map(|h| h[0]);
            let (lo, hi) = bests.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), f| {
                (lo.min(f), hi.max(f))
            });
            if hi - lo < tol_fun {
                return Some(Stop::TolFun);
            }
        }
        let tol_x = 1e-11 * s.settings.sigma0;
        if (0..n).all(|i| s.sigma * s.c[i * n + i].sqrt() < tol_x && s.sigma * s.p_c[i].abs() < tol_x) {
            return Some(Stop::TolX);
        }
        let g = s.generation as usize;
        let window = ((120.0 + 30.0 * n as f64 / lam).ceil() as usize)
            .max(g.div_ceil(5))
            .min(HISTORY);
        if g >= window && s.history.len() >= window {
            let part = (3 * window).div_ceil(10);
            let recent = &s.history[s.history.len() - part..];
            let old = &s.history[s.history.len() - window..s.history.len() - window + part];
            let worse =
                |j: usize| median_of(recent.iter().map(|h| h[j])) >= median_of(old.iter().map(|h| h[j]));
            if worse(0) && worse(1) {
                return Some(Stop::TolStagnation);
            }
        }
        let (d_min, d_max) =
            s.d.iter()
                .fold((f64::INFINITY, 0.0f64), |(lo, hi), &d| (lo.min(d), hi.max(d)));
        if d_max > 1e7 * d_min {
            return Some(Stop::TolConditionCov);
        }
        let axis = g % n;
        if (0..n).all(|r| s.mean[r] == s.mean[r] + 0.1 * s.sigma * s.d[axis] * s.b[r * n + axis]) {
            return Some(Stop::NoEffectAxis);
        }
        if (0..n).any(|i| s.mean[i] == s.mean[i] + 0.2 * s.sigma * s.c[i * n + i].sqrt()) {
            return Some(Stop::NoEffectCoord);
        }
        if s.flat > 1 {
            return Some(Stop::TolFlatFitness);
        }
        None
    }
}

fn median_of(values: impl Iterator<Item = f64>) -> f64 {
    let mut v: Vec<f64> = values.collect();
    v.sort_by(f64::total_cmp);
    let k = v.len();
    (v[(k - 1) / 2] + v[k / 2]) / 2.0
}
