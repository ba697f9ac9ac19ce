//! What things look like, generated in code: four 64x64 wall textures, three 64x64 sprites and the
//! flat floor and ceiling shading, in RGB for the person's view and in grey (their luma, [`luma`]) for
//! the agent's, so the two views show the same picture.
//!
//! A [`Look`] holds every texel ready to copy: wall textures column by column (a slice is one column),
//! a lit and a dark version of each (east and west faces are drawn darker, as in Wolfenstein 3D, so
//! corners read without lighting), and sprites with a mask of their opaque texels.

use std::ops::Range;

/// Texels per side of a texture.
pub const SIZE: usize = 64;
const TEXELS: usize = SIZE * SIZE;
/// Wall textures, numbered `1..=TEXTURES` in a map.
pub const TEXTURES: usize = 4;
/// Shades of the floor and ceiling gradient, from the horizon (0) to the edge of the view.
pub const SHADES: usize = 256;
/// Brightness of the dark (east and west) faces, in 1/256.
const DARK: u32 = 176;

/// The sprites there are.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SpriteKind {
    Enemy,
    /// An enemy in the tic it shoots: the same figure with a muzzle flash.
    EnemyFiring,
    Flag,
}

const SPRITES: usize = 3;

impl SpriteKind {
    fn index(self) -> usize {
        self as usize
    }
}

/// Half the width of the enemy figure in texels, which is world units: a shot within this distance
/// of an enemy's centre hits it (`world.rs` uses it, so what is hit is what is seen).
pub const ENEMY_HALF_WIDTH: f32 = 18.0;

/// Every texel of the world in pixels of type `P` (`u8` grey or `[u8; 3]` RGB).
#[derive(Debug, Clone)]
pub struct Look<P> {
    /// `TEXTURES x 2 (lit, dark) x SIZE columns x SIZE rows`.
    walls: Vec<P>,
    /// `SPRITES x SIZE columns x SIZE rows`, with `mask` true where opaque.
    sprites: Vec<P>,
    mask: Vec<bool>,
    /// Per sprite column (`SPRITES x SIZE`), the rows from its first opaque texel to its last (empty
    /// where it has none): the drawing skips what lies outside.
    opaque: Vec<Range<usize>>,
    pub floor: Vec<P>,
    pub ceiling: Vec<P>,
}

/// The grey of an RGB colour (ITU-R BT.601 weights in 1/256, rounded): the agent's view is the person's
/// view through this.
#[inline]
pub fn luma([r, g, b]: [u8; 3]) -> u8 {
    ((77 * r as u32 + 150 * g as u32 + 29 * b as u32 + 128) >> 8) as u8
}

impl Look<[u8; 3]> {
    /// The colours of everything.
    pub fn rgb() -> Look<[u8; 3]> {
        let mut walls = Vec::with_capacity(TEXTURES * 2 * TEXELS);
        for t in 1..=TEXTURES as u8 {
            for dark in [false, true] {
                for u in 0..SIZE {
                    for v in 0..SIZE {
                        let c = wall_texel(t, u, v);
                        walls.push(if dark { scale(c, DARK) } else { c });
                    }
                }
            }
        }
        let (mut sprites, mut mask) = (
            Vec::with_capacity(SPRITES * TEXELS),
            Vec::with_capacity(SPRITES * TEXELS),
        );
        for kind in [SpriteKind::Enemy, SpriteKind::EnemyFiring, SpriteKind::Flag] {
            debug_assert_eq!(sprites.len(), kind.index() * TEXELS);
            for u in 0..SIZE {
                for v in 0..SIZE {
                    let t = sprite_texel(kind, u, v);
                    mask.push(t.is_some());
                    sprites.push(t.unwrap_or([0, 0, 0]));
                }
            }
        }
        let opaque = mask
            .chunks_exact(SIZE)
            .map(|column| {
                let first = column.iter().position(|&m| m).unwrap_or(0);
                first..column.iter().rposition(|&m| m).map_or(0, |last| last + 1)
            })
            .collect();
        let gradient = |base: [u8; 3]| -> Vec<[u8; 3]> {
            (0..SHADES)
                .map(|s| scale(base, 64 + (192 * s / (SHADES - 1)) as u32))
                .collect()
        };
        Look {
            walls,
            sprites,
            mask,
            opaque,
            floor: gradient([112, 104, 92]),
            ceiling: gradient([72, 72, 84]),
        }
    }

