//! A run directory: `runs/<name>-<timestamp>/` with the resolved config, metrics, checkpoints, summary.

use std::path::{Path, PathBuf};

/// What a run writes into its directory: one of them there means the directory holds a run.
const RUN_FILES: [&str; 4] = ["config.toml", "metrics.csv", "summary.json", "checkpoints"];

/// Create a fresh run directory. With `explicit`, that path (created if missing), refused before
/// anything is written when it already holds a run; otherwise `runs/<name>-<UTC timestamp>`, with
/// `-2`, `-3`… appended when two runs start in the same second.
pub fn create(explicit: Option<&Path>, name: &str) -> std::io::Result<PathBuf> {
    let dir = match explicit {
        Some(p) => {
            if let Some(f) = RUN_FILES.iter().find(|f| p.join(f).exists()) {
                return Err(std::io::Error::new(
                    std::io::ErrorKind::AlreadyExists,
                    format!(
                        "{} holds a run already (it has {f}); continue it with `hive train --resume {}` \
                         or give another --run-dir",
                        p.display(),
                        p.display()
                    ),
                ));
            }
            p.to_path_buf()
        }
        None => {
            let base = PathBuf::from("runs").join(format!("{name}-{}", utc_timestamp()));
            let mut dir = base.clone();
            let mut k = 2;
            while dir.exists() {
                dir = PathBuf::from(format!("{}-{k}", base.display()));
                k += 1;
            }
            dir
        }
    };
    std::fs::create_dir_all(dir.join("checkpoints"))?;
    Ok(dir)
}

/// `YYYYmmdd-HHMMSS` in UTC, from the system clock (civil-from-days, no time-zone crate needed).
pub fn utc_timestamp() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs() as i64)
        .unwrap_or(0);
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    let (y, m, d) = civil_from_days(days);
    format!(
        "{y:04}{m:02}{d:02}-{:02}{:02}{:02}",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

/// Howard Hinnant's days-since-1970 to (year, month, day).
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    (yoe + era * 400 + i64::from(m <= 2), m, d)
}

#[cfg(test)]
mod tests {
    #[test]
    fn civil_dates() {
        assert_eq!(super::civil_from_days(0), (1970, 1, 1));
        assert_eq!(super::civil_from_days(20_802), (2026, 12, 15));
        assert_eq!(super::civil_from_days(11_016), (2000, 2, 29));
    }
}
