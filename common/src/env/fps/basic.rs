//! `Fps-Basic-v0` (seed section 3.3.1, after ViZDoom's `basic`): a rectangular room; the player
//! stands at the centre of the south wall facing north; one enemy stands near the north wall at a
//! random place in view and walks left or right (chosen at random), turning at the side walls. It does
//! no damage; one hit kills it.
//!
//! Actions: move left, move right (sideways, the view does not turn), shoot. Rewards (the seed's):
//! +100 for the kill, -5 for a shot that misses, -1 every tic. The episode ends (terminated) on the
//! kill, or is truncated at 300 tics (ViZDoom's `basic` timeout) unless `fps.time_limit` says otherwise.
//! The player has 50 bullets (ViZDoom's), more than a 300-tic episode can fire.

use super::FpsParams;
use super::level::{Level, Tic};
use super::map::{CELL, Map};
use super::world::{Enemy, MOVE_SPEED, Shot, World};

/// The room: 11 x 9 cells with the walls, 576 x 448 units inside.
const WIDTH: usize = 11;
const HEIGHT: usize = 9;
/// The enemy's walking speed, units per tic.
pub const ENEMY_SPEED: f32 = 1.5;
/// The enemy spawns at most this far left or right of the player: 384 units ahead, the 60-degree
/// view is 443 units wide, so it is always in view at the start.
const SPAWN_SPREAD: f32 = 192.0;

pub const KILL: f64 = 100.0;
pub const MISSED_SHOT: f64 = -5.0;
pub const PER_TIC: f64 = -1.0;

/// The level; it has no parameters beyond the common ones.
#[derive(Debug, Clone, Copy)]
pub struct Basic;

impl Basic {
    fn centre_x() -> f32 {
        WIDTH as f32 * CELL / 2.0
    }
}

impl Level for Basic {
    const ID: &'static str = "Fps-Basic-v0";
    const ACTIONS: &'static [&'static str] = &["move_left", "move_right", "shoot"];
    const TIME_LIMIT: u32 = 300;

    fn new(_: &FpsParams) -> Basic {
        Basic
    }

    fn world(&self) -> World {
        World::new(Map::room(WIDTH, HEIGHT, 1))
    }

    fn reset(&self, w: &mut World) {
        let south = (HEIGHT - 1) as f32 * CELL - CELL / 2.0;
        w.start((Self::centre_x(), south, 1.5 * std::f32::consts::PI), 100, 50);
        let x = Self::centre_x() + w.uniform(-SPAWN_SPREAD, SPAWN_SPREAD);
        let mut e = Enemy::at(x, CELL + CELL / 2.0, 1);
        e.vx = if w.coin() { ENEMY_SPEED } else { -ENEMY_SPEED };
        w.enemies.push(e);
    }

    fn tic(&self, w: &mut World, action: usize) -> Tic {
        let mut tic = Tic {
            reward: PER_TIC,
            terminated: false,
        };
        match action {
            0 => w.walk(0.0, -MOVE_SPEED),
            1 => w.walk(0.0, MOVE_SPEED),
            _ => match w.fire() {
                // One hit kills: every hit is the kill.
                Shot::Hit { .. } => {
                    tic.reward += KILL;
                    tic.terminated = true;
                }
                Shot::Missed => tic.reward += MISSED_SHOT,
                Shot::NotFired => {}
            },
        }
        // The enemy walks between the side walls (its figure's half-width from them).
        let (lo, hi) = (CELL + CELL / 2.0, (WIDTH - 1) as f32 * CELL - CELL / 2.0);
        if let Some(e) = w.enemies.first_mut().filter(|e| e.alive) {
            e.x += e.vx;
            if e.x < lo || e.x > hi {
                e.x = e.x.clamp(lo, hi);
                e.vx = -e.vx;
            }
        }
        tic
    }

    fn scripted(&self, w: &World) -> usize {
        super::scripted::basic(w)
    }

    fn success(&self, w: &World) -> Option<bool> {
        Some(w.stats.kills > 0)
    }
}
