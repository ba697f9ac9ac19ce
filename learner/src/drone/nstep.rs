//! n-step returns (Sutton 1988; Rainbow's multi-step targets): the replay gets
//! `(s_t, a_t, r_t + γ r_{t+1} + … + γ^{n-1} r_{t+n-1}, s_{t+n})` and the TD target bootstraps with
//! `γ^n` ([`NStep::discount`]). A reward reaches the value of a state n steps back in one update instead
//! of n, which is what the swarm needs: a greedy drone that stands next to its partner settles into a
//! state that only bootstraps from itself, and its over-estimated value shrinks by γ per target copy
//! with 1-step targets, by γ^n with n-step ones (docs/drone-swarm.md).
//!
//! One *stream* per row of a step (one in turn mode: the team's sequence of movers; N with simultaneous
//! moves: each drone's own). A stream's transitions must chain (`next_obs` of one is `obs` of the next).
//! Drone episodes only truncate: at the end of an episode [`NStep::end`] drops a stream's last n − 1
//! steps, whose return would be cut short and need another discount; a *terminated* transition
//! (classic envs) flushes every held step with its shorter return and no bootstrap. The learner keeps
//! one set of streams per actor, and a checkpoint holds each actor's ([`NStep::save`]), so a resumed
//! run's streams go on where they were.

use crate::replay::Transition;

/// The last n − 1 transitions of each stream, in rings allocated once.
#[derive(Debug, Clone)]
pub struct NStep {
    n: usize,
    gamma: f32,
    row_len: usize,
    /// Per stream, n slots: observation, action, reward.
    obs: Vec<f32>,
    actions: Vec<usize>,
    rewards: Vec<f32>,
    /// Per stream: oldest held slot, and how many are held.
    head: Vec<usize>,
    held: Vec<usize>,
}

impl NStep {
    /// `n` ≥ 1 steps per return (1: every transition passes unchanged), `streams` ≥ 1.
    pub fn new(n: usize, gamma: f32, row_len: usize, streams: usize) -> Result<NStep, String> {
        if n == 0 {
            return Err("drone_train.n_step must be at least 1 (1 = one-step targets)".into());
        }
        if streams == 0 {
            return Err("n-step returns need at least one stream of transitions".into());
        }
        Ok(NStep {
            n,
            gamma,
            row_len,
            obs: vec![0.0; streams * n * row_len],
            actions: vec![0; streams * n],
            rewards: vec![0.0; streams * n],
            head: vec![0; streams],
            held: vec![0; streams],
        })
    }

    /// The bootstrap discount of the transitions it emits: γ^n.
    pub fn discount(&self) -> f32 {
        (self.gamma as f64).powi(self.n as i32) as f32
    }

