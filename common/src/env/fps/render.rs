//! Drawing one frame: one ray per column for the walls, then the sprites behind a per-column depth
//! buffer.
//!
//! A [`View`] is one resolution (the agent's 160x100, the person's 320x200); it keeps the cosine and
//! sine of every column's angle and its buffers, so a frame costs one [`cast`] per column and the
//! pixels, with no trigonometry per column and no allocation. The frame is filled row by row with the
//! floor and ceiling shades; every column's ray and slice are found, then each wall slice is copied
//! from its texture column with a 16.16 fixed-point step, then the sprites are drawn far to near where
//! they are nearer than the wall (only the rows and columns of their opaque texels).
//! The same code draws grey (`u8`) and RGB (`[u8; 3]`) pixels: only the [`Look`] differs.

use super::map::Map;
use super::raycast::{FOV, PLANE_HEIGHT, PLANE_WIDTH, cast, slice_height};
use super::texture::{Look, SHADES, SIZE, SpriteKind};

/// Where the eye is and where it looks (radians; 0 is east, increasing clockwise on the map, since y
/// points south).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Eye {
    pub x: f32,
    pub y: f32,
    pub angle: f32,
}

/// A thing to draw at a point on the floor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sprite {
    pub x: f32,
    pub y: f32,
    pub kind: SpriteKind,
}

/// One column's wall slice: the rows `[y0, y1)` it covers, the 16.16 texture row of `y0` and the step
/// per row, and the texture column.
#[derive(Debug, Clone, Copy, Default)]
struct Slice {
    y0: usize,
    y1: usize,
    v: u32,
    step: u32,
    texture: u8,
    dark: bool,
    u: u32,
}

/// One resolution's tables and buffers.
#[derive(Debug, Clone)]
pub struct View {
    width: usize,
    height: usize,
    /// Pixels per plane unit: `width / 320`.
    scale: f32,
    /// Texture rows per pixel of a slice per unit of distance: `SIZE / (WALL_HEIGHT * 277 * scale)`.
    texel_per_distance: f32,
    /// Cosine and sine of each column's angle from the view direction ([`super::raycast::column_angle`]).
    ray_cos: Vec<f32>,
    ray_sin: Vec<f32>,
    /// The corrected wall distance of each column in the last frame.
    depth: Vec<f32>,
    /// The wall slice of each column in the frame being drawn.
    slices: Vec<Slice>,
    /// The floor or ceiling shade of each row.
    row_shade: Vec<usize>,
    /// Sprites of the frame being drawn: (distance ahead, index), nearest last.
    order: Vec<(f32, usize)>,
}

impl View {
    /// The agent's view: the seed's observation, (100, 160, 1).
    pub const AGENT: (usize, usize) = (160, 100);
    /// The person's view: the seed's projection plane.
    pub const PERSON: (usize, usize) = (PLANE_WIDTH, PLANE_HEIGHT);

    /// A view `width x height` pixels, of the plane's aspect ratio (320:200).
    pub fn new((width, height): (usize, usize)) -> View {
        assert_eq!(
            width * PLANE_HEIGHT,
            height * PLANE_WIDTH,
            "a view has the plane's 320:200 shape"
        );
        let (ray_cos, ray_sin) = (0..width)
            .map(|c| {
                let b = super::raycast::column_angle(c, width);
                (b.cos(), b.sin())
            })
            .unzip();
        let half = height as f32 / 2.0;
        let row_shade = (0..height)
            .map(|r| {
                let off = ((r as f32 + 0.5 - half).abs() / half).min(1.0);
                (off * (SHADES - 1) as f32) as usize
            })
            .collect();
        View {
            width,
            height,
            scale: width as f32 / PLANE_WIDTH as f32,
            texel_per_distance: SIZE as f32 / (slice_height(1.0) * width as f32 / PLANE_WIDTH as f32),
            ray_cos,
            ray_sin,
            depth: vec![0.0; width],
            slices: vec![Slice::default(); width],
            row_shade,
            order: Vec::new(),
        }
    }

    pub fn width(&self) -> usize {
        self.width
    }

    pub fn height(&self) -> usize {
        self.height
    }

