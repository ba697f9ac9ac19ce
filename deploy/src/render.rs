//! Pictures of episodes: an env's [`Scene`] rasterised into RGB frames, written as numbered PNGs and
//! one animated GIF per episode.
//!
//! Shapes are filled as polygons at twice the output size and averaged down 2 × 2, which smooths
//! their edges (plotters' bitmap fill has no anti-aliasing); the text line (env, episode, step, return,
//! the scene's caption) is drawn afterwards at full size with the embedded font.
//!
//! The GIF uses the `gif` crate (pure Rust, two small dependencies): plotters' `image` dependency is
//! built without its GIF encoder, and `image` itself would be far more than this needs.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use hive_common::env::scene::{Rgb, Scene, Shape};
use plotters::backend::DrawingBackend;
use plotters::prelude::*;

/// The longer side of a frame, in pixels (Gymnasium's classic-control windows are 600 × 400).
pub const FRAME_SIDE: u32 = 600;
/// Supersampling factor of the shape fill.
const SS: u32 = 2;

/// One rasterised frame: `width × height` RGB pixels, row-major from the top.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
}

/// The frame size for a scene: the longer side [`FRAME_SIDE`], the scene window's aspect ratio.
pub fn frame_size(scene: &Scene) -> (u32, u32) {
    let (w, h) = (scene.x.1 - scene.x.0, scene.y.1 - scene.y.0);
    let side = FRAME_SIDE as f64;
    let (fw, fh) = if w >= h {
        (side, side * h / w)
    } else {
        (side * w / h, side)
    };
    // Even sizes keep video tools (ffmpeg's yuv420p) happy with the PNG sequence.
    let even = |x: f64| ((x.round() as u32).max(2) + 1) & !1;
    (even(fw), even(fh))
}

fn color(c: Rgb) -> RGBColor {
    RGBColor(c.0, c.1, c.2)
}

/// A closed polygon approximating a circle.
fn circle_points(center: (f64, f64), radius: f64, n: usize) -> Vec<(f64, f64)> {
    (0..n)
        .map(|i| {
            let a = std::f64::consts::TAU * i as f64 / n as f64;
            (center.0 + radius * a.cos(), center.1 + radius * a.sin())
        })
        .collect()
}

/// The four corners of a segment of `width`.
fn segment_quad(from: (f64, f64), to: (f64, f64), width: f64) -> Vec<(f64, f64)> {
    let (dx, dy) = (to.0 - from.0, to.1 - from.1);
    let len = (dx * dx + dy * dy).sqrt().max(1e-12);
    let (nx, ny) = (-dy / len * width / 2.0, dx / len * width / 2.0);
    vec![
        (from.0 + nx, from.1 + ny),
        (to.0 + nx, to.1 + ny),
        (to.0 - nx, to.1 - ny),
        (from.0 - nx, from.1 - ny),
    ]
}

/// Every shape of the scene as filled polygons (world coordinates) with their colours.
fn polygons(scene: &Scene) -> Vec<(Vec<(f64, f64)>, Rgb)> {
    let mut out = Vec::new();
    for shape in &scene.shapes {
        match shape {
            Shape::Polygon { points, fill } => out.push((points.clone(), *fill)),
            Shape::Rect { min, max, fill } => out.push((
                vec![(min.0, min.1), (max.0, min.1), (max.0, max.1), (min.0, max.1)],
                *fill,
            )),
            Shape::Line {
                from,
                to,
                width,
                color,
            } => out.push((segment_quad(*from, *to, *width), *color)),
            Shape::Path { points, width, color } => {
                for pair in points.windows(2) {
                    out.push((segment_quad(pair[0], pair[1], *width), *color));
                }
                // Round joins, so a bent path has no notches.
                for &p in points.iter().skip(1).take(points.len().saturating_sub(2)) {
                    out.push((circle_points(p, width / 2.0, 12), *color));
                }
            }
            Shape::Circle { center, radius, fill } => out.push((circle_points(*center, *radius, 48), *fill)),
            Shape::Ring {
                center,
                radius,
                width,
                color,
            } => {
                let n = 64;
                let outer = circle_points(*center, radius + width / 2.0, n);
                let inner = circle_points(*center, (radius - width / 2.0).max(0.0), n);
                for i in 0..n {
                    let j = (i + 1) % n;
                    out.push((vec![outer[i], outer[j], inner[j], inner[i]], *color));
                }
            }
        }
    }
    out
}

