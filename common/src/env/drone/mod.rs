//! The drone-swarm grid world of the thesis (`shared/seeds/003_…`, chapter 3), as a multi-agent env and
//! two single-agent views over it.
//!
//! - [`DroneParams`]: the world: a W×W grid, Gaussian targets, N drones, reveal radius, rewards, move rule.
//! - [`DroneSwarm`] ([`world`]): the multi-agent core in the style of PettingZoo's parallel API: every drone
//!   has its own observation, action and reward each step, and there is one global state. By default one
//!   drone moves per step, in turn (the thesis); [`DroneParams::simultaneous`] moves all of them at once.
//! - [`Distributed`] and [`Centralized`] ([`views`]): the two ways to learn it, each an [`Env`](super::Env):
//!   *distributed* is one 5-action policy shared by every drone, acting on the observation of the drone
//!   whose turn it is (so a model trained with N drones runs with any other number); *centralized* is one
//!   policy over the 5^N joint actions, acting on the global state, rewarded with the mean (or min) of the
//!   drones' rewards.
//!
//! Actions: 0 Stand, 1 Left (column − 1), 2 Right (column + 1), 3 Down (row + 1), 4 Up (row − 1).
//! A move off the grid leaves the drone where it was and costs [`DroneParams::leave_malus`].
//!
//! Observation of drone i, channel-major `3 × W × W` (the thesis CNN's input): its known map (1 where not
//! yet seen, the real value where seen), a one-hot of its own cell, and the cells of the other drones
//! (all zero with one drone). The global state is `(1 + N) × W × W`: the union of what the drones have
//! seen, then one one-hot channel per drone (the joint action needs to know which drone is which).

pub mod runner;
mod views;
mod world;

#[cfg(test)]
mod tests;

pub use runner::{Row, Runner, View};
pub use views::{Centralized, Distributed, decode_joint_action, encode_joint_action};
pub use world::{DroneSwarm, NUM_ACTIONS, SwarmStep};

/// How the centralized view turns the drones' rewards into one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, bincode::Encode, bincode::Decode)]
pub enum JointReward {
    /// The mean of the per-drone rewards (the thesis's better choice, section 5.2.1).
    Mean,
    /// The smallest per-drone reward.
    Min,
}

/// Everything that defines a drone world. [`DroneParams::default`] is the thesis's single-drone 6×6 world
/// with one target of peak 0.8.
#[derive(Debug, Clone, PartialEq, bincode::Encode, bincode::Decode)]
pub struct DroneParams {
    /// Side of the square grid.
    pub grid: usize,
    pub drones: usize,
    pub targets: usize,
    /// Peak value of target k (`peaks[k]`, the last one repeated if there are more targets), in (0, 1].
    pub peaks: Vec<f64>,
    /// Standard deviation of each target's Gaussian, in cells.
    pub spread: f64,
    /// A drone sees the (2r+1)×(2r+1) window around itself.
    pub reveal_radius: usize,
    /// Steps per episode (then the episode is truncated; it never terminates).
    pub episode_steps: usize,
    /// Reward of success: one drone on a highest target's centre, or all drones on distinct targets.
    pub target_reward: f64,
    /// Instead of `target_reward` on success, every drone earns the real value of its cell each step.
    pub proportional_reward: bool,
    /// Added to each drone's reward when it shares its cell with another drone.
    pub overlap_malus: f64,
    /// Added to a drone's reward when it tries to leave the grid.
    pub leave_malus: f64,
    /// All drones move every step instead of one per step, in turn.
    pub simultaneous: bool,
    /// The drones share what they see: every reveal goes into every drone's known map.
    pub shared_map: bool,
    /// Target centres as `[row0, col0, row1, col1, ...]` (2 × targets values); empty: random each episode.
    pub fixed_targets: Vec<usize>,
    /// Drone start cells as `[row0, col0, ...]` (2 × drones values); empty: random distinct cells.
    pub fixed_starts: Vec<usize>,
    /// Centralized view: how the drones' rewards become one.
    pub joint_reward: JointReward,
    /// Centralized view: refuse joint action spaces larger than this (5^N grows fast).
    pub max_joint_actions: usize,
    /// Potential-based shaping (Ng, Harada & Russell 1999), 0 = off (the thesis's reward): every drone's
    /// reward also gets `shaping · (γ · c' − c)`, where `c` counts the targets occupied by exactly one
    /// drone (one drone: 1 on a highest target). It pays for each target taken on the way to full
    /// success and, being a difference of potentials, leaves the optimal policies unchanged.
    pub shaping: f64,
    /// The γ of the shaping term: the learner's discount, for the invariance to hold.
    pub shaping_gamma: f64,
}

