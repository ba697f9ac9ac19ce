//! How each actor's generators are seeded: one rule, so an actor process reproduces an actor thread and
//! the learner, which checkpoints the actors' counters, agrees with both.

/// The first env seed of actor `actor` (env i gets this + i): `seed + 1000 actor`, the same in-process
/// and over processes, so one actor process reproduces one actor thread. A restarted actor
/// (`incarnation` > 0) and a resumed run (`resumed_updates` > 0) start new episodes from other seeds
/// instead of replaying old ones.
pub fn actor_seed(seed: u64, actor: u32, incarnation: u64, resumed_updates: u64) -> u64 {
    seed + 1000 * actor as u64 + 7919 * incarnation + 1_000_003 * resumed_updates
}

/// The seed of CMA-ES generation `generation`'s evaluation episodes: every candidate of the generation
/// plays the same episodes (common random numbers, so the ranking compares policies, not luck), a
/// fitness is a pure function of candidate and generation whichever actor scores it, and no
/// generation's episodes are the final evaluation's (`seed + 100_000`).
pub fn fitness_seed(seed: u64, generation: u64) -> u64 {
    seed.wrapping_add(200_000)
        .wrapping_add(1_000_003u64.wrapping_mul(generation))
}
