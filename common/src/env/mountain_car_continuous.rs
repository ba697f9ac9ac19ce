//! `MountainCarContinuous-v0`, transcribed from Gymnasium 1.x `classic_control/continuous_mountain_car.py`.
//!
//! Gymnasium's arithmetic here is dynamically typed, and NumPy 2 (NEP 50) decides the width of each
//! operation: the reset state is a `float64` array, so the first step runs in `float64`; every step
//! stores the state as `float32`, so later steps run in `float32`, where a Python float that meets a
//! `float32` scalar (including in comparisons) is cast to `float32` first. The force is the `float32`
//! action unless `min(max(a, -1.0), 1.0)` replaced it by the Python float `±1.0`, which changes the
//! width of `force * power`.

use super::numpy_rng::NumpyRng;
use super::{Action, Env, Space, Step};

const MIN_ACTION: f32 = -1.0;
const MAX_ACTION: f32 = 1.0;
const MIN_POSITION: f64 = -1.2;
const MAX_POSITION: f64 = 0.6;
const MAX_SPEED: f64 = 0.07;
const GOAL_POSITION: f64 = 0.45;
const POWER: f64 = 0.0015;
const MAX_EPISODE_STEPS: usize = 999;

/// Drive an underpowered car up the right hill with a force in [-1, 1]: +100 on reaching x ≥ 0.45,
/// minus 0.1·action² every step; truncated at 999 steps.
#[derive(Debug, Clone, bincode::Encode, bincode::Decode)]
pub struct MountainCarContinuous {
    /// position, velocity (float32 values except right after reset).
    state: [f64; 2],
    /// True between reset and the first step, while Gymnasium's state is a float64 array.
    state_is_f64: bool,
    rng: Option<NumpyRng>,
    elapsed: usize,
}

impl Default for MountainCarContinuous {
    fn default() -> Self {
        Self::new()
    }
}

impl MountainCarContinuous {
    pub const ID: &'static str = "MountainCarContinuous-v0";

    pub fn new() -> Self {
        MountainCarContinuous {
            state: [0.0; 2],
            state_is_f64: true,
            rng: None,
            elapsed: 0,
        }
    }

    /// `force * power - 0.0025 * math.cos(3 * position)` as NumPy computes it: in `float32` (returned
    /// widened) when the force is the float32 action, in `float64` when the clip replaced it.
    #[inline(always)]
    fn acceleration(a: f32, cos3p: f64) -> f64 {
        let c = 0.0025 * cos3p;
        #[allow(clippy::manual_range_contains)] // NaN takes the float32 branch, as in Python
        if MIN_ACTION > a || MAX_ACTION < a {
            // The clip returned the Python float; all of it is float64.
            let force = if MIN_ACTION > a { MIN_ACTION } else { MAX_ACTION } as f64;
            force * POWER - c
        } else {
            (a * POWER as f32 - c as f32) as f64
        }
    }

    /// One step with the force `a` (clipped to [-1, 1] for the dynamics; the reward uses `a` itself).
    #[inline]
    pub fn step_force(&mut self, a: f32, obs: &mut [f32]) -> Step {
        let (position, velocity, terminated) = if self.state_is_f64 {
            let [mut position, mut velocity] = self.state;
            velocity += Self::acceleration(a, (3.0 * position).cos());
            velocity = velocity.clamp(-MAX_SPEED, MAX_SPEED);
            position += velocity;
            position = position.clamp(MIN_POSITION, MAX_POSITION);
            if position == MIN_POSITION && velocity < 0.0 {
                velocity = 0.0;
            }
            let terminated = position >= GOAL_POSITION && velocity >= 0.0;
            (position as f32, velocity as f32, terminated)
        } else {
            let (mut position, mut velocity) = (self.state[0] as f32, self.state[1] as f32);
            let cos3p = ((3.0 * position) as f64).cos();
            // float32 + (float32 or Python float cast to float32).
            velocity += Self::acceleration(a, cos3p) as f32;
            let (max_speed, min_pos, max_pos) = (MAX_SPEED as f32, MIN_POSITION as f32, MAX_POSITION as f32);
            velocity = velocity.clamp(-max_speed, max_speed);
            position += velocity;
            position = position.clamp(min_pos, max_pos);
            if position == min_pos && velocity < 0.0 {
                velocity = 0.0;
            }
            let terminated = position >= GOAL_POSITION as f32 && velocity >= 0.0;
            (position, velocity, terminated)
        };
        self.state = [position as f64, velocity as f64];
        self.state_is_f64 = false;
        obs[..2].copy_from_slice(&[position, velocity]);
        // `math.pow(action[0], 2) * 0.1`: the square of a float32 is exact in float64, so the library
        // pow returns exactly `a * a` here.
        let a = a as f64;
        let reward = if terminated { 100.0 } else { 0.0 } - a * a * 0.1;
        self.elapsed += 1;
        Step {
            reward,
            terminated,
            truncated: self.elapsed >= MAX_EPISODE_STEPS,
        }
    }
}

impl Env for MountainCarContinuous {
    fn save_state(&self, out: &mut Vec<u8>) {
        crate::state::append(self, out);
    }

    fn load_state(&mut self, bytes: &[u8]) -> Result<(), crate::state::StateError> {
        *self = crate::state::read(Self::ID, bytes)?;
        Ok(())
    }

    fn id(&self) -> &'static str {
        Self::ID
    }

    fn observation_space(&self) -> Space {
        Space::Box {
            low: vec![MIN_POSITION as f32, -MAX_SPEED as f32],
            high: vec![MAX_POSITION as f32, MAX_SPEED as f32],
            shape: vec![2],
        }
    }

    fn action_space(&self) -> Space {
        Space::Box {
            low: vec![MIN_ACTION],
            high: vec![MAX_ACTION],
            shape: vec![1],
        }
    }

    fn max_episode_steps(&self) -> Option<usize> {
        Some(MAX_EPISODE_STEPS)
    }

    fn reward_threshold(&self) -> Option<f64> {
        Some(90.0)
    }

    fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) {
        let rng = super::seeded(&mut self.rng, seed);
        self.state = [rng.uniform(-0.6, -0.4), 0.0];
        self.state_is_f64 = true;
        self.elapsed = 0;
        obs[..2].copy_from_slice(&[self.state[0] as f32, 0.0]);
    }

    #[inline]
    fn step(&mut self, action: Action<'_>, obs: &mut [f32]) -> Step {
        match action {
            Action::Continuous([a]) => self.step_force(*a, obs),
            other => panic!("MountainCarContinuous-v0 takes a Box action of length 1, got {other:?}"),
        }
    }
}
