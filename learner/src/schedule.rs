//! Schedules over training progress: learning rate and clip range (exploration epsilon is
//! `hive_common::exploration`).

/// `start` at progress 0, falling linearly to `start * (1 - progress)`: SB3's `lin_<x>` and CleanRL's
/// `anneal_lr` (frac = 1 - (update - 1) / num_updates).
pub fn linear_decay(start: f64, progress: f64) -> f64 {
    start * (1.0 - progress.clamp(0.0, 1.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn linear_decay_goes_to_zero() {
        assert_eq!(linear_decay(1e-3, 0.0), 1e-3);
        assert_eq!(linear_decay(1e-3, 1.0), 0.0);
        assert!((linear_decay(0.2, 0.25) - 0.15).abs() < 1e-12);
    }
}
