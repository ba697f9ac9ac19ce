//! `hive eval --env ID --policy random|scripted` through the real binary: the same JSON line as for a
//! checkpoint, with the FPS counters where the env is an FPS level, and `scripted` refused elsewhere.

use std::path::PathBuf;
use std::process::{Command, Output};

fn hive(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hive"))
        .args(args)
        .output()
        .unwrap()
}

fn json(out: &Output) -> serde_json::Value {
    assert!(
        out.status.success(),
        "hive failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(stdout.lines().last().expect("a JSON line")).unwrap()
}

fn f(v: &serde_json::Value, key: &str) -> f64 {
    v[key].as_f64().unwrap_or_else(|| panic!("{key} in {v}"))
}

/// The keys every evaluation line has, checkpoint or not.
const KEYS: &[&str] = &[
    "checkpoint",
    "algo",
    "env",
    "trained_env_steps",
    "episodes",
    "seed",
    "deterministic",
    "return_mean",
    "return_std",
    "return_min",
    "return_max",
    "length_mean",
    "success_rate",
    "returns",
    "lengths",
];

#[test]
fn the_scripted_policy_kills_in_basic_and_reaches_the_flag_in_the_corridor() {
    let basic = json(&hive(&[
        "eval",
        "--env",
        "Fps-Basic-v0",
        "--policy",
        "scripted",
        "--episodes",
        "5",
        "--seed",
        "1",
        "-q",
    ]));
    for key in KEYS {
        assert!(basic.get(key).is_some(), "{key} missing from {basic}");
    }
    assert_eq!(basic["policy"], "scripted");
    assert_eq!(
        (basic["episodes"].as_u64(), basic["seed"].as_u64()),
        (Some(5), Some(1))
    );
    // One enemy, one hit kills, and the script shoots only when the shot would hit.
    assert_eq!((f(&basic, "kills"), f(&basic, "ammo_used")), (1.0, 1.0));
    assert_eq!(f(&basic, "success_rate"), 1.0);
    assert!(basic.get("flag_reached").is_none(), "Basic has no flag: {basic}");
    assert!(f(&basic, "return_mean") > 50.0, "{basic}");
    // Deterministic from the seed.
    let again = json(&hive(&[
        "eval",
        "--env",
        "Fps-Basic-v0",
        "--policy",
        "scripted",
        "--episodes",
        "5",
        "--seed",
        "1",
        "-q",
    ]));
    assert_eq!(again["returns"], basic["returns"]);

    let corridor = json(&hive(&[
        "eval",
        "--env",
        "Fps-DeadlyCorridor-v0",
        "--policy",
        "scripted",
        "--episodes",
        "3",
        "--set",
        "fps.difficulty=easy",
        "-q",
    ]));
    assert_eq!(f(&corridor, "flag_reached"), 1.0, "{corridor}");
    assert_eq!(f(&corridor, "kills"), 2.0, "easy has one pair: {corridor}");
    assert!(
        f(&corridor, "ammo_used") >= 4.0,
        "2 enemies of 2 hits: {corridor}"
    );
}

#[test]
fn the_random_policy_plays_every_kind_of_env() {
    let defend = json(&hive(&[
        "eval",
        "--env",
        "Fps-DefendTheCenter-v0",
        "--policy",
        "random",
        "--episodes",
        "2",
        "-q",
    ]));
    assert_eq!(defend["policy"], "random");
    assert_eq!(defend["deterministic"], false);
    assert!(
        f(&defend, "ammo_used") > 0.0 && f(&defend, "kills") >= 0.0,
        "{defend}"
    );
    for env in ["CartPole-v1", "Pendulum-v1"] {
        let out = json(&hive(&[
            "eval",
            "--env",
            env,
            "--policy",
            "random",
            "--episodes",
            "2",
            "-q",
        ]));
        assert_eq!(out["episodes"], 2, "{out}");
        for key in ["kills", "ammo_used", "flag_reached"] {
            assert!(out.get(key).is_none(), "{env} is no FPS level: {out}");
        }
    }
}

#[test]
fn scripted_is_refused_where_there_is_no_script_and_env_with_a_checkpoint() {
    let out = hive(&["eval", "--env", "CartPole-v1", "--policy", "scripted"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("CartPole-v1 has no scripted policy") && err.contains("Fps-Basic-v0"),
        "{err}"
    );
    let out = hive(&["eval", "some-run", "--env", "CartPole-v1", "--policy", "random"]);
    assert!(!out.status.success(), "a checkpoint and --env at once");
}

/// A trained policy's evaluation on an FPS level has the counters too.
#[test]
fn a_trained_policy_on_an_fps_level_reports_kills_and_ammo() {
    let dir: PathBuf = std::env::temp_dir().join(format!("hive-eval-policy-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let run = dir.join("run");
    let run_s = run.to_str().unwrap();
    let train = hive(&[
        "train",
        "--steps",
        "256",
        "--run-dir",
        run_s,
        "--quiet",
        "--set",
        "env=\"Fps-Basic-v0\"",
        "--set",
        "ppo.network=\"nature_cnn\"",
        "--set",
        "num_envs=2",
        "--set",
        "ppo.n_steps=64",
        "--set",
        "ppo.minibatch_size=64",
        "--set",
        "ppo.epochs=1",
        "--set",
        "eval_episodes=2",
    ]);
    json(&train);
    let eval = json(&hive(&["eval", run_s, "-q"]));
    assert_eq!(eval["env"], "Fps-Basic-v0");
    assert!(eval.get("policy").is_none(), "{eval}");
    let kills = f(&eval, "kills");
    assert!((0.0..=1.0).contains(&kills), "{eval}");
    assert!(f(&eval, "ammo_used") >= kills, "{eval}");
    let _ = std::fs::remove_dir_all(&dir);
}
