//! One [`Env`] for every level: [`Fps`] runs a [`Level`]'s tics with frame skip and the time limit,
//! draws the agent's view into the observation (stacked with the frames before it, with
//! `fps.frame_stack`), and saves and loads the world. A level says only where things start, what one
//! tic does and what it is worth.
//!
//! The frame stack is Gymnasium's `FrameStackObservation` with its default padding ("reset"): the
//! observation is the last K frames as channels, `(100, 160, K)`, the newest last; after a reset every
//! channel is the reset's frame. (SB3's `VecFrameStack` pads with zeros instead; repeating the first
//! frame keeps every channel a real view.)

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::FpsParams;
use super::render::{Sprite, View};
use super::texture::Look;
use super::world::{Stats, World};
use crate::env::{Action, Env, ObsDtype, Space, Step};
use crate::state::{self, StateError};

/// What one tic gave: its reward and whether the episode is over (terminated: won or dead).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tic {
    pub reward: f64,
    pub terminated: bool,
}

/// One level of the game.
pub trait Level: Send + Sized {
    /// The registered id.
    const ID: &'static str;
    /// The action names, in the order of the discrete action indices.
    const ACTIONS: &'static [&'static str];
    /// The episode's length in tics when `fps.time_limit` is 0.
    const TIME_LIMIT: u32;
    /// The level as the config's `[fps]` section describes it.
    fn new(params: &FpsParams) -> Self;
    /// The world this level is played in (its map), before the first reset.
    fn world(&self) -> World;
    /// Place the player, the enemies and the flag for a new episode (`World::start` first).
    fn reset(&self, world: &mut World);
    /// One tic of `action`.
    fn tic(&self, world: &mut World, action: usize) -> Tic;
    /// The action the level's scripted policy (`scripted.rs`) takes.
    fn scripted(&self, world: &World) -> usize;
    /// Whether the episode so far is a success (the kill, the flag), where the level has one.
    fn success(&self, world: &World) -> Option<bool>;
}

/// A level as an [`Env`]: observation (100, 160, K) grey `u8` (K = `fps.frame_stack`),
/// `Discrete(L::ACTIONS.len())`.
pub struct Fps<L: Level> {
    level: L,
    pub(super) world: World,
    frame_skip: u32,
    /// Tics per episode.
    time_limit: u32,
    seeded: bool,
    view: View,
    look: Look<u8>,
    sprites: Vec<Sprite>,
    /// Frames per observation.
    stack: usize,
    /// The last observation (`OBS_LEN x stack`, pixel-major) when `stack > 1`: the next one is it
    /// shifted by a frame. Empty with one frame, which is drawn straight into the observation.
    stacked: Vec<u8>,
    /// The newest frame, drawn here to go into `stacked` (empty with one frame).
    drawn: Vec<u8>,
    /// The observation of the `f32` methods (for tools), kept to not allocate per step.
    frame: Vec<u8>,
    /// The person's view, made the first time it is asked for.
    person: Option<Box<(View, Look<[u8; 3]>)>>,
}

impl<L: Level> Fps<L> {
    pub const ID: &'static str = L::ID;

    pub fn new(params: &FpsParams) -> Fps<L> {
        let level = L::new(params);
        let mut world = level.world();
        // Placed once so the world has its level's enemies and flag: a state saved elsewhere loads
        // into a fresh env.
        level.reset(&mut world);
        Fps {
            level,
            world,
            frame_skip: params.frame_skip.max(1),
            time_limit: if params.time_limit == 0 {
                L::TIME_LIMIT
            } else {
                params.time_limit
            },
            seeded: false,
            view: View::new(View::AGENT),
            look: Look::gray(),
            sprites: Vec::new(),
            stack: params.frame_stack.max(1) as usize,
            stacked: if params.frame_stack > 1 {
                vec![0; OBS_LEN * params.frame_stack as usize]
            } else {
                Vec::new()
            },
            drawn: if params.frame_stack > 1 {
                vec![0; OBS_LEN]
            } else {
                Vec::new()
            },
            frame: vec![0; OBS_LEN * params.frame_stack.max(1) as usize],
            person: None,
        }
    }

    pub fn level(&self) -> &L {
        &self.level
    }

    pub fn world(&self) -> &World {
        &self.world
    }

    /// The episode's counters: kills, hits, ammo used, damage taken, the flag.
    pub fn stats(&self) -> Stats {
        self.world.stats
    }

    /// The action of the level's scripted policy in the current state.
    pub fn scripted_action(&self) -> usize {
        self.level.scripted(&self.world)
    }

    /// The person's view of the current state: 320x200 RGB, row-major, 3 bytes a pixel.
    pub fn person_view(&mut self, rgb: &mut [u8]) {
        let (view, look) = &mut **self
            .person
            .get_or_insert_with(|| Box::new((View::new(View::PERSON), Look::rgb())));
        self.world.sprites(&mut self.sprites);
        let (pixels, _) = rgb.as_chunks_mut::<3>();
        view.draw(look, &self.world.map, self.world.eye(), &self.sprites, pixels);
    }

