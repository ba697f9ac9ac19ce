//! What happens in one tic, whatever the level: the player walks (with wall collision) and turns (with
//! wrap-around), fires a hitscan shot, enemies stand, walk or fire; the level decides what they do and
//! what it is worth (`basic.rs`, `defend.rs`, `corridor.rs`).
//!
//! Time is counted in tics (ViZDoom's unit: 35 a second in Doom); speeds are per tic. A weapon fires at
//! most once every [`FIRE_COOLDOWN`] tics, as a pistol does: asking to shoot while it is not ready does
//! nothing (no ammo, no reward), so holding "shoot" is not rewarded or punished per tic.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::map::Map;
use super::raycast::cast;
use super::render::{Eye, Sprite};
use super::texture::{ENEMY_HALF_WIDTH, SpriteKind};
use crate::state::{self, StateError};

/// The player's half-width against walls, units.
pub const PLAYER_RADIUS: f32 = 16.0;
/// Walking (forward, backward, sideways) speed, units per tic.
pub const MOVE_SPEED: f32 = 6.0;
/// Turning speed, radians per tic (5 degrees: a half turn in 36 tics).
pub const TURN_SPEED: f32 = 5.0 * std::f32::consts::PI / 180.0;
/// Tics between two shots.
pub const FIRE_COOLDOWN: u32 = 8;
/// How long an enemy shows its muzzle flash after firing, tics.
pub const FLASH_TICS: u32 = 4;

/// The player.
#[derive(Debug, Clone, Copy, PartialEq, bincode::Encode, bincode::Decode)]
pub struct Player {
    pub x: f32,
    pub y: f32,
    /// Radians in `[0, 2 pi)`; 0 is east, pi / 2 south.
    pub angle: f32,
    pub health: i32,
    pub ammo: u32,
    /// Tics until the weapon can fire again.
    pub cooldown: u32,
}

/// An enemy; dead ones stay in the list (fixed length: the saved state has a fixed size).
#[derive(Debug, Clone, Copy, PartialEq, bincode::Encode, bincode::Decode)]
pub struct Enemy {
    pub x: f32,
    pub y: f32,
    /// Where it (re)spawns.
    pub home: (f32, f32),
    pub alive: bool,
    pub health: i32,
    /// Sideways speed (Basic), units per tic.
    pub vx: f32,
    /// Tics until it fires next (Deadly Corridor).
    pub timer: u32,
    /// Tics left of its muzzle flash.
    pub flash: u32,
}

impl Enemy {
    pub fn at(x: f32, y: f32, health: i32) -> Enemy {
        Enemy {
            x,
            y,
            home: (x, y),
            alive: true,
            health,
            vx: 0.0,
            timer: 0,
            flash: 0,
        }
    }
}

/// What an episode has counted so far (evaluation reports them).
#[derive(Debug, Clone, Copy, Default, PartialEq, bincode::Encode, bincode::Decode)]
pub struct Stats {
    pub kills: u32,
    /// Shots that hit an enemy (a kill is a hit too).
    pub hits: u32,
    /// Shots fired, i.e. ammo used.
    pub shots: u32,
    pub damage_taken: u32,
    pub flag_reached: bool,
}

/// What pressing "shoot" did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Shot {
    /// The weapon was not ready, or there was no ammo: nothing happened.
    NotFired,
    Missed,
    /// Enemy `enemy` was hit; `killed` when that took its last health.
    Hit {
        enemy: usize,
        killed: bool,
    },
}

/// Everything that changes in an episode, and the map it happens on.
#[derive(Debug, Clone)]
pub struct World {
    pub map: Map,
    pub player: Player,
    pub enemies: Vec<Enemy>,
    pub flag: Option<(f32, f32)>,
    pub tic: u32,
    pub stats: Stats,
    pub rng: ChaCha8Rng,
}

impl World {
    /// An empty world on `map`; the level places everything at reset.
    pub fn new(map: Map) -> World {
        World {
            map,
            player: Player {
                x: 0.0,
                y: 0.0,
                angle: 0.0,
                health: 100,
                ammo: 0,
                cooldown: 0,
            },
            enemies: Vec::new(),
            flag: None,
            tic: 0,
            stats: Stats::default(),
            rng: ChaCha8Rng::seed_from_u64(0),
        }
    }

    /// A uniform number in `[lo, hi)` from the episode's generator.
    pub fn uniform(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * ((self.rng.next_u32() >> 8) as f32 / (1u32 << 24) as f32)
    }

    /// A fair coin from the episode's generator.
    pub fn coin(&mut self) -> bool {
        self.rng.next_u32() & 1 == 1
    }

