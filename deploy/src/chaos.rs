//! `hive soak`'s faults: which process the supervisor SIGKILLs when, counted from the moment every
//! actor first said hello. Actors die on a period (a random live one each time), the learner once.

use std::time::Duration;

/// A kill the supervisor makes now.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kill {
    /// One of the actors alive now, chosen by this draw (the supervisor takes it modulo their count).
    Actor(u64),
    Learner,
}

/// When to kill what.
#[derive(Debug, Clone)]
pub struct Schedule {
    kill_actor_every: Option<Duration>,
    kill_learner_at: Option<Duration>,
    actor_kills: u32,
    learner_killed: bool,
    rng: u64,
}

impl Schedule {
    /// An actor killed every `kill_actor_every`, the learner once at `kill_learner_at`; the actors
    /// drawn from `seed`.
    pub fn new(kill_actor_every: Option<Duration>, kill_learner_at: Option<Duration>, seed: u64) -> Self {
        Schedule {
            kill_actor_every: kill_actor_every.filter(|d| !d.is_zero()),
            kill_learner_at,
            actor_kills: 0,
            learner_killed: false,
            rng: seed,
        }
    }

    /// The kills due `elapsed` after the start that were not made yet, oldest first.
    pub fn due(&mut self, elapsed: Duration) -> Vec<Kill> {
        let mut out = Vec::new();
        if let Some(every) = self.kill_actor_every {
            while every * (self.actor_kills + 1) <= elapsed {
                self.actor_kills += 1;
                out.push(Kill::Actor(self.draw()));
            }
        }
        if !self.learner_killed && self.kill_learner_at.is_some_and(|t| t <= elapsed) {
            self.learner_killed = true;
            out.push(Kill::Learner);
        }
        out
    }

    /// splitmix64: a well-mixed draw from a counter, enough to pick a victim.
    fn draw(&mut self) -> u64 {
        self.rng = self.rng.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.rng;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn actors_die_on_the_period_and_the_learner_once() {
        let s = |x: f64| Duration::from_secs_f64(x);
        let mut c = Schedule::new(Some(s(15.0)), Some(s(20.0)), 1);
        assert!(c.due(s(14.9)).is_empty());
        assert!(matches!(c.due(s(15.0))[..], [Kill::Actor(_)]));
        assert!(c.due(s(16.0)).is_empty());
        // a late look makes every kill that fell due, the learner's once
        let k = c.due(s(45.0));
        assert_eq!(k.len(), 3, "{k:?}");
        assert_eq!(k[2], Kill::Learner);
        assert!(c.due(s(59.0)).is_empty());
        assert_eq!(c.due(s(60.0)).len(), 1);
        let mut quiet = Schedule::new(None, None, 1);
        assert!(quiet.due(s(1e6)).is_empty());
        let mut zero = Schedule::new(Some(Duration::ZERO), None, 1);
        assert!(zero.due(s(10.0)).is_empty(), "a zero period kills nothing");
    }

    #[test]
    fn the_draws_differ() {
        let mut c = Schedule::new(Some(Duration::from_secs(1)), None, 7);
        let k = c.due(Duration::from_secs(8));
        let mut draws: Vec<u64> = k
            .iter()
            .map(|k| match k {
                Kill::Actor(r) => *r,
                Kill::Learner => unreachable!(),
            })
            .collect();
        draws.dedup();
        assert_eq!(draws.len(), 8);
    }
}
