//! CMA-ES: the (μ/μ_w, λ) evolution strategy with cumulative step-size adaptation and rank-one plus
//! rank-μ covariance updates, as Hansen's tutorial writes it ("The CMA Evolution Strategy: A Tutorial",
//! arXiv 1604.00772: Table 1's parameters, Fig. 6's loop) and pycma runs it; optional IPOP restarts
//! (λ doubled per restart) on pycma's termination criteria.
//!
//! Ask / tell over a flat parameter vector, minimising: [`CmaEs::ask`] draws λ candidates, the caller
//! evaluates them anywhere (a loop, actor processes), [`CmaEs::tell`] takes their fitnesses in the same
//! order. Seeded with ChaCha8; [`CmaEs::save`] / [`CmaEs::load`] keep the whole state, an asked but
//! untold generation included, so a resumed run continues bit for bit. The termination criteria are in
//! `stop.rs`; the test functions of `hive cmaes` and [`minimize`], a run to a target, in `functions.rs`.
//!
//! The covariance is a full n×n matrix: O(n²) memory, O(n³) per eigendecomposition; meant for up to a
//! few thousand parameters.

use hive_common::nn::normal;
use hive_common::state::{self, StateError};
use nalgebra::{DMatrix, SymmetricEigen};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

mod functions;
mod stop;

pub use functions::{Function, Minimized, minimize};
pub use stop::Stop;

/// The default population size: λ = 4 + ⌊3 ln n⌋.
pub fn default_lambda(n: usize) -> usize {
    4 + (3.0 * (n.max(1) as f64).ln()).floor() as usize
}

/// Table 1's strategy parameters for dimension n and population λ: positive recombination weights for
/// the μ = ⌊λ/2⌋ best and, with `active`, the tutorial's negative weights for the others (active CMA,
/// pycma's default), which only the covariance update uses.
#[derive(Debug, Clone, PartialEq)]
pub struct Params {
    pub n: usize,
    pub lambda: usize,
    pub mu: usize,
    /// w'_i = ln((λ+1)/2) − ln i: w_1 ≥ … ≥ w_μ > 0 summing to 1; with active CMA also
    /// w_μ+1 ≥ … ≥ w_λ, summing to −min(α_μ⁻, α_μeff⁻, α_posdef⁻).
    pub weights: Vec<f64>,
    /// μ_eff = 1 / Σ_(i ≤ μ) w_i², the variance effective selection mass.
    pub mu_eff: f64,
    pub c_sigma: f64,
    pub d_sigma: f64,
    pub c_c: f64,
    pub c_1: f64,
    pub c_mu: f64,
    /// E‖N(0, I)‖ ≈ √n (1 − 1/(4n) + 1/(21n²)).
    pub chi_n: f64,
    /// Generations between eigendecompositions of C: pycma's lazy gap 1/(c_1 + c_μ)/n/10 (the tutorial's
    /// λ/(c_1 + c_μ)/n/10 evaluations), rounded up, at least 1. C is updated every generation; only
    /// its factorisation B D² Bᵀ, which sampling uses, lags.
    pub eigen_gap: u64,
}

impl Params {
    pub fn new(n: usize, lambda: usize, active: bool) -> Params {
        let nf = n as f64;
        let mu = lambda / 2;
        let half = ((lambda as f64 + 1.0) / 2.0).ln();
        let raw: Vec<f64> = (1..=lambda).map(|i| half - (i as f64).ln()).collect();
        let (pos, neg) = raw.split_at(mu);
        let pos_sum: f64 = pos.iter().sum();
        let mut weights: Vec<f64> = pos.iter().map(|w| w / pos_sum).collect();
        let mu_eff = 1.0 / weights.iter().map(|w| w * w).sum::<f64>();
        let c_sigma = (mu_eff + 2.0) / (nf + mu_eff + 5.0);
        let d_sigma = 1.0 + 2.0 * (((mu_eff - 1.0) / (nf + 1.0)).sqrt() - 1.0).max(0.0) + c_sigma;
        let c_c = (4.0 + mu_eff / nf) / (nf + 4.0 + 2.0 * mu_eff / nf);
        let alpha_cov = 2.0;
        let c_1 = alpha_cov / ((nf + 1.3).powi(2) + mu_eff);
        let c_mu = (1.0 - c_1).min(
            alpha_cov * (0.25 + mu_eff + 1.0 / mu_eff - 2.0)
                / ((nf + 2.0).powi(2) + alpha_cov * mu_eff / 2.0),
        );
        if active {
            let neg_sum: f64 = neg.iter().map(|w| -w).sum();
            let mu_eff_neg = neg_sum.powi(2) / neg.iter().map(|w| w * w).sum::<f64>();
            let alpha_mu = 1.0 + c_1 / c_mu;
            let alpha_mu_eff = 1.0 + 2.0 * mu_eff_neg / (mu_eff + 2.0);
            let alpha_posdef = (1.0 - c_1 - c_mu) / (nf * c_mu);
            let scale = alpha_mu.min(alpha_mu_eff).min(alpha_posdef) / neg_sum;
            weights.extend(neg.iter().map(|w| w * scale));
        }
        let chi_n = nf.sqrt() * (1.0 - 1.0 / (4.0 * nf) + 1.0 / (21.0 * nf * nf));
        let gap = 1.0 / (c_1 + c_mu) / nf / 10.0;
        Params {
            n,
            lambda,
            mu,
            weights,
            mu_eff,
            c_sigma,
            d_sigma,
            c_c,
            c_1,
            c_mu,
            chi_n,
            eigen_gap: (gap.ceil() as u64).max(1),
        }
    }
}