    /// Start an episode: the player at `(x, y)` facing `angle` with `health` and `ammo`, no enemies, no
    /// flag, the counters at zero (the generator goes on).
    pub fn start(&mut self, (x, y, angle): (f32, f32, f32), health: i32, ammo: u32) {
        self.player = Player {
            x,
            y,
            angle,
            health,
            ammo,
            cooldown: 0,
        };
        self.enemies.clear();
        self.flag = None;
        self.tic = 0;
        self.stats = Stats::default();
    }

    pub fn eye(&self) -> Eye {
        Eye {
            x: self.player.x,
            y: self.player.y,
            angle: self.player.angle,
        }
    }

    /// Turn by `turns` x [`TURN_SPEED`] (negative: left), wrapping around.
    pub fn turn(&mut self, turns: f32) {
        let a = self.player.angle + turns * TURN_SPEED;
        self.player.angle = a.rem_euclid(std::f32::consts::TAU);
    }

    /// Walk `forward` and `right` units (either negative for the other way) relative to where the player
    /// looks; each axis is blocked by walls on its own, so the player slides along a wall it walks into.
    pub fn walk(&mut self, forward: f32, right: f32) {
        let (s, c) = self.player.angle.sin_cos();
        let (dx, dy) = (forward * c - right * s, forward * s + right * c);
        let p = &mut self.player;
        if !self.map.blocked(p.x + dx, p.y, PLAYER_RADIUS) {
            p.x += dx;
        }
        if !self.map.blocked(p.x, p.y + dy, PLAYER_RADIUS) {
            p.y += dy;
        }
    }

    /// Pull the trigger: if the weapon is ready and loaded, one bullet along the view direction hits the
    /// nearest living enemy whose figure it passes within [`ENEMY_HALF_WIDTH`] of, before any wall.
    pub fn fire(&mut self) -> Shot {
        let p = self.player;
        if p.cooldown > 0 || p.ammo == 0 {
            return Shot::NotFired;
        }
        self.player.ammo -= 1;
        self.player.cooldown = FIRE_COOLDOWN;
        self.stats.shots += 1;
        let (dy, dx) = p.angle.sin_cos();
        let wall = cast(&self.map, p.x, p.y, dx, dy).distance;
        let mut best: Option<(f32, usize)> = None;
        for (i, e) in self.enemies.iter().enumerate().filter(|(_, e)| e.alive) {
            let (rx, ry) = (e.x - p.x, e.y - p.y);
            let along = rx * dx + ry * dy;
            let across = (rx * dy - ry * dx).abs();
            if along > 0.0 && along < wall && across < ENEMY_HALF_WIDTH && best.is_none_or(|(b, _)| along < b)
            {
                best = Some((along, i));
            }
        }
        let Some((_, i)) = best else {
            return Shot::Missed;
        };
        let e = &mut self.enemies[i];
        e.health -= 1;
        self.stats.hits += 1;
        let killed = e.health <= 0;
        if killed {
            e.alive = false;
            self.stats.kills += 1;
        }
        Shot::Hit { enemy: i, killed }
    }

    /// The player loses `damage` health (counted in the stats).
    pub fn hurt(&mut self, damage: i32) {
        self.player.health -= damage;
        self.stats.damage_taken += damage.max(0) as u32;
    }

    /// The end of a tic: the clock, the weapon's and the flashes' timers.
    pub fn end_tic(&mut self) {
        self.tic += 1;
        self.player.cooldown = self.player.cooldown.saturating_sub(1);
        for e in &mut self.enemies {
            e.flash = e.flash.saturating_sub(1);
        }
    }

    /// The signed angle (radians in `(-pi, pi]`, positive to the right) from the view direction to the
    /// point `(x, y)`, and its distance.
    pub fn bearing(&self, x: f32, y: f32) -> (f32, f32) {
        let (rx, ry) = (x - self.player.x, y - self.player.y);
        let mut d = ry.atan2(rx) - self.player.angle;
        d = (d + std::f32::consts::PI).rem_euclid(std::f32::consts::TAU) - std::f32::consts::PI;
        (d, (rx * rx + ry * ry).sqrt())
    }

    /// The sprites of the living enemies and the flag, into `out` (cleared first).
    pub fn sprites(&self, out: &mut Vec<Sprite>) {
        out.clear();
        for e in self.enemies.iter().filter(|e| e.alive) {
            let kind = if e.flash > 0 {
                SpriteKind::EnemyFiring
            } else {
                SpriteKind::Enemy
            };
            out.push(Sprite { x: e.x, y: e.y, kind });
        }
        if let Some((x, y)) = self.flag {
            out.push(Sprite {
                x,
                y,
                kind: SpriteKind::Flag,
            });
        }
    }

    /// Append everything but the map (which the level's parameters decide) to `out`, in a length fixed
    /// by the number of enemies.
    pub fn save_state(&self, out: &mut Vec<u8>) {
        let flag = self.flag.unwrap_or((f32::NAN, f32::NAN));
        let rng = state::chacha_bytes(&self.rng);
        state::append(
            &(self.player, &self.enemies, flag, self.tic, self.stats, rng),
            out,
        );
    }

