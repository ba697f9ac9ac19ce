//! The exploration schedules as pure functions of the config: epsilon over the run (SB3's shapes), the
//! thesis's profiles over drone episodes, Ape-X's fixed per-actor rates. The actors act by them
//! (`hive_actor::exploration`); the learner reports the same rate as `charts/epsilon`. The math lives
//! here rather than in the actor because both need it and the learner must not depend on the actor:
//! computing the reported rate from the config, as before, keeps `metrics.csv` bit for bit what it was,
//! with no column added to the batches.

use crate::config::Config;
use crate::env::drone::View;

/// The shape of an epsilon schedule.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EpsShape {
    /// Straight line from initial to final over the exploration fraction, then flat (SB3).
    Linear,
    /// Geometric decay that reaches the final value at the end of the exploration fraction.
    Exponential,
    /// Initial value for the first half of the exploration fraction, final after it.
    Step,
}

impl EpsShape {
    pub fn parse(name: &str) -> Option<EpsShape> {
        match name {
            "linear" => Some(EpsShape::Linear),
            "exponential" => Some(EpsShape::Exponential),
            "step" => Some(EpsShape::Step),
            _ => None,
        }
    }
}

/// Epsilon at `progress` (fraction of the run done).
pub fn epsilon(shape: EpsShape, initial: f64, last: f64, fraction: f64, progress: f64) -> f64 {
    if fraction <= 0.0 || progress >= fraction {
        return last;
    }
    let p = (progress / fraction).clamp(0.0, 1.0);
    match shape {
        EpsShape::Linear => initial + p * (last - initial),
        EpsShape::Exponential => {
            let floor = last.max(1e-6);
            initial.max(floor) * (floor / initial.max(floor)).powf(p)
        }
        EpsShape::Step => {
            if p < 0.5 {
                initial
            } else {
                last
            }
        }
    }
}

/// The three exploration profiles of the thesis (its Figure 3.6), over the training *episodes*: epsilon
/// goes from 1 at the first training episode to `last` at the end, along a curve that explores less
/// (`fast`), as much (`linear`) or more (`slow`) than a straight line. The figure's exact curves are not in
/// the text; these are cubic shapes with the same start and end: at half-way `fast` is at 1/8 of the
/// way from `last` to 1, `linear` at 1/2, `slow` at 7/8.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EpsProfile {
    Linear,
    Fast,
    Slow,
}

impl EpsProfile {
    pub fn parse(name: &str) -> Option<EpsProfile> {
        match name {
            "linear" => Some(EpsProfile::Linear),
            "fast" => Some(EpsProfile::Fast),
            "slow" => Some(EpsProfile::Slow),
            _ => None,
        }
    }

    /// Epsilon at `progress` = training episode / training episodes, in [0, 1].
    pub fn epsilon(self, last: f64, progress: f64) -> f64 {
        let p = progress.clamp(0.0, 1.0);
        let remaining = match self {
            EpsProfile::Linear => 1.0 - p,
            EpsProfile::Fast => (1.0 - p).powi(3),
            EpsProfile::Slow => 1.0 - p.powi(3),
        };
        last + (1.0 - last) * remaining
    }
}

/// Ape-X's fixed per-actor exploration (Horgan et al. 2018): actor `i` of `n` acts with
/// `base^(1 + 7 i / (n - 1))`, so actor 0 explores with `base` and the last with `base^8`; a single
/// actor gets `base`.
pub fn apex_epsilon(base: f64, actor: usize, actors: usize) -> f64 {
    let spread = if actors > 1 {
        actor as f64 / (actors - 1) as f64
    } else {
        0.0
    };
    base.powf(1.0 + 7.0 * spread)
}

