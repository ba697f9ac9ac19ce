//! `hive train` then `hive eval` through the real binary: the final checkpoint reproduces the run's
//! final evaluation, `--render` writes decodable PNG frames and a GIF, and bad checkpoints are refused.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// A fresh directory under the system temp dir, removed when dropped.
struct TempDir(PathBuf);

impl TempDir {
    fn new(name: &str) -> TempDir {
        let dir = std::env::temp_dir().join(format!("hive-eval-{name}-{}", std::process::id()));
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
    let line = stdout.lines().last().expect("a JSON line");
    serde_json::from_str(line).unwrap()
}

/// A short CartPole PPO run (mediocre, so the eval returns differ between episodes).
fn train(dir: &Path, name: &str) -> PathBuf {
    let out = hive(
        &[
            "train",
            "--steps",
            "3000",
            "--run-dir",
            name,
            "--quiet",
            "--set",
            "eval_episodes=5",
        ],
        dir,
    );
    json(&out);
    dir.join(name)
}

#[test]
fn eval_of_the_final_checkpoint_reproduces_the_training_eval() {
    let tmp = TempDir::new("repro");
    let run = train(&tmp.0, "run");
    assert!(run.join("checkpoints/final.ckpt").is_file());
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
    let eval = json(&hive(&["eval", "run", "--quiet"], &tmp.0));
    assert_eq!(eval["episodes"], 5);
    assert_eq!(eval["seed"], 100_001);
    assert_eq!(eval["return_mean"], summary["eval_return_mean"]);
    assert_eq!(eval["return_std"], summary["eval_return_std"]);
    assert!(eval["success_rate"].is_null(), "CartPole defines no success");
    let returns: Vec<f64> = serde_json::from_value(eval["returns"].clone()).unwrap();
    assert!(
        returns.iter().any(|r| *r != returns[0]),
        "returns {returns:?} all equal: a weak check"
    );
    // The same file named directly, and another seed: other episodes.
    let direct = json(&hive(&["eval", "run/checkpoints/final.ckpt", "-q"], &tmp.0));
    assert_eq!(direct["returns"], eval["returns"]);
    let other = json(&hive(&["eval", "run", "-q", "--seed", "7"], &tmp.0));
    assert_ne!(other["returns"], eval["returns"]);
}

/// Width, height and frame count of a GIF.
fn gif_info(path: &Path) -> (u16, u16, usize) {
    let mut opts = gif::DecodeOptions::new();
    opts.set_color_output(gif::ColorOutput::RGBA);
    let mut dec = opts.read_info(std::fs::File::open(path).unwrap()).unwrap();
    let (w, h) = (dec.width(), dec.height());
    let mut n = 0;
    while dec.read_next_frame().unwrap().is_some() {
        n += 1;
    }
    (w, h, n)
}

#[test]
fn render_writes_a_png_per_frame_and_a_gif() {
    let tmp = TempDir::new("render");
    train(&tmp.0, "run");
    let out = json(&hive(
        &["eval", "run", "-q", "--episodes", "2", "--render", "frames"],
        &tmp.0,
    ));
    let len = out["lengths"][0].as_u64().unwrap() as usize;
    // One frame after the reset and one per step, of the first episode only (--render-episodes 1).
    assert_eq!(out["frames"].as_u64().unwrap() as usize, len + 1);
    let frames = tmp.0.join("frames/episode-1");
    let pngs = std::fs::read_dir(&frames).unwrap().count();
    assert_eq!(pngs, len + 1);
    assert!(!tmp.0.join("frames/episode-2").exists());
    let decoder = png::Decoder::new(std::fs::File::open(frames.join("frame-0000.png")).unwrap());
    let reader = decoder.read_info().unwrap();
    assert_eq!((reader.info().width, reader.info().height), (600, 400));
    assert_eq!(gif_info(&tmp.0.join("frames/episode-1.gif")), (600, 400, len + 1));
}

#[test]
fn bad_checkpoints_are_refused_with_the_reason() {
    let tmp = TempDir::new("bad");
    let run = train(&tmp.0, "run");
    let ckpt = run.join("checkpoints/final.ckpt");
    let bytes = std::fs::read(&ckpt).unwrap();
    let refusal = |args: &[&str]| {
        let out = hive(args, &tmp.0);
        assert!(!out.status.success(), "{args:?} should fail");
        String::from_utf8_lossy(&out.stderr).into_owned()
    };

    std::fs::write(tmp.0.join("cut.ckpt"), &bytes[..bytes.len() / 2]).unwrap();
    let msg = refusal(&["eval", "cut.ckpt"]);
    assert!(
        msg.contains(&format!(
            "truncated: expected {} bytes, got {}",
            bytes.len(),
            bytes.len() / 2
        )),
        "{msg}"
    );

    let mut flipped = bytes.clone();
    let at = flipped.len() - 10;
    flipped[at] ^= 1;
    std::fs::write(tmp.0.join("flipped.ckpt"), &flipped).unwrap();
    assert!(refusal(&["eval", "flipped.ckpt"]).contains("is corrupt"));

    assert!(refusal(&["eval", "run/config.toml"]).contains("is not a Hive checkpoint"));

    // Weights of a 16-unit network under a config that builds 64 units: refused, naming both.
    use hive_learner::checkpoint::{self, Checkpoint};
    let small = hive_common::config::from_str("", "x", &["ppo.hidden=[16]".into()]).unwrap();
    let net = hive_learner::network::id_for(&small).unwrap();
    let mut other = Checkpoint::new(&small, &net, vec![0.1; net.num_params], 10, 1);
    other.config_toml = std::fs::read_to_string(run.join("config.toml")).unwrap();
    checkpoint::write(&tmp.0.join("other.ckpt"), &other).unwrap();
    let msg = refusal(&["eval", "other.ckpt"]);
    assert!(
        msg.contains("another network") && msg.contains("linear 16") && msg.contains("linear 64"),
        "{msg}"
    );
    std::fs::create_dir_all(tmp.0.join("empty")).unwrap();
    assert!(refusal(&["eval", "empty"]).contains("no checkpoint in"));
    assert!(refusal(&["eval", "run", "--deterministic", "--stochastic"]).contains("cannot be used with"));
}

/// A drone run is evaluated on the world of its own `[drone]` section, reports a success rate, and
/// draws itself as a grid (cells, drones, targets).
#[test]
fn drone_runs_evaluate_on_their_world_and_render_as_a_grid() {
    let tmp = TempDir::new("drone");
    let config = format!("{}/../configs/drone-single.toml", env!("CARGO_MANIFEST_DIR"));
    let sets = [
        "drone_train.pretrain_episodes=5",
        "drone_train.train_episodes=5",
        "drone_train.eval_episodes=3",
        "drone.grid=5",
    ];
    let mut args = vec!["train", config.as_str(), "-q", "--run-dir", "run"];
    for s in &sets {
        args.extend(["--set", s]);
    }
    json(&hive(&args, &tmp.0));
    let out = json(&hive(
        &["eval", "run", "-q", "--episodes", "2", "--render", "frames"],
        &tmp.0,
    ));
    let rate = out["success_rate"]
        .as_f64()
        .expect("a drone env has a success rate");
    assert!((0.0..=1.0).contains(&rate), "{out}");
    // Episodes last drone.episode_steps (100 by default): one frame after the reset and one per step.
    assert_eq!(out["lengths"][0], 100, "{out}");
    assert_eq!(out["frames"].as_u64(), Some(101), "{out}");
    let decoder =
        png::Decoder::new(std::fs::File::open(tmp.0.join("frames/episode-1/frame-0000.png")).unwrap());
    let reader = decoder.read_info().unwrap();
    let (w, h) = (reader.info().width, reader.info().height);
    assert_eq!(w, h, "a square grid gives a square frame: {w}x{h}");
}

/// `hive drone-eval` on a (tiny) trained drone run: one JSON line per world and policy on stdout, the
/// success table for a grid, and its progress on stderr only.
#[test]
fn drone_eval_prints_a_line_per_world_and_progress_on_stderr() {
    let tmp = TempDir::new("drone-eval");
    let cfg = format!("{}/../configs/drone-single.toml", env!("CARGO_MANIFEST_DIR"));
    let run = tmp.0.join("run");
    let out = hive(
        &[
            "train",
            &cfg,
            "--set",
            "drone_train.pretrain_episodes=3",
            "--set",
            "drone_train.train_episodes=3",
            "--set",
            "drone_train.eval_episodes=2",
            "-q",
            "--run-dir",
            run.to_str().unwrap(),
        ],
        &tmp.0,
    );
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let out = hive(
        &[
            "drone-eval",
            run.to_str().unwrap(),
            "--drones",
            "1,2",
            "--targets",
            "1",
            "--episodes",
            "3",
            "--lookahead",
            "1",
        ],
        &tmp.0,
    );
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let lines: Vec<serde_json::Value> = stdout
        .lines()
        .filter(|l| l.starts_with('{'))
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 4, "2 worlds x (dqn, lookahead-1): {stdout}");
    assert!(
        lines
            .iter()
            .all(|l| (0.0..=1.0).contains(&l["success_rate"].as_f64().unwrap()))
    );
    assert!(stdout.contains("| drones \\ targets |"), "{stdout}");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("drone-eval done: 4/4 (100%)"), "{stderr}");
    assert!(!stdout.contains("drone-eval done"), "progress stays off stdout");
}
