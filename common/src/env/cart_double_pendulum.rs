//! `CartDoublePendulum-v0`: a cart on a rail, driven by a horizontal force, carrying two links hinged in
//! series (seed 002's Isaac Lab robot, here in plain Rust). Physics at 120 Hz with RK4, control at 60 Hz
//! (the force is held for two physics steps: Isaac Lab's 16.67 ms control step).
//!
//! # Equations of motion
//!
//! Generalised coordinates `q = (x, φ1, φ2)`: the cart's position and the links' *absolute* angles from
//! the upward vertical (0 = upright, positive leans towards +x). Link `i` has mass `m_i`, length `l_i`,
//! its centre of mass at `c_i = l_i / 2` and moment of inertia `I_i = m_i l_i² / 12` about it (uniform
//! rods); the cart has mass `M`, gravity is `g`. The centres of mass are at
//!
//! ```text
//! p1 = (x + c1 sin φ1,            c1 cos φ1)
//! p2 = (x + l1 sin φ1 + c2 sin φ2, l1 cos φ1 + c2 cos φ2)
//! ```
//!
//! so the Lagrangian `L = T − V` has
//!
//! ```text
//! T = ½ M ẋ² + ½ m1 |ṗ1|² + ½ I1 φ̇1² + ½ m2 |ṗ2|² + ½ I2 φ̇2²  =  ½ q̇ᵀ D(q) q̇
//! V = g (m1 c1 + m2 l1) cos φ1 + g m2 c2 cos φ2
//! ```
//!
//! with the symmetric mass matrix (`a = m1 c1 + m2 l1`, `b = m2 c2`, `k = m2 l1 c2`)
//!
//! ```text
//! D11 = M + m1 + m2      D12 = a cos φ1                 D13 = b cos φ2
//! D22 = m1 c1² + I1 + m2 l1²   D23 = k cos(φ1 − φ2)     D33 = m2 c2² + I2
//! ```
//!
//! Lagrange's equations `d/dt ∂L/∂q̇ − ∂L/∂q = Q` give `D(q) q̈ = Q − h(q, q̇) − G(q)` with the
//! centrifugal terms and gravity
//!
//! ```text
//! h = ( −a sin φ1 φ̇1² − b sin φ2 φ̇2²,   k sin(φ1 − φ2) φ̇2²,   −k sin(φ1 − φ2) φ̇1² )
//! G = ( 0,   −g a sin φ1,   −g b sin φ2 )
//! ```
//!
//! and the generalised forces of the push `F`, the cart's viscous friction `μ_c`, and the joints'
//! viscous damping `β1` (cart–link 1, on `φ̇1`) and `β2` (link 1–link 2, on `φ̇2 − φ̇1`):
//!
//! ```text
//! Q = ( F − μ_c ẋ,   −β1 φ̇1 + β2 (φ̇2 − φ̇1),   −β2 (φ̇2 − φ̇1) )
//! ```
//!
//! `D` is positive definite, and the 3×3 system is solved in closed form (cofactors) each evaluation.
//! With `F = μ_c = β = 0` the energy `T + V` is conserved (a test checks RK4's drift).
//!
//! # The task
//!
//! - Observation (8 floats): `x, ẋ, sin θ1, cos θ1, sin θ2, cos θ2, θ̇1, θ̇2` with the *joint* angles
//!   `θ1 = φ1`, `θ2 = φ2 − φ1` (what the robot's encoders read), plus Gaussian sensor noise when
//!   randomised.
//! - Action: one float in [−1, 1] (clipped), the force `F = force_scale · a`.
//! - Reward per control step: `alive_bonus + up_weight (cos φ1 + cos φ2) − cart_vel_weight ẋ² − ang_vel_weight
//!   (φ̇1² + φ̇2²) − action_weight a² − jerk_weight (a − a_prev)²`, plus `termination_reward` on a
//!   terminal step: the upright links are rewarded, fast or jerky motion is not ("smooth motion").
//!   Hanging costs `2 up_weight` a step, so `swing_up` needs `alive_bonus >= 2 up_weight`, or leaving
//!   the rail at once is the best it can do (seed 000's "terminal states that teach dying early").
//! - `balance` starts near upright (every angle and velocity uniform in ±`init_noise`) and terminates
//!   when a link's absolute angle leaves ±`fall_angle`; `swing_up` starts hanging down (φ = π ± noise).
//!   Both terminate when the cart leaves the rail (|x| > `x_limit`) and are truncated at
//!   `episode_steps` control steps.
//! - Domain randomisation (off by default): per episode, the cart and link masses, the link lengths and
//!   the friction and damping are scaled by factors drawn uniformly from their ranges, and the
//!   sensor noise's standard deviation from [0, `sensor_noise`].