/// Where a run starts and how it may restart.
#[derive(Debug, Clone, PartialEq, bincode::Encode, bincode::Decode)]
pub struct Settings {
    /// The initial mean m; its length is the dimension n.
    pub x0: Vec<f64>,
    /// The initial step size σ.
    pub sigma0: f64,
    /// λ of the first run; `None`: [`default_lambda`].
    pub lambda: Option<usize>,
    /// Restart from x0 and σ0 with λ doubled when a termination criterion holds (IPOP-CMA-ES), instead
    /// of stopping.
    pub ipop: bool,
    /// Active CMA: the worse half of each generation shrinks the covariance along its steps (negative
    /// weights), as pycma does by default; off, the tutorial's positive weights alone.
    pub active: bool,
    pub seed: u64,
}

/// What a [`CmaEs::tell`] led to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Told {
    Continue,
    /// IPOP: `why` held, so the next generation starts afresh from x0 with this λ.
    Restarted {
        why: Stop,
        lambda: usize,
    },
    /// `why` held and IPOP is off: the run is over (further asks continue the same distribution).
    Stopped(Stop),
}

/// A call the strategy cannot take.
#[derive(Debug, Clone, PartialEq)]
pub enum CmaError {
    /// Settings that cannot start a run (empty x0, σ0 not positive, λ < 2).
    Settings(String),
    /// `tell` with no generation asked.
    NotAsked,
    /// `tell` with another number of fitnesses than candidates.
    Count { expected: usize, got: usize },
    /// The fitness of this candidate is NaN: it cannot be ranked.
    NotANumber(usize),
}

impl std::fmt::Display for CmaError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CmaError::Settings(m) => write!(f, "CMA-ES settings: {m}"),
            CmaError::NotAsked => write!(f, "CMA-ES: fitnesses told with no candidates asked"),
            CmaError::Count { expected, got } => {
                write!(f, "CMA-ES: {got} fitnesses told for {expected} candidates")
            }
            CmaError::NotANumber(k) => write!(f, "CMA-ES: the fitness of candidate {k} is NaN"),
        }
    }
}

impl std::error::Error for CmaError {}

/// Everything that changes during a run (what a checkpoint keeps, with the generator).
#[derive(Debug, Clone, PartialEq, bincode::Encode, bincode::Decode)]
struct State {
    settings: Settings,
    restarts: u32,
    lambda: usize,
    mean: Vec<f64>,
    sigma: f64,
    /// C, row-major; exactly symmetric (every update adds symmetric terms).
    c: Vec<f64>,
    /// B, row-major: column i is C's i-th eigenvector at the last decomposition.
    b: Vec<f64>,
    /// D: the square roots of those eigenvalues.
    d: Vec<f64>,
    p_sigma: Vec<f64>,
    p_c: Vec<f64>,
    /// Generations told in this run (since the last restart), and the one of the last decomposition.
    generation: u64,
    eigen_at: u64,
    /// Evaluations over all runs.
    evaluations: u64,
    best_x: Vec<f64>,
    best_f: f64,
    /// (best, median) fitness of each generation of this run, the newest last, at most 20000.
    history: Vec<[f64; 2]>,
    flat: u32,
    /// The y = B D z of the generation asked and not told yet (λ × n), empty when none is.
    pending: Vec<f64>,
}

