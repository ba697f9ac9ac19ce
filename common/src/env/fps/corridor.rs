//! `Fps-DeadlyCorridor-v0` (seed section 3.3.1, after ViZDoom's `deadly_corridor`): a corridor three
//! cells wide, the player at its west end facing east, pairs of enemies standing against both side
//! walls, a flag at the east end. The enemies do not move; they shoot at the player.
//!
//! How they shoot (a documented choice; ViZDoom's zombiemen are hitscan too): each enemy fires every
//! [`FIRE_EVERY`] tics (its first shot at a random tic of the first period, so they do not fire
//! together), when the player is within [`RANGE`] and in its line of sight; a shot hits with a chance
//! falling linearly with the distance, [`HIT_CHANCE`] next to it to 0 at [`RANGE`], and takes
//! [`DAMAGE`] of the player's 100 health. A firing enemy shows a muzzle flash for 4 tics. An enemy
//! takes [`ENEMY_HEALTH`] hits; the player has [`AMMO`] bullets.
//!
//! `fps.difficulty` (seed section 3.3.3, "Curriculum Learning"): `easy` is a short corridor with one
//! pair (2 enemies), `medium` a longer one with two pairs (4), `hard` the full corridor with three (6).
//!
//! Actions: forward, backward, turn left, turn right, shoot. Rewards per tic, every coefficient a key
//! of `[fps]` ([`CorridorRewards`]): the seed's sparse ones, `corridor_flag` on reaching the flag (ends
//! the episode), `corridor_death` on dying (ends it), `corridor_out_of_ammo` once when the last bullet
//! is fired with enemies left (the episode goes on); and its shaped ones, `corridor_progress` x the
//! units walked towards the flag (negative away from it), `-corridor_damage` x the health lost,
//! `corridor_hit` x the hits, `-corridor_ammo` x the bullets fired. Set the four shaped ones to 0 for
//! the sparse reward alone. The episode is truncated at 2100 tics (ViZDoom's timeout) unless
//! `fps.time_limit` says otherwise.

use super::level::{Level, Tic};
use super::map::{CELL, Map};
use super::raycast::line_of_sight;
use super::world::{Enemy, MOVE_SPEED, World};
use super::{CorridorRewards, Difficulty, FpsParams};

pub const FIRE_EVERY: u32 = 30;
pub const RANGE: f32 = 640.0;
pub const HIT_CHANCE: f32 = 0.6;
pub const DAMAGE: i32 = 10;
pub const ENEMY_HEALTH: i32 = 2;
pub const AMMO: u32 = 30;
/// Map rows: the corridor is rows 1 to 3, the player walks along row 2.
const ROWS: usize = 5;
/// The first pair of enemies stands in column 5, the next ones every 4 columns; the flag is 4
/// columns past the last pair.
const FIRST_PAIR: usize = 5;
const PAIR_EVERY: usize = 4;
/// The flag is reached within this distance of its centre.
pub const FLAG_REACH: f32 = 40.0;

#[derive(Debug, Clone)]
pub struct DeadlyCorridor {
    pairs: usize,
    rewards: CorridorRewards,
}

impl DeadlyCorridor {
    fn flag_column(&self) -> usize {
        FIRST_PAIR + PAIR_EVERY * self.pairs
    }

    pub fn rewards(&self) -> &CorridorRewards {
        &self.rewards
    }
}

impl Level for DeadlyCorridor {
    const ID: &'static str = "Fps-DeadlyCorridor-v0";
    const ACTIONS: &'static [&'static str] = &["forward", "backward", "turn_left", "turn_right", "shoot"];
    const TIME_LIMIT: u32 = 2100;

    fn new(params: &FpsParams) -> DeadlyCorridor {
        DeadlyCorridor {
            pairs: match params.difficulty {
                Difficulty::Easy => 1,
                Difficulty::Medium => 2,
                Difficulty::Hard => 3,
            },
            rewards: params.corridor,
        }
    }

    fn world(&self) -> World {
        let width = self.flag_column() + 2;
        let mut map = Map::room(width, ROWS, 2);
        for k in 0..self.pairs {
            let c = FIRST_PAIR + PAIR_EVERY * k;
            map.set(c, 0, 4);
            map.set(c, ROWS - 1, 4);
        }
        map.set(width - 1, 2, 3);
        World::new(map)
    }

    fn reset(&self, w: &mut World) {
        let mid = ROWS as f32 * CELL / 2.0;
        w.start((CELL * 1.5, mid, 0.0), 100, AMMO);
        for k in 0..self.pairs {
            let x = (FIRST_PAIR + PAIR_EVERY * k) as f32 * CELL + CELL / 2.0;
            for y in [CELL * 1.5, CELL * (ROWS as f32 - 1.5)] {
                let mut e = Enemy::at(x, y, ENEMY_HEALTH);
                e.timer = 1 + (w.uniform(0.0, FIRE_EVERY as f32) as u32).min(FIRE_EVERY - 1);
                w.enemies.push(e);
            }
        }
        w.flag = Some((self.flag_column() as f32 * CELL + CELL / 2.0, mid));
    }

    fn tic(&self, w: &mut World, action: usize) -> Tic {
        let r = &self.rewards;
        let (x0, stats0) = (w.player.x, w.stats);
        match action {
            0 => w.walk(MOVE_SPEED, 0.0),
            1 => w.walk(-MOVE_SPEED, 0.0),
            2 => w.turn(-1.0),
            3 => w.turn(1.0),
            // What the shot did is read from the counters below.
            _ => {
                w.fire();
            }
        }
        let reached = w
            .flag
            .is_some_and(|(fx, fy)| (fx - w.player.x).hypot(fy - w.player.y) < FLAG_REACH);
        if !reached {
            enemies_fire(w);
        }
        let s = w.stats;
        let mut reward = r.progress * (w.player.x - x0) as f64
            - r.damage * (s.damage_taken - stats0.damage_taken) as f64
            + r.hit * (s.hits - stats0.hits) as f64
            - r.ammo * (s.shots - stats0.shots) as f64;
        if s.shots > stats0.shots && w.player.ammo == 0 && w.enemies.iter().any(|e| e.alive) {
            reward += r.out_of_ammo;
        }
        let dead = w.player.health <= 0;
        if reached {
            w.stats.flag_reached = true;
            reward += r.flag;
        } else if dead {
            reward += r.death;
        }
        Tic {
            reward,
            terminated: reached || dead,
        }
    }

    fn scripted(&self, w: &World) -> usize {
        super::scripted::corridor(w)
    }

    fn success(&self, w: &World) -> Option<bool> {
        Some(w.stats.flag_reached)
    }
}

/// Every living enemy whose timer runs out fires at the player if it sees it within range.
fn enemies_fire(w: &mut World) {
    let (px, py) = (w.player.x, w.player.y);
    let mut damage = 0;
    for i in 0..w.enemies.len() {
        let e = w.enemies[i];
        if !e.alive {
            continue;
        }
        w.enemies[i].timer = e.timer.saturating_sub(1);
        if w.enemies[i].timer > 0 {
            continue;
        }
        w.enemies[i].timer = FIRE_EVERY;
        let d = (px - e.x).hypot(py - e.y);
        if d >= RANGE || !line_of_sight(&w.map, (e.x, e.y), (px, py)) {
            continue;
        }
        w.enemies[i].flash = super::world::FLASH_TICS;
        let chance = HIT_CHANCE * (1.0 - d / RANGE);
        if w.uniform(0.0, 1.0) < chance {
            damage += DAMAGE;
        }
    }
    w.hurt(damage);
}
