//! `hive config show CONFIG`, `hive config keys` and `hive config shm CONFIG`.

use hive_common::config::{Config, all_keys, schema::KeyDoc};
use hive_common::shm::resources::{SHM_DIR, shm_needed};

/// Every key, its type/range, default and meaning, grouped by section.
pub fn keys_table() -> String {
    let keys: Vec<KeyDoc> = all_keys();
    let width = keys.iter().map(|k| k.name.len()).max().unwrap_or(10);
    let mut out = String::new();
    let mut section = None;
    for k in &keys {
        let s = k
            .name
            .rsplit_once('.')
            .map(|(s, _)| s.to_string())
            .unwrap_or_default();
        if section.as_ref() != Some(&s) {
            out.push_str(&format!("\n[{}]\n", if s.is_empty() { "top level" } else { &s }));
            section = Some(s);
        }
        out.push_str(&format!(
            "  {:width$}  = {:<14} {} ({})\n",
            k.name,
            k.default.to_string(),
            k.doc,
            k.allowed()
        ));
    }
    out
}

/// `hive config shm`: the free `/dev/shm` bytes that `hive train` with the same config asks for before
/// it starts (the same function), alone on stdout for the deploy files
/// (`docker run --shm-size=$(hive config shm CONFIG --actors 2)`), and what they are, for stderr.
pub fn shm(cfg: &Config) -> Result<(u64, String), String> {
    Ok(match crate::train::planned_shm(cfg)? {
        Some((planned, what)) => (
            shm_needed(planned),
            format!("{SHM_DIR}: {planned} bytes planned ({what}) and 10% for iceoryx2's management"),
        ),
        None => (
            0,
            format!(
                "{SHM_DIR}: none, transport = \"{}\" maps no shared memory (`--actors N` runs over processes)",
                cfg.run.transport
            ),
        ),
    })
}
