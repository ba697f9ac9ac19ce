//! A raycasting first-person shooter after the seed's Wolfenstein-3D-like game (seed 001, sections 3.1
//! and 3.3), with its three levels as envs: `Fps-Basic-v0`, `Fps-DefendTheCenter-v0` and
//! `Fps-DeadlyCorridor-v0`. `docs/fps.md` has the numbers and the rules.
//!
//! The story of a step, module by module:
//! - [`map`]: the level is a grid of 64-unit cubes, floor or textured wall;
//! - [`world`]: the player walks (wall collision), turns (wrap-around) and fires a hitscan shot;
//!   enemies walk or shoot; the counters (kills, hits, ammo used, damage) go up;
//! - [`basic`], [`defend`], [`corridor`]: each level says where things start, what a tic does and
//!   what it is worth ([`level::Level`]), and [`scripted`] how a simple script plays it;
//! - [`level`]: [`Fps`] makes a level an [`Env`](super::Env): frame skip (the action repeated, rewards
//!   summed, only the last frame drawn), the time limit, save/load;
//! - [`raycast`] and [`render`]: the frame, one ray per column (DDA, fishbowl correction, slice height
//!   `64 / distance * 277`), sprites behind a per-column depth buffer, drawn straight at the agent's
//!   160x100 in grey `u8` (the observation, (100, 160, 1)) or at the person's 320x200 in RGB, from the
//!   textures of [`texture`].
//!
//! Every episode is decided by `reset(seed)`: the world's generator (ChaCha8) is the only randomness.

pub mod basic;
pub mod corridor;
pub mod defend;
pub mod level;
pub mod map;
pub mod raycast;
pub mod render;
pub mod scripted;
pub mod texture;
pub mod world;

pub use basic::Basic;
pub use corridor::DeadlyCorridor;
pub use defend::DefendTheCenter;
pub use level::{Fps, Level};

/// What a level offers beyond [`Env`](super::Env), for the tools that show it or play it by script
/// (`hive env render`, `hive eval --policy scripted`, the counters evaluation reports): the registry
/// builds every level, and [`Env::as_game`](super::Env::as_game) reaches it with these extras.
pub trait Game: super::Env {
    /// The person's view of the current state: 320x200 RGB, row-major, 3 bytes a pixel.
    fn person_view(&mut self, rgb: &mut [u8]);
    /// The scripted policy's action in the current state.
    fn scripted_action(&self) -> usize;
    /// The episode's counters so far.
    fn stats(&self) -> world::Stats;
    /// Whether the level has a flag to reach (Deadly Corridor), so `stats().flag_reached` means something.
    fn has_flag(&self) -> bool;
    /// The action names, in the order of the discrete action indices (`hive play` maps keys to them).
    fn action_names(&self) -> &'static [&'static str];
}

impl<L: Level> Game for Fps<L> {
    fn person_view(&mut self, rgb: &mut [u8]) {
        Fps::person_view(self, rgb)
    }
    fn scripted_action(&self) -> usize {
        Fps::scripted_action(self)
    }
    fn stats(&self) -> world::Stats {
        Fps::stats(self)
    }
    fn has_flag(&self) -> bool {
        self.world.flag.is_some()
    }
    fn action_names(&self) -> &'static [&'static str] {
        L::ACTIONS
    }
}

/// The values of `fps.difficulty`.
pub const DIFFICULTIES: &[&str] = &["easy", "medium", "hard"];

/// The Deadly Corridor's map (seed section 3.3.3): 2, 4 or 6 enemies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Difficulty {
    Easy,
    Medium,
    #[default]
    Hard,
}

impl Difficulty {
    /// One of [`DIFFICULTIES`]; anything else is `None`.
    pub fn parse(name: &str) -> Option<Difficulty> {
        match name {
            "easy" => Some(Difficulty::Easy),
            "medium" => Some(Difficulty::Medium),
            "hard" => Some(Difficulty::Hard),
            _ => None,
        }
    }
}

/// The Deadly Corridor's reward coefficients (`corridor.rs` says what each multiplies).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CorridorRewards {
    pub flag: f64,
    pub death: f64,
    pub out_of_ammo: f64,
    pub progress: f64,
    pub damage: f64,
    pub hit: f64,
    pub ammo: f64,
}

impl Default for CorridorRewards {
    /// The seed's sparse rewards, and shaped ones after the usual ViZDoom deadly-corridor shaping
    /// (movement 1 per unit, damage 10 per health point, 200 per hit, 5 per bullet).
    fn default() -> Self {
        CorridorRewards {
            flag: 1000.0,
            death: -1000.0,
            out_of_ammo: -500.0,
            progress: 1.0,
            damage: 10.0,
            hit: 200.0,
            ammo: 5.0,
        }
    }
}

/// The `[fps]` config section, as the levels read it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FpsParams {
    /// Tics per env step (the action repeated, rewards summed, the last frame observed).
    pub frame_skip: u32,
    /// Frames per observation (`level.rs`: the last K, stacked as channels).
    pub frame_stack: u32,
    /// Tics per episode; 0: the level's own (Basic 300, the others 2100).
    pub time_limit: u32,
    pub difficulty: Difficulty,
    pub corridor: CorridorRewards,
}

impl Default for FpsParams {
    fn default() -> Self {
        FpsParams {
            frame_skip: 1,
            frame_stack: 1,
            time_limit: 0,
            difficulty: Difficulty::Hard,
            corridor: CorridorRewards::default(),
        }
    }
}

#[cfg(test)]
mod tests;
