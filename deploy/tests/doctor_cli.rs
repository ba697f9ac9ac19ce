//! The real `hive doctor` binary, and the line `hive train` prints from it.

use std::process::Command;

fn hive(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_hive"))
        .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
        .args(args)
        .output()
        .expect("run hive")
}

#[test]
fn doctor_json_names_the_item_and_the_key() {
    let out = hive(&["doctor", "configs/pendulum-ppo.toml", "--steps", "4000", "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let line: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(line["env"], "Pendulum-v1");
    assert_eq!(line["steps"], 4000);
    assert_eq!(line["episodes"], 20);
    let findings = line["findings"].as_array().unwrap();
    let reward = findings
        .iter()
        .find(|f| f["item"] == 4)
        .expect("Pendulum's rewards reach -16");
    assert!(
        reward["key"].as_str().unwrap().contains("ppo.reward_scale"),
        "{reward}"
    );
    // The same config with its rewards scaled has nothing to say about them.
    let out = hive(&[
        "doctor",
        "configs/pendulum-ppo.toml",
        "--steps",
        "4000",
        "--json",
        "--set",
        "ppo.reward_scale=0.1",
    ]);
    let line: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(
        line["findings"]
            .as_array()
            .unwrap()
            .iter()
            .all(|f| f["item"] != 4),
        "{line}"
    );
}

#[test]
fn doctor_with_nothing_found_says_so() {
    let out = hive(&["doctor", "configs/cartpole-ppo.toml", "--steps", "2000"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("no findings"), "{text}");
    assert!(text.contains("not checked"), "{text}");
}

#[test]
fn doctor_refuses_a_wrong_key_naming_it() {
    let out = hive(&["doctor", "--set", "ppo.reward_scal=0.1"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("ppo.reward_scal") && err.contains("reward_scale"),
        "{err}"
    );
}

#[test]
fn train_prints_the_doctor_s_summary_at_the_start() {
    let dir = std::env::temp_dir().join(format!("hive-doctor-train-{}", std::process::id()));
    let out = hive(&[
        "train",
        "configs/pendulum-ppo.toml",
        "--steps",
        "2048",
        "--run-dir",
        dir.to_str().unwrap(),
    ]);
    let _ = std::fs::remove_dir_all(&dir);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let err = String::from_utf8_lossy(&out.stderr);
    let line = err
        .lines()
        .find(|l| l.starts_with("doctor: "))
        .expect("a doctor line");
    assert!(
        line.contains("4 rewards in a reasonable range") && line.contains("ppo.reward_scale"),
        "{line}"
    );
}
