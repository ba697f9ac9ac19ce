//! The seed's projection (section 3.1.2) and the ray that finds the walls.
//!
//! The projection plane is 320x200 at distance 277 from the eye (FOV 60 degrees: 160 / tan 30 = 277.1),
//! one ray per column. A wall at corrected distance `d` is a slice `64 / d * 277` high; a view of
//! another width (the agent's 160x100) scales every length by `width / 320`, so it is the same
//! picture at half the resolution.
//!
//! Column `c` of `w` looks at `-30 + (c + 0.5) * 60 / w` degrees from the view direction (the centre
//! of the pixel, not its left edge as in the seed's "column 0 at -30"): so the rays of a 160-column
//! view lie halfway between two rays of the 320-column one, and the view is symmetric.
//!
//! [`cast`] walks the grid from cell boundary to cell boundary (the DDA of Amanatides and Woo), which is
//! the seed's horizontal/vertical intersections taken in order of distance, so the first wall met is
//! the nearer of the two without computing both.

use super::map::{CELL, Map};

/// Field of view, radians (60 degrees).
pub const FOV: f32 = std::f32::consts::FRAC_PI_3;
/// The seed's projection plane, in its own units (pixels of the person's view).
pub const PLANE_WIDTH: usize = 320;
pub const PLANE_HEIGHT: usize = 200;
/// Distance from the eye to the projection plane, in plane units.
pub const PLANE_DISTANCE: f32 = 277.0;
/// Wall height, world units; the eye is at half of it (the seed: player height 32).
pub const WALL_HEIGHT: f32 = CELL;
const INV_CELL: f32 = 1.0 / CELL;
/// Rays give up after this many cell boundaries (no map of a level is that large).
const MAX_STEPS: usize = 256;

/// The seed's formula (3.2): the projected height, in plane units, of a wall slice at corrected
/// distance `distance`.
#[inline]
pub fn slice_height(distance: f32) -> f32 {
    WALL_HEIGHT / distance * PLANE_DISTANCE
}

/// The angle of column `c` of a view `width` columns wide, from the view direction (radians, positive
/// to the right).
#[inline]
pub fn column_angle(c: usize, width: usize) -> f32 {
    -FOV / 2.0 + (c as f32 + 0.5) * FOV / width as f32
}

/// Where a ray met a wall.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Distance along the ray (not yet corrected for the fishbowl effect).
    pub distance: f32,
    /// The wall's texture, `1..=TEXTURES`.
    pub texture: u8,
    /// The texture column, `0..64`, left to right as the wall is seen.
    pub u: u32,
    /// A vertical grid line (an east or west face) was hit; those are drawn darker.
    pub vertical: bool,
}

