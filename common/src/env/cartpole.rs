//! `CartPole-v1`, transcribed from Gymnasium 1.x `classic_control/cartpole.py`.
//!
//! The state is `float64` (Gymnasium keeps `self.state` as a float64 array and only casts the returned
//! observation to float32); every expression keeps Python's left-to-right order of operations, which
//! is what makes the results bit-identical.

use super::numpy_rng::NumpyRng;
use super::{Action, Env, Space, Step};

const GRAVITY: f64 = 9.8;
const MASSCART: f64 = 1.0;
const MASSPOLE: f64 = 0.1;
const TOTAL_MASS: f64 = MASSPOLE + MASSCART;
const LENGTH: f64 = 0.5;
const POLEMASS_LENGTH: f64 = MASSPOLE * LENGTH;
const FORCE_MAG: f64 = 10.0;
const TAU: f64 = 0.02;
const THETA_THRESHOLD_RADIANS: f64 = 12.0 * 2.0 * std::f64::consts::PI / 360.0;
const X_THRESHOLD: f64 = 2.4;
const MAX_EPISODE_STEPS: usize = 500;

/// Push the cart left (0) or right (1); +1 reward per step, terminated when the pole falls past 12°
/// or the cart leaves ±2.4, truncated at 500 steps.
#[derive(Debug, Clone, bincode::Encode, bincode::Decode)]
pub struct CartPole {
    state: [f64; 4],
    rng: Option<NumpyRng>,
    elapsed: usize,
    /// Gymnasium's `steps_beyond_terminated`: the reward is 0 after the terminating step.
    terminated_before: bool,
}

impl Default for CartPole {
    fn default() -> Self {
        Self::new()
    }
}

impl CartPole {
    pub const ID: &'static str = "CartPole-v1";

    pub fn new() -> Self {
        CartPole {
            state: [0.0; 4],
            rng: None,
            elapsed: 0,
            terminated_before: false,
        }
    }

    fn write_obs(&self, obs: &mut [f32]) {
        for (o, s) in obs[..4].iter_mut().zip(self.state) {
            *o = s as f32;
        }
    }

    /// One step with the discrete action `push_right` (Gymnasium's `action == 1`).
    #[inline]
    pub fn step_push(&mut self, push_right: bool, obs: &mut [f32]) -> Step {
        let [x, x_dot, theta, theta_dot] = self.state;
        let force = if push_right { FORCE_MAG } else { -FORCE_MAG };
        let costheta = theta.cos();
        let sintheta = theta.sin();
        let temp = (force + POLEMASS_LENGTH * (theta_dot * theta_dot) * sintheta) / TOTAL_MASS;
        let thetaacc = (GRAVITY * sintheta - costheta * temp)
            / (LENGTH * (4.0 / 3.0 - MASSPOLE * (costheta * costheta) / TOTAL_MASS));
        let xacc = temp - POLEMASS_LENGTH * thetaacc * costheta / TOTAL_MASS;
        let x = x + TAU * x_dot;
        let x_dot = x_dot + TAU * xacc;
        let theta = theta + TAU * theta_dot;
        let theta_dot = theta_dot + TAU * thetaacc;
        self.state = [x, x_dot, theta, theta_dot];
        self.write_obs(obs);

        // Written as Gymnasium does (a NaN state does not terminate), hence no `RangeInclusive`.
        #[allow(clippy::manual_range_contains)]
        let terminated = x < -X_THRESHOLD
            || x > X_THRESHOLD
            || theta < -THETA_THRESHOLD_RADIANS
            || theta > THETA_THRESHOLD_RADIANS;
        let reward = if terminated && self.terminated_before {
            0.0
        } else {
            1.0
        };
        self.terminated_before |= terminated;
        self.elapsed += 1;
        Step {
            reward,
            terminated,
            truncated: self.elapsed >= MAX_EPISODE_STEPS,
        }
    }
}

impl Env for CartPole {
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
        let t = (THETA_THRESHOLD_RADIANS * 2.0) as f32;
        let high = vec![(X_THRESHOLD * 2.0) as f32, f32::INFINITY, t, f32::INFINITY];
        Space::Box {
            low: high.iter().map(|h| -h).collect(),
            high,
            shape: vec![4],
        }
    }

    fn action_space(&self) -> Space {
        Space::Discrete(2)
    }

    fn max_episode_steps(&self) -> Option<usize> {
        Some(MAX_EPISODE_STEPS)
    }

    fn reward_threshold(&self) -> Option<f64> {
        Some(475.0)
    }

    fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) {
        let rng = super::seeded(&mut self.rng, seed);
        rng.uniform_fill(-0.05, 0.05, &mut self.state);
        self.elapsed = 0;
        self.terminated_before = false;
        self.write_obs(obs);
    }

    #[inline]
    fn step(&mut self, action: Action<'_>, obs: &mut [f32]) -> Step {
        match action {
            Action::Discrete(a @ 0..=1) => self.step_push(a == 1, obs),
            other => panic!("CartPole-v1 takes Discrete(0 or 1), got {other:?}"),
        }
    }
}
