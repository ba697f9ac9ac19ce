//! Curriculum runs: `configs/double-pendulum-curriculum.toml` (balance, then swing up) at a few hundred
//! steps, its first stage on a step budget (deterministic). The stages come in order with their column
//! and summary; the actors' envs follow the stage, in threads and in processes; a resumed run goes on
//! in its stage.
//!
//! What shows the envs changed: every episode is 4 steps (`double_pendulum.episode_steps`, too short
//! to fall), so a balance episode returns about 8 (the two links upright, +1 each a step) and a
//! swing-up one about 0 (hanging, -2 a step, and the stage's alive bonus of +2).

use std::cell::Cell;
use std::process::Command;

use hive_common::config::{self, Config};
use hive_common::metrics::names;
use hive_deploy::in_process;
use hive_learner::checkpoint::{self, Saver};
use hive_learner::{LearnError, UpdateReport};

/// 1 actor x 4 envs x 16 steps = 64 env steps an update: the first stage ends after update 4.
const SMALL: &[&str] = &[
    "total_steps=1024",
    "num_envs=4",
    "ppo.n_steps=16",
    "ppo.minibatch_size=64",
    "double_pendulum.episode_steps=4",
    "curriculum.stage.1.max_steps=256",
    "eval_episodes=2",
];

fn file() -> String {
    format!(
        "{}/../configs/double-pendulum-curriculum.toml",
        env!("CARGO_MANIFEST_DIR")
    )
}

fn config(more: &[&str]) -> Config {
    let sets: Vec<String> = SMALL.iter().chain(more).map(|s| s.to_string()).collect();
    config::load(std::path::Path::new(&file()), &sets).expect("the shipped config is valid")
}

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("hive-curriculum-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn scalar(r: &UpdateReport, name: &str) -> f64 {
    r.scalars.iter().find(|s| s.0 == name).map_or(f64::NAN, |s| s.1)
}

/// Each stage's returns are those its envs give: about 8 in balance, about 0 in swing-up.
fn assert_returns_follow_the_stage(rows: &[(f64, f64)]) {
    for &(stage, ret) in rows {
        match stage as u32 {
            1 => assert!(ret > 6.0, "balance episodes return about 8: {rows:?}"),
            2 => assert!(ret.abs() < 1.0, "swing-up episodes return about 0: {rows:?}"),
            s => panic!("stage {s}: {rows:?}"),
        }
    }
}

#[test]
fn a_run_goes_through_its_stages_and_its_actor_threads_change_envs_with_them() {
    let mut reports = Vec::new();
    let out = in_process::train(&config(&[]), &mut |r| reports.push(r.clone())).unwrap();
    let stages: Vec<f64> = reports
        .iter()
        .map(|r| scalar(r, names::CURRICULUM_STAGE))
        .collect();
    let mut expected = vec![1.0; 4];
    expected.extend([2.0; 12]);
    assert_eq!(
        stages, expected,
        "stage 1 for its 256 steps, then stage 2 to the end"
    );
    let labels: Vec<String> = reports
        .iter()
        .filter_map(|r| r.stage.clone())
        .map(|s| s.label)
        .collect();
    assert_eq!((labels[3].as_str(), labels[4].as_str()), ("balance", "swing_up"));
    assert_eq!(reports[4].stage.as_ref().map(|s| (s.index, s.of)), Some((1, 2)));
    let rows: Vec<(f64, f64)> = reports
        .iter()
        .map(|r| {
            (
                scalar(r, names::CURRICULUM_STAGE),
                scalar(r, names::CURRICULUM_RETURN),
            )
        })
        .collect();
    assert_returns_follow_the_stage(&rows);
    let p = out.curriculum.expect("a curriculum run ends with its progress");
    assert_eq!((p.stage, p.ended_at), (1, vec![256]));
    // The trained policy is evaluated on the last stage's task: a swing-up episode's return.
    assert!(
        out.eval_returns.iter().all(|r| r.abs() < 1.0),
        "{:?}",
        out.eval_returns
    );
}

#[test]
fn a_run_without_a_curriculum_has_no_stage_column() {
    let cfg = config::from_str(
        "env = \"CartDoublePendulum-v0\"\ntotal_steps = 256\neval_episodes = 1\n",
        "c",
        &[],
    )
    .unwrap();
    let mut reports = Vec::new();
    let out = in_process::train(&cfg, &mut |r| reports.push(r.clone())).unwrap();
    assert!(out.curriculum.is_none());
    assert!(
        reports
            .iter()
            .all(|r| r.stage.is_none() && scalar(r, names::CURRICULUM_STAGE).is_nan())
    );
}

/// Stop the run (as a signal would) once update `k` is done: the checkpoint is of the state after it.
fn checkpoint_after(cfg: &Config, k: u64, dir: &std::path::Path) -> checkpoint::Checkpoint {
    let done = Cell::new(0);
    let mut saver = Saver::new(dir, 0.0);
    let stopped = in_process::train_ppo(cfg, None, &mut saver, &|| done.get() >= k, &mut |r| {
        done.set(r.update)
    });
    assert!(matches!(stopped, Err(LearnError::Stopped)), "{stopped:?}");
    checkpoint::read(&checkpoint::latest(dir).unwrap()).unwrap()
}

