//! The test functions of `hive cmaes` (pycma's `cma.ff`) and a run of ask / evaluate / tell to a target.

use super::{CmaError, CmaEs, Stop, Told};

/// A run to a target: [`minimize`]'s result.
#[derive(Debug, Clone, PartialEq)]
pub struct Minimized {
    pub evaluations: u64,
    pub best_f: f64,
    pub best_x: Vec<f64>,
    /// The best fitness reached the target.
    pub converged: bool,
    pub restarts: u32,
    /// Why a run without IPOP ended before the target or the budget.
    pub stopped: Option<Stop>,
}

/// Ask, evaluate `f` on each candidate, tell, until the best fitness is at most `target`, the
/// evaluations reach `max_evals` (checked per generation, so the last one may pass it by less than λ),
/// or a termination criterion ends a run without IPOP.
pub fn minimize(
    es: &mut CmaEs,
    f: impl Fn(&[f64]) -> f64,
    target: f64,
    max_evals: u64,
) -> Result<Minimized, CmaError> {
    let mut stopped = None;
    while es.best().1 > target && es.evaluations() < max_evals {
        let fitness: Vec<f64> = es.ask().iter().map(|x| f(x)).collect();
        if let Told::Stopped(why) = es.tell(&fitness)? {
            stopped = Some(why);
            break;
        }
    }
    let (best_x, best_f) = es.best();
    Ok(Minimized {
        evaluations: es.evaluations(),
        best_f,
        best_x: best_x.to_vec(),
        converged: best_f <= target,
        restarts: es.restarts(),
        stopped,
    })
}

/// The test functions of `hive cmaes`, as pycma's `cma.ff` defines them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Function {
    /// Σ x_i².
    Sphere,
    /// Σ 100 (x_{i+1} − x_i²)² + (1 − x_i)² (`ff.rosen`), minimum 0 at (1, …, 1).
    Rosenbrock,
    /// 10 n + Σ x_i² − 10 cos(2π x_i).
    Rastrigin,
    /// Σ 10^(6 i/(n−1)) x_i² (`ff.elli`: condition 1e6).
    Ellipsoid,
}

impl Function {
    pub const ALL: [Function; 4] = [
        Function::Sphere,
        Function::Rosenbrock,
        Function::Rastrigin,
        Function::Ellipsoid,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Function::Sphere => "sphere",
            Function::Rosenbrock => "rosenbrock",
            Function::Rastrigin => "rastrigin",
            Function::Ellipsoid => "ellipsoid",
        }
    }

    /// The function of this name; an unknown one names the allowed ones.
    pub fn parse(name: &str) -> Result<Function, String> {
        Function::ALL
            .into_iter()
            .find(|f| f.name() == name)
            .ok_or_else(|| {
                let names: Vec<&str> = Function::ALL.iter().map(|f| f.name()).collect();
                format!("unknown function `{name}`: one of {}", names.join(", "))
            })
    }

    pub fn eval(self, x: &[f64]) -> f64 {
        let n = x.len();
        match self {
            Function::Sphere => x.iter().map(|v| v * v).sum(),
            Function::Rosenbrock => x
                .windows(2)
                .map(|w| 100.0 * (w[1] - w[0] * w[0]).powi(2) + (1.0 - w[0]).powi(2))
                .sum(),
            Function::Rastrigin => {
                10.0 * n as f64
                    + x.iter()
                        .map(|v| v * v - 10.0 * (std::f64::consts::TAU * v).cos())
                        .sum::<f64>()
            }
            Function::Ellipsoid => x
                .iter()
                .enumerate()
                .map(|(i, v)| {
                    let e = if n > 1 { i as f64 / (n - 1) as f64 } else { 0.0 };
                    1e6f64.powf(e) * v * v
                })
                .sum(),
        }
    }

    /// The start of `hive cmaes`: 0.5 in every coordinate, Rosenbrock's 0 (its optimum is at 1).
    pub fn x0(self, n: usize) -> Vec<f64> {
        let v = if self == Function::Rosenbrock { 0.0 } else { 0.5 };
        vec![v; n]
    }
}