/// The exploration rate of actor `actor` of `actors` at the run's env step `step`: 1 (uniformly
/// random, as SB3) until `learning_starts`, then the epsilon schedule over the run — or, with
/// `dqn.apex_eps`, Ape-X's fixed rate for this actor. A drone run follows the thesis's profile
/// instead ([`drone_epsilon`]; its pre-training set is the learner's, so there is no random start).
pub fn schedule(cfg: &Config, actor: usize, actors: usize) -> impl Fn(u64) -> f64 + Send + 'static {
    let q = &cfg.dqn;
    let shape = EpsShape::parse(&q.eps_schedule).unwrap_or(EpsShape::Linear);
    let (eps0, eps1, frac) = (
        q.exploration_initial_eps,
        q.exploration_final_eps,
        q.exploration_fraction,
    );
    let (starts, total) = (learning_starts(cfg), cfg.run.total_steps);
    let apex = q.apex_eps.then(|| apex_epsilon(q.apex_eps_base, actor, actors));
    let drone = is_drone(cfg).then(|| DroneEpsilon::of(cfg));
    move |step| match (apex, drone) {
        _ if step < starts => 1.0,
        (Some(e), _) => e,
        (None, Some(d)) => d.at(step),
        (None, None) => epsilon(shape, eps0, eps1, frac, step as f64 / total as f64),
    }
}

/// The drone run's exploration at its env step `step` (steps of the world, counted from the first
/// training episode): `drone_train.eps_profile` from 1 to `eps_final`, one rate per training episode,
/// as the thesis anneals it (episode `e` of `train_episodes` is at progress `e / (train_episodes - 1)`).
pub fn drone_epsilon(cfg: &Config, step: u64) -> f64 {
    DroneEpsilon::of(cfg).at(step)
}

/// What [`drone_epsilon`] reads from the config, taken once.
#[derive(Debug, Clone, Copy)]
struct DroneEpsilon {
    profile: EpsProfile,
    last: f64,
    episode_steps: u64,
    episodes: usize,
}

impl DroneEpsilon {
    fn of(cfg: &Config) -> DroneEpsilon {
        DroneEpsilon {
            profile: EpsProfile::parse(&cfg.drone_train.eps_profile).unwrap_or(EpsProfile::Linear),
            last: cfg.drone_train.eps_final,
            episode_steps: cfg.drone.episode_steps.max(1) as u64,
            episodes: cfg.drone_train.train_episodes,
        }
    }

    fn at(self, step: u64) -> f64 {
        let episode = step / self.episode_steps;
        let progress = episode as f64 / (self.episodes.max(2) - 1) as f64;
        self.profile.epsilon(self.last, progress)
    }
}

/// Whether `cfg` runs the drone world (a drone view): its DQN counts env steps of the world.
fn is_drone(cfg: &Config) -> bool {
    View::of_env(&cfg.run.env).is_some()
}

/// The env steps one vector step of a DQN actor counts: one per env of its `num_envs`, but one for a
/// drone world, whose acting drones (the batch's rows) step together in one env step.
pub fn env_steps_per_vector_step(cfg: &Config) -> usize {
    if is_drone(cfg) { 1 } else { cfg.run.num_envs }
}

/// The env steps of uniformly random actions before epsilon follows its schedule: `learning_starts`,
/// none for a drone run (its random-policy pre-training set is the learner's, not the actors').
pub fn learning_starts(cfg: &Config) -> u64 {
    if is_drone(cfg) { 0 } else { cfg.dqn.learning_starts }
}