/// Rasterise `scene` with a text line at the top-left.
pub fn rasterize(scene: &Scene, text: &str) -> Result<Frame, String> {
    let (width, height) = frame_size(scene);
    let (bw, bh) = (width * SS, height * SS);
    let Rgb(r, g, b) = scene.background;
    let mut big = [r, g, b].repeat((bw * bh) as usize);
    let err = |e: plotters::drawing::DrawingAreaErrorKind<_>| format!("drawing a frame failed: {e}");
    {
        let mut backend = BitMapBackend::with_buffer(&mut big, (bw, bh));
        // World to supersampled pixels, uniform scale (the frame has the window's aspect ratio).
        let sx = bw as f64 / (scene.x.1 - scene.x.0);
        let sy = bh as f64 / (scene.y.1 - scene.y.0);
        let to_px = |(x, y): (f64, f64)| {
            (
                ((x - scene.x.0) * sx).round() as i32,
                ((scene.y.1 - y) * sy).round() as i32,
            )
        };
        for (points, fill) in polygons(scene) {
            backend
                .fill_polygon(points.into_iter().map(to_px), &color(fill))
                .map_err(|e| format!("drawing a frame failed: {e}"))?;
        }
        backend
            .present()
            .map_err(|e| format!("drawing a frame failed: {e}"))?;
    }
    // Average each SS × SS block.
    let mut rgb = vec![0u8; (width * height * 3) as usize];
    for y in 0..height as usize {
        for x in 0..width as usize {
            for ch in 0..3 {
                let mut sum = 0u32;
                for dy in 0..SS as usize {
                    for dx in 0..SS as usize {
                        let (px, py) = (x * SS as usize + dx, y * SS as usize + dy);
                        sum += big[(py * bw as usize + px) * 3 + ch] as u32;
                    }
                }
                rgb[(y * width as usize + x) * 3 + ch] = (sum / (SS * SS)) as u8;
            }
        }
    }
    if !text.is_empty() {
        crate::plot::register_font()?;
        let backend = BitMapBackend::with_buffer(&mut rgb, (width, height));
        let root = crate::typeset::Typeset::new(backend, crate::plot::FONT)?.into_drawing_area();
        let style = ("sans-serif", 15).into_font().color(&RGBColor(40, 40, 40));
        // A pale box behind the text keeps it readable on dark scenes (grid cells).
        let text_w = text
            .lines()
            .filter_map(|l| root.estimate_text_size(l, &style).ok())
            .map(|(w, _)| w as i32)
            .max()
            .unwrap_or(0);
        let lines = text.lines().filter(|l| !l.is_empty()).count() as i32;
        root.draw(&Rectangle::new(
            [(0, 0), (text_w + 16, 10 + 18 * lines)],
            WHITE.mix(0.75).filled(),
        ))
        .map_err(err)?;
        for (i, line) in text.lines().enumerate() {
            root.draw(&Text::new(
                line.to_string(),
                (8, 6 + 18 * i as i32),
                style.clone(),
            ))
            .map_err(err)?;
        }
        root.present().map_err(err)?;
    }
    Ok(Frame { width, height, rgb })
}

/// Write `frame` as an 8-bit RGB PNG.
pub fn write_png(path: &Path, frame: &Frame) -> Result<(), String> {
    let fail = |e: &dyn std::fmt::Display| format!("cannot write {}: {e}", path.display());
    let file = File::create(path).map_err(|e| fail(&e))?;
    let mut enc = png::Encoder::new(BufWriter::new(file), frame.width, frame.height);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    enc.set_compression(png::Compression::Fast);
    let mut writer = enc.write_header().map_err(|e| fail(&e))?;
    writer.write_image_data(&frame.rgb).map_err(|e| fail(&e))?;
    writer.finish().map_err(|e| fail(&e))
}

