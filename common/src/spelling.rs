//! "Did you mean": the known name closest to a misspelt one (config keys, env ids).

/// Levenshtein distance, for "did you mean".
pub fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut cur = vec![i + 1; b.len() + 1];
        for (j, &cb) in b.iter().enumerate() {
            let sub = prev[j] + usize::from(ca != cb);
            cur[j + 1] = sub.min(prev[j + 1] + 1).min(cur[j] + 1);
        }
        prev = cur;
    }
    prev[b.len()]
}

/// The known key closest to `key`, if it is plausibly a typo of it.
pub fn closest<'a>(key: &str, known: impl Iterator<Item = &'a str>) -> Option<String> {
    let leaf = |s: &str| s.rsplit('.').next().unwrap_or(s).to_string();
    known
        .map(|k| {
            // Compare whole names, and leaves too so that a key in the wrong section is found.
            let d = edit_distance(key, k).min(edit_distance(&leaf(key), &leaf(k)) + 1);
            (d, k)
        })
        .filter(|(d, k)| *d <= (k.len() / 3).max(2))
        .min_by_key(|(d, _)| *d)
        .map(|(_, k)| k.to_string())
}
