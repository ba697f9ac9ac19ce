//! `Fps-DefendTheCenter-v0` (seed section 3.3.1, after ViZDoom's `defend_the_center`): a square room, the
//! player at its centre (it can only turn), four enemies, one from each corner, walking straight at
//! it at a constant speed. An enemy that reaches the player hurts it ([`CONTACT_DAMAGE`] of its 100
//! health) and, like one that is shot, starts again from its corner at once. The player has 50
//! bullets (the seed's test); one hit kills.
//!
//! Actions: turn left, turn right, shoot. Rewards (the seed's): +1 per kill, -1 for dying. The episode
//! ends (terminated) when the player's health reaches 0 (the fourth contact), or is truncated at 2100
//! tics (ViZDoom's timeout) unless `fps.time_limit` says otherwise. The enemies are fast enough
//! ([`ENEMY_SPEED`]) that 50 kills fit in that time: a corner is 452 units from the centre, 165 tics.

use super::FpsParams;
use super::level::{Level, Tic};
use super::map::{CELL, Map};
use super::world::{Enemy, PLAYER_RADIUS, Shot, World};

/// The room: 13 x 13 cells with the walls, 704 units square inside.
const SIDE: usize = 13;
pub const ENEMY_SPEED: f32 = 2.5;
/// An enemy touches the player when their centres are this close.
pub const CONTACT: f32 = PLAYER_RADIUS + 24.0;
pub const CONTACT_DAMAGE: i32 = 25;
pub const AMMO: u32 = 50;

pub const KILL: f64 = 1.0;
pub const DEATH: f64 = -1.0;

#[derive(Debug, Clone, Copy)]
pub struct DefendTheCenter;

impl Level for DefendTheCenter {
    const ID: &'static str = "Fps-DefendTheCenter-v0";
    const ACTIONS: &'static [&'static str] = &["turn_left", "turn_right", "shoot"];
    const TIME_LIMIT: u32 = 2100;

    fn new(_: &FpsParams) -> DefendTheCenter {
        DefendTheCenter
    }

    fn world(&self) -> World {
        World::new(Map::room(SIDE, SIDE, 3))
    }

    fn reset(&self, w: &mut World) {
        let centre = SIDE as f32 * CELL / 2.0;
        // The view starts in a random direction, so the first enemy to face differs per episode.
        let angle = w.uniform(0.0, std::f32::consts::TAU);
        w.start((centre, centre, angle), 100, AMMO);
        let (near, far) = (CELL * 1.5, (SIDE - 1) as f32 * CELL - CELL / 2.0);
        for (x, y) in [(near, near), (far, near), (far, far), (near, far)] {
            w.enemies.push(Enemy::at(x, y, 1));
        }
    }

    fn tic(&self, w: &mut World, action: usize) -> Tic {
        let mut reward = 0.0;
        match action {
            0 => w.turn(-1.0),
            1 => w.turn(1.0),
            _ => {
                if let Shot::Hit { enemy, .. } = w.fire() {
                    reward += KILL;
                    respawn(&mut w.enemies[enemy]);
                }
            }
        }
        let (px, py) = (w.player.x, w.player.y);
        let mut contacts = 0;
        for e in &mut w.enemies {
            let (dx, dy) = (px - e.x, py - e.y);
            let d = (dx * dx + dy * dy).sqrt();
            if d <= CONTACT + ENEMY_SPEED {
                contacts += 1;
                respawn(e);
            } else {
                e.x += dx / d * ENEMY_SPEED;
                e.y += dy / d * ENEMY_SPEED;
            }
        }
        w.hurt(contacts * CONTACT_DAMAGE);
        let dead = w.player.health <= 0;
        if dead {
            reward += DEATH;
        }
        Tic {
            reward,
            terminated: dead,
        }
    }

    fn scripted(&self, w: &World) -> usize {
        super::scripted::defend(w)
    }

    fn success(&self, _: &World) -> Option<bool> {
        None
    }
}

/// Back to its corner, alive.
fn respawn(e: &mut Enemy) {
    (e.x, e.y) = e.home;
    e.alive = true;
    e.health = 1;
}
