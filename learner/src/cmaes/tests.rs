use super::*;

fn settings(f: Function, n: usize, seed: u64, ipop: bool) -> Settings {
    Settings {
        x0: f.x0(n),
        sigma0: 0.5,
        lambda: None,
        ipop,
        active: false,
        seed,
    }
}

fn run(f: Function, n: usize, seed: u64, ipop: bool, max_evals: u64) -> Minimized {
    run_with(settings(f, n, seed, ipop), f, max_evals)
}

fn run_with(settings: Settings, f: Function, max_evals: u64) -> Minimized {
    let mut es = CmaEs::new(settings).expect("valid settings");
    minimize(&mut es, |x| f.eval(x), 1e-8, max_evals).expect("finite fitness")
}

#[test]
fn weights_are_positive_decreasing_and_sum_to_one() {
    for n in [1, 2, 3, 10, 40, 100, 1000] {
        for lambda in [default_lambda(n), 2 * default_lambda(n), 2, 3] {
            for active in [false, true] {
                let p = Params::new(n, lambda, active);
                let (pos, neg) = p.weights.split_at(p.mu);
                assert_eq!(
                    (pos.len(), neg.len()),
                    (lambda / 2, if active { lambda - lambda / 2 } else { 0 })
                );
                assert!((pos.iter().sum::<f64>() - 1.0).abs() < 1e-15, "n {n} λ {lambda}");
                assert!(pos.iter().all(|&w| w > 0.0) && neg.iter().all(|&w| w <= 0.0));
                assert!(p.weights.windows(2).all(|w| w[0] > w[1]));
                assert!(p.mu_eff >= 1.0 && p.mu_eff <= p.mu as f64);
            }
        }
    }
}

#[test]
fn active_weights_are_pycmas() {
    // pycma 4.6, `cma.CMAEvolutionStrategy(10 * [0.5], 0.5).sp.weights`: the negative ones sum to
    // −α_μ⁻ = −(1 + c_1/c_μ), the smallest of the three bounds in 10-D, so c_1 + c_μ Σ w_j = 0.
    let p = Params::new(10, 10, true);
    let pycma = [
        -0.08001260758087224,
        -0.22176416099914653,
        -0.34455494178482093,
        -0.45286408637842196,
        -0.5497499176973853,
    ];
    for (got, want) in p.weights[5..].iter().zip(pycma) {
        assert!((got - want).abs() < 1e-12, "{got} != {want}");
    }
    assert!((p.c_1 + p.c_mu * p.weights.iter().sum::<f64>()).abs() < 1e-15);
    assert_eq!(p.weights[..5], Params::new(10, 10, false).weights[..]);
}

#[test]
fn constants_for_ten_dimensions_are_the_tutorials() {
    // By hand from Table 1, n = 10: λ = 4 + ⌊3 ln 10⌋ = 4 + ⌊6.908⌋ = 10, μ = 5;
    // w'_i = ln 5.5 − ln i = 1.704748, 1.011601, 0.606136, 0.318454, 0.095310 (sum 3.736249), so
    // w_1 = 0.456273 and μ_eff = 3.736249² / 4.407401 = 3.167299;
    // c_σ = (μ_eff + 2)/(n + μ_eff + 5) = 5.167299/18.167299 = 0.284429;
    // d_σ = 1 + 2 max(0, √(2.167299/11) − 1) + c_σ = 1.284429 (the root is 0.44, below 1);
    // c_c = (4 + μ_eff/n)/(n + 4 + 2 μ_eff/n) = 4.316730/14.633460 = 0.294990;
    // c_1 = 2/((n + 1.3)² + μ_eff) = 2/130.857299 = 0.0152838;
    // c_μ = min(1 − c_1, 2 (1/4 + μ_eff + 1/μ_eff − 2)/((n + 2)² + μ_eff)) = 3.466063/147.167299 = 0.0235518.
    let p = Params::new(10, default_lambda(10), false);
    assert_eq!((p.lambda, p.mu), (10, 5));
    let close =
        |got: f64, want: f64, what: &str| assert!((got - want).abs() < 5e-7, "{what}: {got} != {want}");
    close(p.weights[0], 0.456273, "w_1");
    close(p.weights[4], 0.025510, "w_5");
    close(p.mu_eff, 3.167299, "mu_eff");
    close(p.c_sigma, 0.284429, "c_sigma");
    close(p.d_sigma, 1.284429, "d_sigma");
    close(p.c_c, 0.294990, "c_c");
    close(p.c_1, 0.0152838, "c_1");
    close(p.c_mu, 0.0235518, "c_mu");
    // E‖N(0, I_10)‖ = √10 (1 − 1/40 + 1/2100) = 3.162278 × 0.975476 = 3.084727.
    close(p.chi_n, 3.084727, "chi_n");
    // 1/(c_1 + c_μ)/n/10 = 0.2575: decomposed every generation, as pycma does in 10-D.
    assert_eq!(p.eigen_gap, 1);
    assert!(Params::new(1000, default_lambda(1000), false).eigen_gap > 1);
}

#[test]
fn converges_on_ten_dimensional_sphere_ellipsoid_and_rosenbrock() {
    // Budgets about 1.5x the evaluations these seeds take (1110-1260, 5290-5420, 5890-6740 without
    // active CMA; fewer with it): deterministic, fixed seeds.
    for (f, budget) in [
        (Function::Sphere, 2_000),
        (Function::Ellipsoid, 8_000),
        (Function::Rosenbrock, 10_000),
    ] {
        for seed in 1..=3 {
            let r = run(f, 10, seed, false, budget);
            assert!(r.converged, "{} seed {seed}: {r:?}", f.name());
            assert!(f.eval(&r.best_x) <= 1e-8 && r.best_f == f.eval(&r.best_x));
            let active = run_with(
                Settings {
                    active: true,
                    ..settings(f, 10, seed, false)
                },
                f,
                budget,
            );
            assert!(active.converged, "{} active, seed {seed}: {active:?}", f.name());
        }
    }
}

