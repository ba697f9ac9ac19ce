//! The level's grid: cubes of [`CELL`] units, each cell empty or a wall with a texture.
//!
//! World coordinates are in units, x to the east (columns), y to the south (rows), as in the seed's
//! raycasting tutorial; cell `(c, r)` covers `[64c, 64c + 64) x [64r, 64r + 64)`. Everything outside the
//! grid counts as wall, so a ray or a step can never leave the map.

/// Side of one cube, in world units (the seed: 64x64x64).
pub const CELL: f32 = 64.0;

/// A rectangular grid of cells; `0` is empty, `1..=TEXTURES` a wall with that texture.
#[derive(Debug, Clone, PartialEq)]
pub struct Map {
    width: usize,
    height: usize,
    cells: Vec<u8>,
}

impl Map {
    /// A map from rows of text: `.` is floor, a digit `1`-`4` a wall with that texture, `#` a wall with
    /// texture 1. Rows must be equally long; the border is made wall where the rows leave it open, so
    /// a ray or a step never leaves the grid.
    pub fn parse(rows: &[&str]) -> Map {
        let width = rows.first().map_or(0, |r| r.len());
        assert!(
            rows.iter().all(|r| r.len() == width),
            "map rows of unequal length"
        );
        let cells = rows
            .iter()
            .flat_map(|r| r.bytes())
            .map(|b| match b {
                b'#' => 1,
                b'1'..=b'4' => b - b'0',
                _ => 0,
            })
            .collect();
        let mut map = Map {
            width,
            height: rows.len(),
            cells,
        };
        for r in 0..map.height {
            for c in 0..map.width {
                if (r == 0 || c == 0 || r + 1 == map.height || c + 1 == map.width)
                    && map.wall(c as i32, r as i32) == 0
                {
                    map.set(c, r, 1);
                }
            }
        }
        map
    }

    /// A `width x height` room: walls of `texture` all around, empty inside.
    pub fn room(width: usize, height: usize, texture: u8) -> Map {
        let mut map = Map {
            width,
            height,
            cells: vec![texture; width * height],
        };
        for r in 1..height.saturating_sub(1) {
            for c in 1..width.saturating_sub(1) {
                map.set(c, r, 0);
            }
        }
        map
    }

    pub fn width(&self) -> usize {
        self.width
    }

    pub fn height(&self) -> usize {
        self.height
    }

    /// The cells row by row (what [`super::raycast::cast`] walks).
    pub fn cells(&self) -> &[u8] {
        &self.cells
    }

    /// Set cell `(c, r)` (inside the grid) to `texture` (0: floor; the levels keep the border wall).
    pub fn set(&mut self, c: usize, r: usize, texture: u8) {
        self.cells[r * self.width + c] = texture;
    }

    /// The wall texture of cell `(c, r)`, 0 for floor; outside the grid, texture 1.
    #[inline]
    pub fn wall(&self, c: i32, r: i32) -> u8 {
        if c < 0 || r < 0 || c as usize >= self.width || r as usize >= self.height {
            return 1;
        }
        self.cells[r as usize * self.width + c as usize]
    }

    /// Whether the point `(x, y)` is inside a wall.
    #[inline]
    pub fn solid(&self, x: f32, y: f32) -> bool {
        // `as` truncates towards 0: negative coordinates are outside, hence wall, anyway.
        x < 0.0 || y < 0.0 || self.wall((x / CELL) as i32, (y / CELL) as i32) != 0
    }

    /// Whether a disc of `radius` at `(x, y)` touches a wall (checked at its bounding box's corners,
    /// enough for a radius below half a cell).
    pub fn blocked(&self, x: f32, y: f32, radius: f32) -> bool {
        [
            (-radius, -radius),
            (radius, -radius),
            (-radius, radius),
            (radius, radius),
        ]
        .iter()
        .any(|(dx, dy)| self.solid(x + dx, y + dy))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parsed_rows_and_rooms_have_walls_where_drawn_and_outside() {
        let m = Map::parse(&["#2#", "#.#", "###"]);
        assert_eq!((m.width(), m.height()), (3, 3));
        assert_eq!(m.wall(1, 0), 2);
        assert_eq!(m.wall(1, 1), 0);
        assert_eq!(m.wall(-1, 1), 1);
        assert_eq!(m.wall(1, 3), 1);
        assert!(!m.solid(96.0, 96.0) && m.solid(96.0, 63.9));
        assert!(m.blocked(70.0, 96.0, 16.0) && !m.blocked(96.0, 96.0, 16.0));
        assert_eq!(Map::room(3, 3, 1), Map::parse(&["###", "#.#", "###"]));
    }
}
