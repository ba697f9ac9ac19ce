//! The scripted policy of each level: the bar a trained agent is measured against. They read the
//! world (where the enemies are), not the pixels.
//!
//! - Basic: step sideways until the enemy is straight ahead, then shoot.
//! - Defend The Center: turn to the nearest enemy, shoot when the shot would hit it.
//! - Deadly Corridor: shoot the nearest enemy in sight within [`ENGAGE`], otherwise walk towards the
//!   flag (turning to face it first).
//!
//! A shot is taken only when it would hit: the ray from the eye passes within 80% of the enemy's
//! half-width of its centre. Where the 5-degree turning step cannot bring a far enemy into that
//! window, Defend keeps turning (the enemy comes closer) and Corridor walks on (it gets closer).

use super::raycast::line_of_sight;
use super::texture::ENEMY_HALF_WIDTH;
use super::world::{Enemy, TURN_SPEED, World};

/// Deadly Corridor: enemies further than this are walked towards, not shot at.
pub const ENGAGE: f32 = 400.0;

/// Whether a shot now would hit `e` (if nothing else is in the way).
fn on_target(w: &World, e: &Enemy) -> bool {
    let (bearing, d) = w.bearing(e.x, e.y);
    bearing.abs() < std::f32::consts::FRAC_PI_2 && d * bearing.sin().abs() < 0.8 * ENEMY_HALF_WIDTH
}

/// The level's turning action towards `bearing` (negative: to the left).
fn turn_towards(bearing: f32, left: usize, right: usize) -> usize {
    if bearing < 0.0 { left } else { right }
}

fn nearest(w: &World, seen: impl Fn(&Enemy) -> bool) -> Option<&Enemy> {
    w.enemies
        .iter()
        .filter(|e| e.alive && seen(e))
        .min_by(|a, b| w.bearing(a.x, a.y).1.total_cmp(&w.bearing(b.x, b.y).1))
}

/// Basic: 0 move left, 1 move right, 2 shoot.
pub fn basic(w: &World) -> usize {
    let Some(e) = w.enemies.first().filter(|e| e.alive) else {
        return 2;
    };
    if on_target(w, e) {
        return 2;
    }
    // Sideways offset of the enemy, positive to the right.
    let (s, c) = w.player.angle.sin_cos();
    let right = -(e.x - w.player.x) * s + (e.y - w.player.y) * c;
    if right < 0.0 { 0 } else { 1 }
}

/// Defend The Center: 0 turn left, 1 turn right, 2 shoot.
pub fn defend(w: &World) -> usize {
    match nearest(w, |_| true) {
        Some(e) if on_target(w, e) => 2,
        Some(e) => turn_towards(w.bearing(e.x, e.y).0, 0, 1),
        None => 2,
    }
}

/// Deadly Corridor: 0 forward, 1 backward, 2 turn left, 3 turn right, 4 shoot.
pub fn corridor(w: &World) -> usize {
    let eye = (w.player.x, w.player.y);
    let target = nearest(w, |e| {
        w.bearing(e.x, e.y).1 < ENGAGE && line_of_sight(&w.map, eye, (e.x, e.y))
    });
    if let Some(e) = target {
        let (bearing, _) = w.bearing(e.x, e.y);
        if on_target(w, e) {
            return 4;
        }
        // As close to the enemy's bearing as the turning step allows but still off its figure: walk
        // on towards it, which widens the figure.
        return if bearing.abs() > TURN_SPEED / 2.0 {
            turn_towards(bearing, 2, 3)
        } else {
            0
        };
    }
    let Some((fx, fy)) = w.flag else {
        return 0;
    };
    let (bearing, _) = w.bearing(fx, fy);
    if bearing.abs() > 2.0 * TURN_SPEED {
        turn_towards(bearing, 2, 3)
    } else {
        0
    }
}