    /// The corrected wall distance of each column of the last frame drawn.
    pub fn depth(&self) -> &[f32] {
        &self.depth
    }

    /// The rows `[y0, y1)` a slice of projected height `h` pixels covers, and the 16.16 texture row of
    /// `y0` and the step per row (`step = SIZE / h`, which the caller has without a division). Rows
    /// are in the slice when their centre is; the slice is centred on the horizon (the eye is at half
    /// the wall height).
    #[inline]
    fn slice_rows(&self, h: f32, step: f32) -> (usize, usize, u32, u32) {
        let top = float(self.height) / 2.0 - h / 2.0;
        let y0 = ceil_at_least_0(top - 0.5);
        let y1 = ceil_at_least_0(top + h - 0.5).min(self.height);
        let v0 = (float(y0) + 0.5 - top) * step;
        (y0, y1, (v0 * 65536.0) as u32, (step * 65536.0) as u32)
    }

    /// Draw the frame seen from `eye` into `out` (row-major, `width * height` pixels).
    pub fn draw<P: Copy>(&mut self, look: &Look<P>, map: &Map, eye: Eye, sprites: &[Sprite], out: &mut [P]) {
        let (w, half) = (self.width, self.height / 2);
        assert_eq!(out.len(), w * self.height, "the frame has the view's size");
        for (r, row) in out.chunks_exact_mut(w).enumerate() {
            let shade = self.row_shade[r];
            row.fill(if r < half {
                look.ceiling[shade]
            } else {
                look.floor[shade]
            });
        }
        // First every column's ray and slice, then the pixels: the rays' arithmetic (a division, the
        // conversions) of neighbouring columns then overlaps, where column by column each waited for
        // its own.
        let (sa, ca) = eye.angle.sin_cos();
        for c in 0..w {
            let (rc, rs) = (self.ray_cos[c], self.ray_sin[c]);
            let (dx, dy) = (ca * rc - sa * rs, sa * rc + ca * rs);
            let hit = cast(map, eye.x, eye.y, dx, dy);
            // The fishbowl correction: the distance perpendicular to the view plane.
            let distance = (hit.distance * rc).max(1.0);
            self.depth[c] = distance;
            // 64 / distance * 277 plane units (the seed's formula, `slice_height`) in pixels; the texture
            // step SIZE / h is then a product.
            let (h, step) = (
                slice_height(distance) * self.scale,
                distance * self.texel_per_distance,
            );
            let (y0, y1, v, step) = self.slice_rows(h, step);
            self.slices[c] = Slice {
                y0,
                y1,
                v,
                step,
                texture: hit.texture,
                dark: hit.vertical,
                u: hit.u,
            };
        }
        for (c, s) in self.slices.iter().enumerate() {
            let (y0, y1, mut v, step) = (s.y0, s.y1, s.v, s.step);
            let texels = look.wall_column(s.texture, s.dark, s.u);
            // Down the column, one texel copy per pixel (the frame is 16 kB: the strided stores stay in
            // the L1 cache).
            if y1 > y0 {
                for px in out[y0 * w + c..=(y1 - 1) * w + c].iter_mut().step_by(w) {
                    *px = texels[(v >> 16) as usize & (SIZE - 1)];
                    v = v.wrapping_add(step);
                }
            }
        }
        self.draw_sprites(look, eye, sprites, out);
    }

