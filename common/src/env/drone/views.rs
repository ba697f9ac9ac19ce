//! The two single-agent views of a [`DroneSwarm`]: distributed (shared 5-action policy, one drone's
//! observation) and centralized (5^N joint actions on the global state).

use super::world::{DroneSwarm, NUM_ACTIONS};
use super::{DroneError, DroneParams, JointReward};
use crate::env::{Action, Env, Space, Step};

fn image_space(c: usize, w: usize) -> Space {
    Space::Box {
        low: vec![0.0; c * w * w],
        high: vec![1.0; c * w * w],
        shape: vec![c, w, w],
    }
}

/// Distributed view, turn by turn: the observation is that of the drone whose turn it is, the action
/// moves it, the reward is its reward. The next observation is the *next* mover's: with a shared
/// reward and a shared network, `r + γ max_a Q(o_next_mover, a)` is the Bellman target of the team, and
/// every drone's transitions land in one replay. With one drone this is the single-drone scenario.
#[derive(Debug, Clone)]
pub struct Distributed {
    world: DroneSwarm,
    actions: Vec<usize>,
    rewards: Vec<f64>,
}

impl Distributed {
    pub const ID: &'static str = "Drone-v0";

    pub fn new(params: DroneParams) -> Result<Distributed, DroneError> {
        if params.simultaneous && params.drones > 1 {
            return Err(DroneError::SimultaneousNeedsMultiAgent);
        }
        let n = params.drones;
        Ok(Distributed {
            world: DroneSwarm::new(params)?,
            actions: vec![0; n],
            rewards: vec![0.0; n],
        })
    }

    pub fn world(&self) -> &DroneSwarm {
        &self.world
    }
}

impl Env for Distributed {
    fn save_state(&self, out: &mut Vec<u8>) {
        self.world.save_state(out);
    }

    fn load_state(&mut self, bytes: &[u8]) -> Result<(), crate::state::StateError> {
        self.world.load_state(Self::ID, bytes)
    }

    fn id(&self) -> &'static str {
        Self::ID
    }
    fn scene(&self) -> Option<crate::env::scene::Scene> {
        Some(self.world.scene())
    }
    fn success(&self) -> Option<bool> {
        Some(self.world.success())
    }
    fn observation_space(&self) -> Space {
        image_space(DroneSwarm::OBS_CHANNELS, self.world.grid())
    }
    fn action_space(&self) -> Space {
        Space::Discrete(NUM_ACTIONS)
    }
    fn max_episode_steps(&self) -> Option<usize> {
        Some(self.world.params().episode_steps)
    }
    fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) {
        self.world.reset(seed);
        self.world.observe(self.world.movers().start, obs);
    }
    fn step(&mut self, action: Action<'_>, obs: &mut [f32]) -> Step {
        let mover = self.world.movers().start;
        // An action outside 0..5 (the trait cannot refuse it; VecEnv checks spaces first) stands still.
        self.actions[mover] = match action {
            Action::Discrete(a) if a < NUM_ACTIONS => a,
            _ => 0,
        };
        let step = self
            .world
            .step(&self.actions, &mut self.rewards)
            .unwrap_or(super::SwarmStep {
                truncated: true,
                success: false,
            });
        self.world.observe(self.world.movers().start, obs);
        Step {
            reward: self.rewards[mover],
            terminated: false,
            truncated: step.truncated,
        }
    }
}

/// Joint action `a = Σ_i a_i · 5^i` (drone 0 is the least significant digit).
pub fn encode_joint_action(per_drone: &[usize]) -> usize {
    per_drone.iter().rev().fold(0, |acc, &a| acc * NUM_ACTIONS + a)
}

/// The inverse of [`encode_joint_action`], into `out` (one action per drone).
pub fn decode_joint_action(mut joint: usize, out: &mut [usize]) {
    for a in out.iter_mut() {
        *a = joint % NUM_ACTIONS;
        joint /= NUM_ACTIONS;
    }
}

/// Centralized view: one policy over the 5^N joint actions, on the global state; the reward is the mean
/// (default) or min of the drones' rewards. In turn mode only the mover's part of the joint action
/// takes effect, as in the world itself; with `simultaneous` every drone moves.
#[derive(Debug, Clone)]
pub struct Centralized {
    world: DroneSwarm,
    actions: Vec<usize>,
    rewards: Vec<f64>,
    n_joint: usize,
}

impl Centralized {
    pub const ID: &'static str = "DroneCentralized-v0";

    pub fn new(params: DroneParams) -> Result<Centralized, DroneError> {
        let n = params.drones;
        let joint = (NUM_ACTIONS as u128).checked_pow(n as u32).unwrap_or(u128::MAX);
        if joint > params.max_joint_actions as u128 {
            return Err(DroneError::JointActionsTooMany {
                drones: n,
                actions: joint,
                limit: params.max_joint_actions,
            });
        }
        Ok(Centralized {
            world: DroneSwarm::new(params)?,
            actions: vec![0; n],
            rewards: vec![0.0; n],
            n_joint: joint as usize,
        })
    }

    pub fn world(&self) -> &DroneSwarm {
        &self.world
    }

    /// The joint reward of per-drone rewards.
    pub fn joint_reward(how: JointReward, rewards: &[f64]) -> f64 {
        match how {
            JointReward::Mean => rewards.iter().sum::<f64>() / rewards.len().max(1) as f64,
            JointReward::Min => rewards.iter().copied().fold(f64::INFINITY, f64::min),
        }
    }
}

impl Env for Centralized {
    fn save_state(&self, out: &mut Vec<u8>) {
        self.world.save_state(out);
    }

    fn load_state(&mut self, bytes: &[u8]) -> Result<(), crate::state::StateError> {
        self.world.load_state(Self::ID, bytes)
    }

    fn id(&self) -> &'static str {
        Self::ID
    }
    fn scene(&self) -> Option<crate::env::scene::Scene> {
        Some(self.world.scene())
    }
    fn success(&self) -> Option<bool> {
        Some(self.world.success())
    }
    fn observation_space(&self) -> Space {
        image_space(self.world.state_channels(), self.world.grid())
    }
    fn action_space(&self) -> Space {
        Space::Discrete(self.n_joint)
    }
    fn max_episode_steps(&self) -> Option<usize> {
        Some(self.world.params().episode_steps)
    }
    fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) {
        self.world.reset(seed);
        self.world.state(obs);
    }
    fn step(&mut self, action: Action<'_>, obs: &mut [f32]) -> Step {
        let joint = match action {
            Action::Discrete(a) if a < self.n_joint => a,
            _ => 0,
        };
        decode_joint_action(joint, &mut self.actions);
        let step = self
            .world
            .step(&self.actions, &mut self.rewards)
            .unwrap_or(super::SwarmStep {
                truncated: true,
                success: false,
            });
        self.world.state(obs);
        Step {
            reward: Self::joint_reward(self.world.params().joint_reward, &self.rewards),
            terminated: false,
            truncated: step.truncated,
        }
    }
}
