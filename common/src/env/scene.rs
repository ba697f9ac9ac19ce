//! What an environment looks like, as a list of 2-D shapes in world coordinates: `hive eval --render`
//! rasterises these into PNG frames and a GIF. Nothing here runs while training; a scene is built only
//! when someone asks for a picture.
//!
//! Two ways in:
//! - an env whose observation shows its whole state is drawn from that observation by
//!   [`from_observation`]: the four classic-control envs, after Gymnasium's `render()` geometry and
//!   colours (so their `Env` impls stay untouched);
//! - an env whose observation does not (the drone grid: the real target map is hidden) implements
//!   [`Env::scene`](super::Env::scene) from its own state. [`Scene::grid`], [`Scene::disc`],
//!   [`Scene::ring`] and [`heat`] build the usual grid-world picture: coloured cells, drones as
//!   filled discs, targets as rings.
//!
//! Coordinates: x to the right, y up, in the env's own units; [`Scene::x`] and [`Scene::y`] give the
//! window that is shown, and the rasteriser keeps its aspect ratio.

use std::f64::consts::PI;

/// A colour, 8 bits per channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rgb(pub u8, pub u8, pub u8);

impl Rgb {
    pub const WHITE: Rgb = Rgb(255, 255, 255);
    pub const BLACK: Rgb = Rgb(0, 0, 0);
    pub const GREY: Rgb = Rgb(128, 128, 128);
}

/// One thing to draw. Widths and radii are in world units.
#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    /// A filled polygon (closed; any winding).
    Polygon { points: Vec<(f64, f64)>, fill: Rgb },
    /// A straight segment of the given width.
    Line {
        from: (f64, f64),
        to: (f64, f64),
        width: f64,
        color: Rgb,
    },
    /// A connected line through the points (a curve, e.g. the mountain).
    Path {
        points: Vec<(f64, f64)>,
        width: f64,
        color: Rgb,
    },
    Circle {
        center: (f64, f64),
        radius: f64,
        fill: Rgb,
    },
    /// A circle outline of the given line width.
    Ring {
        center: (f64, f64),
        radius: f64,
        width: f64,
        color: Rgb,
    },
    /// An axis-aligned filled rectangle from `min` to `max`.
    Rect {
        min: (f64, f64),
        max: (f64, f64),
        fill: Rgb,
    },
}

/// A picture of one moment of an env.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// Shown window: x from `x.0` to `x.1`, y from `y.0` to `y.1`.
    pub x: (f64, f64),
    pub y: (f64, f64),
    pub background: Rgb,
    /// Drawn in order (later shapes on top).
    pub shapes: Vec<Shape>,
    /// A line of text about the state (e.g. the torque), shown with the step counter.
    pub caption: String,
    /// Frames per second an animation of this env plays at (Gymnasium's `render_fps`).
    pub fps: u32,
}

impl Scene {
    pub fn new(x: (f64, f64), y: (f64, f64)) -> Scene {
        Scene {
            x,
            y,
            background: Rgb::WHITE,
            shapes: Vec::new(),
            caption: String::new(),
            fps: 30,
        }
    }

    pub fn push(&mut self, shape: Shape) -> &mut Self {
        self.shapes.push(shape);
        self
    }

    /// A `rows × cols` grid of unit cells, row 0 at the top (as a matrix is printed), cell `(r, c)`
    /// coloured `color(r, c)`, with thin grid lines. The window is the grid: x in `[0, cols]`, y in
    /// `[0, rows]`; use [`Scene::cell_centre`] to place things on cells.
    pub fn grid(rows: usize, cols: usize, mut color: impl FnMut(usize, usize) -> Rgb) -> Scene {
        let mut s = Scene::new((0.0, cols as f64), (0.0, rows as f64));
        for r in 0..rows {
            for c in 0..cols {
                let (x, y) = (c as f64, (rows - 1 - r) as f64);
                s.push(Shape::Rect {
                    min: (x, y),
                    max: (x + 1.0, y + 1.0),
                    fill: color(r, c),
                });
            }
        }
        let line = Rgb(90, 90, 90);
        for c in 0..=cols {
            s.push(Shape::Line {
                from: (c as f64, 0.0),
                to: (c as f64, rows as f64),
                width: 0.03,
                color: line,
            });
        }
        for r in 0..=rows {
            s.push(Shape::Line {
                from: (0.0, r as f64),
                to: (cols as f64, r as f64),
                width: 0.03,
                color: line,
            });
        }
        s
    }

    /// The centre of grid cell `(row, col)` in a [`Scene::grid`] of `rows` rows.
    pub fn cell_centre(rows: usize, row: usize, col: usize) -> (f64, f64) {
        (col as f64 + 0.5, (rows - 1 - row) as f64 + 0.5)
    }