/// An animated GIF being written, one frame at a time, looping forever.
pub struct GifWriter {
    path: PathBuf,
    encoder: gif::Encoder<BufWriter<File>>,
    size: (u32, u32),
    /// Delay per frame in hundredths of a second.
    delay_cs: u16,
}

impl GifWriter {
    /// A GIF of `width × height` frames shown at `fps` frames per second (GIF delays are whole
    /// hundredths of a second, and most viewers show at most 50 frames per second).
    pub fn create(path: &Path, width: u32, height: u32, fps: u32) -> Result<GifWriter, String> {
        let fail = |e: &dyn std::fmt::Display| format!("cannot write {}: {e}", path.display());
        let (w, h) = (
            u16::try_from(width).map_err(|e| fail(&e))?,
            u16::try_from(height).map_err(|e| fail(&e))?,
        );
        let file = File::create(path).map_err(|e| fail(&e))?;
        let mut encoder = gif::Encoder::new(BufWriter::new(file), w, h, &[]).map_err(|e| fail(&e))?;
        encoder.set_repeat(gif::Repeat::Infinite).map_err(|e| fail(&e))?;
        let delay_cs = (100.0 / fps.clamp(1, 50) as f64).round().max(2.0) as u16;
        Ok(GifWriter {
            path: path.to_path_buf(),
            encoder,
            size: (width, height),
            delay_cs,
        })
    }

    /// Append a frame; frames of another size than the first are refused.
    pub fn add(&mut self, frame: &Frame) -> Result<(), String> {
        if (frame.width, frame.height) != self.size {
            return Err(format!(
                "{}: frame of {}x{} in a GIF of {}x{}",
                self.path.display(),
                frame.width,
                frame.height,
                self.size.0,
                self.size.1
            ));
        }
        let (w, h) = (self.size.0 as u16, self.size.1 as u16);
        let mut f = match exact_palette(&frame.rgb) {
            Some((palette, indices)) => gif::Frame::from_palette_pixels(w, h, indices, palette, None),
            // More than 256 colours: NeuQuant at its fastest setting (the drawings are flat colours
            // and their edges, so it loses nothing visible).
            None => gif::Frame::from_rgb_speed(w, h, &frame.rgb, 30),
        };
        f.delay = self.delay_cs;
        self.encoder
            .write_frame(&f)
            .map_err(|e| format!("cannot write {}: {e}", self.path.display()))
    }
}

/// The frame's own colours as a palette and one index per pixel, if there are at most 256 of them
/// (flat shapes, their 2 × 2-averaged edges and the text usually are): exact, and faster than
/// quantising.
fn exact_palette(rgb: &[u8]) -> Option<(Vec<u8>, Vec<u8>)> {
    let mut index: std::collections::HashMap<[u8; 3], u8> = std::collections::HashMap::with_capacity(256);
    let mut palette = Vec::with_capacity(256 * 3);
    let mut indices = Vec::with_capacity(rgb.len() / 3);
    let mut last: Option<([u8; 3], u8)> = None;
    for px in rgb.chunks_exact(3) {
        let key = [px[0], px[1], px[2]];
        // Runs of one colour are the common case; skip the hash for them.
        if let Some((k, i)) = last
            && k == key
        {
            indices.push(i);
            continue;
        }
        let i = match index.get(&key) {
            Some(&i) => i,
            None => {
                let i = u8::try_from(index.len()).ok()?;
                index.insert(key, i);
                palette.extend_from_slice(&key);
                i
            }
        };
        last = Some((key, i));
        indices.push(i);
    }
    Some((palette, indices))
}

#[cfg(test)]
mod tests {
    use super::*;
    use hive_common::env::scene::{from_observation, heat};

    fn pixel(f: &Frame, x: u32, y: u32) -> [u8; 3] {
        let i = ((y * f.width + x) * 3) as usize;
        [f.rgb[i], f.rgb[i + 1], f.rgb[i + 2]]
    }

