//! The pre-training set (thesis 3.2.2): episodes of uniformly random actions, stored on disk so that
//! every run of an experiment starts from the same data, and loaded into the replay before training.
//!
//! File layout (little-endian): `HIVEDRN1`, the fingerprint's length (u64) and text, rows (u64), row
//! length (u64), then all observations, all next observations (f32), actions (u32), rewards (f32). The
//! fingerprint names the world, the view, the episode count and the seed; a file made for another
//! experiment is refused rather than silently used.

use std::io::{Read, Write};
use std::path::Path;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use hive_common::env::drone::{DroneError, DroneParams};

use super::runner::{Runner, View};
use crate::replay::Transition;

const MAGIC: &[u8; 8] = b"HIVEDRN1";

/// Transitions, flat.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TransitionSet {
    pub fingerprint: String,
    pub row_len: usize,
    pub obs: Vec<f32>,
    pub next_obs: Vec<f32>,
    pub actions: Vec<u32>,
    pub rewards: Vec<f32>,
}

impl TransitionSet {
    pub fn len(&self) -> usize {
        self.actions.len()
    }
    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }
    /// Row `i` as a replay transition (never terminated: drone episodes only truncate).
    pub fn get(&self, i: usize) -> Transition<'_> {
        let d = self.row_len;
        Transition {
            obs: &self.obs[i * d..(i + 1) * d],
            action: self.actions[i] as usize,
            reward: self.rewards[i],
            next_obs: &self.next_obs[i * d..(i + 1) * d],
            terminated: false,
        }
    }
}

/// What identifies a pre-training set.
pub fn fingerprint(params: &DroneParams, view: View, episodes: usize, seed: u64) -> String {
    format!("{view:?} episodes={episodes} seed={seed} {params:?}")
}

/// `episodes` random-policy episodes from a world seeded with `seed`.
pub fn generate(
    params: &DroneParams,
    view: View,
    episodes: usize,
    seed: u64,
) -> Result<TransitionSet, DroneError> {
    let mut runner = Runner::new(params, view)?;
    let n_actions = runner.num_actions();
    let mut set = TransitionSet {
        fingerprint: fingerprint(params, view, episodes, seed),
        row_len: runner.row_len(),
        ..Default::default()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed_d70e);
    let mut choose = |_: &_, _: &[f32], n: usize, out: &mut [usize]| {
        for a in out[..n].iter_mut() {
            *a = rng.random_range(0..n_actions);
        }
    };
    for ep in 0..episodes {
        runner.reset(if ep == 0 { Some(seed) } else { None });
        loop {
            let mut sink = |r: super::runner::Row<'_>| {
                set.obs.extend_from_slice(r.obs);
                set.next_obs.extend_from_slice(r.next_obs);
                set.actions.push(r.action as u32);
                set.rewards.push(r.reward);
            };
            let (_, step) = runner.step(&mut choose, &mut sink)?;
            if step.truncated {
                break;
            }
        }
    }
    Ok(set)
}

/// Write `set` to `path`.
pub fn save(set: &TransitionSet, path: &Path) -> std::io::Result<()> {
    let mut f = std::io::BufWriter::new(std::fs::File::create(path)?);
    f.write_all(MAGIC)?;
    f.write_all(&(set.fingerprint.len() as u64).to_le_bytes())?;
    f.write_all(set.fingerprint.as_bytes())?;
    f.write_all(&(set.len() as u64).to_le_bytes())?;
    f.write_all(&(set.row_len as u64).to_le_bytes())?;
    for x in set.obs.iter().chain(&set.next_obs) {
        f.write_all(&x.to_le_bytes())?;
    }
    for a in &set.actions {
        f.write_all(&a.to_le_bytes())?;
    }
    for r in &set.rewards {
        f.write_all(&r.to_le_bytes())?;
    }
    f.flush()
}

