//! The real `hive cmaes` binary: one JSON line with the fields the pycma comparison reads, the same for
//! the same seed, and a wrong function name that lists the allowed ones.

use std::process::Command;

fn hive(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_hive"))
        .args(args)
        .output()
        .expect("run hive")
}

fn json_line(args: &[&str]) -> serde_json::Value {
    let out = hive(args);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout).expect("utf-8");
    assert_eq!(text.lines().count(), 1, "{text}");
    serde_json::from_str(text.trim()).expect("one JSON line")
}

#[test]
fn cmaes_prints_one_json_line_and_converges_on_the_sphere() {
    let args = ["cmaes", "sphere", "--dim", "5", "--seed", "2", "--json"];
    let line = json_line(&args);
    assert_eq!(line["function"], "sphere");
    assert_eq!(line["dim"], 5);
    assert_eq!(line["converged"], true);
    assert!(line["best_f"].as_f64().is_some_and(|f| f <= 1e-8), "{line}");
    assert!(
        line["evaluations"].as_u64().is_some_and(|e| e > 0 && e < 10_000),
        "{line}"
    );
    assert_eq!(json_line(&args), line, "the same seed, the same run");
}

#[test]
fn cmaes_stops_at_the_budget() {
    let line = json_line(&[
        "cmaes",
        "rastrigin",
        "--dim",
        "10",
        "--max-evals",
        "500",
        "--ipop",
        "--json",
    ]);
    assert_eq!(line["converged"], false);
    let evals = line["evaluations"].as_u64().expect("a count");
    assert!((500..520).contains(&evals), "{line}");
}

#[test]
fn unknown_function_fails_cleanly_naming_the_allowed() {
    let out = hive(&["cmaes", "griewank", "--json"]);
    assert!(!out.status.success());
    let err = String::from_utf8(out.stderr).expect("utf-8");
    assert!(
        err.contains("unknown function `griewank`")
            && err.contains("sphere, rosenbrock, rastrigin, ellipsoid"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
}