/// The first wall a ray from `(x, y)` (inside the map) along the unit vector `(dx, dy)` meets.
///
/// This runs once per column of every frame, so it avoids what a plain x86-64 build makes slow: the
/// floors are `as` truncations (the coordinates are non-negative inside the map), there are two
/// divisions, and the cell is followed as an index into the grid (whose border is all wall, so a ray
/// stops before it could leave).
pub fn cast(map: &Map, x: f32, y: f32, dx: f32, dy: f32) -> Hit {
    let (c, r) = ((x * INV_CELL) as i32, (y * INV_CELL) as i32);
    let (inv_dx, inv_dy) = (1.0 / dx, 1.0 / dy);
    let width = map.width() as isize;
    let (step_x, step_y) = (
        if dx > 0.0 { 1 } else { -1 },
        if dy > 0.0 { width } else { -width },
    );
    // Distance along the ray between two vertical (x) or horizontal (y) grid lines, and to the first
    // of each (infinite along an axis the ray is parallel to: 1 / 0 is infinite).
    let (delta_x, delta_y) = (CELL * inv_dx.abs(), CELL * inv_dy.abs());
    let mut next_x = if dx > 0.0 {
        ((c + 1) as f32 * CELL - x) * inv_dx
    } else if dx < 0.0 {
        (c as f32 * CELL - x) * inv_dx
    } else {
        f32::INFINITY
    };
    let mut next_y = if dy > 0.0 {
        ((r + 1) as f32 * CELL - y) * inv_dy
    } else if dy < 0.0 {
        (r as f32 * CELL - y) * inv_dy
    } else {
        f32::INFINITY
    };
    let cells = map.cells();
    let mut at = r as isize * width + c as isize;
    for _ in 0..MAX_STEPS {
        // A branch, not a select: with a select each step waits for the last one's comparison (measured
        // nearly 3x slower), while the branch is predicted well enough along neighbouring rays.
        let (distance, vertical) = if next_x < next_y {
            at += step_x;
            let d = next_x;
            next_x += delta_x;
            (d, true)
        } else {
            at += step_y;
            let d = next_y;
            next_y += delta_y;
            (d, false)
        };
        // A negative index wraps to one far past the end: outside the grid either way, hence wall.
        let texture = cells.get(at as usize).copied().unwrap_or(1);
        if texture != 0 {
            let along = if vertical {
                y + distance * dy
            } else {
                x + distance * dx
            };
            // Within the map `along` is non-negative: its position within the cell is the texture
            // column.
            let mut u = (along.max(0.0) as u32) & 63;
            // Seen from the other side the texture would be mirrored: flip it so it reads left to right.
            if (vertical && dx < 0.0) || (!vertical && dy > 0.0) {
                u = 63 - u;
            }
            return Hit {
                distance,
                texture,
                u,
                vertical,
            };
        }
    }
    Hit {
        distance: MAX_STEPS as f32 * CELL,
        texture: 1,
        u: 0,
        vertical: false,
    }
}

/// Whether nothing solid lies on the segment from `a` to `b`.
pub fn line_of_sight(map: &Map, a: (f32, f32), b: (f32, f32)) -> bool {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let len = (dx * dx + dy * dy).sqrt();
    if len < 1e-3 {
        return true;
    }
    cast(map, a.0, a.1, dx / len, dy / len).distance >= len
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_plane_distance_is_the_fov_s() {
        let d = (PLANE_WIDTH as f32 / 2.0) / (FOV / 2.0).tan();
        assert!((d - PLANE_DISTANCE).abs() < 0.5, "{d}");
    }

    #[test]
    fn a_wall_straight_ahead_is_hit_at_its_distance_with_the_hand_computed_height() {
        // Eye at the centre of cell (1, 1) of a 6-wide room, looking east: the east wall's face is
        // the line x = 5 * 64 = 320, so 320 - 96 = 224 units ahead.
        let map = Map::room(6, 3, 2);
        let hit = cast(&map, 96.0, 96.0, 1.0, 0.0);
        assert_eq!(hit.distance, 224.0);
        assert_eq!(hit.texture, 2);
        assert!(hit.vertical);
        // 64 / 224 * 277 = 79.142857...
        assert!((slice_height(hit.distance) - 79.142_86).abs() < 1e-3);
        // Looking north: the wall face y = 64 is 32 units away; 64 / 32 * 277 = 554.
        let north = cast(&map, 96.0, 96.0, 0.0, -1.0);
        assert_eq!(north.distance, 32.0);
        assert!(!north.vertical);
        assert_eq!(slice_height(north.distance), 554.0);
    }

    #[test]
    fn an_oblique_ray_takes_the_nearer_of_the_two_intersections() {
        // 45 degrees south-east from (96, 96) in a 3x3 room: the corner (128, 128) region; the first
        // grid line crossed is at 32 units in both x and y, and both are walls.
        let map = Map::room(3, 3, 1);
        let s = std::f32::consts::FRAC_1_SQRT_2;
        let hit = cast(&map, 96.0, 80.0, s, s);
        // x = 128 is reached after 32 / s; y = 128 after 48 / s: the vertical face is nearer.
        assert!((hit.distance - 32.0 / s).abs() < 1e-3, "{hit:?}");
        assert!(hit.vertical);
    }

    #[test]
    fn line_of_sight_stops_at_walls() {
        let map = Map::parse(&["#####", "#.#.#", "#####"]);
        assert!(!line_of_sight(&map, (96.0, 96.0), (224.0, 96.0)));
        assert!(line_of_sight(&map, (80.0, 96.0), (110.0, 90.0)));
    }
}
