//! Text drawn where the font says: a drawing backend that wraps another and sets text itself.
//!
//! plotters 0.3's ab_glyph text path puts each glyph's bitmap at the pen position, dropping the glyph's
//! left side bearing, and truncates the pen to whole pixels. Glyphs with a large bearing then sit too
//! far left: `1` crowds its left neighbour and leaves a gap before the next digit ("1 0k"), `v` and `o`
//! in "env" and "ppo" look detached. [`Typeset`] lays out every glyph at its fractional pen position
//! with its outline bounds (bearing included), adds the coverage of all glyphs of a string (so
//! overlapping anti-aliased edges are not blended twice) and draws the result through the wrapped
//! backend. plotters also puts the baseline at half the font size below the top of its layout box,
//! which draws text about a quarter of its size too high (y tick labels sat above their ticks); here
//! the font's ascent-to-descent band is centred on that box instead. Text size, anchoring by the
//! layout box, and rotation are plotters' own, so the chart layout does not move; everything but
//! text is passed through unchanged.

use ab_glyph::{Font, FontRef, ScaleFont, point};
use plotters_backend::text_anchor::{HPos, VPos};
use plotters_backend::{
    BackendColor, BackendCoord, BackendStyle, BackendTextStyle, DrawingBackend, DrawingErrorKind,
};

/// `inner` with text set by `font` (every family and style: the plots embed one font).
pub struct Typeset<B> {
    inner: B,
    font: FontRef<'static>,
}

impl<B: DrawingBackend> Typeset<B> {
    pub fn new(inner: B, font_data: &'static [u8]) -> Result<Typeset<B>, String> {
        let font = FontRef::try_from_slice(font_data).map_err(|e| format!("the embedded font: {e}"))?;
        Ok(Typeset { inner, font })
    }
}

/// Coverage of a string's glyphs in its own pixel grid (origin at the top left of its layout box).
struct Coverage {
    x0: i32,
    y0: i32,
    width: usize,
    alpha: Vec<f32>,
}

/// Where the baseline goes in a layout box `box_height` high: the font's band from ascent to descent
/// centred on the box, so digits and capitals sit in its middle.
fn baseline(font: &FontRef<'static>, size: f32, box_height: f32) -> f32 {
    let scaled = font.as_scaled(size);
    box_height / 2.0 + (scaled.ascent() + scaled.descent()) / 2.0
}

/// Lays out `text` at `size` px on the baseline `base_y`: pen positions from advances and kerning, as
/// plotters' layout box counts them.
fn rasterise(font: &FontRef<'static>, size: f32, base_y: f32, text: &str) -> Option<Coverage> {
    let scaled = font.as_scaled(size);
    let mut pen = 0f32;
    let mut prev = None;
    let mut outlines = Vec::new();
    for c in text.chars() {
        let id = scaled.glyph_id(c);
        if let Some(p) = prev {
            pen += scaled.kern(p, id);
        }
        prev = Some(id);
        if let Some(o) = scaled.outline_glyph(id.with_scale_and_position(size, point(pen, base_y))) {
            outlines.push(o);
        }
        pen += scaled.h_advance(id);
    }
    let bounds = outlines.iter().map(|o| o.px_bounds());
    let (mut x0, mut y0, mut x1, mut y1) = (f32::MAX, f32::MAX, f32::MIN, f32::MIN);
    for b in bounds {
        (x0, y0) = (x0.min(b.min.x), y0.min(b.min.y));
        (x1, y1) = (x1.max(b.max.x), y1.max(b.max.y));
    }
    if outlines.is_empty() || x1 <= x0 || y1 <= y0 {
        return None; // blanks only
    }
    let (x0, y0) = (x0.floor() as i32, y0.floor() as i32);
    let width = (x1.ceil() as i32 - x0) as usize;
    let height = (y1.ceil() as i32 - y0) as usize;
    let mut alpha = vec![0f32; width * height];
    for o in &outlines {
        let b = o.px_bounds();
        let (gx, gy) = (b.min.x as i32 - x0, b.min.y as i32 - y0);
        o.draw(|x, y, c| {
            let (px, py) = (gx + x as i32, gy + y as i32);
            if px >= 0 && py >= 0 && (px as usize) < width && (py as usize) < height {
                let a = &mut alpha[py as usize * width + px as usize];
                *a = (*a + c).min(1.0);
            }
        });
    }
    Some(Coverage { x0, y0, width, alpha })
}