    fn draw_sprites<P: Copy>(&mut self, look: &Look<P>, eye: Eye, sprites: &[Sprite], out: &mut [P]) {
        let (sa, ca) = eye.angle.sin_cos();
        self.order.clear();
        for (i, s) in sprites.iter().enumerate() {
            let ahead = (s.x - eye.x) * ca + (s.y - eye.y) * sa;
            if ahead > 1.0 {
                self.order.push((ahead, i));
            }
        }
        self.order
            .sort_unstable_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
        let w = self.width;
        for k in 0..self.order.len() {
            let (ahead, i) = self.order[k];
            let s = sprites[i];
            let right = -(s.x - eye.x) * sa + (s.y - eye.y) * ca;
            let beta = right.atan2(ahead);
            if beta.abs() > FOV {
                continue;
            }
            // Continuous screen x of the centre (column c spans [c, c + 1)), and the sprite's size: a
            // 64-unit box, as high as a wall slice at its distance.
            let centre = (beta + FOV / 2.0) / FOV * float(w);
            let size = slice_height(ahead) * self.scale;
            let left = centre - size / 2.0;
            let c0 = ceil_at_least_0(left - 0.5);
            let c1 = ceil_at_least_0(left + size - 0.5).min(w);
            let (y0, y1, v0, step) = self.slice_rows(size, SIZE as f32 / size);
            let n = y1.saturating_sub(y0);
            // Down a column the texel row only grows (v0, then by step): unless it runs past the
            // texture's bottom (and `& (SIZE - 1)` wraps it), the rows above and below the column's
            // opaque texels are skipped.
            let monotone = n == 0 || v0 as u64 + (n as u64 - 1) * (step as u64) < (SIZE as u64) << 16;
            for c in c0..c1 {
                if self.depth[c] <= ahead {
                    continue;
                }
                let u = (((float(c) + 0.5 - left) / size * SIZE as f32) as u32 as usize).min(SIZE - 1);
                let opaque = look.sprite_opaque(s.kind, u);
                let (k0, k1) = if monotone {
                    (
                        first_reaching(v0, step, opaque.start, n),
                        first_reaching(v0, step, opaque.end, n),
                    )
                } else {
                    (0, n)
                };
                if opaque.is_empty() || k1 <= k0 {
                    continue;
                }
                let (texels, mask) = look.sprite_column(s.kind, u);
                let mut v = v0.wrapping_add((k0 as u32).wrapping_mul(step));
                for px in out[(y0 + k0) * w + c..].iter_mut().step_by(w).take(k1 - k0) {
                    let t = (v >> 16) as usize & (SIZE - 1);
                    // A select, not a jump: the outline's texels come in no order a predictor learns.
                    *px = if mask[t] { texels[t] } else { *px };
                    v = v.wrapping_add(step);
                }
            }
        }
    }
}

/// `max(ceil(x), 0)` as an index, without a call to `ceilf` (a plain x86-64 build has no rounding
/// instruction); large values saturate.
#[inline]
fn ceil_at_least_0(x: f32) -> usize {
    // Branch-free: this runs a few times per column. Through `i64`, which x86-64 converts from and to
    // `f32` in one instruction each (`usize` takes a dozen).
    let x = x.max(0.0);
    let t = x as i64;
    (t + ((t as f32) < x) as i64) as usize
}

/// The first of `n` pixels, whose 16.16 texel positions go from `v0` by `step`, at texel row `row` or
/// below it; `n` if none is.
#[inline]
fn first_reaching(v0: u32, step: u32, row: usize, n: usize) -> usize {
    let target = (row as u64) << 16;
    match target.checked_sub(v0 as u64) {
        None | Some(0) => 0,
        Some(_) if step == 0 => n,
        Some(gap) => (gap.div_ceil(step as u64) as usize).min(n),
    }
}

/// `n as f32` for a pixel count or index: one instruction through `i64`, where `usize` takes a dozen.
#[inline]
fn float(n: usize) -> f32 {
    n as i64 as f32
}

#[cfg(test)]
mod tests {
    use super::super::texture::luma;
    use super::*;

    /// A 12 x 7 room with a pillar, seen from near its west wall looking a little north of east.
    fn scene() -> (Map, Eye, Vec<Sprite>) {
        let mut map = Map::room(12, 7, 1);
        map.set(6, 2, 2);
        map.set(9, 4, 3);
        map.set(11, 3, 4);
        let eye = Eye {
            x: 100.0,
            y: 230.0,
            angle: -0.15,
        };
        let sprites = vec![
            Sprite {
                x: 420.0,
                y: 250.0,
                kind: SpriteKind::Enemy,
            },
            Sprite {
                x: 300.0,
                y: 120.0,
                kind: SpriteKind::Flag,
            },
        ];
        (map, eye, sprites)
    }