use std::f64::consts::PI;

use super::numpy_rng::NumpyRng;
use super::scene::{Rgb, Scene, Shape};
use super::{Action, Env, Space, Step};
use crate::state::StateError;

/// Control steps per second (Isaac Lab's 60 Hz) and physics steps per control step (120 Hz).
pub const CONTROL_HZ: f64 = 60.0;
pub const SUBSTEPS: usize = 2;
const OBS_LEN: usize = 8;

/// Which task an episode poses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, bincode::Encode, bincode::Decode)]
pub enum Task {
    /// Start near upright and keep both links there.
    Balance,
    /// Start hanging down, swing both links up and hold them.
    SwingUp,
}

impl Task {
    pub const NAMES: &'static [&'static str] = &["balance", "swing_up"];

    pub fn parse(name: &str) -> Option<Task> {
        match name {
            "balance" => Some(Task::Balance),
            "swing_up" => Some(Task::SwingUp),
            _ => None,
        }
    }
}

/// The physical constants of one episode (before or after randomisation).
#[derive(Debug, Clone, Copy, PartialEq, bincode::Encode, bincode::Decode)]
pub struct Physics {
    pub cart_mass: f64,
    pub masses: [f64; 2],
    pub lengths: [f64; 2],
    pub gravity: f64,
    /// Viscous friction of the cart on the rail, N·s/m.
    pub cart_friction: f64,
    /// Viscous damping of the two joints, N·m·s/rad.
    pub joint_damping: [f64; 2],
}

/// Everything the `[double_pendulum]` config section sets (`Config::env_params`).
#[derive(Debug, Clone, PartialEq, bincode::Encode, bincode::Decode)]
pub struct DoublePendulumParams {
    pub task: Task,
    pub physics: Physics,
    /// Newtons for an action of 1.
    pub force_scale: f64,
    /// The rail's half length, m.
    pub x_limit: f64,
    /// `balance`: a link further than this from upright (rad) ends the episode.
    pub fall_angle: f64,
    /// Half width of the uniform start perturbation of every angle (rad) and velocity.
    pub init_noise: f64,
    pub episode_steps: usize,
    /// Added to every step's reward: with it at least `2 up_weight`, a step is never worth less than
    /// ending the episode, which `swing_up` (hanging costs `-2 up_weight` a step) needs.
    pub alive_bonus: f64,
    pub up_weight: f64,
    pub cart_vel_weight: f64,
    pub ang_vel_weight: f64,
    pub action_weight: f64,
    pub jerk_weight: f64,
    pub termination_reward: f64,
    /// Domain randomisation: on or off, and the ranges of the per-episode scale factors.
    pub randomize: bool,
    pub mass_range: [f64; 2],
    pub length_range: [f64; 2],
    pub friction_range: [f64; 2],
    /// Largest standard deviation of the observation noise (drawn per episode from [0, this]).
    pub sensor_noise: f64,
}

impl Default for DoublePendulumParams {
    fn default() -> Self {
        DoublePendulumParams {
            task: Task::Balance,
            physics: Physics {
                cart_mass: 1.0,
                masses: [0.25, 0.25],
                lengths: [0.5, 0.5],
                gravity: 9.81,
                cart_friction: 0.1,
                joint_damping: [0.005, 0.005],
            },
            force_scale: 20.0,
            x_limit: 2.4,
            fall_angle: 0.6,
            init_noise: 0.05,
            episode_steps: 500,
            alive_bonus: 0.0,
            up_weight: 1.0,
            cart_vel_weight: 0.01,
            ang_vel_weight: 0.005,
            action_weight: 0.001,
            jerk_weight: 0.01,
            termination_reward: -10.0,
            randomize: false,
            mass_range: [0.8, 1.2],
            length_range: [0.9, 1.1],
            friction_range: [0.5, 1.5],
            sensor_noise: 0.0,
        }
    }
}

