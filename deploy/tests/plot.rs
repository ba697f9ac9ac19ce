//! `hive plot` through the real binary, on run directories fabricated with `MetricsLog`.

use hive_common::metrics::{MetricsLog, names};
use hive_deploy::plot::{HEIGHT, WIDTH};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// A fresh directory under the system temp dir, removed when dropped.
struct TempDir(PathBuf);

impl TempDir {
    fn new(name: &str) -> TempDir {
        let dir = std::env::temp_dir().join(format!("hive-plot-{name}-{}", std::process::id()));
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

/// A run as `hive train` lays it out: `<runs>/<name>-<timestamp>/` with config.toml and metrics.csv.
fn fake_run(runs: &Path, dir_name: &str, offset: f64, updates: u64) -> PathBuf {
    let dir = runs.join(dir_name);
    let mut log = MetricsLog::create(&dir).unwrap();
    std::fs::write(dir.join("config.toml"), "seed = 1\n").unwrap();
    for i in 0..updates {
        let x = i as f64;
        // The first row has no finished episode yet: an empty cell the plot must skip.
        let ret = if i == 0 {
            f64::NAN
        } else {
            20.0 + 10.0 * x + offset
        };
        log.log(
            i * 1000,
            x,
            &[
                (names::EPISODIC_RETURN, ret),
                (names::VALUE_LOSS, 10.0 / (1.0 + x)),
            ],
        )
        .unwrap();
    }
    dir
}

fn hive(args: &[&str], cwd: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hive"))
        .args(args)
        .current_dir(cwd)
        .output()
        .unwrap()
}

/// Width, height and RGB pixels of a PNG, decoded.
fn decode_png(path: &Path) -> (u32, u32, Vec<[u8; 3]>) {
    let decoder = png::Decoder::new(std::fs::File::open(path).unwrap());
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!(info.color_type, png::ColorType::Rgb, "plotters writes RGB");
    let pixels = buf[..info.buffer_size()]
        .chunks(3)
        .map(|p| [p[0], p[1], p[2]])
        .collect();
    (info.width, info.height, pixels)
}

#[test]
fn plot_draws_mean_and_band_per_config_into_a_png_of_the_expected_size() {
    let tmp = TempDir::new("ok");
    let runs = tmp.0.join("runs");
    fake_run(&runs, "cartpole-ppo-20260101-120000", 0.0, 30);
    fake_run(&runs, "cartpole-ppo-20260101-130000", 40.0, 25);
    fake_run(&runs, "cartpole-dqn-20260102-090000", -50.0, 30);

    // Default output: plot.png in the current directory; `runs` expands to the runs inside it.
    let out = hive(&["plot", "runs"], &tmp.0);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("cartpole-ppo: 2 runs") && stdout.contains("cartpole-dqn: 1 run"),
        "{stdout}"
    );

    let png = tmp.0.join("plot.png");
    assert!(
        std::fs::metadata(&png).unwrap().len() > 10_000,
        "a real picture, not an empty file"
    );
    let (width, height, pixels) = decode_png(&png);
    assert_eq!((width, height), (WIDTH, HEIGHT));
    // The first config's line is drawn in the palette's first colour, the second in its second, and
    // the 2-run group's band is that colour mixed over white.
    let count = |rgb: [u8; 3]| pixels.iter().filter(|p| **p == rgb).count();
    assert!(count([31, 119, 180]) > 500, "first curve (blue) drawn");
    assert!(count([255, 127, 14]) > 500, "second curve (orange) drawn");
    // Orange at 18% over white: the 2-run group's ±1 std band (the 1-run group has none).
    let band = count([255, 232, 212]);
    assert!(
        band > 2_000,
        "mean ± std band of the 2-run group drawn ({band} pixels)"
    );
    assert_eq!(count([215, 231, 242]), 0, "no band for the single blue run");
}

#[test]
fn out_and_metric_suffix_are_honoured() {
    let tmp = TempDir::new("out");
    let run = fake_run(&tmp.0, "lunar-20260101-120000", 0.0, 10);
    let out_path = tmp.0.join("loss.png");
    let out = hive(
        &[
            "plot",
            run.to_str().unwrap(),
            "--metric",
            "value_loss",
            "--out",
            out_path.to_str().unwrap(),
        ],
        &tmp.0,
    );
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("losses/value_loss"));
    assert_eq!(decode_png(&out_path).0, WIDTH);
}

#[test]
fn a_bad_metric_lists_the_available_ones() {
    let tmp = TempDir::new("bad-metric");
    let run = fake_run(&tmp.0, "cartpole-20260101-120000", 0.0, 5);
    let out = hive(
        &["plot", run.to_str().unwrap(), "--metric", "charts/reward"],
        &tmp.0,
    );
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("\"charts/reward\" is not in"), "{stderr}");
    assert!(stderr.contains("available metrics:"), "{stderr}");
    assert!(
        stderr.contains("charts/episodic_return") && stderr.contains("losses/value_loss"),
        "{stderr}"
    );
    assert!(!tmp.0.join("plot.png").exists(), "nothing written on error");
}

#[test]
fn missing_and_empty_directories_and_a_bad_out_are_refused_clearly() {
    let tmp = TempDir::new("missing");
    let out = hive(&["plot", "no-such-run"], &tmp.0);
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("no-such-run is not a directory"), "{stderr}");

    std::fs::create_dir(tmp.0.join("empty")).unwrap();
    let stderr = String::from_utf8_lossy(&hive(&["plot", "empty"], &tmp.0).stderr).into_owned();
    assert!(stderr.contains("has no metrics.csv"), "{stderr}");

    fake_run(&tmp.0, "r-20260101-120000", 0.0, 3);
    let stderr =
        String::from_utf8_lossy(&hive(&["plot", "r-20260101-120000", "--out", "x.svg"], &tmp.0).stderr)
            .into_owned();
    assert!(stderr.contains("ending in .png"), "{stderr}");
}

#[test]
fn runs_group_by_the_config_name_key_when_there_is_one() {
    let tmp = TempDir::new("name-key");
    for dir in ["a-20260101-120000", "b-20260101-120000"] {
        let run = fake_run(&tmp.0, dir, 0.0, 5);
        std::fs::write(run.join("config.toml"), "name = \"shared\"\nseed = 2\n").unwrap();
    }
    let out = hive(&["plot", "a-20260101-120000", "b-20260101-120000"], &tmp.0);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success() && stdout.contains("shared: 2 runs"),
        "{stdout}"
    );
}
