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
                // Like Gymnasium: scalar bounds when they are uniform, the arrays otherwise.
                let bound = |v: &[f32]| match v {
                    [first, rest @ ..] if rest.iter().all(|x| x == first) => format!("{first}"),
                    _ => format!("{v:?}"),
                };
                write!(f, "Box({}, {}, {shape:?}, float32)", bound(low), bound(high))
            }
            Space::MultiDiscrete(n) => write!(f, "MultiDiscrete({n:?})"),
        }
    }
}

impl Space {
    /// Whether `action` fits this space: a discrete index below `n`, a continuous vector of the
    /// flattened length (values outside the bounds are allowed: Gymnasium's continuous envs clip them),
    /// or one index per sub-space below its size.
    pub fn check_action(&self, action: super::Action<'_>) -> Result<(), ActionError> {
        use super::Action;
        let fits = match (self, action) {
            (Space::Discrete(n), Action::Discrete(a)) => a < *n,
            (Space::Box { .. }, Action::Continuous(v)) => v.len() == self.flat_len(),
            (Space::MultiDiscrete(n), Action::MultiDiscrete(v)) => {
                v.len() == n.len() && v.iter().zip(n).all(|(a, n)| a < n)
            }
            _ => false,
        };
        if fits {
            Ok(())
        } else {
            Err(ActionError {
                space: self.clone(),
                action: format!("{action:?}"),
            })
        }
    }
}

/// An action that does not fit the env's action space.
#[derive(Debug, Clone, PartialEq)]
pub struct ActionError {
    pub space: Space,
    /// The offending action, printed.
    pub action: String,
}

impl std::fmt::Display for ActionError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "action {} is not in the action space {}",
            self.action, self.space
        )
    }
}

impl std::error::Error for ActionError {}