/// Read a set written by [`save`]; a wrong magic or a short file is an error naming the file.
pub fn load(path: &Path) -> Result<TransitionSet, String> {
    let bad = |what: &str| format!("pre-training file {}: {what}", path.display());
    let mut bytes = Vec::new();
    std::fs::File::open(path)
        .and_then(|mut f| f.read_to_end(&mut bytes))
        .map_err(|e| bad(&e.to_string()))?;
    let mut at = 0usize;
    let mut take = |n: usize| -> Result<&[u8], String> {
        let s = bytes.get(at..at + n).ok_or_else(|| bad("truncated"))?;
        at += n;
        Ok(s)
    };
    if take(8)? != MAGIC {
        return Err(bad("not a Hive drone pre-training set (bad magic)"));
    }
    let u64_of = |b: &[u8]| u64::from_le_bytes(b.try_into().unwrap_or([0; 8])) as usize;
    let flen = u64_of(take(8)?);
    let fingerprint = String::from_utf8(take(flen)?.to_vec()).map_err(|_| bad("fingerprint is not UTF-8"))?;
    let rows = u64_of(take(8)?);
    let row_len = u64_of(take(8)?);
    let floats = rows.checked_mul(row_len).ok_or_else(|| bad("sizes overflow"))?;
    let f32s = |b: &[u8]| -> Vec<f32> {
        b.chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    };
    let obs = f32s(take(floats * 4)?);
    let next_obs = f32s(take(floats * 4)?);
    let actions = take(rows * 4)?
        .chunks_exact(4)
        .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    let rewards = f32s(take(rows * 4)?);
    Ok(TransitionSet {
        fingerprint,
        row_len,
        obs,
        next_obs,
        actions,
        rewards,
    })
}

/// The set for this experiment: reloaded from `path` when it was made for the same fingerprint,
/// otherwise generated (and written to `path` when it is not empty). A file made for another experiment
/// is an error: delete it or choose another `drone_train.pretrain_file`.
pub fn load_or_generate(
    params: &DroneParams,
    view: View,
    episodes: usize,
    seed: u64,
    path: &str,
) -> Result<TransitionSet, String> {
    let want = fingerprint(params, view, episodes, seed);
    if !path.is_empty() && Path::new(path).exists() {
        let set = load(Path::new(path))?;
        if set.fingerprint != want {
            return Err(format!(
                "pre-training file {path} was made for another experiment:\n  file: {}\n  this: {want}\n\
                 delete it or set drone_train.pretrain_file to another path",
                set.fingerprint
            ));
        }
        return Ok(set);
    }
    let set = generate(params, view, episodes, seed).map_err(|e| e.to_string())?;
    if !path.is_empty() {
        save(&set, Path::new(path)).map_err(|e| format!("cannot write pre-training file {path}: {e}"))?;
    }
    Ok(set)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_saved_set_reloads_identically_and_a_foreign_one_is_refused() {
        let p = DroneParams {
            drones: 2,
            targets: 2,
            episode_steps: 20,
            ..DroneParams::default()
        };
        let dir = std::env::temp_dir().join(format!("hive-pretrain-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("set.bin");
        let path_s = path.to_string_lossy().into_owned();
        let _ = std::fs::remove_file(&path);
        let a = load_or_generate(&p, View::Distributed, 3, 5, &path_s).unwrap();
        assert_eq!(a.len(), 60);
        assert_eq!(a.row_len, 3 * 36);
        assert!(a.rewards.iter().any(|&r| r < 0.0), "random moves hit the border");
        let b = load_or_generate(&p, View::Distributed, 3, 5, &path_s).unwrap();
        assert_eq!(a, b);
        assert_eq!(
            generate(&p, View::Distributed, 3, 5).unwrap(),
            a,
            "same seed, same set"
        );
        let e = load_or_generate(&p, View::Distributed, 4, 5, &path_s).unwrap_err();
        assert!(e.contains("another experiment"), "{e}");
        std::fs::write(&path, b"nonsense").unwrap();
        assert!(load(&path).unwrap_err().contains("bad magic"));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
