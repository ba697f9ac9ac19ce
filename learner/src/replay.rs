//! Experience replay for DQN: a ring buffer of transitions, sampled uniformly.
//!
//! The seam for the other variants (prioritized, reward-bucketed) is [`Replay::sample`]: it fills a
//! [`Batch`] with rows and their indices, and a variant may additionally weight them and take back
//! updated priorities by index.

use rand::RngExt;

/// One transition's view as pushed by the actor. `next_obs` is the true final observation when the
/// episode ended; `terminated` (not truncated) stops the bootstrap.
pub struct Transition<'a> {
    pub obs: &'a [f32],
    pub action: usize,
    pub reward: f32,
    pub next_obs: &'a [f32],
    pub terminated: bool,
}

/// A sampled minibatch, flat and reused between calls.
#[derive(Debug, Default, Clone)]
pub struct Batch {
    pub obs: Vec<f32>,
    pub next_obs: Vec<f32>,
    pub actions: Vec<usize>,
    pub rewards: Vec<f32>,
    pub terminated: Vec<bool>,
    pub indices: Vec<usize>,
}

/// Uniform replay with a fixed capacity; the oldest transitions are overwritten.
#[derive(Debug, Clone, bincode::Encode, bincode::Decode)]
pub struct Replay {
    obs_dim: usize,
    capacity: usize,
    len: usize,
    next: usize,
    obs: Vec<f32>,
    next_obs: Vec<f32>,
    actions: Vec<usize>,
    rewards: Vec<f32>,
    terminated: Vec<bool>,
}

impl Replay {
    pub fn new(capacity: usize, obs_dim: usize) -> Replay {
        Replay {
            obs_dim,
            capacity,
            len: 0,
            next: 0,
            obs: vec![0.0; capacity * obs_dim],
            next_obs: vec![0.0; capacity * obs_dim],
            actions: vec![0; capacity],
            rewards: vec![0.0; capacity],
            terminated: vec![false; capacity],
        }
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn push(&mut self, t: Transition<'_>) {
        let d = self.obs_dim;
        let i = self.next;
        self.obs[i * d..(i + 1) * d].copy_from_slice(t.obs);
        self.next_obs[i * d..(i + 1) * d].copy_from_slice(t.next_obs);
        self.actions[i] = t.action;
        self.rewards[i] = t.reward;
        self.terminated[i] = t.terminated;
        self.next = (i + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
    }

    /// The ring's invariants, for a decoded replay: every column `capacity` rows long, `len` and the
    /// next slot inside it, rewards finite.
    pub fn check(&self) -> Result<(), String> {
        let (cap, d) = (self.capacity, self.obs_dim);
        let rows = cap.checked_mul(d).ok_or("capacity x obs_dim overflows")?;
        if self.obs.len() != rows || self.next_obs.len() != rows {
            return Err(format!(
                "{} and {} observation floats, expected {cap} x {d}",
                self.obs.len(),
                self.next_obs.len()
            ));
        }
        if [self.actions.len(), self.rewards.len(), self.terminated.len()] != [cap; 3] {
            return Err(format!("a column is not {cap} rows long"));
        }
        if cap == 0 || self.len > cap || self.next >= cap || (self.len < cap && self.next != self.len) {
            return Err(format!(
                "{} rows held, next slot {}, of capacity {cap}",
                self.len, self.next
            ));
        }
        if !self.rewards.iter().all(|r| r.is_finite()) {
            return Err("a reward is not finite".into());
        }
        Ok(())
    }

    /// The slot the next [`Replay::push`] writes (variants keep per-slot data such as priorities).
    pub fn next_slot(&self) -> usize {
        self.next
    }

    /// Floats per observation.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// The observations of the stored rows `0..len`, flat (rows are slots, not ages).
    pub fn stored_obs(&self) -> &[f32] {
        &self.obs[..self.len * self.obs_dim]
    }

    /// The reward stored in slot `i`.
    pub fn reward(&self, i: usize) -> f32 {
        self.rewards[i]
    }

    /// Empty `batch` (keeping its allocations).
    pub fn clear_batch(batch: &mut Batch) {
        batch.obs.clear();
        batch.next_obs.clear();
        batch.actions.clear();
        batch.rewards.clear();
        batch.terminated.clear();
        batch.indices.clear();
    }

    /// Append slot `i` to `batch`, recording `index` (the caller's name for the row) in `batch.indices`.
    pub fn append_row(&self, i: usize, index: usize, batch: &mut Batch) {
        let d = self.obs_dim;
        batch.indices.push(index);
        batch.obs.extend_from_slice(&self.obs[i * d..(i + 1) * d]);
        batch
            .next_obs
            .extend_from_slice(&self.next_obs[i * d..(i + 1) * d]);
        batch.actions.push(self.actions[i]);
        batch.rewards.push(self.rewards[i]);
        batch.terminated.push(self.terminated[i]);
    }

    /// Fill `batch` with `n` rows drawn uniformly with replacement (as SB3 does).
    pub fn sample(&self, n: usize, rng: &mut impl rand::Rng, batch: &mut Batch) {
        let d = self.obs_dim;
        batch.obs.clear();
        batch.next_obs.clear();
        batch.actions.clear();
        batch.rewards.clear();
        batch.terminated.clear();
        batch.indices.clear();
        for _ in 0..n {
            let i = rng.random_range(0..self.len);
            batch.indices.push(i);
            batch.obs.extend_from_slice(&self.obs[i * d..(i + 1) * d]);
            batch
                .next_obs
                .extend_from_slice(&self.next_obs[i * d..(i + 1) * d]);
            batch.actions.push(self.actions[i]);
            batch.rewards.push(self.rewards[i]);
            batch.terminated.push(self.terminated[i]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn check_finds_what_a_forged_ring_gets_wrong() {
        let mut r = Replay::new(4, 2);
        let o = [1.0, 2.0];
        for _ in 0..3 {
            r.push(Transition {
                obs: &o,
                action: 1,
                reward: 0.5,
                next_obs: &o,
                terminated: false,
            });
        }
        assert_eq!(r.check(), Ok(()));
        let broken = |f: &dyn Fn(&mut Replay)| {
            let mut b = r.clone();
            f(&mut b);
            b.check().unwrap_err()
        };
        assert!(broken(&|b| b.next = 4).contains("next slot 4"));
        assert!(broken(&|b| b.len = 5).contains("5 rows held"));
        assert!(
            broken(&|b| b.next = 1).contains("next slot 1"),
            "not yet full: next is len"
        );
        assert!(broken(&|b| b.obs.truncate(5)).contains("observation floats"));
        assert!(broken(&|b| b.actions.clear()).contains("not 4 rows long"));
        assert!(broken(&|b| b.rewards[0] = f32::NAN).contains("not finite"));
        assert!(broken(&|b| b.capacity = usize::MAX).contains("overflows"));
    }

    #[test]
    fn ring_overwrites_oldest_and_samples_only_stored_rows() {
        let mut r = Replay::new(3, 1);
        for k in 0..5 {
            let o = [k as f32];
            r.push(Transition {
                obs: &o,
                action: k,
                reward: k as f32,
                next_obs: &o,
                terminated: false,
            });
        }
        assert_eq!(r.len(), 3);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let mut b = Batch::default();
        r.sample(200, &mut rng, &mut b);
        assert!(
            b.actions.iter().all(|&a| (2..5).contains(&a)),
            "only the newest three survive"
        );
        for k in 2..5 {
            assert!(b.actions.contains(&k));
        }
        for (o, a) in b.obs.iter().zip(&b.actions) {
            assert_eq!(*o, *a as f32);
        }
    }
}
