//! What can go wrong when a network is built or run: every variant names the problem and what was expected.

use std::fmt;

/// An error from the network library. Shapes and lengths come from configs, checkpoints and shared memory,
/// so they are checked and reported, never trusted.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum NnError {
    /// A layer cannot follow the shape before it (e.g. `Linear` on an image without `Flatten`).
    BadLayer { index: usize, reason: String },
    /// A size that must be positive was zero.
    ZeroSize { what: &'static str },
    /// A slice had the wrong length.
    Len {
        what: &'static str,
        expected: usize,
        got: usize,
    },
    /// `backward` was called without a matching `forward` on this workspace.
    NoForward,
    /// A discrete action outside `0..num_actions`.
    BadAction {
        row: usize,
        action: usize,
        num_actions: usize,
    },
    /// A workspace was used with a different spec than the one it was made for.
    WrongSpec,
}

impl NnError {
    pub(crate) fn check_len(what: &'static str, expected: usize, got: usize) -> Result<(), NnError> {
        if expected == got {
            Ok(())
        } else {
            Err(NnError::Len { what, expected, got })
        }
    }
}

impl fmt::Display for NnError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            NnError::BadLayer { index, reason } => write!(f, "layer {index}: {reason}"),
            NnError::ZeroSize { what } => write!(f, "{what} must be at least 1"),
            NnError::Len { what, expected, got } => {
                write!(f, "{what} has {got} values, expected {expected}")
            }
            NnError::NoForward => {
                write!(
                    f,
                    "backward needs a forward pass on the same workspace, spec and batch first"
                )
            }
            NnError::BadAction {
                row,
                action,
                num_actions,
            } => {
                write!(f, "row {row}: action {action} is not in 0..{num_actions}")
            }
            NnError::WrongSpec => write!(
                f,
                "this workspace was made for a different spec (Workspace::new(&spec))"
            ),
        }
    }
}

impl std::error::Error for NnError {}