    /// A filled disc on a grid cell (a drone), `size` of the cell's width.
    pub fn disc(&mut self, rows: usize, row: usize, col: usize, size: f64, fill: Rgb) -> &mut Self {
        self.push(Shape::Circle {
            center: Scene::cell_centre(rows, row, col),
            radius: size / 2.0,
            fill,
        })
    }

    /// A ring on a grid cell (a target).
    pub fn ring(&mut self, rows: usize, row: usize, col: usize, size: f64, color: Rgb) -> &mut Self {
        self.push(Shape::Ring {
            center: Scene::cell_centre(rows, row, col),
            radius: size / 2.0,
            width: 0.08,
            color,
        })
    }
}

/// A value in `[0, 1]` as a colour from dark blue (0) through green to yellow (1), viridis-like; for
/// maps of target values. Values outside are clamped.
pub fn heat(v: f64) -> Rgb {
    const STOPS: [(f64, [f64; 3]); 5] = [
        (0.00, [68.0, 1.0, 84.0]),
        (0.25, [59.0, 82.0, 139.0]),
        (0.50, [33.0, 145.0, 140.0]),
        (0.75, [94.0, 201.0, 98.0]),
        (1.00, [253.0, 231.0, 37.0]),
    ];
    let v = if v.is_nan() { 0.0 } else { v.clamp(0.0, 1.0) };
    let i = STOPS
        .iter()
        .rposition(|(at, _)| *at <= v)
        .unwrap_or(0)
        .min(STOPS.len() - 2);
    let ((a, ca), (b, cb)) = (STOPS[i], STOPS[i + 1]);
    let t = (v - a) / (b - a);
    let mix = |k: usize| (ca[k] + t * (cb[k] - ca[k])).round() as u8;
    Rgb(mix(0), mix(1), mix(2))
}

/// The scene of a classic-control env drawn from its observation (and the action that led to it, if
/// any: Pendulum shows its torque); `None` for an env this function does not know or an observation of
/// the wrong length.
pub fn from_observation(env_id: &str, obs: &[f32], action: Option<&[f32]>) -> Option<Scene> {
    let o = |i: usize| obs.get(i).map(|&x| x as f64);
    match env_id {
        "CartPole-v1" => Some(cartpole(o(0)?, o(2)?)),
        "Acrobot-v1" => Some(acrobot(o(1)?.atan2(o(0)?), o(3)?.atan2(o(2)?))),
        "Pendulum-v1" => {
            let torque = action
                .and_then(|a| a.first())
                .map(|&u| (u as f64).clamp(-2.0, 2.0));
            Some(pendulum(o(1)?.atan2(o(0)?), torque))
        }
        "MountainCarContinuous-v0" => Some(mountain_car(o(0)?)),
        _ => None,
    }
}

/// Rotate `p` by `angle` (radians, counter-clockwise) and move it by `by`.
fn place(p: (f64, f64), angle: f64, by: (f64, f64)) -> (f64, f64) {
    let (s, c) = angle.sin_cos();
    (by.0 + p.0 * c - p.1 * s, by.1 + p.0 * s + p.1 * c)
}

/// A bar of `width` from `from` of length `len` pointing at `angle` (radians from +x), rounded ends.
fn bar(s: &mut Scene, from: (f64, f64), angle: f64, len: f64, width: f64, color: Rgb) -> (f64, f64) {
    let to = place((len, 0.0), angle, from);
    s.push(Shape::Line {
        from,
        to,
        width,
        color,
    });
    for center in [from, to] {
        s.push(Shape::Circle {
            center,
            radius: width / 2.0,
            fill: color,
        });
    }
    to
}