impl DoublePendulumParams {
    /// What is wrong with these parameters, naming the field, if anything.
    pub fn check(&self) -> Result<(), (&'static str, String)> {
        let p = &self.physics;
        let positive = [
            ("cart_mass", p.cart_mass),
            ("masses", p.masses[0].min(p.masses[1])),
            ("lengths", p.lengths[0].min(p.lengths[1])),
        ];
        for (field, v) in positive {
            if !(v > 0.0 && v.is_finite()) {
                return Err((field, format!("{v}: must be positive")));
            }
        }
        for (field, [lo, hi]) in [
            ("mass_range", self.mass_range),
            ("length_range", self.length_range),
            ("friction_range", self.friction_range),
        ] {
            if !(lo > 0.0 && lo <= hi && hi.is_finite()) {
                return Err((field, format!("[{lo}, {hi}]: expected 0 < low <= high")));
            }
        }
        Ok(())
    }
}

/// The full state: `[x, φ1, φ2, ẋ, φ̇1, φ̇2]`.
type State = [f64; 6];

/// The cart double pendulum; see the module.
#[derive(Debug, Clone, bincode::Encode, bincode::Decode)]
pub struct CartDoublePendulum {
    params: DoublePendulumParams,
    /// This episode's physics (randomised or the parameters').
    physics: Physics,
    noise_std: f64,
    state: State,
    last_action: f64,
    rng: Option<NumpyRng>,
    elapsed: usize,
}

impl CartDoublePendulum {
    pub const ID: &'static str = "CartDoublePendulum-v0";

    /// An env of `params` (check them first: [`DoublePendulumParams::check`]).
    pub fn new(params: DoublePendulumParams) -> CartDoublePendulum {
        CartDoublePendulum {
            physics: params.physics,
            params,
            noise_std: 0.0,
            state: [0.0; 6],
            last_action: 0.0,
            rng: None,
            elapsed: 0,
        }
    }

    /// Put the system in `state` (`[x, φ1, φ2, ẋ, φ̇1, φ̇2]`) with `physics`, as if an episode started
    /// there: for tests and tools.
    pub fn set_state(&mut self, state: [f64; 6], physics: Physics) {
        (self.state, self.physics, self.elapsed, self.last_action) = (state, physics, 0, 0.0);
    }

    pub fn state(&self) -> [f64; 6] {
        self.state
    }

    /// The kinetic plus potential energy of the current state.
    pub fn energy(&self) -> f64 {
        energy(&self.physics, &self.state)
    }