    #[test]
    fn cartpole_frame_has_the_cart_where_the_state_says() {
        let scene = from_observation("CartPole-v1", &[1.0, 0.0, 0.0, 0.0], None).unwrap();
        let f = rasterize(&scene, "").unwrap();
        assert_eq!((f.width, f.height), (600, 400));
        // Cart centre: x = 1 -> 300 + 125 px, 100 px above the bottom; black. Above the track on the left: white.
        assert_eq!(pixel(&f, 425, 300), [0, 0, 0]);
        assert_eq!(pixel(&f, 100, 250), [255, 255, 255]);
        // The pole is straight up above the axle: tan at 60 px above the cart.
        assert_eq!(pixel(&f, 425, 220), [202, 152, 101]);
    }

    #[test]
    fn grid_frame_colours_cells() {
        let mut scene = hive_common::env::scene::Scene::grid(2, 3, |r, c| heat((r * 3 + c) as f64 / 5.0));
        scene.disc(2, 1, 2, 0.6, Rgb(230, 30, 30));
        let f = rasterize(&scene, "").unwrap();
        assert_eq!((f.width, f.height), (600, 400));
        // Cell (0, 0) is heat(0) at its centre; the disc on cell (1, 2) is red.
        let c = heat(0.0);
        assert_eq!(pixel(&f, 100, 100), [c.0, c.1, c.2]);
        assert_eq!(pixel(&f, 500, 300), [230, 30, 30]);
    }

    #[test]
    fn exact_palette_keeps_colours_or_gives_up() {
        let rgb = [10, 20, 30, 10, 20, 30, 200, 0, 0, 10, 20, 30];
        let (palette, idx) = exact_palette(&rgb).unwrap();
        assert_eq!(palette, vec![10, 20, 30, 200, 0, 0]);
        assert_eq!(idx, vec![0, 0, 1, 0]);
        let many: Vec<u8> = (0..257u32)
            .flat_map(|i| [(i % 256) as u8, (i / 256) as u8, 0])
            .collect();
        assert!(exact_palette(&many).is_none(), "257 colours");
        assert!(exact_palette(&many[..256 * 3]).is_some(), "256 colours");
    }

    /// Writes example frames for a person to look at (`cargo test -p hive-deploy render -- --ignored`).
    #[test]
    #[ignore]
    fn write_example_frames() {
        let mut grid = hive_common::env::scene::Scene::grid(6, 6, |r, c| {
            let d = ((r as f64 - 2.0).powi(2) + (c as f64 - 3.0).powi(2)).sqrt();
            heat((0.8 * (-d * d / 4.0).exp()).max(0.05))
        });
        grid.ring(6, 2, 3, 0.8, Rgb(230, 30, 30));
        grid.disc(6, 4, 1, 0.55, Rgb::WHITE);
        grid.caption = "drone grid seam: cells, a drone (disc), a target (ring)".into();
        let f = rasterize(&grid, &grid.caption).unwrap();
        write_png(Path::new("/tmp/hive-grid-example.png"), &f).unwrap();
        let p = from_observation("Pendulum-v1", &[0.0, 1.0, 0.0], Some(&[-1.6])).unwrap();
        write_png(
            Path::new("/tmp/hive-pendulum-example.png"),
            &rasterize(&p, &p.caption).unwrap(),
        )
        .unwrap();
        let (t1, t2) = (2.0f32, 1.0f32);
        let obs = [t1.cos(), t1.sin(), t2.cos(), t2.sin(), 0.0, 0.0];
        let a = from_observation("Acrobot-v1", &obs, None).unwrap();
        write_png(
            Path::new("/tmp/hive-acrobot-example.png"),
            &rasterize(&a, &a.caption).unwrap(),
        )
        .unwrap();
        let m = from_observation("MountainCarContinuous-v0", &[0.3, 0.0], None).unwrap();
        write_png(
            Path::new("/tmp/hive-mountaincar-example.png"),
            &rasterize(&m, &m.caption).unwrap(),
        )
        .unwrap();
    }
}