    /// The same look in grey.
    pub fn gray() -> Look<u8> {
        let rgb = Look::rgb();
        let g = |v: &[[u8; 3]]| v.iter().map(|&c| luma(c)).collect();
        Look {
            walls: g(&rgb.walls),
            sprites: g(&rgb.sprites),
            mask: rgb.mask,
            opaque: rgb.opaque,
            floor: g(&rgb.floor),
            ceiling: g(&rgb.ceiling),
        }
    }
}

impl<P: Copy> Look<P> {
    /// Column `u` of wall texture `texture` (`1..=TEXTURES`), top to bottom.
    #[inline]
    pub fn wall_column(&self, texture: u8, dark: bool, u: u32) -> &[P; SIZE] {
        let t = (texture as usize).clamp(1, TEXTURES) - 1;
        let at = ((t * 2 + dark as usize) * SIZE + (u as usize & (SIZE - 1))) * SIZE;
        column(&self.walls, at)
    }

    /// Column `u` of a sprite and its mask, top to bottom.
    #[inline]
    pub fn sprite_column(&self, kind: SpriteKind, u: usize) -> (&[P; SIZE], &[bool; SIZE]) {
        let at = (kind.index() * SIZE + (u & (SIZE - 1))) * SIZE;
        (column(&self.sprites, at), column(&self.mask, at))
    }

    /// The rows of column `u` of a sprite from its first opaque texel to its last (empty if it has none).
    #[inline]
    pub fn sprite_opaque(&self, kind: SpriteKind, u: usize) -> Range<usize> {
        self.opaque[kind.index() * SIZE + (u & (SIZE - 1))].clone()
    }
}

/// The `SIZE` texels from `at` (a column: the look's vectors are whole columns).
#[inline]
fn column<T>(texels: &[T], at: usize) -> &[T; SIZE] {
    texels[at..at + SIZE].try_into().expect("the slice is SIZE long")
}

fn scale([r, g, b]: [u8; 3], by: u32) -> [u8; 3] {
    let s = |x: u8| ((x as u32 * by) >> 8).min(255) as u8;
    [s(r), s(g), s(b)]
}

/// A small integer hash of a texel, for texture grain.
fn noise(u: usize, v: usize, salt: u32) -> i32 {
    let mut h = (u as u32).wrapping_mul(0x9E37_79B1) ^ (v as u32).wrapping_mul(0x85EB_CA77) ^ salt;
    h ^= h >> 15;
    h = h.wrapping_mul(0x2C1B_3C6D);
    h ^= h >> 12;
    (h & 31) as i32 - 16
}

fn add([r, g, b]: [u8; 3], d: i32) -> [u8; 3] {
    let a = |x: u8| (x as i32 + d).clamp(0, 255) as u8;
    [a(r), a(g), a(b)]
}

/// Texture 1: grey stone blocks; 2: red brick; 3: wooden planks; 4: blue metal panels with rivets.
fn wall_texel(texture: u8, u: usize, v: usize) -> [u8; 3] {
    match texture {
        1 => {
            let row = v / 16;
            let shift = if row.is_multiple_of(2) { 0 } else { 16 };
            if v.is_multiple_of(16) || (u + shift).is_multiple_of(32) {
                [60, 60, 64]
            } else {
                add(
                    [128, 128, 132],
                    noise(u, v, 1) + 6 * ((u + shift) / 32 % 2) as i32,
                )
            }
        }
        2 => {
            let row = v / 8;
            let shift = if row.is_multiple_of(2) { 0 } else { 8 };
            if v % 8 == 7 || (u + shift) % 16 == 15 {
                [150, 146, 140]
            } else {
                add([150, 58, 40], noise(u, v, 2) / 2)
            }
        }
        3 => {
            if u.is_multiple_of(16) {
                [58, 38, 20]
            } else {
                let grain = ((v as i32 * 3 + (u as i32 % 16) * 7) % 11) - 5;
                add([132, 90, 48], grain * 2 + noise(u, v, 3) / 4)
            }
        }
        _ => {
            let (pu, pv) = (u % 32, v % 32);
            let rivet = (pu == 4 || pu == 27) && (pv == 4 || pv == 27);
            if rivet {
                [200, 204, 220]
            } else if pu == 0 || pv == 0 {
                [30, 34, 60]
            } else {
                add([64, 76, 150], noise(u, v, 4) / 4)
            }
        }
    }
}

