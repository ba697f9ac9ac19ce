//! `--record FILE` and `hive eval --replay FILE` through the real binary: a recorded evaluation
//! (of a built-in policy or of a trained checkpoint) replays with the same returns, lengths and final
//! states; a damaged or foreign file is refused with what is wrong, never a panic.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use hive_deploy::recording::{self, Actions, RecordingError};

/// A fresh directory under the system temp dir, removed when dropped.
struct TempDir(PathBuf);

impl TempDir {
    fn new(name: &str) -> TempDir {
        let dir = std::env::temp_dir().join(format!("hive-recording-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        TempDir(dir)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn hive(args: &[&str], cwd: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hive"))
        .args(args)
        .current_dir(cwd)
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

/// Record `eval_args` to `file`, replay it, and check the two lines agree on every episode.
fn record_and_replay(dir: &Path, file: &str, eval_args: &[&str]) -> serde_json::Value {
    let mut args = vec!["eval", "--quiet", "--record", file];
    args.extend_from_slice(eval_args);
    let recorded = json(&hive(&args, dir));
    assert_eq!(recorded["record"], file);
    let replayed = json(&hive(&["eval", "--quiet", "--replay", file], dir));
    for key in ["env", "seed", "episodes", "returns", "lengths", "return_mean"] {
        assert_eq!(recorded[key], replayed[key], "{key}: {recorded} vs {replayed}");
    }
    replayed
}

#[test]
fn a_recorded_evaluation_replays_with_the_same_returns_and_final_states() {
    let dir = TempDir::new("replay");
    // Pixels with an action repeat, the level's script (3 episodes: the later ones go on with the
    // env's generator); a discrete and a continuous classic env with random actions.
    let fps = record_and_replay(
        &dir.0,
        "basic.json",
        &[
            "--env",
            "Fps-Basic-v0",
            "--policy",
            "scripted",
            "--episodes",
            "3",
            "--seed",
            "5",
            "--set",
            "fps.frame_skip=2",
        ],
    );
    assert_eq!(fps["frame_skip"], 2);
    assert_eq!(fps["kills"], 1.0, "{fps}");
    let cartpole = ["--env", "CartPole-v1", "--policy", "random", "--episodes", "2"];
    record_and_replay(&dir.0, "cartpole.json", &cartpole);
    let pendulum = ["--env", "Pendulum-v1", "--policy", "random", "--episodes", "1"];
    assert_eq!(
        record_and_replay(&dir.0, "pendulum.json", &pendulum)["frame_skip"],
        serde_json::Value::Null
    );

    // A replay draws as an evaluation does: an FPS level's person view, one frame after the reset
    // and one per step, and the GIF.
    let drawn = json(&hive(
        &["eval", "-q", "--replay", "basic.json", "--render", "frames"],
        &dir.0,
    ));
    let steps = drawn["lengths"][0].as_u64().unwrap() as usize;
    assert_eq!(drawn["frames"], steps + 1);
    let first = std::fs::read(dir.0.join("frames/episode-1/frame-0000.png")).unwrap();
    assert_eq!(&first[1..4], b"PNG");
    let gif = std::fs::read(dir.0.join("frames/episode-1.gif")).unwrap();
    assert_eq!(&gif[..6], b"GIF89a");
    assert_eq!((gif[6], gif[8]), (64, 200), "320x200, little-endian");

    // Replaying checks the final state too: one recorded with another fingerprint is refused.
    let path = dir.0.join("basic.json");
    let mut rec = recording::read(&path).unwrap();
    assert_eq!(rec.frame_skip, Some(2));
    recording::replay(&rec, &path, &mut |_| {}).unwrap();
    rec.episodes[1].final_state ^= 1;
    let err = recording::replay(&rec, &path, &mut |_| {}).unwrap_err();
    assert!(
        matches!(err, RecordingError::Diverged { episode: 1, .. }),
        "{err}"
    );
    assert!(err.to_string().contains("final state"), "{err}");
}

#[test]
fn a_trained_policy_recorded_headless_replays_exactly() {
    let dir = TempDir::new("checkpoint");
    let train = [
        "train",
        "--steps",
        "2048",
        "--run-dir",
        "run",
        "--quiet",
        "--set",
        "eval_episodes=2",
    ];
    json(&hive(&train, &dir.0));
    let replayed = record_and_replay(&dir.0, "policy.json", &["run", "--episodes", "3", "--stochastic"]);
    assert_eq!(replayed["env"], "CartPole-v1");
    assert_eq!(replayed["episodes"], 3);
}

/// Every way of damaging a recording is refused by `read` with an error that says what is wrong.
#[test]
fn a_damaged_or_foreign_recording_is_refused_with_what_is_wrong() {
    let dir = TempDir::new("damaged");
    json(&hive(
        &[
            "eval",
            "--quiet",
            "--record",
            "good.json",
            "--env",
            "Fps-Basic-v0",
            "--policy",
            "random",
            "--episodes",
            "2",
        ],
        &dir.0,
    ));
    let good: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.0.join("good.json")).unwrap()).unwrap();
    let write = |name: &str, text: &str| {
        let p = dir.0.join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    let edited = |f: &dyn Fn(&mut serde_json::Value)| {
        let mut v = good.clone();
        f(&mut v);
        v.to_string()
    };
    let cases: Vec<(&str, String, &str)> = vec![
        ("not json", "hello".into(), "expected value"),
        ("cut short", good.to_string()[..200].into(), "EOF"),
        (
            "another format",
            r#"{"format":"png","version":1}"#.into(),
            "\"format\"",
        ),
        (
            "a newer version",
            edited(&|v| v["version"] = 2.into()),
            "version 2",
        ),
        (
            "no version",
            edited(&|v| _ = v.as_object_mut().unwrap().remove("version")),
            "no \"version\"",
        ),
        (
            "unknown env",
            edited(&|v| v["env"] = "Fps-Nowhere-v0".into()),
            "Fps-Nowhere-v0",
        ),
        (
            "bad config",
            edited(&|v| v["config"] = "[fps]\nframe_skip = 0\n".into()),
            "fps.frame_skip",
        ),
        (
            "frame skip disagrees",
            edited(&|v| v["frame_skip"] = 3.into()),
            "frame_skip",
        ),
        (
            "no episodes",
            edited(&|v| v["episodes"] = serde_json::json!([])),
            "no episodes",
        ),
        (
            "an action out of range",
            edited(&|v| v["episodes"][1]["actions"]["discrete"][0] = 3.into()),
            "episode 2 step 1: action 3",
        ),
        (
            "continuous actions for a discrete env",
            edited(&|v| v["episodes"][0]["actions"] = serde_json::json!({"continuous": [[0.5]]})),
            "continuous actions",
        ),
        (
            "an episode without actions",
            edited(&|v| v["episodes"][0]["actions"]["discrete"] = serde_json::json!([])),
            "episode 1 has no actions",
        ),
        (
            "an unknown field",
            edited(&|v| v["extra"] = 1.into()),
            "unknown field",
        ),
        (
            "a negative seed",
            edited(&|v| v["seed"] = (-1).into()),
            "expected u64",
        ),
    ];
    for (what, text, expected) in cases {
        let path = write("bad.json", &text);
        let err = recording::read(&path).expect_err(what).to_string();
        assert!(err.contains(expected), "{what}: {err:?} should say {expected:?}");
        assert!(err.contains("bad.json"), "{what}: {err:?} names the file");
    }
    // Any prefix of a good file is refused, none panics.
    let text = good.to_string();
    for cut in (0..text.len()).step_by(97) {
        assert!(
            recording::read(&write("cut.json", &text[..cut])).is_err(),
            "cut at {cut}"
        );
    }
    // An edited return is read (it is a number) but the replay says where it diverged.
    let path = write(
        "return.json",
        &edited(&|v| v["episodes"][0]["return"] = 1e9.into()),
    );
    let rec = recording::read(&path).unwrap();
    assert!(matches!(rec.episodes[0].actions, Actions::Discrete(_)));
    let err = recording::replay(&rec, &path, &mut |_| {})
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("episode 1") && err.contains("recorded 1000000000"),
        "{err}"
    );
}
