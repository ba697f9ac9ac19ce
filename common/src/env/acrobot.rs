//! `Acrobot-v1`, transcribed from Gymnasium 1.x `classic_control/acrobot.py` ("book" dynamics, no
//! torque noise).
//!
//! Two float-width details make it bit-identical: the reset state is `float32` (so the first
//! observation's cos/sin are NumPy's float32 kernels), while after the first step the state is the
//! `float64` result of `rk4`. The integrator runs in `f64` with NumPy's element-wise order; the
//! `x ** 2` of NumPy scalars are library `pow` calls (see [`numpy_math`](super::numpy_math)).

use std::f64::consts::PI;

use super::numpy_math::{cos_f32, sin_f32, square_f64};
use super::numpy_rng::NumpyRng;
use super::{Action, Env, Space, Step};

const DT: f64 = 0.2;
const LINK_LENGTH_1: f64 = 1.0;
const LINK_MASS_1: f64 = 1.0;
const LINK_MASS_2: f64 = 1.0;
const LINK_COM_POS_1: f64 = 0.5;
const LINK_COM_POS_2: f64 = 0.5;
const LINK_MOI: f64 = 1.0;
const MAX_VEL_1: f64 = 4.0 * PI;
const MAX_VEL_2: f64 = 9.0 * PI;
const AVAIL_TORQUE: [f64; 3] = [-1.0, 0.0, 1.0];
const MAX_EPISODE_STEPS: usize = 500;

/// Swing the tip above the bar: torque -1, 0 or +1 on the joint; -1 reward per step until the tip is
/// more than one link length above the base; truncated at 500 steps.
#[derive(Debug, Clone, bincode::Encode, bincode::Decode)]
pub struct Acrobot {
    state: [f64; 4],
    /// True until the first step: the state then holds `float32` values (Gymnasium's reset casts).
    state_is_f32: bool,
    /// cos and sin of `state[1]` in float64 once stepped (the observation computed them already; the
    /// next rk4 needs them again).
    cos_sin_theta2: (f64, f64),
    rng: Option<NumpyRng>,
    elapsed: usize,
}

impl Default for Acrobot {
    fn default() -> Self {
        Self::new()
    }
}

/// `AcrobotEnv._dsdt` for the state `s` (theta1, theta2, dtheta1, dtheta2) and torque `a`, given
/// `cos(theta2)` and `sin(theta2)` (the caller may already have them).
#[inline(always)]
fn dsdt_with(s: &[f64; 4], a: f64, cos2: f64, sin2: f64) -> [f64; 4] {
    let (m1, m2, l1, lc1, lc2, i1, i2, g) = (
        LINK_MASS_1,
        LINK_MASS_2,
        LINK_LENGTH_1,
        LINK_COM_POS_1,
        LINK_COM_POS_2,
        LINK_MOI,
        LINK_MOI,
        9.8,
    );
    let [theta1, theta2, dtheta1, dtheta2] = *s;
    // Python-float powers of constants (`lc1**2`) are exact squares of 0.5 and 1.0.
    let d1 = m1 * (lc1 * lc1) + m2 * (l1 * l1 + lc2 * lc2 + 2.0 * l1 * lc2 * cos2) + i1 + i2;
    let d2 = m2 * (lc2 * lc2 + l1 * lc2 * cos2) + i2;
    let phi2 = m2 * lc2 * g * (theta1 + theta2 - PI / 2.0).cos();
    let phi1 = -m2 * l1 * lc2 * square_f64(dtheta2) * sin2 - 2.0 * m2 * l1 * lc2 * dtheta2 * dtheta1 * sin2
        + (m1 * lc1 + m2 * l1) * g * (theta1 - PI / 2.0).cos()
        + phi2;
    let ddtheta2 = (a + d2 / d1 * phi1 - m2 * l1 * lc2 * square_f64(dtheta1) * sin2 - phi2)
        / (m2 * (lc2 * lc2) + i2 - square_f64(d2) / d1);
    let ddtheta1 = -(d2 * ddtheta2 + phi1) / d1;
    [dtheta1, dtheta2, ddtheta1, ddtheta2]
}

#[inline(always)]
fn dsdt(s: &[f64; 4], a: f64) -> [f64; 4] {
    dsdt_with(s, a, s[1].cos(), s[1].sin())
}

/// `y + h * k`, element-wise (the torque component stays constant: its derivative is 0).
#[inline(always)]
fn axpy(y: &[f64; 4], h: f64, k: &[f64; 4]) -> [f64; 4] {
    [y[0] + h * k[0], y[1] + h * k[1], y[2] + h * k[2], y[3] + h * k[3]]
}