/// Gymnasium's CartPole picture: 4.8 units of track across, a black cart, a tan pole of length 1.
fn cartpole(x: f64, theta: f64) -> Scene {
    let scale = 600.0 / 4.8; // pixels per unit in Gymnasium's 600 × 400 window
    let mut s = Scene::new((-2.4, 2.4), (0.0, 400.0 / scale));
    let (cart_w, cart_h) = (50.0 / scale, 30.0 / scale);
    let cart_y = 100.0 / scale;
    let pole_w = 10.0 / scale;
    s.push(Shape::Line {
        from: (-2.4, cart_y),
        to: (2.4, cart_y),
        width: 1.5 / scale,
        color: Rgb::BLACK,
    });
    s.push(Shape::Rect {
        min: (x - cart_w / 2.0, cart_y - cart_h / 2.0),
        max: (x + cart_w / 2.0, cart_y + cart_h / 2.0),
        fill: Rgb::BLACK,
    });
    let axle = (x, cart_y + cart_h / 4.0);
    // theta > 0 leans the pole to the right (towards +x).
    let pole_len = 1.0 - pole_w / 2.0;
    let corners = [
        (-pole_w / 2.0, -pole_w / 2.0),
        (-pole_w / 2.0, pole_len),
        (pole_w / 2.0, pole_len),
        (pole_w / 2.0, -pole_w / 2.0),
    ];
    s.push(Shape::Polygon {
        points: corners.iter().map(|&p| place(p, -theta, axle)).collect(),
        fill: Rgb(202, 152, 101),
    });
    s.push(Shape::Circle {
        center: axle,
        radius: pole_w / 2.0,
        fill: Rgb(129, 132, 203),
    });
    s.caption = format!("x {x:+.2}  angle {:+.1} deg", theta.to_degrees());
    s.fps = 50;
    s
}

/// Gymnasium's Acrobot picture: two links of length 1 hanging from the origin (angle 0 = straight
/// down), and the line at height 1 the tip has to rise above.
fn acrobot(theta1: f64, theta2: f64) -> Scene {
    let mut s = Scene::new((-2.2, 2.2), (-2.2, 2.2));
    s.push(Shape::Line {
        from: (-2.2, 1.0),
        to: (2.2, 1.0),
        width: 0.015,
        color: Rgb::BLACK,
    });
    let link = Rgb(0, 204, 204);
    let down = -PI / 2.0;
    let elbow = bar(&mut s, (0.0, 0.0), down + theta1, 1.0, 0.2, link);
    bar(&mut s, elbow, down + theta1 + theta2, 1.0, 0.2, link);
    for center in [(0.0, 0.0), elbow] {
        s.push(Shape::Circle {
            center,
            radius: 0.1,
            fill: Rgb(204, 204, 0),
        });
    }
    s.caption = format!(
        "joint angles {:+.0} {:+.0} deg",
        theta1.to_degrees(),
        theta2.to_degrees()
    );
    s.fps = 15;
    s
}

/// Gymnasium's Pendulum picture: a red rod of length 1 from the axle (angle 0 = upright,
/// counter-clockwise positive) and the applied torque as an arc around the axle.
fn pendulum(theta: f64, torque: Option<f64>) -> Scene {
    let mut s = Scene::new((-2.2, 2.2), (-2.2, 2.2));
    let rod = Rgb(204, 77, 77);
    bar(&mut s, (0.0, 0.0), PI / 2.0 + theta, 1.0, 0.2, rod);
    if let Some(u) = torque.filter(|u| u.abs() > 1e-3) {
        // An arc of up to 3/4 of a turn, sized by |u| / 2, drawn in the torque's direction of turn,
        // with an arrow head at its end.
        let r = 1.45;
        let sweep = u / 2.0 * 1.5 * PI;
        let start = PI / 2.0 + theta;
        let n = 40;
        let points: Vec<(f64, f64)> = (0..=n)
            .map(|i| {
                let a = start + sweep * i as f64 / n as f64;
                (r * a.cos(), r * a.sin())
            })
            .collect();
        let end_angle = start + sweep;
        let tip = (r * end_angle.cos(), r * end_angle.sin());
        let tangent = end_angle + sweep.signum() * PI / 2.0;
        // The head grows with the torque too, so a faint torque is a faint arrow.
        let k = 0.4 + 0.6 * u.abs() / 2.0;
        let head = [
            place((0.25 * k, 0.0), tangent, tip),
            place((0.0, 0.13 * k), tangent, tip),
            place((0.0, -0.13 * k), tangent, tip),
        ];
        let arrow = Rgb(60, 60, 60);
        s.push(Shape::Path {
            points,
            width: 0.07,
            color: arrow,
        });
        s.push(Shape::Polygon {
            points: head.to_vec(),
            fill: arrow,
        });
    }
    s.push(Shape::Circle {
        center: (0.0, 0.0),
        radius: 0.05,
        fill: Rgb::BLACK,
    });
    s.caption = match torque {
        Some(u) => format!("torque {u:+.2}"),
        None => String::new(),
    };
    s
}