    #[test]
    fn a_flat_wall_straight_ahead_has_equal_slices_of_the_formula_s_height() {
        // Facing a wall 128 units away square on: every column's corrected distance is 128 (the
        // fishbowl correction), so every slice is 64 / 128 * 277 = 138.5 plane units, 69.25 pixels at
        // 160x100: the rows whose centres y + 0.5 lie in [50 - 34.625, 50 + 34.625), i.e. 15..=84.
        let map = Map::room(12, 12, 1);
        let eye = Eye {
            x: 64.0 * 6.0,
            y: 64.0 + 128.0,
            angle: -std::f32::consts::FRAC_PI_2,
        };
        let mut view = View::new(View::AGENT);
        let mut frame = vec![0u8; 160 * 100];
        view.draw(&Look::gray(), &map, eye, &[], &mut frame);
        for &d in view.depth() {
            assert!((d - 128.0).abs() < 1e-3, "{d}");
        }
        for c in 0..160 {
            let h = slice_height(view.depth[c]) * view.scale;
            let (y0, y1, _, _) = view.slice_rows(h, SIZE as f32 / h);
            assert_eq!((y0, y1), (15, 85), "column {c}");
            // And the frame shows it: the wall's texels from row 15 to 84, floor and ceiling around.
            assert_ne!(frame[14 * 160 + c], frame[15 * 160 + c]);
        }
        // Without the correction the edges would be further: 128 / cos(29.8 degrees) = 147.5.
        let raw = 128.0 / view.ray_cos[0];
        assert!((raw - 147.5).abs() < 0.2, "{raw}");
    }

    #[test]
    fn the_agent_s_view_is_the_person_s_view_downscaled() {
        // The 320x200 RGB frame through luma, averaged 2x2, against the 160x100 grey frame drawn
        // directly: they differ only where an edge (a slice end, a sprite's outline, a texel boundary)
        // falls inside a 2x2 block, or a texel the 160-column view skips. Tolerance: mean absolute
        // difference below 4 grey levels (of 255), and 95% of the pixels within 24 (measured: 3.1 and
        // 96.6%).
        let (map, eye, sprites) = scene();
        let mut person = View::new(View::PERSON);
        let mut rgb = vec![[0u8; 3]; 320 * 200];
        person.draw(&Look::rgb(), &map, eye, &sprites, &mut rgb);
        let mut agent = View::new(View::AGENT);
        let mut gray = vec![0u8; 160 * 100];
        agent.draw(&Look::gray(), &map, eye, &sprites, &mut gray);
        let (mut sum, mut close) = (0u64, 0usize);
        for r in 0..100 {
            for c in 0..160 {
                let at = |dr: usize, dc: usize| luma(rgb[(2 * r + dr) * 320 + 2 * c + dc]) as u32;
                let down = (at(0, 0) + at(0, 1) + at(1, 0) + at(1, 1) + 2) / 4;
                let d = (down as i32 - gray[r * 160 + c] as i32).unsigned_abs();
                sum += d as u64;
                close += (d <= 24) as usize;
            }
        }
        let mean = sum as f64 / 16000.0;
        assert!(mean < 4.0, "mean difference {mean}");
        assert!(close as f64 / 16000.0 > 0.95, "{close} of 16000 within 24");
        // The sprites are there: the enemy's and the flag's colours appear.
        assert!(rgb.iter().any(|&p| p[0] > 200 && p[1] > 160 && p[2] < 120));
    }

    /// FNV-1a, 64 bits: a fingerprint of frames.
    fn fnv(hash: &mut u64, bytes: &[u8]) {
        for &b in bytes {
            *hash = (*hash ^ b as u64).wrapping_mul(0x100_0000_01b3);
        }
    }

