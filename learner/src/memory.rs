//! The replay variants of the thesis (section 3.2.4) behind one type, [`Memory`]:
//!
//! - `uniform`: [`Replay`] as DQN uses it.
//! - `prioritized`: proportional prioritized replay (Schaul et al. 2016): slot i is drawn with probability
//!   `p_i^α / Σ p^α` through a [`SumTree`], new transitions get the largest priority so far — or,
//!   Ape-X (Horgan et al. 2018, `initial_priority = "actor"`), `(|δ| + ε)^α` from the TD error δ their
//!   actor computed ([`Memory::push_with_td`]) — and each row carries the importance weight
//!   `(N · P(i))^-β / max_batch` with β annealed to 1. Priorities come
//!   from |TD error| + ε (`priority = "td"`), or, the thesis's variant (`"maxq"`), from a sweep every
//!   `maxq_interval_episodes` episodes that gives priority `1 + boost` to the transitions whose greedy
//!   action changed since the previous sweep and 1 to the others.
//! - `bucketed`: three buffers, for positive, zero and negative rewards, each minibatch mixing them in the
//!   configured ratios (renormalised over the buffers that hold something).
//! - `prioritized_bucketed`: the same three buffers, each prioritized. Importance weights correct the
//!   sampling inside a bucket; the bucket ratios are a deliberate bias and are not corrected.
//!
//! Row indices in a [`Batch`] are `bucket * capacity + slot`, so priorities come back by index.

use rand::RngExt;

use hive_common::config::ReplayConfig;

use crate::replay::{Batch, Replay, Transition};
use crate::sum_tree::SumTree;

/// One buffer, optionally prioritized.
#[derive(Debug, Clone, bincode::Encode, bincode::Decode)]
struct Buffer {
    rows: Replay,
    tree: Option<SumTree>,
    max_priority: f64,
    /// maxq variant: the greedy action of each slot at the last sweep (`u32::MAX`: none yet).
    greedy: Vec<u32>,
}

impl Buffer {
    fn new(capacity: usize, obs_dim: usize, prioritized: bool) -> Buffer {
        Buffer {
            rows: Replay::new(capacity, obs_dim),
            tree: prioritized.then(|| SumTree::new(capacity)),
            max_priority: 1.0,
            greedy: if prioritized {
                vec![u32::MAX; capacity]
            } else {
                Vec::new()
            },
        }
    }

    /// Append `t` with priority `p` (`None`: the largest so far).
    fn push(&mut self, t: Transition<'_>, p: Option<f64>) {
        let slot = self.rows.next_slot();
        if let Some(tree) = &mut self.tree {
            tree.set(slot, p.unwrap_or(self.max_priority));
            self.greedy[slot] = u32::MAX;
        }
        if let Some(p) = p {
            self.max_priority = self.max_priority.max(p);
        }
        self.rows.push(t);
    }

    /// Append `n` rows; importance weights (unnormalised) go to `weights`.
    fn sample(
        &self,
        n: usize,
        beta: f64,
        base: usize,
        rng: &mut impl rand::Rng,
        batch: &mut Batch,
        weights: &mut Vec<f32>,
    ) {
        let len = self.rows.len();
        if len == 0 {
            return;
        }
        match &self.tree {
            None => {
                for _ in 0..n {
                    let i = rng.random_range(0..len);
                    self.rows.append_row(i, base + i, batch);
                    weights.push(1.0);
                }
            }
            Some(tree) => {
                // Stratified: one draw in each of n equal slices of the total mass.
                let total = tree.total();
                let seg = total / n as f64;
                for k in 0..n {
                    let i = tree.find((k as f64 + rng.random::<f64>()) * seg).min(len - 1);
                    self.rows.append_row(i, base + i, batch);
                    let p = tree.get(i) / total;
                    weights.push(((len as f64 * p).powf(-beta)) as f32);
                }
            }
        }
    }

    fn set_priority(&mut self, slot: usize, p: f64) {
        if let Some(tree) = &mut self.tree {
            tree.set(slot, p);
            self.max_priority = self.max_priority.max(p);
        }
    }
}

