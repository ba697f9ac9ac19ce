//! A stand-in CartPole-v1 (Gymnasium's equations, not checked against its traces) so the transport
//! bench runs before the environments branch lands. Delete once `hive_common::env::make` knows
//! CartPole.

use hive_common::env::{Action, Env, Space, Step};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub struct StandInCartPole {
    s: [f64; 4],
    steps: usize,
    rng: ChaCha8Rng,
}

impl StandInCartPole {
    pub fn new() -> Self {
        StandInCartPole {
            s: [0.0; 4],
            steps: 0,
            rng: ChaCha8Rng::seed_from_u64(0),
        }
    }

    fn write(&self, obs: &mut [f32]) {
        for (o, s) in obs.iter_mut().zip(self.s) {
            *o = s as f32;
        }
    }
}

impl Default for StandInCartPole {
    fn default() -> Self {
        Self::new()
    }
}

impl Env for StandInCartPole {
    fn id(&self) -> &'static str {
        "CartPole-v1"
    }

    fn observation_space(&self) -> Space {
        let high = vec![4.8, f32::MAX, 0.418, f32::MAX];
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
        Some(500)
    }

    fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) {
        if let Some(seed) = seed {
            self.rng = ChaCha8Rng::seed_from_u64(seed);
        }
        for s in &mut self.s {
            *s = self.rng.random_range(-0.05..0.05);
        }
        self.steps = 0;
        self.write(obs);
    }

    fn step(&mut self, action: Action<'_>, obs: &mut [f32]) -> Step {
        let force = if matches!(action, Action::Discrete(1)) {
            10.0
        } else {
            -10.0
        };
        let [x, x_dot, theta, theta_dot] = self.s;
        let (g, mc, mp, l, tau) = (9.8, 1.0, 0.1, 0.5, 0.02);
        let (cos, sin) = (theta.cos(), theta.sin());
        let temp = (force + mp * l * theta_dot * theta_dot * sin) / (mc + mp);
        let theta_acc = (g * sin - cos * temp) / (l * (4.0 / 3.0 - mp * cos * cos / (mc + mp)));
        let x_acc = temp - mp * l * theta_acc * cos / (mc + mp);
        self.s = [
            x + tau * x_dot,
            x_dot + tau * x_acc,
            theta + tau * theta_dot,
            theta_dot + tau * theta_acc,
        ];
        self.steps += 1;
        self.write(obs);
        let terminated = self.s[0].abs() > 2.4 || self.s[2].abs() > 12.0 * 2.0 * std::f64::consts::PI / 360.0;
        Step {
            reward: 1.0,
            terminated,
            truncated: !terminated && self.steps >= 500,
        }
    }
}