/// Generations of (best, median) fitness the stagnation test looks back at most.
const HISTORY: usize = 20_000;

/// A CMA-ES run: see the module doc.
pub struct CmaEs {
    rng: ChaCha8Rng,
    p: Params,
    s: State,
}

impl CmaEs {
    pub fn new(settings: Settings) -> Result<CmaEs, CmaError> {
        let n = settings.x0.len();
        if n == 0 {
            return Err(CmaError::Settings("x0 is empty".into()));
        }
        if !(settings.sigma0 > 0.0 && settings.sigma0.is_finite()) {
            return Err(CmaError::Settings(format!(
                "sigma0 = {} is not positive",
                settings.sigma0
            )));
        }
        if settings.x0.iter().any(|x| !x.is_finite()) {
            return Err(CmaError::Settings("x0 is not finite".into()));
        }
        let lambda = settings.lambda.unwrap_or_else(|| default_lambda(n));
        if lambda < 2 {
            return Err(CmaError::Settings(format!("lambda = {lambda}: at least 2")));
        }
        let rng = ChaCha8Rng::seed_from_u64(settings.seed);
        let active = settings.active;
        let s = State {
            restarts: 0,
            lambda,
            mean: Vec::new(),
            sigma: 0.0,
            c: Vec::new(),
            b: Vec::new(),
            d: Vec::new(),
            p_sigma: Vec::new(),
            p_c: Vec::new(),
            generation: 0,
            eigen_at: 0,
            evaluations: 0,
            best_x: settings.x0.clone(),
            best_f: f64::INFINITY,
            history: Vec::new(),
            flat: 0,
            pending: Vec::new(),
            settings,
        };
        let mut es = CmaEs {
            rng,
            p: Params::new(n, lambda, active),
            s,
        };
        es.start_run(lambda);
        Ok(es)
    }

    /// A (re)start: mean x0, step σ0, C = I, paths zero, with population `lambda`.
    fn start_run(&mut self, lambda: usize) {
        let n = self.p.n;
        let s = &mut self.s;
        s.lambda = lambda;
        s.mean = s.settings.x0.clone();
        s.sigma = s.settings.sigma0;
        s.c = identity(n);
        s.b = identity(n);
        s.d = vec![1.0; n];
        s.p_sigma = vec![0.0; n];
        s.p_c = vec![0.0; n];
        s.generation = 0;
        s.eigen_at = 0;
        s.history.clear();
        s.flat = 0;
        s.pending.clear();
        self.p = Params::new(n, lambda, self.s.settings.active);
    }

    pub fn params(&self) -> &Params {
        &self.p
    }
    pub fn mean(&self) -> &[f64] {
        &self.s.mean
    }
    pub fn sigma(&self) -> f64 {
        self.s.sigma
    }
    /// Function evaluations told so far, over all restarts.
    pub fn evaluations(&self) -> u64 {
        self.s.evaluations
    }
    /// The best candidate told so far and its fitness (∞ before the first tell).
    pub fn best(&self) -> (&[f64], f64) {
        (&self.s.best_x, self.s.best_f)
    }
    pub fn restarts(&self) -> u32 {
        self.s.restarts
    }

    /// The λ candidates x_k = m + σ B D z_k, z_k ~ N(0, I), of the next generation. Asking again before
    /// telling returns the same candidates.
    pub fn ask(&mut self) -> Vec<Vec<f64>> {
        let (n, lambda) = (self.p.n, self.s.lambda);
        if self.s.pending.is_empty() {
            let mut z = vec![0.0; n];
            self.s.pending.reserve(lambda * n);
            for _ in 0..lambda {
                for zi in z.iter_mut() {
                    *zi = normal(&mut self.rng);
                }
                let (b, d) = (&self.s.b, &self.s.d);
                self.s
                    .pending
                    .extend((0..n).map(|r| (0..n).map(|i| b[r * n + i] * d[i] * z[i]).sum::<f64>()));
            }
        }
        let s = &self.s;
        s.pending
            .chunks_exact(n)
            .map(|y| s.mean.iter().zip(y).map(|(m, y)| m + s.sigma * y).collect())
            .collect()
    }