    /// Advance the physics by one step of `dt` seconds under the force `force`, with RK4.
    pub fn integrate(&mut self, force: f64, dt: f64) {
        let p = &self.physics;
        let s = self.state;
        let k1 = derivative(p, &s, force);
        let k2 = derivative(p, &axpy(&s, dt / 2.0, &k1), force);
        let k3 = derivative(p, &axpy(&s, dt / 2.0, &k2), force);
        let k4 = derivative(p, &axpy(&s, dt, &k3), force);
        for i in 0..6 {
            self.state[i] = s[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
    }

    fn write_obs(&mut self, obs: &mut [f32]) {
        let [x, p1, p2, xd, p1d, p2d] = self.state;
        let (t2, t2d) = (p2 - p1, p2d - p1d);
        let mut o = [x, xd, p1.sin(), p1.cos(), t2.sin(), t2.cos(), p1d, t2d];
        if self.noise_std > 0.0 {
            let rng = self.rng.get_or_insert_with(NumpyRng::from_entropy);
            for v in &mut o {
                *v += self.noise_std * gaussian(rng);
            }
        }
        for (out, v) in obs[..OBS_LEN].iter_mut().zip(o) {
            *out = v as f32;
        }
    }

    /// One control step with the action `a` (clipped to [−1, 1]; NaN counts as 0).
    pub fn step_force(&mut self, a: f32, obs: &mut [f32]) -> Step {
        let a = if a.is_nan() {
            0.0
        } else {
            a.clamp(-1.0, 1.0) as f64
        };
        let dt = 1.0 / (CONTROL_HZ * SUBSTEPS as f64);
        for _ in 0..SUBSTEPS {
            self.integrate(self.params.force_scale * a, dt);
        }
        self.elapsed += 1;
        let p = &self.params;
        let [x, p1, p2, xd, p1d, p2d] = self.state;
        let fallen = |phi: f64| wrap(phi).abs() > p.fall_angle;
        let terminated = x.abs() > p.x_limit || (p.task == Task::Balance && (fallen(p1) || fallen(p2)));
        let jerk = a - self.last_action;
        let mut reward = p.alive_bonus + p.up_weight * (p1.cos() + p2.cos())
            - p.cart_vel_weight * xd * xd
            - p.ang_vel_weight * (p1d * p1d + p2d * p2d)
            - p.action_weight * a * a
            - p.jerk_weight * jerk * jerk;
        if terminated {
            reward += p.termination_reward;
        }
        let truncated = !terminated && self.elapsed >= p.episode_steps;
        self.last_action = a;
        self.write_obs(obs);
        Step {
            reward,
            terminated,
            truncated,
        }
    }

    /// This episode's physics: the parameters', or scaled by factors drawn from their ranges.
    fn draw_physics(&mut self) {
        let p = &self.params;
        let mut physics = p.physics;
        self.noise_std = 0.0;
        if p.randomize {
            let rng = self.rng.get_or_insert_with(NumpyRng::from_entropy);
            let mut draw = |[lo, hi]: [f64; 2]| rng.uniform(lo, hi);
            physics.cart_mass *= draw(p.mass_range);
            for i in 0..2 {
                physics.masses[i] *= draw(p.mass_range);
                physics.lengths[i] *= draw(p.length_range);
            }
            let friction = draw(p.friction_range);
            physics.cart_friction *= friction;
            physics.joint_damping = physics.joint_damping.map(|d| d * friction);
            self.noise_std = draw([0.0, p.sensor_noise]);
        }
        self.physics = physics;
    }
}

/// `φ` wrapped into [−π, π).
fn wrap(phi: f64) -> f64 {
    (phi + PI).rem_euclid(2.0 * PI) - PI
}

/// A standard normal draw (Box–Muller on two uniforms).
fn gaussian(rng: &mut NumpyRng) -> f64 {
    let u1 = 1.0 - rng.uniform(0.0, 1.0); // in (0, 1]
    let u2 = rng.uniform(0.0, 1.0);
    (-2.0 * u1.ln()).sqrt() * (2.0 * PI * u2).cos()
}

fn axpy(s: &State, h: f64, k: &State) -> State {
    std::array::from_fn(|i| s[i] + h * k[i])
}

/// The mass matrix `D(q)` of the module's equations, and the link constants `a`, `b`, `k`.
fn mass_matrix(p: &Physics, phi1: f64, phi2: f64) -> ([[f64; 3]; 3], f64, f64, f64) {
    let [m1, m2] = p.masses;
    let [l1, l2] = p.lengths;
    let (c1, c2) = (l1 / 2.0, l2 / 2.0);
    let (i1, i2) = (m1 * l1 * l1 / 12.0, m2 * l2 * l2 / 12.0);
    let (a, b, k) = (m1 * c1 + m2 * l1, m2 * c2, m2 * l1 * c2);
    let d12 = a * phi1.cos();
    let d13 = b * phi2.cos();
    let d23 = k * (phi1 - phi2).cos();
    let d = [
        [p.cart_mass + m1 + m2, d12, d13],
        [d12, m1 * c1 * c1 + i1 + m2 * l1 * l1, d23],
        [d13, d23, m2 * c2 * c2 + i2],
    ];
    (d, a, b, k)
}

/// `ṡ` for the state `s` under the force `force`.
fn derivative(p: &Physics, s: &State, force: f64) -> State {
    let [_, p1, p2, xd, p1d, p2d] = *s;
    let (d, a, b, k) = mass_matrix(p, p1, p2);
    let g = p.gravity;
    let s12 = (p1 - p2).sin();
    let h = [
        -a * p1.sin() * p1d * p1d - b * p2.sin() * p2d * p2d,
        k * s12 * p2d * p2d,
        -k * s12 * p1d * p1d,
    ];
    let grav = [0.0, -g * a * p1.sin(), -g * b * p2.sin()];
    let [b1, b2] = p.joint_damping;
    let q = [
        force - p.cart_friction * xd,
        -b1 * p1d + b2 * (p2d - p1d),
        -b2 * (p2d - p1d),
    ];
    let rhs: [f64; 3] = std::array::from_fn(|i| q[i] - h[i] - grav[i]);
    let acc = solve3(&d, &rhs);
    [xd, p1d, p2d, acc[0], acc[1], acc[2]]
}

/// `D⁻¹ r` for a symmetric positive definite 3×3 `D`, by cofactors.
fn solve3(d: &[[f64; 3]; 3], r: &[f64; 3]) -> [f64; 3] {
    let c00 = d[1][1] * d[2][2] - d[1][2] * d[2][1];
    let c01 = d[1][2] * d[2][0] - d[1][0] * d[2][2];
    let c02 = d[1][0] * d[2][1] - d[1][1] * d[2][0];
    let c11 = d[0][0] * d[2][2] - d[0][2] * d[2][0];
    let c12 = d[0][1] * d[2][0] - d[0][0] * d[2][1];
    let c22 = d[0][0] * d[1][1] - d[0][1] * d[1][0];
    let det = d[0][0] * c00 + d[0][1] * c01 + d[0][2] * c02;
    // The inverse is the transposed cofactor matrix over det; D is symmetric, so is it.
    [
        (c00 * r[0] + c01 * r[1] + c02 * r[2]) / det,
        (c01 * r[0] + c11 * r[1] + c12 * r[2]) / det,
        (c02 * r[0] + c12 * r[1] + c22 * r[2]) / det,
    ]
}

/// `T + V` of the state `s` (the module's expressions).
fn energy(p: &Physics, s: &State) -> f64 {
    let [_, p1, p2, xd, p1d, p2d] = *s;
    let (d, a, b, _) = mass_matrix(p, p1, p2);
    let v = [xd, p1d, p2d];
    let mut t = 0.0;
    for i in 0..3 {
        for j in 0..3 {
            t += 0.5 * v[i] * d[i][j] * v[j];
        }
    }
    t + p.gravity * (a * p1.cos() + b * p2.cos())
}

impl Env for CartDoublePendulum {
    fn id(&self) -> &'static str {
        Self::ID
    }

    fn observation_space(&self) -> Space {
        let inf = f32::INFINITY;
        let high = vec![inf, inf, 1.0, 1.0, 1.0, 1.0, inf, inf];
        Space::Box {
            low: high.iter().map(|h| -h).collect(),
            high,
            shape: vec![OBS_LEN],
        }
    }

    fn action_space(&self) -> Space {
        Space::Box {
            low: vec![-1.0],
            high: vec![1.0],
            shape: vec![1],
        }
    }

    fn max_episode_steps(&self) -> Option<usize> {
        Some(self.params.episode_steps)
    }

    fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) {
        super::seeded(&mut self.rng, seed);
        self.draw_physics();
        let n = self.params.init_noise;
        let rng = self.rng.get_or_insert_with(NumpyRng::from_entropy);
        let mut s: State = std::array::from_fn(|_| rng.uniform(-n, n));
        s[0] = 0.0; // the cart starts at the rail's centre
        if self.params.task == Task::SwingUp {
            s[1] += PI;
            s[2] += PI;
        }
        (self.state, self.elapsed, self.last_action) = (s, 0, 0.0);
        self.write_obs(obs);
    }