/// Gymnasium's `rk4(self._dsdt, s_augmented, [0, self.dt])`: one classic Runge-Kutta step;
/// `cos2`, `sin2` are cos and sin of `y0[1]`.
#[inline(always)]
fn rk4(y0: &[f64; 4], a: f64, cos2: f64, sin2: f64) -> [f64; 4] {
    let dt = DT - 0.0;
    let dt2 = dt / 2.0;
    let k1 = dsdt_with(y0, a, cos2, sin2);
    let k2 = dsdt(&axpy(y0, dt2, &k1), a);
    let k3 = dsdt(&axpy(y0, dt2, &k2), a);
    let k4 = dsdt(&axpy(y0, dt, &k3), a);
    let h = dt / 6.0;
    let mut out = [0.0; 4];
    for j in 0..4 {
        out[j] = y0[j] + h * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
    }
    out
}

/// Gymnasium's `wrap`: shift by whole turns into [m, M].
#[inline(always)]
fn wrap(mut x: f64, m: f64, big_m: f64) -> f64 {
    let diff = big_m - m;
    while x > big_m {
        x -= diff;
    }
    while x < m {
        x += diff;
    }
    x
}

/// Gymnasium's `bound`: Python's `min(max(x, m), M)`, which keeps `x` on ties.
#[inline(always)]
fn bound(x: f64, m: f64, big_m: f64) -> f64 {
    let x = if m > x { m } else { x };
    if big_m < x { big_m } else { x }
}

impl Acrobot {
    pub const ID: &'static str = "Acrobot-v1";

    pub fn new() -> Self {
        Acrobot {
            state: [0.0; 4],
            state_is_f32: true,
            cos_sin_theta2: (1.0, 0.0),
            rng: None,
            elapsed: 0,
        }
    }

    /// The reset observation: the state holds float32 values, so NumPy's float32 cos/sin apply.
    fn write_reset_obs(&self, obs: &mut [f32]) {
        let s = self.state.map(|v| v as f32);
        obs[..6].copy_from_slice(&[
            cos_f32(s[0]),
            sin_f32(s[0]),
            cos_f32(s[1]),
            sin_f32(s[1]),
            s[2],
            s[3],
        ]);
    }

    /// One step with the torque index `a` in 0..3.
    #[inline]
    pub fn step_torque(&mut self, a: usize, obs: &mut [f32]) -> Step {
        let torque = AVAIL_TORQUE[a];
        let (cos2, sin2) = if self.state_is_f32 {
            (self.state[1].cos(), self.state[1].sin())
        } else {
            self.cos_sin_theta2
        };
        let mut ns = rk4(&self.state, torque, cos2, sin2);
        ns[0] = wrap(ns[0], -PI, PI);
        ns[1] = wrap(ns[1], -PI, PI);
        ns[2] = bound(ns[2], -MAX_VEL_1, MAX_VEL_1);
        ns[3] = bound(ns[3], -MAX_VEL_2, MAX_VEL_2);
        self.state = ns;
        self.state_is_f32 = false;
        let (cos0, sin0, cos1, sin1) = (ns[0].cos(), ns[0].sin(), ns[1].cos(), ns[1].sin());
        self.cos_sin_theta2 = (cos1, sin1);
        // `_terminal`: -cos(s[0]) - cos(s[1] + s[0]) > 1.0
        let terminated = -cos0 - (ns[1] + ns[0]).cos() > 1.0;
        obs[..6].copy_from_slice(&[
            cos0 as f32,
            sin0 as f32,
            cos1 as f32,
            sin1 as f32,
            ns[2] as f32,
            ns[3] as f32,
        ]);
        self.elapsed += 1;
        Step {
            reward: if terminated { 0.0 } else { -1.0 },
            terminated,
            truncated: self.elapsed >= MAX_EPISODE_STEPS,
        }
    }
}

impl Env for Acrobot {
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
        let high = vec![1.0, 1.0, 1.0, 1.0, MAX_VEL_1 as f32, MAX_VEL_2 as f32];
        Space::Box {
            low: high.iter().map(|h| -h).collect(),
            high,
            shape: vec![6],
        }
    }

    fn action_space(&self) -> Space {
        Space::Discrete(3)
    }

    fn max_episode_steps(&self) -> Option<usize> {
        Some(MAX_EPISODE_STEPS)
    }

    fn reward_threshold(&self) -> Option<f64> {
        Some(-100.0)
    }

    fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) {
        let rng = super::seeded(&mut self.rng, seed);
        let mut s = [0.0f64; 4];
        rng.uniform_fill(-0.1, 0.1, &mut s);
        // `.astype(np.float32)`, kept widened: the first rk4 sees these exact float32 values.
        self.state = s.map(|v| v as f32 as f64);
        self.state_is_f32 = true;
        self.elapsed = 0;
        self.write_reset_obs(obs);
    }

    #[inline]
    fn step(&mut self, action: Action<'_>, obs: &mut [f32]) -> Step {
        match action {
            Action::Discrete(a @ 0..=2) => self.step_torque(a, obs),
            other => panic!("Acrobot-v1 takes Discrete(0, 1 or 2), got {other:?}"),
        }
    }
}