/// Vector steps of one actor per DQN round of gradient steps: `train_freq` counts env steps (all envs
/// together, as SB3 does), rounded up to whole vector steps. The learner trains by it; an actor places
/// itself on the schedule by it (see `hive_actor::exploration::steps_at_version`).
pub fn round_steps(cfg: &Config) -> usize {
    (cfg.dqn.train_freq as usize)
        .div_ceil(env_steps_per_vector_step(cfg))
        .max(1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn apex_epsilon_spreads_from_base_to_base_to_the_eighth() {
        assert_eq!(apex_epsilon(0.4, 0, 1), 0.4, "one actor explores with the base");
        assert_eq!(apex_epsilon(0.4, 0, 8), 0.4);
        assert!((apex_epsilon(0.4, 7, 8) - 0.4f64.powi(8)).abs() < 1e-15);
        // i = 1 of 2 is the last actor: base^8.
        assert!((apex_epsilon(0.4, 1, 2) - 0.000_655_36).abs() < 1e-12);
        // Halfway (i = 2 of 5): base^(1 + 3.5).
        assert!((apex_epsilon(0.4, 2, 5) - 0.4f64.powf(4.5)).abs() < 1e-15);
        let eps: Vec<f64> = (0..8).map(|i| apex_epsilon(0.4, i, 8)).collect();
        assert!(
            eps.windows(2).all(|w| w[1] < w[0]),
            "{eps:?}: later actors explore less"
        );
    }

    #[test]
    fn eps_profiles_share_their_ends_and_order_in_between() {
        for p in [EpsProfile::Linear, EpsProfile::Fast, EpsProfile::Slow] {
            assert_eq!(p.epsilon(0.05, 0.0), 1.0);
            assert!((p.epsilon(0.05, 1.0) - 0.05).abs() < 1e-12);
        }
        let at = |p: EpsProfile| p.epsilon(0.0, 0.5);
        assert_eq!(
            (at(EpsProfile::Fast), at(EpsProfile::Linear), at(EpsProfile::Slow)),
            (0.125, 0.5, 0.875)
        );
        assert_eq!(EpsProfile::parse("slow"), Some(EpsProfile::Slow));
        assert_eq!(EpsProfile::parse("steep"), None);
    }

    #[test]
    fn a_drone_run_anneals_once_per_training_episode_from_its_first_step() {
        let mut cfg = Config::defaults();
        cfg.run.env = "Drone-v0".into();
        (cfg.drone.episode_steps, cfg.drone_train.train_episodes) = (10, 5);
        (cfg.drone_train.eps_final, cfg.dqn.learning_starts) = (0.2, 1000);
        let eps = schedule(&cfg, 0, 1);
        assert_eq!(eps(0), 1.0, "the first training episode");
        assert_eq!(eps(9), 1.0, "one rate for the whole episode");
        assert!((eps(20) - 0.6).abs() < 1e-12, "half-way: {}", eps(20));
        assert!((eps(40) - 0.2).abs() < 1e-12, "the last episode at eps_final");
        assert_eq!(eps(40), drone_epsilon(&cfg, 49));
        assert_eq!((env_steps_per_vector_step(&cfg), learning_starts(&cfg)), (1, 0));
        cfg.run.env = "CartPole-v1".into();
        assert_eq!(
            (env_steps_per_vector_step(&cfg), learning_starts(&cfg)),
            (8, 1000)
        );
    }

    #[test]
    fn linear_epsilon_matches_sb3() {
        // SB3: exploration_fraction 0.16 of 50k = 8k steps from 1.0 to 0.04.
        let e = |step: f64| epsilon(EpsShape::Linear, 1.0, 0.04, 0.16, step / 50_000.0);
        assert_eq!(e(0.0), 1.0);
        assert!((e(4000.0) - 0.52).abs() < 1e-12);
        assert_eq!(e(8000.0), 0.04);
        assert_eq!(e(40_000.0), 0.04);
    }

    #[test]
    fn exponential_and_step_reach_the_final_value() {
        let x = epsilon(EpsShape::Exponential, 1.0, 0.01, 0.5, 0.25);
        assert!((x - 0.1).abs() < 1e-12, "{x}");
        assert_eq!(epsilon(EpsShape::Exponential, 1.0, 0.01, 0.5, 0.5), 0.01);
        assert_eq!(epsilon(EpsShape::Step, 1.0, 0.1, 0.5, 0.2), 1.0);
        assert_eq!(epsilon(EpsShape::Step, 1.0, 0.1, 0.5, 0.3), 0.1);
    }
}
