//! Observation and action spaces, as Gymnasium names them.

/// A Gymnasium space.
#[derive(Debug, Clone, PartialEq)]
pub enum Space {
    /// `Discrete(n)`: actions `0..n`.
    Discrete(usize),
    /// `Box(low, high, shape)`, float32, flattened row-major.
    Box {
        low: Vec<f32>,
        high: Vec<f32>,
        shape: Vec<usize>,
    },
    /// `MultiDiscrete(nvec)`.
    MultiDiscrete(Vec<usize>),
}

impl Space {
    /// Number of `f32` values an element of this space takes when flattened.
    pub fn flat_len(&self) -> usize {
        match self {
            Space::Discrete(_) => 1,
            Space::Box { shape, .. } => shape.iter().product(),
            Space::MultiDiscrete(n) => n.len(),
        }
    }
}

impl std::fmt::Display for Space {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Space::Discrete(n) => write!(f, "Discrete({n})"),
            Space::Box { low, high, shape } => {
                let lo = low.iter().cloned().fold(f32::INFINITY, f32::min);
                let hi = high.iter().cloned().fold(f32::NEG_INFINITY, f32::max);
                write!(f, "Box({lo}, {hi}, {shape:?}, float32)")
            }
            Space::MultiDiscrete(n) => write!(f, "MultiDiscrete({n:?})"),
        }
    }
}