    fn step(&mut self, action: Action<'_>, obs: &mut [f32]) -> Step {
        match action {
            Action::Continuous([a]) => self.step_force(*a, obs),
            other => panic!("{} takes a Box action of length 1, got {other:?}", Self::ID),
        }
    }

    fn scene(&self) -> Option<Scene> {
        let [x, p1, p2, ..] = self.state;
        let [l1, l2] = self.physics.lengths;
        let lim = self.params.x_limit;
        let reach = l1 + l2;
        let mut s = Scene::new((-lim - reach, lim + reach), (-reach - 0.3, reach + 0.7));
        s.fps = CONTROL_HZ as u32;
        s.push(Shape::Line {
            from: (-lim, 0.0),
            to: (lim, 0.0),
            width: 0.01,
            color: Rgb::BLACK,
        });
        s.push(Shape::Rect {
            min: (x - 0.15, -0.07),
            max: (x + 0.15, 0.07),
            fill: Rgb::BLACK,
        });
        let joint = (x + l1 * p1.sin(), l1 * p1.cos());
        let tip = (joint.0 + l2 * p2.sin(), joint.1 + l2 * p2.cos());
        for (from, to, color) in [
            ((x, 0.0), joint, Rgb(202, 152, 101)),
            (joint, tip, Rgb(101, 152, 202)),
        ] {
            s.push(Shape::Line {
                from,
                to,
                width: 0.05,
                color,
            });
        }
        for center in [(x, 0.0), joint] {
            s.push(Shape::Circle {
                center,
                radius: 0.03,
                fill: Rgb(129, 132, 203),
            });
        }
        s.caption = format!(
            "x {x:+.2}  force {:+.2}",
            self.last_action * self.params.force_scale
        );
        Some(s)
    }

