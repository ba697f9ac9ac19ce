//! Step a drone world in one of its two learning views and hand out the transitions.
//!
//! A step shows the policy the *rows* that act now and asks for one action per row:
//! - distributed, turn by turn: one row, the mover's observation; the next row is the next mover's
//!   observation (the team's Bellman target, see [`hive_common::env::DroneDistributed`]);
//! - distributed, simultaneous: one row per drone, each with its own next observation;
//! - centralized: one row, the global state, with a joint action in 0..5^N.
//!
//! It lives next to the world because both sides of a run step it: the learner's pre-training set,
//! validations and tests (`hive_learner::drone`), and the DQN actor, on a thread or in an actor
//! process (`hive_actor::dqn_actor`).

use super::{
    Centralized as DroneCentralized, DroneError, DroneParams, DroneSwarm, NUM_ACTIONS, SwarmStep,
    decode_joint_action,
};
use crate::nn::{NnError, Padding, Shape, Spec};

/// Which of the two single-policy views drives the world.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum View {
    Distributed,
    Centralized,
}

/// A policy as the runner asks it: `(world, acting rows, number of rows, one action per row out)`.
pub type Choose<'a> = dyn FnMut(&DroneSwarm, &[f32], usize, &mut [usize]) + 'a;

/// One transition as a runner hands it out (rows are views into the runner's buffers).
pub struct Row<'a> {
    pub obs: &'a [f32],
    pub action: usize,
    pub reward: f32,
    pub next_obs: &'a [f32],
}

/// A world, a view and the buffers of one step; nothing allocates per step.
pub struct Runner {
    world: DroneSwarm,
    view: View,
    row_len: usize,
    num_actions: usize,
    rows: Vec<f32>,
    next: Vec<f32>,
    chosen: Vec<usize>,
    actions: Vec<usize>,
    rewards: Vec<f64>,
}

impl View {
    /// The view an env id names (`Drone-v0`, `DroneCentralized-v0`), or `None` for any other env.
    pub fn of_env(id: &str) -> Option<View> {
        match id {
            super::Distributed::ID => Some(View::Distributed),
            DroneCentralized::ID => Some(View::Centralized),
            _ => None,
        }
    }
}

/// The thesis CNN (section 3.2.1): conv `c` k3 same, conv `c` k2 valid, conv `c` k2 valid (ReLU after
/// each), flatten, dense to `actions`.
pub fn network(channels: usize, grid: usize, conv: usize, actions: usize) -> Result<Spec, NnError> {
    Spec::new(Shape::image(channels, grid, grid))
        .conv2d(conv, 3, 1, Padding::Same)
        .relu()
        .conv2d(conv, 2, 1, Padding::Valid)
        .relu()
        .conv2d(conv, 2, 1, Padding::Valid)
        .relu()
        .flatten()
        .linear(actions)
        .build()
}

impl Runner {
    pub fn new(params: &DroneParams, view: View) -> Result<Runner, DroneError> {
        let world = DroneSwarm::new(params.clone())?;
        let n = params.drones;
        let (row_len, num_actions, max_rows) = match view {
            View::Distributed => (world.obs_len(), NUM_ACTIONS, n),
            View::Centralized => {
                // The centralized env's constructor holds the joint-action limit; reuse its check.
                DroneCentralized::new(params.clone())?;
                (world.state_len(), NUM_ACTIONS.pow(n as u32), 1)
            }
        };
        Ok(Runner {
            world,
            view,
            row_len,
            num_actions,
            rows: vec![0.0; max_rows * row_len],
            next: vec![0.0; max_rows * row_len],
            chosen: vec![0; max_rows],
            actions: vec![0; n],
            rewards: vec![0.0; n],
        })
    }