impl Default for DroneParams {
    fn default() -> Self {
        DroneParams {
            grid: 6,
            drones: 1,
            targets: 1,
            peaks: vec![0.8],
            spread: 1.5,
            reveal_radius: 1,
            episode_steps: 100,
            target_reward: 1.0,
            proportional_reward: false,
            overlap_malus: -0.4,
            leave_malus: -1.0,
            simultaneous: false,
            shared_map: false,
            fixed_targets: Vec::new(),
            fixed_starts: Vec::new(),
            joint_reward: JointReward::Mean,
            max_joint_actions: 625,
            shaping: 0.0,
            shaping_gamma: 0.9,
        }
    }
}

impl DroneParams {
    /// Side of one placement region: targets are spread over a ⌈√K⌉×⌈√K⌉ partition of the grid, one
    /// target per region, so that their centres never coincide (the thesis split the map into 4 regions).
    pub fn regions_per_side(&self) -> usize {
        (1..).find(|r| r * r >= self.targets).unwrap_or(1)
    }

    /// The peak of target `k`.
    pub fn peak(&self, k: usize) -> f64 {
        self.peaks.get(k).or(self.peaks.last()).copied().unwrap_or(1.0)
    }

    /// Check every relation between the fields; the error names the field and what it needs.
    pub fn check(&self) -> Result<(), DroneError> {
        let bad = |field: &'static str, message: String| Err(DroneError::Invalid { field, message });
        if self.grid < 2 || self.grid > 4096 {
            return bad("grid", format!("{} must be in [2, 4096]", self.grid));
        }
        if self.drones == 0 || self.drones > self.grid * self.grid {
            return bad(
                "drones",
                format!(
                    "{} must be in [1, grid² = {}]",
                    self.drones,
                    self.grid * self.grid
                ),
            );
        }
        if self.targets == 0 || self.regions_per_side() > self.grid {
            return bad(
                "targets",
                format!(
                    "{} targets need a {r}×{r} partition of the grid into regions, but the grid is {}×{}",
                    self.targets,
                    self.grid,
                    self.grid,
                    r = self.regions_per_side()
                ),
            );
        }
        if self.peaks.is_empty() || self.peaks.iter().any(|p| !(*p > 0.0 && *p <= 1.0)) {
            return bad(
                "peaks",
                format!("{:?}: need at least one, each in (0, 1]", self.peaks),
            );
        }
        if !(self.spread > 0.0 && self.spread.is_finite()) {
            return bad("spread", format!("{} must be positive", self.spread));
        }
        if self.episode_steps == 0 {
            return bad("episode_steps", "must be at least 1".into());
        }
        for (field, cells, n) in [
            ("fixed_targets", &self.fixed_targets, self.targets),
            ("fixed_starts", &self.fixed_starts, self.drones),
        ] {
            if cells.is_empty() {
                continue;
            }
            if cells.len() != 2 * n {
                return bad(
                    field,
                    format!("has {} values; expected 2 × {n} (row, column pairs)", cells.len()),
                );
            }
            if let Some(v) = cells.iter().find(|&&v| v >= self.grid) {
                return bad(field, format!("value {v} is outside the grid [0, {})", self.grid));
            }
        }
        Ok(())
    }
}

/// A drone world that cannot be built or stepped as asked.
#[derive(Debug, Clone, PartialEq)]
pub enum DroneError {
    /// A parameter (or a relation between parameters) is out of range.
    Invalid { field: &'static str, message: String },
    /// The centralized view's 5^N joint actions exceed the configured limit.
    JointActionsTooMany {
        drones: usize,
        actions: u128,
        limit: usize,
    },
    /// The single-agent distributed view needs one mover per step.
    SimultaneousNeedsMultiAgent,
    /// `step` got the wrong number of actions or an action outside 0..5.
    BadActions { expected: usize, got: String },
}

impl std::fmt::Display for DroneError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            DroneError::Invalid { field, message } => write!(f, "drone.{field}: {message}"),
            DroneError::JointActionsTooMany {
                drones,
                actions,
                limit,
            } => write!(
                f,
                "the centralized view of {drones} drones has 5^{drones} = {actions} joint actions, more than \
                 drone.max_joint_actions = {limit}; use the distributed view or raise the limit"
            ),
            DroneError::SimultaneousNeedsMultiAgent => write!(
                f,
                "the distributed single-agent view moves one drone per step; with drone.simultaneous = true \
                 use the multi-agent DroneSwarm directly (the drone trainer does)"
            ),
            DroneError::BadActions { expected, got } => {
                write!(f, "expected {expected} actions in 0..5, got {got}")
            }
        }
    }
}

impl std::error::Error for DroneError {}