    /// Add stream `k`'s next transition; `out` gets every n-step transition this completes (one once the
    /// stream holds n steps; all held ones if `t` terminated).
    pub fn push(&mut self, k: usize, t: Transition<'_>, out: &mut dyn FnMut(Transition<'_>)) {
        if self.n == 1 {
            out(t);
            return;
        }
        let (n, d) = (self.n, self.row_len);
        let slot = k * n + (self.head[k] + self.held[k]) % n;
        self.obs[slot * d..(slot + 1) * d].copy_from_slice(t.obs);
        self.actions[slot] = t.action;
        self.rewards[slot] = t.reward;
        self.held[k] += 1;
        while self.held[k] == n || (t.terminated && self.held[k] > 0) {
            let first = k * n + self.head[k];
            // Σ γ^i r_{t+i} over the held steps, oldest first.
            let (mut ret, mut g) = (0.0f32, 1.0f32);
            for i in 0..self.held[k] {
                ret += g * self.rewards[k * n + (self.head[k] + i) % n];
                g *= self.gamma;
            }
            out(Transition {
                obs: &self.obs[first * d..(first + 1) * d],
                action: self.actions[first],
                reward: ret,
                next_obs: t.next_obs,
                terminated: t.terminated,
            });
            self.head[k] = (self.head[k] + 1) % n;
            self.held[k] -= 1;
        }
    }

    /// End of an episode: drop the held steps of every stream.
    pub fn clear(&mut self) {
        self.held.fill(0);
        self.head.fill(0);
    }

    /// End of stream `k`'s episode: drop its held steps.
    pub fn end(&mut self, k: usize) {
        (self.held[k], self.head[k]) = (0, 0);
    }

    /// Append what streams `streams` hold (oldest first), for a checkpoint.
    pub fn save(&self, streams: std::ops::Range<usize>, out: &mut Vec<u8>) {
        let (n, d) = (self.n, self.row_len);
        let mut held: Vec<(Vec<f32>, Vec<usize>, Vec<f32>)> = Vec::new();
        for k in streams {
            let slots = (0..self.held[k]).map(|i| k * n + (self.head[k] + i) % n);
            let (mut obs, mut actions, mut rewards) = (Vec::new(), Vec::new(), Vec::new());
            for slot in slots {
                obs.extend_from_slice(&self.obs[slot * d..(slot + 1) * d]);
                actions.push(self.actions[slot]);
                rewards.push(self.rewards[slot]);
            }
            held.push((obs, actions, rewards));
        }
        hive_common::state::append(&held, out);
    }

    /// Put back what [`Self::save`] wrote for `streams`; false (nothing changed) if it does not fit.
    pub fn load(&mut self, streams: std::ops::Range<usize>, bytes: &[u8]) -> bool {
        type Held = Vec<(Vec<f32>, Vec<usize>, Vec<f32>)>;
        let Ok(held) = hive_common::state::read::<Held>("the n-step streams", bytes) else {
            return false;
        };
        let (n, d) = (self.n, self.row_len);
        let fits = |(obs, actions, rewards): &(Vec<f32>, Vec<usize>, Vec<f32>)| {
            actions.len() < n && rewards.len() == actions.len() && obs.len() == actions.len() * d
        };
        if held.len() != streams.len() || !held.iter().all(fits) || streams.end > self.held.len() {
            return false;
        }
        for (k, (obs, actions, rewards)) in streams.zip(held) {
            (self.head[k], self.held[k]) = (0, actions.len());
            self.obs[k * n * d..(k * n + actions.len()) * d].copy_from_slice(&obs);
            self.actions[k * n..k * n + actions.len()].copy_from_slice(&actions);
            self.rewards[k * n..k * n + actions.len()].copy_from_slice(&rewards);
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A chain of 1-value observations: obs of step i is [i], next obs [i + 1], reward r_i.
    fn run(ns: &mut NStep, rewards: &[f32], terminal_last: bool) -> Vec<(f32, usize, f32, f32, bool)> {
        let mut got = Vec::new();
        for (i, &r) in rewards.iter().enumerate() {
            let (o, no) = ([i as f32], [i as f32 + 1.0]);
            let t = Transition {
                obs: &o,
                action: i,
                reward: r,
                next_obs: &no,
                terminated: terminal_last && i + 1 == rewards.len(),
            };
            ns.push(0, t, &mut |t| {
                got.push((t.obs[0], t.action, t.reward, t.next_obs[0], t.terminated))
            });
        }
        got
    }

    #[test]
    fn three_step_returns_discount_and_skip_to_the_state_three_steps_on() {
        let mut ns = NStep::new(3, 0.5, 1, 1).unwrap();
        assert!((ns.discount() - 0.125).abs() < 1e-7);
        let got = run(&mut ns, &[1.0, 2.0, 4.0, 8.0, 16.0], false);
        // (s_0, a_0, 1 + 0.5·2 + 0.25·4 = 3, s_3), (s_1, a_1, 2 + 2 + 2 = 6, s_4), (s_2, …, 12, s_5).
        assert_eq!(
            got,
            vec![
                (0.0, 0, 3.0, 3.0, false),
                (1.0, 1, 6.0, 4.0, false),
                (2.0, 2, 12.0, 5.0, false)
            ]
        );
        // A truncated episode's last two steps are dropped, and the next episode starts afresh.
        ns.clear();
        assert_eq!(run(&mut ns, &[1.0, 1.0], false), vec![]);
    }

    #[test]
    fn a_terminal_step_flushes_every_held_step_with_its_shorter_return() {
        let mut ns = NStep::new(3, 0.5, 1, 1).unwrap();
        let got = run(&mut ns, &[1.0, 2.0, 4.0, 8.0], true);
        assert_eq!(
            got,
            vec![
                (0.0, 0, 3.0, 3.0, false),
                (1.0, 1, 2.0 + 2.0 + 2.0, 4.0, true),
                (2.0, 2, 4.0 + 4.0, 4.0, true),
                (3.0, 3, 8.0, 4.0, true)
            ]
        );
    }

    #[test]
    fn one_step_passes_transitions_unchanged_and_streams_are_separate() {
        let mut one = NStep::new(1, 0.9, 1, 1).unwrap();
        assert!((one.discount() - 0.9).abs() < 1e-7);
        assert_eq!(
            run(&mut one, &[0.3, -1.0], false),
            vec![(0.0, 0, 0.3, 1.0, false), (1.0, 1, -1.0, 2.0, false)]
        );

        let mut two = NStep::new(2, 1.0, 1, 2).unwrap();
        let mut got = Vec::new();
        for (k, o, r) in [(0, 0.0, 1.0), (1, 10.0, 5.0), (0, 1.0, 2.0), (1, 11.0, 7.0)] {
            let (obs, next) = ([o], [o + 1.0]);
            let t = Transition {
                obs: &obs,
                action: k,
                reward: r,
                next_obs: &next,
                terminated: false,
            };
            two.push(k, t, &mut |t| got.push((t.obs[0], t.reward, t.next_obs[0])));
        }
        assert_eq!(got, vec![(0.0, 3.0, 2.0), (10.0, 12.0, 12.0)]);
        assert!(NStep::new(0, 0.9, 1, 1).is_err());
    }

    #[test]
    fn saved_streams_go_on_as_the_ones_never_saved() {
        let mut a = NStep::new(3, 0.5, 1, 2).unwrap();
        let rewards = [1.0, 2.0, 4.0, 8.0, 16.0];
        run(&mut a, &rewards[..4], false); // stream 0 holds two steps, its ring wrapped once
        let mut bytes = Vec::new();
        a.save(0..2, &mut bytes);
        let mut b = NStep::new(3, 0.5, 1, 2).unwrap();
        assert!(b.load(0..2, &bytes));
        let (o, no) = ([4.0], [5.0]);
        let t = || Transition {
            obs: &o,
            action: 4,
            reward: 16.0,
            next_obs: &no,
            terminated: false,
        };
        let (mut ga, mut gb) = (Vec::new(), Vec::new());
        a.push(0, t(), &mut |t| ga.push((t.obs[0], t.reward, t.next_obs[0])));
        b.push(0, t(), &mut |t| gb.push((t.obs[0], t.reward, t.next_obs[0])));
        assert_eq!(ga, gb);
        assert_eq!(ga, vec![(2.0, 4.0 + 4.0 + 4.0, 5.0)]);
        assert!(!b.load(0..1, &bytes), "another number of streams");
        b.end(0);
        assert_eq!(
            run(&mut b, &[1.0], false),
            vec![],
            "an ended stream starts afresh"
        );
    }
}