/// Gymnasium's MountainCar picture: the hill y = 0.45 sin(3x) + 0.55, a car tilted with the slope,
/// and the yellow flag at the goal x = 0.45.
fn mountain_car(pos: f64) -> Scene {
    let (lo, hi) = (-1.2, 0.6);
    let scale = 600.0 / (hi - lo);
    let height = |x: f64| (3.0 * x).sin() * 0.45 + 0.55;
    let mut s = Scene::new((lo, hi), (0.0, 400.0 / scale));
    let hill: Vec<(f64, f64)> = (0..=100)
        .map(|i| lo + (hi - lo) * i as f64 / 100.0)
        .map(|x| (x, height(x)))
        .collect();
    // The ground under the curve, lightly shaded, then the curve itself.
    let mut ground = hill.clone();
    ground.extend([(hi, 0.0), (lo, 0.0)]);
    s.push(Shape::Polygon {
        points: ground,
        fill: Rgb(235, 235, 225),
    });
    s.push(Shape::Path {
        points: hill,
        width: 2.0 / scale,
        color: Rgb::BLACK,
    });
    let goal = 0.45;
    let flag_bottom = (goal, height(goal));
    let flag_top = (goal, height(goal) + 50.0 / scale);
    s.push(Shape::Line {
        from: flag_bottom,
        to: flag_top,
        width: 2.0 / scale,
        color: Rgb::BLACK,
    });
    s.push(Shape::Polygon {
        points: vec![
            flag_top,
            (goal, flag_top.1 - 10.0 / scale),
            (goal + 25.0 / scale, flag_top.1 - 5.0 / scale),
        ],
        fill: Rgb(204, 204, 0),
    });
    // Gymnasium tilts the car by cos(3 x), close to the slope's angle atan(1.35 cos(3 x)).
    let angle = (3.0 * pos).cos();
    let clearance = 10.0 / scale;
    let base = (pos, height(pos));
    let (car_w, car_h) = (40.0 / scale, 20.0 / scale);
    let body = [
        (-car_w / 2.0, clearance),
        (-car_w / 2.0, clearance + car_h),
        (car_w / 2.0, clearance + car_h),
        (car_w / 2.0, clearance),
    ];
    s.push(Shape::Polygon {
        points: body.iter().map(|&p| place(p, angle, base)).collect(),
        fill: Rgb::BLACK,
    });
    for wx in [car_w / 4.0, -car_w / 4.0] {
        s.push(Shape::Circle {
            center: place((wx, clearance), angle, base),
            radius: car_h / 2.5,
            fill: Rgb::GREY,
        });
    }
    s.caption = format!("position {pos:+.3}");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn classic_control_scenes_come_from_observations() {
        for (id, obs) in [
            ("CartPole-v1", vec![0.1, 0.0, 0.05, 0.0]),
            ("Acrobot-v1", vec![1.0, 0.0, 1.0, 0.0, 0.0, 0.0]),
            ("Pendulum-v1", vec![1.0, 0.0, 0.0]),
            ("MountainCarContinuous-v0", vec![-0.5, 0.0]),
        ] {
            let s = from_observation(id, &obs, Some(&[1.0])).unwrap();
            assert!(s.shapes.len() >= 3, "{id}");
            assert!(s.x.1 > s.x.0 && s.y.1 > s.y.0, "{id}");
        }
        assert!(from_observation("Nope-v0", &[0.0], None).is_none());
        assert!(
            from_observation("CartPole-v1", &[0.0], None).is_none(),
            "too short an observation"
        );
    }

    #[test]
    fn cartpole_pole_leans_with_theta() {
        // The pole polygon's far corners sit right of the axle for theta > 0.
        let s = cartpole(0.0, 0.2);
        let Some(Shape::Polygon { points, .. }) = s.shapes.get(2) else {
            panic!("third shape is the pole");
        };
        assert!(points[1].0 > 0.1 && points[2].0 > 0.1, "{points:?}");
    }

    #[test]
    fn acrobot_hangs_down_at_zero() {
        let s = acrobot(0.0, 0.0);
        let tips: Vec<(f64, f64)> = s
            .shapes
            .iter()
            .filter_map(|sh| match sh {
                Shape::Line { to, width, .. } if *width > 0.1 => Some(*to),
                _ => None,
            })
            .collect();
        assert_eq!(tips.len(), 2);
        assert!(
            (tips[1].0).abs() < 1e-9 && (tips[1].1 + 2.0).abs() < 1e-9,
            "{tips:?}"
        );
    }

    #[test]
    fn grid_puts_row_zero_on_top() {
        let s = Scene::grid(3, 4, |r, c| heat((r * 4 + c) as f64 / 11.0));
        assert_eq!((s.x, s.y), ((0.0, 4.0), (0.0, 3.0)));
        assert_eq!(Scene::cell_centre(3, 0, 0), (0.5, 2.5));
        assert_eq!(heat(0.0), Rgb(68, 1, 84));
        assert_eq!(heat(1.0), Rgb(253, 231, 37));
        assert_eq!(heat(2.0), heat(1.0));
    }
}
