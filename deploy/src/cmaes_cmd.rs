//! `hive cmaes FUNCTION`: CMA-ES on a test function on its own, the check against pycma
//! (`scripts/cmaes_vs_pycma.py`): from x0 = 0.5 in every coordinate (Rosenbrock: 0) with σ0 = 0.5.

use hive_learner::cmaes::{self, CmaEs, Function, Settings};

/// The command line of `hive cmaes`.
#[derive(Debug, Clone, clap::Args)]
pub struct CmaesArgs {
    /// sphere, rosenbrock, rastrigin or ellipsoid.
    pub function: String,
    /// Dimension n.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..=10_000))]
    pub dim: u64,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Converged when the best fitness is at most this.
    #[arg(long, default_value_t = 1e-8)]
    pub target: f64,
    /// Evaluation budget (checked per generation).
    #[arg(long, default_value_t = 1_000_000)]
    pub max_evals: u64,
    /// IPOP: restart with the population doubled when a run stops, until the target or the budget.
    #[arg(long)]
    pub ipop: bool,
    /// Recombination weights: `active` (negative weights for the worse half too: active CMA, pycma's
    /// default) or `positive` (the μ best only, pycma's `CMA_active=False`).
    #[arg(long, default_value = "active", value_parser = ["active", "positive"])]
    pub weights: String,
    /// Print one JSON line (function, dim, seed, evaluations, best_f, converged, restarts, stopped).
    #[arg(long)]
    pub json: bool,
}

/// Run `hive cmaes`; returns the line it prints.
pub fn run(args: &CmaesArgs) -> Result<String, String> {
    let f = Function::parse(&args.function)?;
    let n = args.dim as usize;
    let mut es = CmaEs::new(Settings {
        x0: f.x0(n),
        sigma0: 0.5,
        lambda: None,
        ipop: args.ipop,
        active: args.weights == "active",
        seed: args.seed,
    })
    .map_err(|e| e.to_string())?;
    let r =
        cmaes::minimize(&mut es, |x| f.eval(x), args.target, args.max_evals).map_err(|e| e.to_string())?;
    let stopped = r.stopped.map(|s| s.name());
    Ok(if args.json {
        serde_json::json!({
            "function": f.name(),
            "dim": n,
            "seed": args.seed,
            "evaluations": r.evaluations,
            "best_f": r.best_f,
            "converged": r.converged,
            "restarts": r.restarts,
            "stopped": stopped,
        })
        .to_string()
    } else {
        format!(
            "{} {n}-D seed {}: best f {:.3e} after {} evaluations ({}{} restarts){}",
            f.name(),
            args.seed,
            r.best_f,
            r.evaluations,
            if r.converged {
                "converged, "
            } else {
                "not converged, "
            },
            r.restarts,
            stopped.map(|s| format!(", stopped on {s}")).unwrap_or_default(),
        )
    })
}
