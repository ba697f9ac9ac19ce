//! Writes a fabricated run directory through `MetricsLog`, as `hive train` would: `config.toml`,
//! `metrics.csv` and a TensorBoard event file, with a made-up learning curve. For checking the files with
//! other tools (`scripts/check_tensorboard.py`, `tensorboard --logdir`) and trying `hive plot`.
//!
//! ```sh
//! cargo run -p hive-common --release --example fake_run -- runs/cartpole-ppo-20260101-120000 --seed 1
//! ```

use hive_common::metrics::{MetricsLog, names};
use std::path::PathBuf;

fn main() {
    if let Err(e) = run() {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let mut dir: Option<PathBuf> = None;
    let (mut seed, mut updates) = (0u64, 60u64);
    while let Some(arg) = args.next() {
        match arg.as_str() {
            "--seed" => seed = args.next().ok_or("--seed needs a number")?.parse()?,
            "--updates" => updates = args.next().ok_or("--updates needs a number")?.parse()?,
            _ if dir.is_none() => dir = Some(PathBuf::from(arg)),
            _ => return Err(format!("unexpected argument {arg:?}").into()),
        }
    }
    let dir = dir.ok_or("usage: fake_run RUN_DIR [--seed N] [--updates N]")?;
    let name = dir
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or("run")
        .to_string();
    std::fs::create_dir_all(&dir)?;
    std::fs::write(
        dir.join("config.toml"),
        format!("# fabricated by fake_run\nseed = {seed}\n"),
    )?;

    let mut log = MetricsLog::create(&dir)?;
    let mut rng = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
    let mut noise = move || {
        // xorshift64: enough for a plausible wobble, no dependency.
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        (rng >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    let rate = 1.0 + 0.3 * noise();
    for update in 0..updates {
        let step = update * 2048;
        let progress = 1.0 - (-(step as f64) * rate / 40_000.0).exp();
        // No episode has finished at the first update: NaN, an empty cell, no TensorBoard point.
        let ret = if update == 0 {
            f64::NAN
        } else {
            (20.0 + 470.0 * progress + 60.0 * noise()).max(8.0)
        };
        let scalars = [
            (names::EPISODIC_RETURN, ret),
            (names::EPISODIC_LENGTH, ret.round()),
            (
                names::LEARNING_RATE,
                2.5e-4 * (1.0 - update as f64 / updates as f64),
            ),
            (names::SPS, 9000.0 + 500.0 * noise()),
            (names::VALUE_LOSS, 50.0 * (1.0 - progress) + 2.0 * noise().abs()),
            (names::POLICY_LOSS, -0.01 + 0.005 * noise()),
            (names::ENTROPY, 0.69 - 0.3 * progress),
            (names::APPROX_KL, 0.01 + 0.004 * noise()),
        ];
        log.log(step, update as f64 * 0.25, &scalars)?;
    }
    log.flush()?;
    println!("{} ({name}): {updates} updates", log.events_path().display());
    Ok(())
}