    /// The fitnesses of the asked candidates, in their order (smaller is better): recombination, the
    /// evolution paths, the covariance and step-size updates, and the termination tests.
    pub fn tell(&mut self, fitness: &[f64]) -> Result<Told, CmaError> {
        let (n, lambda) = (self.p.n, self.s.lambda);
        if self.s.pending.is_empty() {
            return Err(CmaError::NotAsked);
        }
        if fitness.len() != lambda {
            return Err(CmaError::Count {
                expected: lambda,
                got: fitness.len(),
            });
        }
        if let Some(k) = fitness.iter().position(|f| f.is_nan()) {
            return Err(CmaError::NotANumber(k));
        }
        let pending = std::mem::take(&mut self.s.pending);
        let y = |k: usize| &pending[k * n..(k + 1) * n];
        // Ranking: ties keep the order asked, so the result does not depend on the sort.
        let mut order: Vec<usize> = (0..lambda).collect();
        order.sort_by(|&a, &b| fitness[a].total_cmp(&fitness[b]));
        let sorted: Vec<f64> = order.iter().map(|&k| fitness[k]).collect();
        let (p, s) = (&self.p, &mut self.s);
        s.evaluations += lambda as u64;
        if sorted[0] < s.best_f {
            s.best_f = sorted[0];
            s.best_x = s
                .mean
                .iter()
                .zip(y(order[0]))
                .map(|(m, y)| m + s.sigma * y)
                .collect();
        }

        // Selection and recombination: ⟨y⟩_w = Σ_(i ≤ μ) w_i y_i:λ, m ← m + c_m σ ⟨y⟩_w with c_m = 1.
        let mut y_w = vec![0.0; n];
        for (w, &k) in p.weights[..p.mu].iter().zip(&order) {
            for (a, yi) in y_w.iter_mut().zip(y(k)) {
                *a += w * yi;
            }
        }
        for (m, yi) in s.mean.iter_mut().zip(&y_w) {
            *m += s.sigma * yi;
        }

        // Step-size control: p_σ ← (1 − c_σ) p_σ + √(c_σ (2 − c_σ) μ_eff) C^(−1/2) ⟨y⟩_w, with
        // C^(−1/2) = B D⁻¹ Bᵀ of the decomposition the candidates were drawn from.
        let bt_y: Vec<f64> = (0..n)
            .map(|i| (0..n).map(|r| s.b[r * n + i] * y_w[r]).sum::<f64>() / s.d[i])
            .collect();
        let ps_in = (p.c_sigma * (2.0 - p.c_sigma) * p.mu_eff).sqrt();
        for (r, ps) in s.p_sigma.iter_mut().enumerate() {
            let c_inv_sqrt_y: f64 = (0..n).map(|i| s.b[r * n + i] * bt_y[i]).sum();
            *ps = (1.0 - p.c_sigma) * *ps + ps_in * c_inv_sqrt_y;
        }
        let ps_norm = norm(&s.p_sigma);

        // Covariance matrix adaptation: h_σ stalls the rank-one path while ‖p_σ‖ is large (σ is
        // growing fast), and δ(h_σ) = (1 − h_σ) c_c (2 − c_c) makes up the variance it loses.
        let g = (s.generation + 1) as f64;
        let h_sigma = ps_norm / (1.0 - (1.0 - p.c_sigma).powf(2.0 * g)).sqrt()
            < (1.4 + 2.0 / (n as f64 + 1.0)) * p.chi_n;
        let pc_in = if h_sigma {
            (p.c_c * (2.0 - p.c_c) * p.mu_eff).sqrt()
        } else {
            0.0
        };
        for (pc, yi) in s.p_c.iter_mut().zip(&y_w) {
            *pc = (1.0 - p.c_c) * *pc + pc_in * yi;
        }
        let delta = if h_sigma { 0.0 } else { p.c_c * (2.0 - p.c_c) };
        // C ← (1 + c_1 δ − c_1 − c_μ Σ w_j) C + c_1 p_c p_cᵀ + c_μ Σ w°_i y_i:λ y_i:λᵀ, where a
        // negative weight is scaled to w°_i = w_i n / ‖C^(−1/2) y_i:λ‖², so a long bad step cannot
        // shrink C by more than a short one.
        let keep = 1.0 + p.c_1 * delta - p.c_1 - p.c_mu * p.weights.iter().sum::<f64>();
        let w_o: Vec<f64> = p
            .weights
            .iter()
            .zip(&order)
            .map(|(&w, &k)| {
                if w >= 0.0 {
                    return w;
                }
                let yk = y(k);
                let whitened: f64 = (0..n)
                    .map(|i| ((0..n).map(|r| s.b[r * n + i] * yk[r]).sum::<f64>() / s.d[i]).powi(2))
                    .sum();
                w * n as f64 / whitened.max(f64::MIN_POSITIVE)
            })
            .collect();
        for r in 0..n {
            for col in 0..n {
                let rank_mu: f64 = w_o
                    .iter()
                    .zip(&order)
                    .map(|(w, &k)| w * y(k)[r] * y(k)[col])
                    .sum();
                let at = r * n + col;
                s.c[at] = keep * s.c[at] + p.c_1 * s.p_c[r] * s.p_c[col] + p.c_mu * rank_mu;
            }
        }

        // Cumulative step-size adaptation: σ ← σ exp(c_σ/d_σ (‖p_σ‖ / E‖N(0, I)‖ − 1)), the exponent
        // capped at 1 as pycma caps it.
        s.sigma *= ((p.c_sigma / p.d_sigma) * (ps_norm / p.chi_n - 1.0))
            .min(1.0)
            .exp();

        s.generation += 1;
        if s.generation - s.eigen_at >= p.eigen_gap {
            decompose(n, &s.c, &mut s.b, &mut s.d);
            s.eigen_at = s.generation;
        }
        let median = (sorted[(lambda - 1) / 2] + sorted[lambda / 2]) / 2.0;
        s.history.push([sorted[0], median]);
        if s.history.len() > HISTORY {
            s.history.remove(0);
        }
        s.flat = if sorted[0] == sorted[(3 * lambda) / 4] {
            s.flat + 1
        } else {
            0
        };

        Ok(match self.stop(&sorted) {
            None => Told::Continue,
            Some(why) if self.s.settings.ipop => {
                let lambda = 2 * self.s.lambda;
                self.s.restarts += 1;
                self.start_run(lambda);
                Told::Restarted { why, lambda }
            }
            Some(why) => Told::Stopped(why),
        })
    }