    /// Put back what [`World::save_state`] wrote; refused (and nothing changed) for a state with another
    /// number of enemies or another flag.
    pub fn load_state(&mut self, id: &str, bytes: &[u8]) -> Result<(), StateError> {
        type Saved = (Player, Vec<Enemy>, (f32, f32), u32, Stats, [u8; 56]);
        let (player, enemies, flag, tic, stats, rng): Saved = state::read(id, bytes)?;
        if enemies.len() != self.enemies.len() || flag.0.is_nan() != self.flag.is_none() {
            return Err(StateError {
                into: id.to_string(),
                reason: format!(
                    "the state has {} enemies and {} flag; this level has {} and {}",
                    enemies.len(),
                    if flag.0.is_nan() { "no" } else { "a" },
                    self.enemies.len(),
                    if self.flag.is_none() { "no" } else { "a" },
                ),
            });
        }
        self.player = player;
        self.enemies = enemies;
        self.flag = (!flag.0.is_nan()).then_some(flag);
        self.tic = tic;
        self.stats = stats;
        self.rng = state::chacha_from_bytes(&rng);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn room() -> World {
        let mut w = World::new(Map::room(8, 8, 1));
        w.start((256.0, 256.0, 0.0), 100, 3);
        w
    }

    #[test]
    fn walking_stops_at_walls_and_slides_along_them() {
        let mut w = room();
        for _ in 0..100 {
            w.walk(MOVE_SPEED, 0.0);
        }
        // The east wall's face is x = 448; the player keeps its radius from it.
        assert!(w.player.x <= 448.0 - PLAYER_RADIUS && w.player.x > 448.0 - PLAYER_RADIUS - MOVE_SPEED);
        w.player.angle = 0.3;
        let y = w.player.y;
        w.walk(MOVE_SPEED, 0.0);
        assert!(w.player.y > y, "slid along the wall");
    }

    #[test]
    fn turning_wraps_around() {
        let mut w = room();
        w.turn(-1.0);
        assert!((w.player.angle - (std::f32::consts::TAU - TURN_SPEED)).abs() < 1e-5);
        for _ in 0..72 {
            w.turn(1.0);
        }
        assert!(w.player.angle >= 0.0 && w.player.angle < std::f32::consts::TAU);
        assert!((w.player.angle - (std::f32::consts::TAU - TURN_SPEED)).abs() < 1e-3);
    }

    #[test]
    fn a_shot_hits_the_nearest_enemy_in_line_and_needs_a_ready_loaded_weapon() {
        let mut w = room();
        w.enemies = vec![
            Enemy::at(400.0, 256.0 + 10.0, 1),
            Enemy::at(350.0, 256.0 - 17.0, 2),
        ];
        assert_eq!(
            w.fire(),
            Shot::Hit {
                enemy: 1,
                killed: false
            }
        );
        assert_eq!(w.fire(), Shot::NotFired, "cooling down");
        for _ in 0..FIRE_COOLDOWN {
            w.end_tic();
        }
        assert_eq!(
            w.fire(),
            Shot::Hit {
                enemy: 1,
                killed: true
            }
        );
        for _ in 0..FIRE_COOLDOWN {
            w.end_tic();
        }
        assert_eq!(
            w.fire(),
            Shot::Hit {
                enemy: 0,
                killed: true
            }
        );
        for _ in 0..FIRE_COOLDOWN {
            w.end_tic();
        }
        assert_eq!(w.fire(), Shot::NotFired, "no ammo left");
        assert_eq!((w.stats.shots, w.stats.hits, w.stats.kills), (3, 3, 2));
        // Behind a wall or beside the line: a miss.
        let mut w = room();
        w.enemies = vec![Enemy::at(256.0, 256.0 + 30.0, 1)];
        assert_eq!(w.fire(), Shot::Missed);
    }

    #[test]
    fn a_saved_world_loads_back_and_refuses_another_level_s() {
        let mut w = room();
        w.enemies = vec![Enemy::at(300.0, 300.0, 1)];
        w.uniform(0.0, 1.0);
        let mut saved = Vec::new();
        w.save_state(&mut saved);
        let mut other = room();
        other.enemies = vec![Enemy::at(1.0, 1.0, 1)];
        other.load_state("test", &saved).unwrap();
        assert_eq!(other.enemies, w.enemies);
        assert_eq!(other.uniform(0.0, 1.0), w.uniform(0.0, 1.0));
        let mut two = room();
        two.enemies = vec![Enemy::at(1.0, 1.0, 1); 2];
        assert!(two.load_state("test", &saved).is_err());
        assert_eq!(two.enemies.len(), 2);
    }
}