    pub fn world(&self) -> &DroneSwarm {
        &self.world
    }
    pub fn view(&self) -> View {
        self.view
    }
    /// Length of one row the policy sees.
    pub fn row_len(&self) -> usize {
        self.row_len
    }
    /// Actions per row: 5, or 5^N for the centralized view.
    pub fn num_actions(&self) -> usize {
        self.num_actions
    }
    /// Rows (transitions) of every step: N for the distributed view with simultaneous moves, else 1.
    pub fn rows_per_step(&self) -> usize {
        match self.view {
            View::Distributed if self.world.params().simultaneous => self.world.num_agents(),
            _ => 1,
        }
    }
    /// The thesis CNN for this view: one Q-value per action of a row, with `conv` filters per layer.
    pub fn network(&self, conv: usize) -> Result<Spec, NnError> {
        let grid = self.world.grid();
        network(self.row_len / (grid * grid), grid, conv, self.num_actions)
    }

    pub fn reset(&mut self, seed: Option<u64>) {
        self.world.reset(seed);
    }

    /// Append the world's state (everything a step depends on: the rows are drawn from it).
    pub fn save_state(&self, out: &mut Vec<u8>) {
        self.world.save_state(out);
    }

    /// Put back what [`Self::save_state`] wrote; refused for a world with other parameters.
    pub fn load_state(&mut self, bytes: &[u8]) -> Result<(), crate::state::StateError> {
        self.world.load_state("a drone world", bytes)
    }

    /// The rows that act in the next step, written into the runner's buffer and returned (`n_rows ×
    /// row_len`).
    pub fn rows(&mut self) -> (&[f32], usize) {
        let n = self.fill_rows(false);
        (&self.rows[..n * self.row_len], n)
    }

    fn fill_rows(&mut self, next: bool) -> usize {
        let d = self.row_len;
        let buf = if next { &mut self.next } else { &mut self.rows };
        match self.view {
            View::Centralized => {
                self.world.state(&mut buf[..d]);
                1
            }
            View::Distributed if self.world.params().simultaneous => {
                for i in 0..self.world.num_agents() {
                    self.world.observe(i, &mut buf[i * d..(i + 1) * d]);
                }
                self.world.num_agents()
            }
            View::Distributed => {
                self.world.observe(self.world.movers().start, &mut buf[..d]);
                1
            }
        }
    }

    /// One env step. `choose(world, rows, n_rows, actions)` writes one action per row (its `rows` are the
    /// acting rows); `sink` gets each transition. Returns the team reward (mean over the drones) and the
    /// step's flags.
    pub fn step(
        &mut self,
        choose: &mut Choose<'_>,
        sink: &mut dyn FnMut(Row<'_>),
    ) -> Result<(f64, SwarmStep), DroneError> {
        let n_rows = self.fill_rows(false);
        let d = self.row_len;
        choose(
            &self.world,
            &self.rows[..n_rows * d],
            n_rows,
            &mut self.chosen[..n_rows],
        );
        if let Some(&bad) = self.chosen[..n_rows].iter().find(|&&a| a >= self.num_actions) {
            return Err(DroneError::BadActions {
                expected: n_rows,
                got: format!("action {bad} of {}", self.num_actions),
            });
        }
        let movers = self.world.movers();
        match self.view {
            View::Centralized => decode_joint_action(self.chosen[0], &mut self.actions),
            View::Distributed => {
                for (k, i) in movers.clone().enumerate() {
                    self.actions[i] = self.chosen[k];
                }
            }
        }
        let step = self.world.step(&self.actions, &mut self.rewards)?;
        self.fill_rows(true);
        let n = self.rewards.len() as f64;
        let team = self.rewards.iter().sum::<f64>() / n;
        for k in 0..n_rows {
            let reward = match self.view {
                View::Centralized => {
                    DroneCentralized::joint_reward(self.world.params().joint_reward, &self.rewards)
                }
                View::Distributed => self.rewards[movers.start + k],
            };
            // Turn mode: the single next row is the next mover's view; simultaneous: drone k's own.
            sink(Row {
                obs: &self.rows[k * d..(k + 1) * d],
                action: self.chosen[k],
                reward: reward as f32,
                next_obs: &self.next[k * d..(k + 1) * d],
            });
        }
        Ok((team, step))
    }
}
