//! `DotCenter-v0`, a test env (not a Gymnasium one): a bright 3x3 dot on a dark 36x36 `u8` frame, moved
//! one cell (3 pixels) per step; the episode ends (terminated) when the dot reaches the centre cell.
//!
//! It exists so that pixels can be tested end to end through `hive train`: u8 frames, u8 rollout columns
//! and the Nature CNN (`ppo.network = "nature_cnn"`), whose valid 8x8/4, 4x4/2, 3x3/1 convolutions need
//! frames of at least 36x36. The task is easy on purpose (a shaped reward of 0.1 per cell closer, 1 on
//! arrival), so a few thousand steps learn it.

use super::{Action, Env, ObsDtype, Space, Step};
use crate::state::{self, StateError};

/// Cells per side; a cell is [`CELL`] pixels square.
const CELLS: i64 = 12;
const CELL: usize = 3;
/// Frame side in pixels.
pub const SIDE: usize = CELLS as usize * CELL;
const CENTRE: i64 = CELLS / 2;
const MAX_STEPS: usize = 40;
const DOT: u8 = 255;
const BACKGROUND: u8 = 20;

/// The dot's cell, the step count and the generator that places the dot at reset.
pub struct DotCenter {
    x: i64,
    y: i64,
    t: usize,
    rng: u64,
}

impl Default for DotCenter {
    fn default() -> Self {
        Self::new()
    }
}

impl DotCenter {
    pub const ID: &'static str = "DotCenter-v0";

    /// An env whose unseeded resets start from a fixed generator (a test env needs no OS entropy).
    pub fn new() -> DotCenter {
        DotCenter {
            x: 0,
            y: 0,
            t: 0,
            rng: 0x9e37_79b9_7f4a_7c15,
        }
    }

    /// splitmix64: small, seedable and enough to place a dot.
    fn next(&mut self) -> u64 {
        self.rng = self.rng.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.rng;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    fn distance(&self) -> i64 {
        (self.x - CENTRE).abs() + (self.y - CENTRE).abs()
    }

    fn reset_state(&mut self, seed: Option<u64>) {
        if let Some(s) = seed {
            self.rng = s;
        }
        loop {
            self.x = (self.next() % CELLS as u64) as i64;
            self.y = (self.next() % CELLS as u64) as i64;
            if self.distance() > 0 {
                break;
            }
        }
        self.t = 0;
    }

    fn step_state(&mut self, action: Action<'_>) -> Step {
        let Action::Discrete(a) = action else {
            panic!("{} takes a discrete action, not {action:?}", Self::ID)
        };
        assert!(a < 4, "{}: action {a} outside Discrete(4)", Self::ID);
        let before = self.distance();
        let (dx, dy) = [(0, -1), (0, 1), (-1, 0), (1, 0)][a];
        self.x = (self.x + dx).clamp(0, CELLS - 1);
        self.y = (self.y + dy).clamp(0, CELLS - 1);
        self.t += 1;
        let arrived = self.distance() == 0;
        Step {
            reward: 0.1 * (before - self.distance()) as f64 + if arrived { 1.0 } else { 0.0 },
            terminated: arrived,
            truncated: self.t >= MAX_STEPS && !arrived,
        }
    }

    /// The frame, row-major (H, W, 1), each pixel through `px`.
    fn draw<T>(&self, obs: &mut [T], px: impl Fn(u8) -> T) {
        for (i, o) in obs.iter_mut().enumerate() {
            let (r, c) = ((i / SIDE / CELL) as i64, (i % SIDE / CELL) as i64);
            *o = px(if (c, r) == (self.x, self.y) {
                DOT
            } else {
                BACKGROUND
            });
        }
    }
}

impl Env for DotCenter {
    fn id(&self) -> &'static str {
        Self::ID
    }
    fn observation_space(&self) -> Space {
        Space::Box {
            low: vec![0.0; SIDE * SIDE],
            high: vec![255.0; SIDE * SIDE],
            shape: vec![SIDE, SIDE, 1],
        }
    }
    fn action_space(&self) -> Space {
        Space::Discrete(4)
    }
    fn max_episode_steps(&self) -> Option<usize> {
        Some(MAX_STEPS)
    }
    fn obs_dtype(&self) -> ObsDtype {
        ObsDtype::U8
    }
    fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) {
        self.reset_state(seed);
        self.draw(obs, |p| p as f32 / 255.0);
    }
    fn step(&mut self, action: Action<'_>, obs: &mut [f32]) -> Step {
        let s = self.step_state(action);
        self.draw(obs, |p| p as f32 / 255.0);
        s
    }
    fn reset_u8(&mut self, seed: Option<u64>, obs: &mut [u8]) {
        self.reset_state(seed);
        self.draw(obs, |p| p);
    }
    fn step_u8(&mut self, action: Action<'_>, obs: &mut [u8]) -> Step {
        let s = self.step_state(action);
        self.draw(obs, |p| p);
        s
    }
    fn success(&self) -> Option<bool> {
        Some(self.distance() == 0)
    }
    fn save_state(&self, out: &mut Vec<u8>) {
        state::append(&(self.x, self.y, self.t as u64, self.rng), out);
    }
    fn load_state(&mut self, bytes: &[u8]) -> Result<(), StateError> {
        let (x, y, t, rng): (i64, i64, u64, u64) = state::read(Self::ID, bytes)?;
        (self.x, self.y, self.t, self.rng) = (x, y, t as usize, rng);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn walking_to_the_centre_terminates_with_the_shaped_reward() {
        let mut env = DotCenter::new();
        let mut frame = vec![0u8; SIDE * SIDE];
        env.reset_u8(Some(3), &mut frame);
        assert_eq!(frame.iter().filter(|&&p| p == DOT).count(), CELL * CELL);
        let (mut total, start) = (0.0, env.distance());
        loop {
            let a = if env.x < CENTRE {
                3
            } else if env.x > CENTRE {
                2
            } else if env.y < CENTRE {
                1
            } else {
                0
            };
            let s = env.step_u8(Action::Discrete(a), &mut frame);
            total += s.reward;
            if s.terminated {
                assert!((total - (0.1 * start as f64 + 1.0)).abs() < 1e-9, "{total}");
                assert_eq!(env.success(), Some(true));
                break;
            }
            assert!(!s.truncated);
        }
        let mut again = DotCenter::new();
        let mut f2 = vec![0u8; SIDE * SIDE];
        again.reset_u8(Some(3), &mut f2);
        let mut saved = Vec::new();
        env.save_state(&mut saved);
        again.load_state(&saved).unwrap();
        assert_eq!((again.x, again.y, again.t), (env.x, env.y, env.t));
    }
}
