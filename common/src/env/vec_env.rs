//! K environments stepped together, with auto-reset (to be written by the environments work).

/// Return and length of one finished episode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeStats {
    pub ret: f64,
    pub len: usize,
}

/// K envs of one id stepped together.
pub struct VecEnv {}