/// The sprites, drawn in a 64x64 box that stands on the floor: `None` is transparent.
fn sprite_texel(kind: SpriteKind, u: usize, v: usize) -> Option<[u8; 3]> {
    let (x, y) = (u as i32, v as i32);
    let disc = |cx: i32, cy: i32, r: i32| (x - cx).pow(2) + (y - cy).pow(2) <= r * r;
    match kind {
        SpriteKind::Enemy | SpriteKind::EnemyFiring => {
            if kind == SpriteKind::EnemyFiring && disc(32, 30, 6) {
                return Some([255, 240, 120]);
            }
            let half = ENEMY_HALF_WIDTH as i32;
            if disc(32, 13, 7) {
                Some([210, 170, 130])
            } else if (22..42).contains(&x) && (21..46).contains(&y) {
                Some(add([96, 120, 60], noise(u, v, 5) / 4))
            } else if (32 - half..22).contains(&x) && (22..40).contains(&y)
                || (42..32 + half).contains(&x) && (22..40).contains(&y)
            {
                Some([84, 104, 52])
            } else if ((23..30).contains(&x) || (34..41).contains(&x)) && (46..64).contains(&y) {
                Some([56, 48, 40])
            } else {
                None
            }
        }
        SpriteKind::Flag => {
            if (20..23).contains(&x) && (4..64).contains(&y) {
                Some([170, 170, 170])
            } else if (23..50).contains(&x) && (6..28).contains(&y) {
                Some(add([240, 210, 40], noise(u, v, 6) / 4))
            } else {
                None
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_grey_look_is_the_luma_of_the_colours() {
        let (rgb, gray) = (Look::rgb(), Look::gray());
        for t in 1..=TEXTURES as u8 {
            for dark in [false, true] {
                let (c, g) = (rgb.wall_column(t, dark, 5), gray.wall_column(t, dark, 5));
                assert!(c.iter().zip(g).all(|(&c, &g)| luma(c) == g));
            }
        }
        let (c, m) = rgb.sprite_column(SpriteKind::Enemy, 32);
        assert!(m.iter().any(|&m| m) && m.iter().any(|&m| !m));
        assert_eq!(luma(c[30]), gray.sprite_column(SpriteKind::Enemy, 32).0[30]);
        assert_eq!((luma([255, 255, 255]), luma([0, 0, 0])), (255, 0));
    }

    #[test]
    fn the_enemy_is_as_wide_as_its_hit_box() {
        let look = Look::rgb();
        let opaque: Vec<usize> = (0..SIZE)
            .filter(|&u| look.sprite_column(SpriteKind::Enemy, u).1.iter().any(|&m| m))
            .collect();
        assert_eq!(opaque.first(), Some(&(32 - ENEMY_HALF_WIDTH as usize)));
        assert_eq!(opaque.last(), Some(&(32 + ENEMY_HALF_WIDTH as usize - 1)));
        // Each column's opaque rows span exactly its mask's opaque texels.
        for kind in [SpriteKind::Enemy, SpriteKind::EnemyFiring, SpriteKind::Flag] {
            for u in 0..SIZE {
                let (rows, mask) = (look.sprite_opaque(kind, u), look.sprite_column(kind, u).1);
                let any = mask.iter().any(|&m| m);
                assert_eq!(rows.is_empty(), !any, "{kind:?} column {u}");
                assert!(mask.iter().enumerate().all(|(v, &m)| !m || rows.contains(&v)));
                assert!(!any || (mask[rows.start] && mask[rows.end - 1]));
            }
        }
    }
}