/// A replay of any of the four kinds; see the module doc.
#[derive(Debug, Clone, bincode::Encode, bincode::Decode)]
pub struct Memory {
    buffers: Vec<Buffer>,
    /// Bucket shares (positive, zero, negative); empty for a single buffer.
    ratios: Vec<f64>,
    capacity: usize,
    alpha: f64,
    eps: f64,
    maxq: bool,
    boost: f64,
    counts: Vec<usize>,
}

impl Memory {
    /// A memory of the configured kind; `capacity` is per buffer (bucketed: each of the three).
    pub fn new(cfg: &ReplayConfig, capacity: usize, obs_dim: usize) -> Memory {
        let prioritized = cfg.kind == "prioritized" || cfg.kind == "prioritized_bucketed";
        let bucketed = cfg.kind == "bucketed" || cfg.kind == "prioritized_bucketed";
        let n = if bucketed { 3 } else { 1 };
        Memory {
            buffers: (0..n)
                .map(|_| Buffer::new(capacity, obs_dim, prioritized))
                .collect(),
            ratios: if bucketed {
                cfg.bucket_ratios.clone()
            } else {
                Vec::new()
            },
            capacity,
            alpha: cfg.alpha,
            eps: cfg.priority_eps,
            maxq: cfg.priority == "maxq",
            boost: cfg.maxq_boost,
            counts: vec![0; n],
        }
    }

    /// Uniform replay (what DQN used before the variants).
    pub fn uniform(capacity: usize, obs_dim: usize) -> Memory {
        Memory::new(&ReplayConfig::default(), capacity, obs_dim)
    }

    /// The replay as bytes, for a checkpoint (`dqn.checkpoint_replay`).
    pub fn to_bytes(&self) -> Result<Vec<u8>, String> {
        bincode::encode_to_vec(self, bincode::config::standard())
            .map_err(|e| format!("encoding the replay: {e}"))
    }

    /// A replay written by [`Memory::to_bytes`], refused unless it has the kind and shape of `like`
    /// (the replay the resuming run's config builds).
    pub fn from_bytes(bytes: &[u8], like: &Memory) -> Result<Memory, String> {
        let (m, used): (Memory, usize) = hive_common::state::decode_standard(bytes)
            .map_err(|e| format!("its replay section does not decode: {e}"))?;
        if used != bytes.len() {
            return Err(format!(
                "its replay section has {} bytes after the replay's {used}",
                bytes.len() - used
            ));
        }
        m.check()
            .map_err(|e| format!("its replay is inconsistent: {e}"))?;
        if m.shape() != like.shape() {
            return Err(format!(
                "its replay is {}, the config builds {}",
                m.shape(),
                like.shape()
            ));
        }
        Ok(m)
    }

    /// What every method relies on, checked on a decoded replay (a forged checkpoint passes its CRC):
    /// one or three buffers of one capacity and width, each consistent ([`Replay::check`],
    /// [`SumTree::check`]), finite parameters.
    fn check(&self) -> Result<(), String> {
        let n = self.buffers.len();
        if n != 1 && n != 3 {
            return Err(format!("{n} buffers, expected 1 or 3"));
        }
        if self.counts.len() != n || !(self.ratios.is_empty() || self.ratios.len() == n) {
            return Err(format!(
                "{} sample counts and {} bucket ratios for {n} buffers",
                self.counts.len(),
                self.ratios.len()
            ));
        }
        let finite = |x: f64| x.is_finite() && x >= 0.0;
        if ![self.alpha, self.eps, self.boost].into_iter().all(finite)
            || !self.ratios.iter().all(|&r| finite(r))
        {
            return Err("alpha, priority_eps, maxq_boost and bucket ratios must be finite and >= 0".into());
        }
        let (cap, dim, prioritized) = (self.capacity, self.obs_dim(), self.is_prioritized());
        for (i, b) in self.buffers.iter().enumerate() {
            let at = |e: String| format!("buffer {i}: {e}");
            b.rows.check().map_err(at)?;
            if b.rows.capacity() != cap || b.rows.obs_dim() != dim {
                return Err(at(format!(
                    "{} transitions of {} floats, buffer 0 has {cap} of {dim}",
                    b.rows.capacity(),
                    b.rows.obs_dim()
                )));
            }
            match &b.tree {
                Some(t) if prioritized && t.capacity() == cap && b.greedy.len() == cap => {
                    t.check().map_err(at)?
                }
                None if !prioritized && b.greedy.is_empty() => {}
                _ => return Err(at("its priorities do not match its kind and capacity".into())),
            }
            if !finite(b.max_priority) {
                return Err(at(format!("largest priority {}", b.max_priority)));
            }
        }
        Ok(())
    }