#[test]
fn ipop_restarts_double_the_population() {
    let mut es = CmaEs::new(settings(Function::Rastrigin, 5, 1, true)).expect("valid settings");
    let mut lambdas = vec![es.params().lambda];
    while es.evaluations() < 20_000 && es.best().1 > 1e-8 {
        let fitness: Vec<f64> = es.ask().iter().map(|x| Function::Rastrigin.eval(x)).collect();
        if let Told::Restarted { lambda, .. } = es.tell(&fitness).expect("finite") {
            assert_eq!(es.mean(), Function::Rastrigin.x0(5).as_slice());
            assert_eq!((es.sigma(), es.params().lambda), (0.5, lambda));
            lambdas.push(lambda);
        }
    }
    assert!(lambdas.len() > 1, "no restart in 20000 evaluations");
    assert!(lambdas.windows(2).all(|w| w[1] == 2 * w[0]), "{lambdas:?}");
    assert_eq!(es.restarts() as usize, lambdas.len() - 1);
}

#[test]
fn a_stopped_run_says_why() {
    // Without IPOP a 2-D Rastrigin run ends on a criterion long before a million evaluations.
    let r = run(Function::Rastrigin, 2, 3, false, 1_000_000);
    assert!(r.converged || r.stopped.is_some(), "{r:?}");
    assert!(r.evaluations < 1_000_000);
}

/// Ask / tell on the ellipsoid with IPOP, for `generations`; a save taken before the tell of
/// generation `save_at` (after its ask) is loaded and continued instead when `resume`.
fn ellipsoid_run(generations: usize, save_at: usize, resume: bool) -> Vec<u8> {
    let f = Function::Ellipsoid;
    let mut es = CmaEs::new(settings(f, 6, 7, true)).expect("valid settings");
    for g in 0..generations {
        let candidates = es.ask();
        if g == save_at && resume {
            es = CmaEs::load(&es.save()).expect("own save");
            assert_eq!(es.ask(), candidates, "the untold generation comes back");
        }
        let fitness: Vec<f64> = candidates.iter().map(|x| f.eval(x)).collect();
        es.tell(&fitness).expect("finite");
        if g == save_at + 10 && resume {
            es = CmaEs::load(&es.save()).expect("own save");
        }
    }
    es.save()
}

#[test]
fn a_resumed_run_ends_bit_identical_to_the_uninterrupted_one() {
    let whole = ellipsoid_run(400, 100, false);
    assert_eq!(ellipsoid_run(400, 100, true), whole);
    let es = CmaEs::load(&whole).expect("own save");
    assert!(
        es.evaluations() > 0 && es.best().1 < 1e-8,
        "the run went somewhere"
    );
}

#[test]
fn a_damaged_state_is_refused() {
    let es = CmaEs::new(settings(Function::Sphere, 3, 1, false)).expect("valid settings");
    let bytes = es.save();
    assert!(CmaEs::load(&bytes[..40]).is_err());
    assert!(CmaEs::load(&bytes[..bytes.len() - 1]).is_err());
}

#[test]
fn wrong_calls_are_errors_not_panics() {
    let mut es = CmaEs::new(settings(Function::Sphere, 3, 1, false)).expect("valid settings");
    assert_eq!(es.tell(&[1.0; 7]), Err(CmaError::NotAsked));
    let lambda = es.ask().len();
    assert_eq!(
        es.tell(&[1.0]),
        Err(CmaError::Count {
            expected: lambda,
            got: 1
        })
    );
    let mut fitness = vec![1.0; lambda];
    fitness[2] = f64::NAN;
    assert_eq!(es.tell(&fitness), Err(CmaError::NotANumber(2)));
    let bad = |x0: Vec<f64>, sigma0: f64, lambda: Option<usize>| {
        CmaEs::new(Settings {
            x0,
            sigma0,
            lambda,
            ipop: false,
            active: false,
            seed: 0,
        })
        .is_err()
    };
    assert!(bad(vec![], 0.5, None) && bad(vec![0.0], 0.0, None) && bad(vec![0.0], 0.5, Some(1)));
    assert!(bad(vec![f64::NAN], 0.5, None));
}

#[test]
fn functions_are_pycmas_and_unknown_names_list_the_allowed() {
    let x = [0.5, -1.0, 2.0];
    assert_eq!(Function::Sphere.eval(&x), 5.25);
    // 100 (−1 − 0.25)² + 0.25 + 100 (2 − 1)² + 4
    assert_eq!(Function::Rosenbrock.eval(&x), 156.25 + 0.25 + 100.0 + 4.0);
    assert!((Function::Rastrigin.eval(&x) - (30.0 + 5.25 - 10.0 * (-1.0 + 1.0 + 1.0))).abs() < 1e-12);
    assert!((Function::Ellipsoid.eval(&x) - (0.25 + 1e3 + 1e6 * 4.0)).abs() < 1e-6);
    assert_eq!(Function::Rosenbrock.eval(&[1.0; 5]), 0.0);
    let err = Function::parse("sphre").expect_err("unknown");
    assert!(err.contains("sphere, rosenbrock, rastrigin, ellipsoid"), "{err}");
    assert_eq!(Function::parse("ellipsoid"), Ok(Function::Ellipsoid));
}