    fn reset_world(&mut self, seed: Option<u64>) {
        match seed {
            Some(s) => self.world.rng = ChaCha8Rng::seed_from_u64(s),
            None if !self.seeded => self.world.rng = ChaCha8Rng::seed_from_u64(rand::random()),
            None => {}
        }
        self.seeded = true;
        self.level.reset(&mut self.world);
    }

    /// `frame_skip` tics of `action` (fewer if the episode ends), their rewards summed.
    fn step_world(&mut self, action: Action<'_>) -> Step {
        let a = match action {
            Action::Discrete(a) if a < L::ACTIONS.len() => a,
            other => panic!(
                "{} takes an action in Discrete({}), not {other:?}",
                L::ID,
                L::ACTIONS.len()
            ),
        };
        let (mut reward, mut terminated) = (0.0, false);
        for _ in 0..self.frame_skip {
            let t = self.level.tic(&mut self.world, a);
            self.world.end_tic();
            reward += t.reward;
            terminated = t.terminated;
            if terminated || self.world.tic >= self.time_limit {
                break;
            }
        }
        Step {
            reward,
            terminated,
            truncated: !terminated && self.world.tic >= self.time_limit,
        }
    }

    pub(super) fn draw(&mut self, obs: &mut [u8]) {
        self.world.sprites(&mut self.sprites);
        self.view
            .draw(&self.look, &self.world.map, self.world.eye(), &self.sprites, obs);
    }

    /// The observation: the frame, or with a stack the frames before it and the new one last
    /// (`reset`: the new one in every channel).
    fn observe(&mut self, reset: bool, obs: &mut [u8]) {
        if self.stack == 1 {
            return self.draw(obs);
        }
        let k = self.stack;
        let mut drawn = std::mem::take(&mut self.drawn);
        self.draw(&mut drawn);
        for (px, &new) in self.stacked.chunks_exact_mut(k).zip(&drawn) {
            if reset {
                px.fill(new);
            } else {
                px.copy_within(1.., 0);
                px[k - 1] = new;
            }
        }
        self.drawn = drawn;
        obs.copy_from_slice(&self.stacked);
    }

    /// The observation scaled by 1/255, as the network sees it.
    fn observe_f32(&mut self, reset: bool, obs: &mut [f32]) {
        let mut frame = std::mem::take(&mut self.frame);
        self.observe(reset, &mut frame);
        for (o, &p) in obs.iter_mut().zip(&frame) {
            *o = p as f32 / 255.0;
        }
        self.frame = frame;
    }
}

/// Pixels of the agent's view (one frame).
const OBS_LEN: usize = View::AGENT.0 * View::AGENT.1;

impl<L: Level> Env for Fps<L> {
    fn id(&self) -> &'static str {
        L::ID
    }
    fn observation_space(&self) -> Space {
        let n = OBS_LEN * self.stack;
        Space::Box {
            low: vec![0.0; n],
            high: vec![255.0; n],
            shape: vec![View::AGENT.1, View::AGENT.0, self.stack],
        }
    }
    fn action_space(&self) -> Space {
        Space::Discrete(L::ACTIONS.len())
    }
    fn max_episode_steps(&self) -> Option<usize> {
        Some(self.time_limit.div_ceil(self.frame_skip) as usize)
    }
    fn obs_dtype(&self) -> ObsDtype {
        ObsDtype::U8
    }
    fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) {
        self.reset_world(seed);
        self.observe_f32(true, obs);
    }
    fn step(&mut self, action: Action<'_>, obs: &mut [f32]) -> Step {
        let s = self.step_world(action);
        self.observe_f32(false, obs);
        s
    }
    fn reset_u8(&mut self, seed: Option<u64>, obs: &mut [u8]) {
        self.reset_world(seed);
        self.observe(true, obs);
    }
    fn step_u8(&mut self, action: Action<'_>, obs: &mut [u8]) -> Step {
        let s = self.step_world(action);
        self.observe(false, obs);
        s
    }
    fn success(&self) -> Option<bool> {
        self.level.success(&self.world)
    }
    fn as_game(&self) -> Option<&dyn super::Game> {
        Some(self)
    }
    fn as_game_mut(&mut self) -> Option<&mut dyn super::Game> {
        Some(self)
    }
    /// The world; with a frame stack, the world's bytes framed ([`state::append_bytes`]) and then the
    /// stack (the frames before the next one cannot be drawn again from the world).
    fn save_state(&self, out: &mut Vec<u8>) {
        if self.stack == 1 {
            return self.world.save_state(out);
        }
        state::append_bytes(|o| self.world.save_state(o), out);
        out.extend_from_slice(&self.stacked);
    }
    fn load_state(&mut self, bytes: &[u8]) -> Result<(), StateError> {
        if self.stack == 1 {
            self.world.load_state(L::ID, bytes)?;
        } else {
            let (world, stacked) = state::split_bytes(L::ID, bytes)?;
            if stacked.len() != self.stacked.len() {
                return Err(StateError {
                    into: L::ID.to_string(),
                    reason: format!(
                        "its frame stack is {} bytes; {} frames of this level are {}",
                        stacked.len(),
                        self.stack,
                        self.stacked.len()
                    ),
                });
            }
            self.world.load_state(L::ID, world)?;
            self.stacked.copy_from_slice(stacked);
        }
        self.seeded = true;
        Ok(())
    }
}