#[test]
fn a_resumed_run_goes_on_in_its_stage_exactly_as_the_uninterrupted_one() {
    let cfg = config(&[]);
    let full = in_process::train(&cfg, &mut |_| {}).unwrap();
    // Mid first stage; right after the update that ended it (the actors' envs still of stage 1, the
    // weights to come of stage 2); mid second stage.
    for k in [2, 4, 6] {
        let dir = tmp(&format!("resume-{k}"));
        let ckpt = checkpoint_after(&cfg, k, &dir);
        assert_eq!(ckpt.updates, k);
        let mut stages = Vec::new();
        let resumed = in_process::train_ppo(&cfg, Some(&ckpt), &mut Saver::disabled(), &|| false, &mut |r| {
            stages.push(scalar(r, names::CURRICULUM_STAGE))
        })
        .unwrap();
        let first = if k < 4 { 1.0 } else { 2.0 };
        assert_eq!(stages.first(), Some(&first), "resumed after update {k}");
        assert_eq!(
            resumed.curriculum.as_ref().map(|p| p.ended_at.clone()),
            Some(vec![256])
        );
        assert_eq!(
            resumed.final_params, full.final_params,
            "resumed after update {k}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}

fn hive(args: &[&str]) -> serde_json::Value {
    let out = Command::new(env!("CARGO_BIN_EXE_hive"))
        .args(args)
        .output()
        .expect("run hive");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("the summary line")
}

/// `metrics.csv` as a header and rows of cells.
fn csv(dir: &std::path::Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
    let mut lines = text
        .lines()
        .map(|l| l.split(',').map(String::from).collect::<Vec<_>>());
    let header = lines.next().unwrap();
    (header, lines.collect())
}

fn column(header: &[String], rows: &[Vec<String>], name: &str) -> Vec<f64> {
    let i = header
        .iter()
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("no {name} in {header:?}"));
    rows.iter().map(|r| r[i].parse().unwrap()).collect()
}

fn train_args<'a>(dir: &'a std::path::Path, sets: &'a [String], extra: &[&'a str]) -> Vec<&'a str> {
    let mut args = vec!["train", "-q", "--seed", "1", "--run-dir", dir.to_str().unwrap()];
    args.extend(extra);
    for s in sets {
        args.extend(["--set", s.as_str()]);
    }
    args
}

#[test]
fn actor_processes_rebuild_their_envs_per_stage_as_threads_do_and_resume_in_their_stage() {
    let file = file();
    // 2 actors x 2 envs x 16 steps: 64 env steps an update, as above.
    let sets: Vec<String> = SMALL
        .iter()
        .filter(|s| !s.starts_with("num_envs"))
        .map(|s| s.to_string())
        .collect();
    let procs = tmp("processes");
    let s = hive(&train_args(
        &procs,
        &sets,
        &[&file, "--actors", "2", "--envs-per-actor", "2"],
    ));
    assert_eq!(s["transport"], "processes");
    assert_eq!(s["curriculum"]["ended_at_step"], serde_json::json!([256]));
    assert_eq!(s["curriculum"]["final_stage"], 2);
    assert_eq!(
        s["curriculum"]["stages"],
        serde_json::json!(["balance", "swing_up"])
    );
    let (header, rows) = csv(&procs);
    let stage = column(&header, &rows, names::CURRICULUM_STAGE);
    let ret = column(&header, &rows, names::CURRICULUM_RETURN);
    assert_eq!(stage.iter().filter(|&&s| s == 1.0).count(), 4, "{stage:?}");
    assert_returns_follow_the_stage(&stage.into_iter().zip(ret).collect::<Vec<_>>());

    // Two actor threads learn exactly what the two processes did.
    let threads = tmp("threads");
    let thread_sets: Vec<String> = sets
        .iter()
        .cloned()
        .chain(["actors=2".into(), "num_envs=2".into()])
        .collect();
    hive(&train_args(&threads, &thread_sets, &[&file]));
    let (theader, trows) = csv(&threads);
    assert_eq!(theader, header);
    let timing = ["wall_s", names::SPS, "time/rollout_s", "time/learn_s"];
    for (i, name) in header
        .iter()
        .enumerate()
        .filter(|(_, h)| !timing.contains(&h.as_str()))
    {
        let (a, b): (Vec<_>, Vec<_>) = rows.iter().zip(&trows).map(|(p, t)| (&p[i], &t[i])).unzip();
        assert_eq!(a, b, "column {name}: processes vs threads");
    }

    // Stopped in the first stage and resumed over processes: it goes on there, then in the second.
    let resumed = tmp("resumed");
    let short: Vec<String> = sets.iter().cloned().chain(["total_steps=128".into()]).collect();
    hive(&train_args(
        &resumed,
        &short,
        &[&file, "--actors", "2", "--envs-per-actor", "2"],
    ));
    let s = hive(&[
        "train",
        "-q",
        "--resume",
        resumed.to_str().unwrap(),
        "--steps",
        "1024",
    ]);
    assert_eq!(s["resumed_from_step"], 128);
    assert_eq!(s["curriculum"]["ended_at_step"], serde_json::json!([256]));
    let (header, rows) = csv(&resumed);
    let stage = column(&header, &rows, names::CURRICULUM_STAGE);
    let mut expected = vec![1.0; 4];
    expected.extend([2.0; 12]);
    assert_eq!(stage, expected);
    let ret = column(&header, &rows, names::CURRICULUM_RETURN);
    assert_returns_follow_the_stage(&stage.into_iter().zip(ret).collect::<Vec<_>>());
    for d in [procs, threads, resumed] {
        let _ = std::fs::remove_dir_all(d);
    }
}
