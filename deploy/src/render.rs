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
    let mut big = vec![0u8; (bw * bh * 3) as usize];
    let err = |e: plotters::drawing::DrawingAreaErrorKind<_>| format!("drawing a frame failed: {e}");
    {
        let mut backend = BitMapBackend::with_buffer(&mut big, (bw, bh));
        let bg = color(scene.background);
        backend
            .fill_polygon(
                [(0, 0), (bw as i32, 0), (bw as i32, bh as i32), (0, bh as i32)],
                &bg,
            )
            .map_err(|e| format!("drawing a frame failed: {e}"))?;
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
        let root = BitMapBackend::with_buffer(&mut rgb, (width, height)).into_drawing_area();
        let style = ("sans-serif", 15).into_font().color(&RGBColor(40, 40, 40));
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
        // NeuQuant at its fastest setting: the drawings have few colours, so it loses nothing visible.
        let mut f = gif::Frame::from_rgb_speed(self.size.0 as u16, self.size.1 as u16, &frame.rgb, 30);
        f.delay = self.delay_cs;
        self.encoder
            .write_frame(&f)
            .map_err(|e| format!("cannot write {}: {e}", self.path.display()))
    }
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
        // Cart centre: x = 1 -> 300 + 125 px, 100 px above the bottom; black. The far left is white.
        assert_eq!(pixel(&f, 425, 300), [0, 0, 0]);
        assert_eq!(pixel(&f, 100, 300), [255, 255, 255]);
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
}