impl<B: DrawingBackend> DrawingBackend for Typeset<B> {
    type ErrorType = B::ErrorType;

    fn get_size(&self) -> (u32, u32) {
        self.inner.get_size()
    }

    fn ensure_prepared(&mut self) -> Result<(), DrawingErrorKind<B::ErrorType>> {
        self.inner.ensure_prepared()
    }

    fn present(&mut self) -> Result<(), DrawingErrorKind<B::ErrorType>> {
        self.inner.present()
    }

    fn draw_pixel(
        &mut self,
        point: BackendCoord,
        color: BackendColor,
    ) -> Result<(), DrawingErrorKind<B::ErrorType>> {
        self.inner.draw_pixel(point, color)
    }

    fn draw_line<S: BackendStyle>(
        &mut self,
        from: BackendCoord,
        to: BackendCoord,
        style: &S,
    ) -> Result<(), DrawingErrorKind<B::ErrorType>> {
        self.inner.draw_line(from, to, style)
    }

    fn draw_rect<S: BackendStyle>(
        &mut self,
        upper_left: BackendCoord,
        bottom_right: BackendCoord,
        style: &S,
        fill: bool,
    ) -> Result<(), DrawingErrorKind<B::ErrorType>> {
        self.inner.draw_rect(upper_left, bottom_right, style, fill)
    }