    /// The whole state (generator, distribution, paths, counters, histories, an untold generation).
    pub fn save(&self) -> Vec<u8> {
        let mut out = state::chacha_bytes(&self.rng).to_vec();
        state::append(&self.s, &mut out);
        out
    }

    /// The run [`CmaEs::save`] wrote, continuing exactly where it was.
    pub fn load(bytes: &[u8]) -> Result<CmaEs, StateError> {
        let into = "a CMA-ES run";
        let err = |reason: &str| StateError {
            into: into.into(),
            reason: reason.into(),
        };
        let rng: &[u8; 56] = bytes
            .get(..56)
            .and_then(|b| b.try_into().ok())
            .ok_or_else(|| err("it is cut short"))?;
        let s: State = state::read(into, &bytes[56..])?;
        let n = s.settings.x0.len();
        let square = |v: &Vec<f64>| v.len() == n * n;
        let vector = |v: &Vec<f64>| v.len() == n;
        if n == 0
            || s.lambda < 2
            || !(square(&s.c) && square(&s.b))
            || !([&s.mean, &s.d, &s.p_sigma, &s.p_c, &s.best_x]
                .into_iter()
                .all(vector))
            || !(s.pending.is_empty() || s.pending.len() == s.lambda * n)
        {
            return Err(err("its sizes do not agree"));
        }
        Ok(CmaEs {
            rng: state::chacha_from_bytes(rng),
            p: Params::new(n, s.lambda, s.settings.active),
            s,
        })
    }
}

fn identity(n: usize) -> Vec<f64> {
    (0..n * n)
        .map(|k| if k % (n + 1) == 0 { 1.0 } else { 0.0 })
        .collect()
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// C = B D² Bᵀ by nalgebra's symmetric eigendecomposition. An eigenvalue that rounding made
/// non-positive is raised to 1e-14 of the largest (the condition tolconditioncov stops at).
fn decompose(n: usize, c: &[f64], b: &mut [f64], d: &mut [f64]) {
    let eig = SymmetricEigen::new(DMatrix::from_row_slice(n, n, c));
    let largest = eig.eigenvalues.iter().fold(0.0f64, |a, &e| a.max(e));
    for i in 0..n {
        d[i] = eig.eigenvalues[i].max(1e-14 * largest).sqrt();
        for r in 0..n {
            b[r * n + i] = eig.eigenvectors[(r, i)];
        }
    }
}

#[cfg(test)]
mod tests;