    /// Floats per observation.
    pub fn obs_dim(&self) -> usize {
        self.buffers[0].rows.obs_dim()
    }

    /// Kind and size, for the check above.
    fn shape(&self) -> String {
        let b = &self.buffers[0];
        format!(
            "{} buffer(s) of {} transitions of {} floats, {}",
            self.buffers.len(),
            b.rows.capacity(),
            b.rows.obs_dim(),
            if b.tree.is_some() {
                "prioritized"
            } else {
                "uniform"
            }
        )
    }

    pub fn is_prioritized(&self) -> bool {
        self.buffers[0].tree.is_some()
    }

    /// Whether priorities come from the thesis's greedy-action sweep rather than TD errors.
    pub fn uses_maxq(&self) -> bool {
        self.maxq && self.is_prioritized()
    }

    pub fn len(&self) -> usize {
        self.buffers.iter().map(|b| b.rows.len()).sum()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Rows held by each buffer (one entry, or positive/zero/negative).
    pub fn bucket_lens(&self) -> Vec<usize> {
        self.buffers.iter().map(|b| b.rows.len()).collect()
    }

    /// Append a transition; prioritized, it enters at the largest priority so far (Schaul et al.).
    pub fn push(&mut self, t: Transition<'_>) {
        let b = self.bucket_of(t.reward);
        self.buffers[b].push(t, None);
    }

    /// Append a transition whose actor computed its TD error `td` (Ape-X): prioritized, it enters at
    /// `(|td| + ε)^α`, the priority [`Memory::update_td`] would give it; otherwise as [`Memory::push`].
    pub fn push_with_td(&mut self, t: Transition<'_>, td: f32) {
        let b = self.bucket_of(t.reward);
        let p = self.is_prioritized().then(|| self.td_priority(td));
        self.buffers[b].push(t, p);
    }

    /// The buffer a reward goes to: the only one, or positive / zero / negative.
    fn bucket_of(&self, reward: f32) -> usize {
        if self.buffers.len() == 1 || reward > 0.0 {
            0
        } else if reward == 0.0 {
            1
        } else {
            2
        }
    }

    /// The priority of a TD error: `(|td| + ε)^α`.
    pub fn td_priority(&self, td: f32) -> f64 {
        (td.abs() as f64 + self.eps).powf(self.alpha)
    }

    /// The largest priority given so far (over the buckets); 1 before any and without priorities.
    pub fn max_priority(&self) -> f64 {
        self.buffers.iter().map(|b| b.max_priority).fold(1.0, f64::max)
    }

    /// Fill `batch` with `n` rows and `weights` with their importance weights (all 1 unless prioritized;
    /// prioritized weights are divided by the batch's largest, as Schaul et al. do).
    pub fn sample(
        &mut self,
        n: usize,
        beta: f64,
        rng: &mut impl rand::Rng,
        batch: &mut Batch,
        weights: &mut Vec<f32>,
    ) {
        Replay::clear_batch(batch);
        weights.clear();
        if self.buffers.len() == 1 {
            self.buffers[0].sample(n, beta, 0, rng, batch, weights);
        } else {
            // Shares renormalised over non-empty buckets; counts by largest remainder so they sum to n.
            let shares: Vec<f64> = self
                .buffers
                .iter()
                .zip(&self.ratios)
                .map(|(b, r)| if b.rows.is_empty() { 0.0 } else { *r })
                .collect();
            let sum: f64 = shares.iter().sum();
            let shares: Vec<f64> = if sum > 0.0 {
                shares.iter().map(|s| s / sum).collect()
            } else {
                // Every non-empty bucket has ratio 0: fall back to sizes.
                let len = self.len().max(1) as f64;
                self.buffers.iter().map(|b| b.rows.len() as f64 / len).collect()
            };
            let mut given = 0;
            for (c, s) in self.counts.iter_mut().zip(&shares) {
                *c = (s * n as f64).floor() as usize;
                given += *c;
            }
            let mut order: Vec<usize> = (0..shares.len()).collect();
            order.sort_by(|&a, &b| {
                let fa = shares[a] * n as f64 - self.counts[a] as f64;
                let fb = shares[b] * n as f64 - self.counts[b] as f64;
                fb.total_cmp(&fa)
            });
            for &b in order.iter().filter(|&&b| shares[b] > 0.0).cycle().take(n - given) {
                self.counts[b] += 1;
            }
            for b in 0..self.buffers.len() {
                self.buffers[b].sample(self.counts[b], beta, b * self.capacity, rng, batch, weights);
            }
        }
        if self.is_prioritized() {
            let max = weights.iter().copied().fold(0.0f32, f32::max);
            if max > 0.0 {
                weights.iter_mut().for_each(|w| *w /= max);
            }
        }
    }

    /// TD-error priorities for the rows of the last batch: `(|δ| + ε)^α`. No-op unless prioritized by TD.
    pub fn update_td(&mut self, indices: &[usize], td_errors: &[f32]) {
        if !self.is_prioritized() || self.maxq {
            return;
        }
        for (&idx, &d) in indices.iter().zip(td_errors) {
            let (b, slot) = (idx / self.capacity, idx % self.capacity);
            let p = self.td_priority(d);
            self.buffers[b].set_priority(slot, p);
        }
    }

    /// The thesis's sweep: `greedy(obs_rows, out)` writes the current greedy action of each row; a slot
    /// whose action changed since the previous sweep gets priority `(1 + boost)^α`, the others 1.
    /// Returns how many changed. No-op unless prioritized by maxq.
    pub fn refresh_maxq(
        &mut self,
        obs_dim: usize,
        chunk: usize,
        greedy: &mut dyn FnMut(&[f32], &mut [usize]),
    ) -> usize {
        if !self.uses_maxq() {
            return 0;
        }
        let high = (1.0 + self.boost).powf(self.alpha);
        let mut out = vec![0usize; chunk];
        let mut changed = 0;
        for buf in &mut self.buffers {
            let len = buf.rows.len();
            let mut start = 0;
            while start < len {
                let end = (start + chunk).min(len);
                let obs = &buf.rows.stored_obs()[start * obs_dim..end * obs_dim];
                greedy(obs, &mut out[..end - start]);
                for (k, &a) in out[..end - start].iter().enumerate() {
                    let slot = start + k;
                    let was = buf.greedy[slot];
                    let p = if was != u32::MAX && was != a as u32 {
                        changed += 1;
                        high
                    } else {
                        1.0
                    };
                    buf.greedy[slot] = a as u32;
                    if let Some(tree) = &mut buf.tree {
                        tree.set(slot, p);
                    }
                }
                start = end;
            }
            buf.max_priority = high;
        }
        changed
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn a_decoded_replay_is_checked_for_what_sampling_relies_on() {
        let cfg = ReplayConfig {
            kind: "prioritized".into(),
            ..ReplayConfig::default()
        };
        let mut m = Memory::new(&cfg, 8, 1);
        for i in 0..5 {
            push(&mut m, i as f32, i as f32);
        }
        let fresh = Memory::new(&cfg, 8, 1);
        assert!(Memory::from_bytes(&m.to_bytes().unwrap(), &fresh).is_ok());
        let refused = |f: &dyn Fn(&mut Memory)| {
            let mut bad = m.clone();
            f(&mut bad);
            Memory::from_bytes(&bad.to_bytes().unwrap(), &fresh).unwrap_err()
        };
        // (The ring's and the tree's own checks have their tests in replay.rs and sum_tree.rs.)
        let e = refused(&|b| b.buffers[0].tree = Some(SumTree::new(4)));
        assert!(e.contains("priorities do not match"), "{e}");
        let e = refused(&|b| b.buffers[0].max_priority = f64::INFINITY);
        assert!(e.contains("largest priority inf"), "{e}");
        let e = refused(&|b| b.buffers[0].greedy.clear());
        assert!(e.contains("priorities do not match"), "{e}");
        // A length forged to 2^58 floats: an error, no allocation of it.
        let mut forged = m.to_bytes().unwrap();
        let at = forged.iter().position(|&b| b == 8).unwrap();
        forged[at] = 253;
        forged.splice(at + 1..at + 1, (1u64 << 58).to_le_bytes());
        assert!(Memory::from_bytes(&forged, &fresh).is_err());
    }

    fn push(m: &mut Memory, reward: f32, tag: f32) {
        let o = [tag];
        m.push(Transition {
            obs: &o,
            action: 0,
            reward,
            next_obs: &o,
            terminated: false,
        });
    }

    fn cfg(kind: &str) -> ReplayConfig {
        ReplayConfig {
            kind: kind.into(),
            ..ReplayConfig::default()
        }
    }

    #[test]
    fn buckets_mix_in_the_configured_ratios() {
        let mut c = cfg("bucketed");
        c.bucket_ratios = vec![0.5, 0.3, 0.2];
        let mut m = Memory::new(&c, 100, 1);
        for i in 0..90 {
            push(
                &mut m,
                [1.0, 0.0, -1.0][i % 3] * if i % 2 == 0 { 1.0 } else { 0.5 },
                i as f32,
            );
        }
        assert_eq!(m.bucket_lens(), vec![30, 30, 30]);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let (mut b, mut w) = (Batch::default(), Vec::new());
        m.sample(10, 0.4, &mut rng, &mut b, &mut w);
        let count = |f: fn(f32) -> bool| b.rewards.iter().filter(|&&r| f(r)).count();
        assert_eq!(count(|r| r > 0.0), 5);
        assert_eq!(count(|r| r == 0.0), 3);
        assert_eq!(count(|r| r < 0.0), 2);
        assert!(w.iter().all(|&x| x == 1.0));
        // An empty bucket's share goes to the others.
        let mut m = Memory::new(&c, 100, 1);
        for i in 0..20 {
            push(&mut m, if i % 2 == 0 { 1.0 } else { 0.0 }, i as f32);
        }
        m.sample(16, 0.4, &mut rng, &mut b, &mut w);
        assert_eq!(b.rewards.len(), 16);
        assert_eq!(
            b.rewards.iter().filter(|&&r| r > 0.0).count(),
            10,
            "0.5/0.8 of 16"
        );
    }

    #[test]
    fn td_priorities_steer_sampling_and_weights_correct_it() {
        let mut c = cfg("prioritized");
        c.alpha = 1.0;
        c.priority_eps = 1e-9;
        let mut m = Memory::new(&c, 8, 1);
        for i in 0..4 {
            push(&mut m, 0.0, i as f32);
        }
        // Priorities 1, 1, 1, 7: slot 3 is drawn 70% of the time and weighs the least.
        m.update_td(&[0, 1, 2, 3], &[1.0, 1.0, 1.0, 7.0]);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        let (mut b, mut w) = (Batch::default(), Vec::new());
        let (mut hits, mut total) = (0usize, 0usize);
        for _ in 0..2000 {
            m.sample(10, 1.0, &mut rng, &mut b, &mut w);
            hits += b.indices.iter().filter(|&&i| i == 3).count();
            total += b.indices.len();
            for (i, x) in b.indices.iter().zip(&w) {
                // (N P)^-1 / max: slot 3 has P = 0.7, the others 0.1 -> weights 1/7 and 1.
                let want = if *i == 3 { 1.0 / 7.0 } else { 1.0 };
                if b.indices.iter().any(|&j| j != 3) {
                    assert!((x - want).abs() < 1e-5, "slot {i}: weight {x}");
                }
            }
        }
        let share = hits as f64 / total as f64;
        assert!((share - 0.7).abs() < 0.02, "{share}");
        // A new transition enters at the largest priority seen.
        push(&mut m, 0.0, 9.0);
        let tree = m.buffers[0].tree.as_ref().unwrap();
        assert_eq!(tree.get(4), 7.0 + 1e-9);
    }

    #[test]
    fn maxq_sweep_raises_only_changed_transitions() {
        let mut c = cfg("prioritized");
        c.priority = "maxq".into();
        c.alpha = 1.0;
        c.maxq_boost = 3.0;
        let mut m = Memory::new(&c, 8, 1);
        for i in 0..5 {
            push(&mut m, 0.0, i as f32);
        }
        let mut first = |_: &[f32], out: &mut [usize]| out.fill(0);
        assert_eq!(m.refresh_maxq(1, 2, &mut first), 0, "no previous sweep");
        // Rows with obs >= 3 now prefer action 1.
        let mut second = |obs: &[f32], out: &mut [usize]| {
            for (o, a) in obs.iter().zip(out.iter_mut()) {
                *a = usize::from(*o >= 3.0);
            }
        };
        assert_eq!(m.refresh_maxq(1, 2, &mut second), 2);
        let tree = m.buffers[0].tree.as_ref().unwrap();
        assert_eq!(
            (0..5).map(|i| tree.get(i)).collect::<Vec<_>>(),
            vec![1.0, 1.0, 1.0, 4.0, 4.0]
        );
        // TD updates do not override maxq priorities.
        m.update_td(&[0], &[100.0]);
        assert_eq!(m.buffers[0].tree.as_ref().unwrap().get(0), 1.0);
    }

    #[test]
    fn actor_priorities_enter_the_tree_as_the_learners_would() {
        let mut c = cfg("prioritized");
        (c.alpha, c.priority_eps) = (0.5, 0.01);
        let mut m = Memory::new(&c, 8, 1);
        let tds = [0.99f32, -0.24, 3.99, 0.0];
        for (i, &td) in tds.iter().enumerate() {
            let o = [i as f32];
            let t = Transition {
                obs: &o,
                action: 0,
                reward: 0.0,
                next_obs: &o,
                terminated: false,
            };
            m.push_with_td(t, td);
        }
        // (|td| + 0.01)^0.5 = 1, 0.5, 2, 0.1: the tree holds them, not the max priority.
        let want = [1.0, 0.5, 2.0, 0.1];
        let tree = m.buffers[0].tree.as_ref().unwrap();
        for (i, w) in want.iter().enumerate() {
            assert!((tree.get(i) - w).abs() < 1e-6, "slot {i}: {}", tree.get(i));
        }
        assert!((tree.total() - 3.6).abs() < 1e-6);
        assert!((m.max_priority() - 2.0).abs() < 1e-6);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let (mut b, mut w) = (Batch::default(), Vec::new());
        let mut hits = [0usize; 4];
        for _ in 0..2000 {
            m.sample(8, 1.0, &mut rng, &mut b, &mut w);
            b.indices.iter().for_each(|&i| hits[i] += 1);
        }
        for (i, want) in want.iter().enumerate() {
            let share = hits[i] as f64 / 16_000.0;
            assert!((share - want / 3.6).abs() < 0.015, "slot {i}: drawn {share}");
        }
        // A plain push after them enters at the largest priority, as before.
        push(&mut m, 0.0, 9.0);
        assert!((m.buffers[0].tree.as_ref().unwrap().get(4) - 2.0).abs() < 1e-6);
        // Bucketed: each transition's priority goes to its reward's bucket.
        let mut c = cfg("prioritized_bucketed");
        (c.alpha, c.priority_eps) = (1.0, 0.0);
        let mut m = Memory::new(&c, 4, 1);
        let o = [0.0];
        let t = |reward| Transition {
            obs: &o,
            action: 0,
            reward,
            next_obs: &o,
            terminated: false,
        };
        m.push_with_td(t(-1.0), 0.25);
        m.push_with_td(t(1.0), 3.0);
        let total = |b: usize| m.buffers[b].tree.as_ref().unwrap().total();
        assert_eq!((total(0), total(1), total(2)), (3.0, 0.0, 0.25));
        // Uniform replay takes the transition and ignores the priority.
        let mut m = Memory::uniform(4, 1);
        m.push_with_td(t(0.0), 5.0);
        assert_eq!((m.len(), m.max_priority()), (1, 1.0));
    }
}