    fn draw_path<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        path: I,
        style: &S,
    ) -> Result<(), DrawingErrorKind<B::ErrorType>> {
        self.inner.draw_path(path, style)
    }

    fn draw_circle<S: BackendStyle>(
        &mut self,
        center: BackendCoord,
        radius: u32,
        style: &S,
        fill: bool,
    ) -> Result<(), DrawingErrorKind<B::ErrorType>> {
        self.inner.draw_circle(center, radius, style, fill)
    }

    fn fill_polygon<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        vert: I,
        style: &S,
    ) -> Result<(), DrawingErrorKind<B::ErrorType>> {
        self.inner.fill_polygon(vert, style)
    }

    fn blit_bitmap(
        &mut self,
        pos: BackendCoord,
        size: (u32, u32),
        src: &[u8],
    ) -> Result<(), DrawingErrorKind<B::ErrorType>> {
        self.inner.blit_bitmap(pos, size, src)
    }

    fn draw_text<S: BackendTextStyle>(
        &mut self,
        text: &str,
        style: &S,
        pos: BackendCoord,
    ) -> Result<(), DrawingErrorKind<B::ErrorType>> {
        let color = style.color();
        if color.alpha == 0.0 {
            return Ok(());
        }
        // Anchoring as plotters' default: by the layout box (advances and kerning, size / 1.24 high).
        let ((min_x, min_y), (max_x, max_y)) = style
            .layout_box(text)
            .map_err(|e| DrawingErrorKind::FontError(Box::new(e)))?;
        let (width, height) = (max_x - min_x, max_y - min_y);
        let dx = match style.anchor().h_pos {
            HPos::Left => 0,
            HPos::Right => -width,
            HPos::Center => -width / 2,
        };
        let dy = match style.anchor().v_pos {
            VPos::Top => 0,
            VPos::Center => -height / 2,
            VPos::Bottom => -height,
        };
        let size = style.size() as f32;
        let base_y = baseline(&self.font, size, height as f32);
        let Some(cov) = rasterise(&self.font, size, base_y, text) else {
            return Ok(());
        };
        let trans = style.transform();
        let (w, h) = self.get_size();
        for (i, &a) in cov.alpha.iter().enumerate() {
            if a <= 0.0 {
                continue;
            }
            let (x, y) = (cov.x0 + (i % cov.width) as i32, cov.y0 + (i / cov.width) as i32);
            let (x, y) = trans.transform(x + dx - min_x, y + dy - min_y);
            let (x, y) = (pos.0 + x, pos.1 + y);
            if x >= 0 && x < w as i32 && y >= 0 && y < h as i32 {
                let c = BackendColor {
                    alpha: color.alpha * a as f64,
                    rgb: color.rgb,
                };
                self.inner.draw_pixel((x, y), c)?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    static FONT: &[u8] = include_bytes!("../assets/DejaVuSans-subset.ttf");

    /// The ink of each glyph of `text` as (first, last) inked column, glyphs told apart by the columns
    /// without ink between them; x in pen coordinates (the first glyph's pen at 0).
    fn ink_runs(text: &str, size: f32) -> Vec<(i32, i32)> {
        let font = FontRef::try_from_slice(FONT).unwrap();
        let cov = rasterise(&font, size, size / 2.0, text).unwrap();
        let height = cov.alpha.len() / cov.width;
        let inked = |x: usize| x < cov.width && (0..height).any(|y| cov.alpha[y * cov.width + x] > 0.01);
        let mut runs = Vec::new();
        let mut start = None;
        for x in 0..=cov.width {
            match (inked(x), start) {
                (true, None) => start = Some(x as i32),
                (false, Some(s)) => {
                    runs.push((cov.x0 + s, cov.x0 + x as i32 - 1));
                    start = None;
                }
                _ => {}
            }
        }
        runs
    }

    /// Each digit of "1010" is inked where the font's outline bounds put it (pen position plus left
    /// bearing, to the outline's right edge), to the pixel. plotters' own path dropped the bearing,
    /// about 3 px for `1` at 16 px, so a `1` crowded the digit before it and left a gap after it.
    #[test]
    fn digits_are_inked_where_the_font_metrics_put_them() {
        let size = 16.0;
        let font = FontRef::try_from_slice(FONT).unwrap();
        let scaled = font.as_scaled(size);
        let runs = ink_runs("1010", size);
        assert_eq!(runs.len(), 4, "{runs:?}");
        let mut pen = 0f32;
        let mut prev = None;
        for (k, c) in "1010".chars().enumerate() {
            let id = scaled.glyph_id(c);
            if let Some(p) = prev {
                pen += scaled.kern(p, id);
            }
            prev = Some(id);
            // the outline's extent in font units, scaled: independent of how the glyph was drawn
            let b = font.outline(id).unwrap().bounds;
            let (x0, x1) = (
                pen + b.min.x * scaled.h_scale_factor(),
                pen + b.max.x * scaled.h_scale_factor(),
            );
            let (left, right) = (x0.floor() as i32, x1.ceil() as i32 - 1);
            assert!(
                (runs[k].0 - left).abs() <= 1 && (runs[k].1 - right).abs() <= 1,
                "glyph {k} `{c}` inked over {:?}, its outline spans {x0:.2}..{x1:.2} ({runs:?})",
                runs[k]
            );
            pen += scaled.h_advance(id);
        }
    }

    /// Digits are centred in plotters' layout box (`size / 1.24` high, which anchors a y tick label on
    /// its tick), within a pixel; plotters' own baseline put their middle about 3.5 px high at 16 px.
    #[test]
    fn digits_sit_in_the_middle_of_the_layout_box() {
        let font = FontRef::try_from_slice(FONT).unwrap();
        let size = 16.0;
        let box_height = (size / 1.24f32) as i32 as f32; // as plotters' layout_box rounds it
        let cov = rasterise(&font, size, baseline(&font, size, box_height), "500").unwrap();
        let height = cov.alpha.len() / cov.width;
        let rows: Vec<usize> = (0..height)
            .filter(|&y| (0..cov.width).any(|x| cov.alpha[y * cov.width + x] > 0.25))
            .collect();
        let (top, bottom) = (rows[0] as i32 + cov.y0, *rows.last().unwrap() as i32 + cov.y0);
        let middle = (top + bottom + 1) as f32 / 2.0;
        assert!(
            (middle - box_height / 2.0).abs() <= 1.0,
            "ink rows {top}..={bottom}, box 0..{box_height}"
        );
    }

    #[test]
    fn blanks_draw_nothing() {
        let font = FontRef::try_from_slice(FONT).unwrap();
        assert!(rasterise(&font, 16.0, 8.0, "   ").is_none());
        assert!(rasterise(&font, 16.0, 8.0, "").is_none());
    }
}
