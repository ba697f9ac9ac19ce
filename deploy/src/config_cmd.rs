//! `hive config show CONFIG` and `hive config keys`.

use hive_common::config::{all_keys, schema::KeyDoc};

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