    fn save_state(&self, out: &mut Vec<u8>) {
        crate::state::append(self, out);
    }

    fn load_state(&mut self, bytes: &[u8]) -> Result<(), StateError> {
        let saved: CartDoublePendulum = crate::state::read(Self::ID, bytes)?;
        if saved.params != self.params {
            return Err(StateError {
                into: Self::ID.into(),
                reason: "it was saved with other [double_pendulum] parameters".into(),
            });
        }
        *self = saved;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// No force, friction or damping: only the conservative forces act.
    fn frictionless() -> Physics {
        Physics {
            cart_friction: 0.0,
            joint_damping: [0.0, 0.0],
            ..DoublePendulumParams::default().physics
        }
    }

    /// The largest relative energy error over 10 s of a violent free motion (both links falling from
    /// 90° and 60° off upright, with speed: up to ~25 rad/s), integrated with `substeps` RK4 steps per
    /// physics step of the env.
    fn drift(substeps: usize, physics: Physics) -> f64 {
        let mut env = CartDoublePendulum::new(DoublePendulumParams::default());
        env.set_state([0.0, PI / 2.0, -PI / 3.0, 0.5, 2.0, -1.0], physics);
        let e0 = env.energy();
        let dt = 1.0 / (CONTROL_HZ * SUBSTEPS as f64) / substeps as f64;
        let mut worst = 0.0f64;
        for _ in 0..(10.0 / dt).round() as usize {
            env.integrate(0.0, dt);
            worst = worst.max(((env.energy() - e0) / e0).abs());
        }
        worst
    }

    #[test]
    fn energy_is_conserved_without_force_or_friction() {
        // RK4's global error is O(h^4), so the energy error of equations that conserve energy shrinks
        // ~16x per halving of the step; equations that do not would converge to a drift that stays.
        // Measured: 4.5e-3 at the env's 120 Hz (this motion is violent: 0.2 rad per step), 7.5e-5 at
        // 240 Hz, 6.3e-6 at 480 Hz, 2.5e-7 at 960 Hz.
        let d = [1, 2, 4, 8].map(|n| drift(n, frictionless()));
        assert!(d[0] < 1e-2, "relative energy drift at 120 Hz: {:e}", d[0]);
        assert!(d[3] < 1e-6, "relative energy drift at 960 Hz: {:e}", d[3]);
        for w in d.windows(2) {
            assert!(
                w[1] < w[0] / 8.0,
                "halving the step must shrink the drift ~16x: {d:?}"
            );
        }
        // And the check can fail: friction and damping take energy out.
        assert!(drift(8, DoublePendulumParams::default().physics) > 1e-2);
    }

    #[test]
    fn a_massless_second_link_leaves_the_first_a_single_pendulum() {
        // A very heavy cart (it stays put) and a second link of negligible mass: link 1 is a uniform
        // rod of length l hanging from a fixed pivot, period 2π √(I_pivot / (m g c)) = 2π √(2l / 3g).
        let mut physics = frictionless();
        physics.cart_mass = 1e9;
        physics.masses[1] = 1e-9;
        let l = physics.lengths[0];
        let expected = 2.0 * PI * (2.0 * l / (3.0 * physics.gravity)).sqrt();
        let mut env = CartDoublePendulum::new(DoublePendulumParams::default());
        // Hanging down (φ1 = π) with a small swing of 0.01 rad.
        env.set_state([0.0, PI + 0.01, PI, 0.0, 0.0, 0.0], physics);
        let dt = 1e-4;
        let (mut t, mut crossings) = (0.0, Vec::new());
        let mut prev = env.state()[1] - PI;
        while crossings.len() < 5 {
            env.integrate(0.0, dt);
            t += dt;
            let now = env.state()[1] - PI;
            if prev > 0.0 && now <= 0.0 {
                // interpolate the downward crossing
                crossings.push(t - dt * now / (now - prev));
            }
            prev = now;
        }
        let period = (crossings[4] - crossings[0]) / 4.0;
        assert!(
            ((period - expected) / expected).abs() < 1e-3,
            "period {period} s, expected {expected} s"
        );
    }

    #[test]
    fn episodes_are_deterministic_from_a_seed_and_resume_from_saved_state() {
        let params = DoublePendulumParams {
            randomize: true,
            sensor_noise: 0.01,
            ..DoublePendulumParams::default()
        };
        let trace = |env: &mut CartDoublePendulum, steps: usize| -> Vec<f32> {
            let mut obs = [0.0f32; OBS_LEN];
            let mut out = Vec::new();
            for t in 0..steps {
                let a = ((t as f32) * 0.37).sin();
                let step = env.step(Action::Continuous(&[a]), &mut obs);
                out.extend_from_slice(&obs);
                out.push(step.reward as f32);
            }
            out
        };
        let mut obs = [0.0f32; OBS_LEN];
        let mut a = CartDoublePendulum::new(params.clone());
        let mut b = CartDoublePendulum::new(params.clone());
        a.reset(Some(3), &mut obs);
        b.reset(Some(3), &mut obs);
        assert_eq!(trace(&mut a, 50), trace(&mut b, 50));
        let mut saved = Vec::new();
        a.save_state(&mut saved);
        let rest = trace(&mut a, 50);
        let mut c = CartDoublePendulum::new(params.clone());
        c.load_state(&saved).unwrap();
        assert_eq!(trace(&mut c, 50), rest);
        // Another seed, another episode; other parameters refuse the state.
        b.reset(Some(4), &mut obs);
        assert_ne!(trace(&mut b, 5), trace(&mut c, 5));
        let mut other = CartDoublePendulum::new(DoublePendulumParams::default());
        let e = other.load_state(&saved).unwrap_err();
        assert!(e.reason.contains("[double_pendulum]"), "{e}");
    }

    #[test]
    fn balance_ends_when_a_link_falls_and_swing_up_starts_hanging() {
        let mut obs = [0.0f32; OBS_LEN];
        let mut env = CartDoublePendulum::new(DoublePendulumParams::default());
        env.reset(Some(1), &mut obs);
        assert!(obs[3] > 0.99 && obs[5] > 0.99, "starts upright: {obs:?}");
        let mut steps = 0;
        loop {
            steps += 1;
            let s = env.step(Action::Continuous(&[0.0]), &mut obs);
            if s.terminated {
                assert!(s.reward < 0.0, "the fall costs termination_reward");
                break;
            }
            assert!(!s.truncated && steps < 500, "an unactuated double pendulum falls");
        }
        let mut swing = CartDoublePendulum::new(DoublePendulumParams {
            task: Task::SwingUp,
            ..DoublePendulumParams::default()
        });
        swing.reset(Some(1), &mut obs);
        assert!(
            obs[3] < -0.99 && obs[5] > 0.99,
            "link 1 hangs down, joint 2 straight: {obs:?}"
        );
        let s = swing.step(Action::Continuous(&[0.0]), &mut obs);
        assert!(
            !s.terminated && s.reward < -1.9,
            "hanging costs about -2 per step: {}",
            s.reward
        );
        // With the alive bonus the swing-up config sets, hanging on is worth about 0 a step, more
        // than ending the episode (termination_reward).
        let mut bonus = CartDoublePendulum::new(DoublePendulumParams {
            task: Task::SwingUp,
            alive_bonus: 2.0,
            ..DoublePendulumParams::default()
        });
        bonus.reset(Some(1), &mut obs);
        let b = bonus.step(Action::Continuous(&[0.0]), &mut obs);
        assert!(
            (b.reward - (s.reward + 2.0)).abs() < 1e-12,
            "{} vs {}",
            b.reward,
            s.reward
        );
    }
}