    /// The fingerprints of the frames of seeded runs of `L` (400 tics from each of 3 seeds, a finished
    /// episode followed by the next): the agent's view every tic, the person's every 10th, drawn from
    /// the world with views of their own (so what the env does with a frame after drawing it does
    /// not matter). The actions alternate runs of the scripted policy and of
    /// fixed pseudo-random ones, so the player turns, walks into walls and meets enemies close up.
    fn fingerprints<L: super::super::Level>(params: &super::super::FpsParams) -> [u64; 2] {
        use crate::env::{Action, Env};
        let mut env = super::super::Fps::<L>::new(params);
        let (mut agent, mut person) = (View::new(View::AGENT), View::new(View::PERSON));
        let (gray, rgb) = (Look::gray(), Look::rgb());
        let (mut frame, mut colour) = (vec![0u8; 160 * 100], vec![[0u8; 3]; 320 * 200]);
        let mut sprites = Vec::new();
        let (mut a, mut p) = (0xcbf2_9ce4_8422_2325u64, 0xcbf2_9ce4_8422_2325u64);
        let mut obs = vec![0u8; 160 * 100];
        let mut z = 0x9e37_79b9_7f4a_7c15u64;
        for seed in 0..3 {
            env.reset_u8(Some(seed), &mut obs);
            for t in 0..400 {
                let world = &env.world;
                world.sprites(&mut sprites);
                agent.draw(&gray, &world.map, world.eye(), &sprites, &mut frame);
                fnv(&mut a, &frame);
                if t % 10 == 0 {
                    person.draw(&rgb, &world.map, world.eye(), &sprites, &mut colour);
                    fnv(&mut p, colour.as_flattened());
                }
                z = z
                    .wrapping_mul(6_364_136_223_846_793_005)
                    .wrapping_add(1_442_695_040_888_963_407);
                let action = if (t / 40) % 2 == 0 {
                    env.scripted_action()
                } else {
                    (z >> 33) as usize % L::ACTIONS.len()
                };
                let s = env.step_u8(Action::Discrete(action), &mut obs);
                if s.terminated || s.truncated {
                    env.reset_u8(None, &mut obs);
                }
            }
        }
        [a, p]
    }

    /// The renderer draws exactly the frames it drew when these fingerprints were taken (commit
    /// 8b7ee01): a change that is only meant to be faster must keep every pixel of both views.
    #[test]
    fn the_frames_of_seeded_runs_of_every_level_are_unchanged() {
        use super::super::{Basic, DeadlyCorridor, DefendTheCenter, Difficulty, FpsParams};
        let at = |difficulty| FpsParams {
            difficulty,
            ..FpsParams::default()
        };
        let got = [
            fingerprints::<Basic>(&FpsParams::default()),
            fingerprints::<DefendTheCenter>(&FpsParams::default()),
            fingerprints::<DeadlyCorridor>(&at(Difficulty::Easy)),
            fingerprints::<DeadlyCorridor>(&at(Difficulty::Medium)),
            fingerprints::<DeadlyCorridor>(&at(Difficulty::Hard)),
        ];
        let want: [[u64; 2]; 5] = [
            [0x0482_3fe0_74c2_db9a, 0x2cbf_0893_2a6a_263b],
            [0x3c04_ec63_713c_1c4d, 0xece7_55db_1b8b_d91e],
            [0xd3f5_67b8_c50d_c0b0, 0x06e5_b1be_1177_0f79],
            [0xcf0e_8bfe_7ca3_7274, 0x7b55_c051_68f2_489e],
            [0xfbf1_17d0_a145_9b12, 0x1431_403a_53ef_24c9],
        ];
        assert_eq!(got, want, "{got:#x?}");
    }

    #[test]
    fn a_sprite_behind_a_wall_is_hidden_by_the_depth_buffer() {
        let map = Map::parse(&["#######", "#.....#", "#..2..#", "#.....#", "#######"]);
        let eye = Eye {
            x: 3.5 * 64.0,
            y: 3.5 * 64.0,
            angle: -std::f32::consts::FRAC_PI_2,
        };
        let behind = [Sprite {
            x: 3.5 * 64.0,
            y: 1.5 * 64.0,
            kind: SpriteKind::Flag,
        }];
        let mut view = View::new(View::AGENT);
        let (mut a, mut b) = (vec![0u8; 16000], vec![0u8; 16000]);
        view.draw(&Look::gray(), &map, eye, &[], &mut a);
        view.draw(&Look::gray(), &map, eye, &behind, &mut b);
        assert_eq!(a, b);
        let mut open = map.clone();
        open.set(3, 2, 0);
        view.draw(&Look::gray(), &open, eye, &[], &mut a);
        view.draw(&Look::gray(), &open, eye, &behind, &mut b);
        assert_ne!(a, b);
    }
}
