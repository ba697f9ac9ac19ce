//! `Pendulum-v1`, transcribed from Gymnasium 1.x `classic_control/pendulum.py` (g = 10).
//!
//! The state is `float64`; the torque `u` is the `float32` action, so under NumPy 2's promotion rules
//! `0.001 * u**2` and `3.0 * u` are computed in `float32` (`u**2` being the library `powf`) before
//! they meet the `float64` terms.

use std::f64::consts::PI;

use super::numpy_math::{remainder, square_f32, square_f64};
use super::numpy_rng::NumpyRng;
use super::{Action, Env, Space, Step};

const MAX_SPEED: f64 = 8.0;
const MAX_TORQUE: f32 = 2.0;
const DT: f64 = 0.05;
const G: f64 = 10.0;
const M: f64 = 1.0;
const L: f64 = 1.0;
const MAX_EPISODE_STEPS: usize = 200;

/// Swing a pendulum up and keep it upright with a torque in [-2, 2]; the reward is minus a cost on
/// angle, speed and torque; never terminates, truncated at 200 steps.
#[derive(Debug, Clone, bincode::Encode, bincode::Decode)]
pub struct Pendulum {
    /// theta, theta_dot.
    state: [f64; 2],
    rng: Option<NumpyRng>,
    elapsed: usize,
}

impl Default for Pendulum {
    fn default() -> Self {
        Self::new()
    }
}

/// Gymnasium's `angle_normalize`: `((x + pi) % (2 * pi)) - pi` with Python's floored `%`.
#[inline(always)]
fn angle_normalize(x: f64) -> f64 {
    remainder(x + PI, 2.0 * PI) - PI
}

impl Pendulum {
    pub const ID: &'static str = "Pendulum-v1";

    pub fn new() -> Self {
        Pendulum {
            state: [0.0; 2],
            rng: None,
            elapsed: 0,
        }
    }

    fn write_obs(&self, obs: &mut [f32]) {
        let [theta, thetadot] = self.state;
        obs[..3].copy_from_slice(&[theta.cos() as f32, theta.sin() as f32, thetadot as f32]);
    }

    /// One step with the torque `u` (clipped to [-2, 2] as Gymnasium's `np.clip` does).
    #[inline]
    pub fn step_torque(&mut self, u: f32, obs: &mut [f32]) -> Step {
        let [th, thdot] = self.state;
        // np.clip(u, -2.0, 2.0) on a float32 array; NaN passes through as in NumPy.
        let u = u.clamp(-MAX_TORQUE, MAX_TORQUE);
        // Python floats meeting a float32 scalar are cast to float32 first (NEP 50).
        let costs = square_f64(angle_normalize(th))
            + 0.1 * square_f64(thdot)
            + (0.001f64 as f32 * square_f32(u)) as f64;
        let newthdot =
            thdot + (3.0 * G / (2.0 * L) * th.sin() + ((3.0 / (M * (L * L))) as f32 * u) as f64) * DT;
        let newthdot = newthdot.clamp(-MAX_SPEED, MAX_SPEED);
        let newth = th + newthdot * DT;
        self.state = [newth, newthdot];
        self.write_obs(obs);
        self.elapsed += 1;
        Step {
            reward: -costs,
            terminated: false,
            truncated: self.elapsed >= MAX_EPISODE_STEPS,
        }
    }
}

impl Env for Pendulum {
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
        let high = vec![1.0, 1.0, MAX_SPEED as f32];
        Space::Box {
            low: high.iter().map(|h| -h).collect(),
            high,
            shape: vec![3],
        }
    }

    fn action_space(&self) -> Space {
        Space::Box {
            low: vec![-MAX_TORQUE],
            high: vec![MAX_TORQUE],
            shape: vec![1],
        }
    }

    fn max_episode_steps(&self) -> Option<usize> {
        Some(MAX_EPISODE_STEPS)
    }

    fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) {
        let rng = super::seeded(&mut self.rng, seed);
        // uniform(low=-[pi, 1], high=[pi, 1]): NumPy subtracts the bound arrays element-wise first.
        self.state = [rng.uniform(-PI, PI), rng.uniform(-1.0, 1.0)];
        self.elapsed = 0;
        self.write_obs(obs);
    }

    #[inline]
    fn step(&mut self, action: Action<'_>, obs: &mut [f32]) -> Step {
        match action {
            Action::Continuous([u]) => self.step_torque(*u, obs),
            other => panic!("Pendulum-v1 takes a Box action of length 1, got {other:?}"),
        }
    }
}
