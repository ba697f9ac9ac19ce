//! Every environment Hive knows, in one table: what `hive env list` says about it and how to build it
//! from the config's parameters ([`EnvParams`]). [`make`] is the only place an env id is matched; an env that has parameters reads
//! them from its own config section (the drone worlds from `[drone]`), so `hive train`, the actors,
//! `hive eval` and the tools all build the same env for the same config.

use super::drone::DroneError;
use super::drone::DroneParams;
use super::fps::{self, Fps, FpsParams, Level};
use super::{
    Acrobot, CartDoublePendulum, CartPole, DotCenter, DoublePendulumParams, DroneCentralized,
    DroneDistributed, Env, MountainCarContinuous, Pendulum,
};
use crate::spelling::closest;

/// What envs with parameters are built from: the config's sections for them
/// (`Config::env_params`; the config points to the envs, never the other way round).
#[derive(Debug, Clone, Default)]
pub struct EnvParams {
    /// The drone world (`[drone]`).
    pub drone: DroneParams,
    /// The FPS levels (`[fps]`).
    pub fps: FpsParams,
    /// The cart double pendulum (`[double_pendulum]`).
    pub double_pendulum: DoublePendulumParams,
}

/// Builds one env from its parameters; it needs a `reset` before the first `step`.
pub type Build = fn(&EnvParams) -> Result<Box<dyn Env>, EnvError>;

/// One registered env. The kinds are what `hive env list` prints next to the spaces (a test checks
/// them against the built env): `observation` starts with its element type (`f32 ...`, `u8 ...`),
/// `action` is `discrete` or `continuous`.
#[derive(Debug, Clone, Copy)]
pub struct Entry {
    pub id: &'static str,
    /// One line for `hive env list`.
    pub summary: &'static str,
    pub observation: &'static str,
    pub action: &'static str,
    /// `hive eval --render` can draw it (its own [`Env::scene`], or one drawn from its observation).
    pub scene: bool,
    pub build: Build,
}

/// The registry, in the order `hive env list` prints it. To add an env, add one line.
#[rustfmt::skip]
pub const ENTRIES: &[Entry] = &[
    Entry { id: CartPole::ID, summary: "balance a pole on a cart (Gymnasium classic control)", observation: "f32 vector", action: "discrete", scene: true, build: |_| Ok(Box::new(CartPole::new())) },
    Entry { id: Acrobot::ID, summary: "swing a two-link chain above a line (Gymnasium classic control)", observation: "f32 vector", action: "discrete", scene: true, build: |_| Ok(Box::new(Acrobot::new())) },
    Entry { id: Pendulum::ID, summary: "swing a pendulum up and hold it (Gymnasium classic control)", observation: "f32 vector", action: "continuous", scene: true, build: |_| Ok(Box::new(Pendulum::new())) },
    Entry { id: MountainCarContinuous::ID, summary: "drive a car up a hill by rocking it (Gymnasium classic control)", observation: "f32 vector", action: "continuous", scene: true, build: |_| Ok(Box::new(MountainCarContinuous::new())) },
    Entry { id: CartDoublePendulum::ID, summary: "balance or swing up two links on a cart, [double_pendulum] (RK4, 120 Hz physics, 60 Hz control)", observation: "f32 vector", action: "continuous", scene: true, build: cart_double_pendulum },
    Entry { id: DroneDistributed::ID, summary: "drones search a [drone] world for targets, one view per drone", observation: "f32 image", action: "discrete", scene: true, build: drone_distributed },
    Entry { id: DroneCentralized::ID, summary: "drones search a [drone] world for targets, one joint view and action", observation: "f32 image", action: "discrete", scene: true, build: drone_centralized },
    Entry { id: fps::Basic::ID, summary: "FPS: strafe and shoot the one enemy across the room (ViZDoom basic; [fps])", observation: "u8 image", action: "discrete", scene: false, build: |p| Ok(Box::new(Fps::<fps::Basic>::new(&p.fps))) },
    Entry { id: fps::DefendTheCenter::ID, summary: "FPS: turn and shoot the enemies walking in from the corners ([fps])", observation: "u8 image", action: "discrete", scene: false, build: |p| Ok(Box::new(Fps::<fps::DefendTheCenter>::new(&p.fps))) },
    Entry { id: fps::DeadlyCorridor::ID, summary: "FPS: reach the flag past enemies that shoot back ([fps], fps.difficulty)", observation: "u8 image", action: "discrete", scene: false, build: |p| Ok(Box::new(Fps::<fps::DeadlyCorridor>::new(&p.fps))) },
    Entry { id: DotCenter::ID, summary: "test env: move a dot to the centre of a 36x36 frame (u8 pixels)", observation: "u8 image", action: "discrete", scene: false, build: |_| Ok(Box::new(DotCenter::new())) },
];

fn cart_double_pendulum(p: &EnvParams) -> Result<Box<dyn Env>, EnvError> {
    p.double_pendulum
        .check()
        .map_err(|(field, message)| EnvError::Invalid {
            id: CartDoublePendulum::ID,
            message: format!("double_pendulum.{field} = {message}"),
        })?;
    Ok(Box::new(CartDoublePendulum::new(p.double_pendulum.clone())))
}

fn drone_distributed(p: &EnvParams) -> Result<Box<dyn Env>, EnvError> {
    let env = DroneDistributed::new(p.drone.clone()).map_err(|e| EnvError::drone(DroneDistributed::ID, e))?;
    Ok(Box::new(env))
}

fn drone_centralized(p: &EnvParams) -> Result<Box<dyn Env>, EnvError> {
    let env = DroneCentralized::new(p.drone.clone()).map_err(|e| EnvError::drone(DroneCentralized::ID, e))?;
    Ok(Box::new(env))
}

/// The entry of `id`, if it is registered.
pub fn entry(id: &str) -> Option<&'static Entry> {
    ENTRIES.iter().find(|e| e.id == id)
}

/// Every registered id, in table order.
pub fn ids() -> impl Iterator<Item = &'static str> {
    ENTRIES.iter().map(|e| e.id)
}

/// The ids whose env is an FPS level ([`Env::as_game`]: a scripted policy, counters, a person's
/// view), in table order; asked of each env built with the default parameters.
pub fn game_ids() -> Vec<&'static str> {
    let params = EnvParams::default();
    ENTRIES
        .iter()
        .filter(|e| (e.build)(&params).is_ok_and(|env| env.as_game().is_some()))
        .map(|e| e.id)
        .collect()
}

/// Build the env `id` from its parameters (`cfg.env_params()`: the env's own section, e.g. `[drone]`).
pub fn make(id: &str, params: &EnvParams) -> Result<Box<dyn Env>, EnvError> {
    let entry = entry(id).ok_or_else(|| EnvError::Unknown(UnknownEnv { id: id.to_string() }))?;
    (entry.build)(params)
}

/// Why [`make`] built nothing.
#[derive(Debug, Clone, PartialEq)]
pub enum EnvError {
    Unknown(UnknownEnv),
    /// The env's config section describes no env it can build (e.g. a `[drone]` world whose joint
    /// action space is larger than `drone.max_joint_actions`).
    Invalid {
        id: &'static str,
        message: String,
    },
}

impl EnvError {
    fn drone(id: &'static str, e: DroneError) -> EnvError {
        EnvError::Invalid {
            id,
            message: e.to_string(),
        }
    }
}

impl std::fmt::Display for EnvError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            EnvError::Unknown(e) => write!(f, "{e}"),
            EnvError::Invalid { id, message } => write!(f, "cannot build `{id}` from the config: {message}"),
        }
    }
}

impl std::error::Error for EnvError {}

impl From<UnknownEnv> for EnvError {
    fn from(e: UnknownEnv) -> Self {
        EnvError::Unknown(e)
    }
}

/// An id that is not in the registry.
#[derive(Debug, Clone, PartialEq)]
pub struct UnknownEnv {
    pub id: String,
}

impl std::fmt::Display for UnknownEnv {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "unknown environment `{}`", self.id)?;
        if let Some(c) = closest(&self.id, ids()) {
            write!(f, " (did you mean `{c}`?)")?;
        }
        write!(f, "; known: {}", ids().collect::<Vec<_>>().join(", "))
    }
}

impl std::error::Error for UnknownEnv {}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::env::{Action, DroneParams, ObsDtype, Space, scene};

    fn refusal(id: &str, cfg: &Config) -> EnvError {
        match make(id, &cfg.env_params()) {
            Ok(_) => panic!("{id} was built"),
            Err(e) => e,
        }
    }

    fn first_action(space: &Space) -> Vec<f32> {
        match space {
            Space::Box { low, high, .. } => low.iter().zip(high).map(|(l, h)| (l + h) / 2.0).collect(),
            _ => Vec::new(),
        }
    }

    #[test]
    fn every_entry_builds_with_the_defaults_resets_steps_and_is_what_it_says() {
        let cfg = Config::defaults();
        for e in ENTRIES {
            let mut env = make(e.id, &cfg.env_params()).unwrap_or_else(|err| panic!("{}: {err}", e.id));
            assert_eq!(env.id(), e.id);
            let mut obs = vec![0.0f32; env.observation_space().flat_len()];
            env.reset(Some(1), &mut obs);
            let space = env.action_space();
            let cont = first_action(&space);
            let action = match space {
                Space::Discrete(_) => Action::Discrete(0),
                _ => Action::Continuous(&cont),
            };
            let step = env.step(action, &mut obs);
            assert!(step.reward.is_finite(), "{}", e.id);
            let dtype = match env.obs_dtype() {
                ObsDtype::F32 => "f32 ",
                ObsDtype::U8 => "u8 ",
            };
            assert!(e.observation.starts_with(dtype), "{}: {}", e.id, e.observation);
            let kind = if matches!(env.action_space(), Space::Discrete(_)) {
                "discrete"
            } else {
                "continuous"
            };
            assert_eq!(e.action, kind, "{}", e.id);
            let draws = env.scene().is_some() || scene::from_observation(e.id, &obs, None).is_some();
            assert_eq!(e.scene, draws, "{}", e.id);
        }
        let mut seen: Vec<_> = ids().collect();
        seen.sort_unstable();
        seen.dedup();
        assert_eq!(seen.len(), ENTRIES.len(), "an id is registered twice");
        let listed = crate::env::ENV_IDS.iter().chain(crate::env::DRONE_ENV_IDS);
        for id in listed.chain(crate::env::CONTROL_ENV_IDS) {
            assert!(entry(id).is_some(), "{id} is not registered");
        }
    }

    #[test]
    fn the_drone_worlds_come_from_the_drone_section() {
        let mut cfg = Config::defaults();
        cfg.drone.grid = 8;
        cfg.drone.drones = 2;
        cfg.drone.targets = 2;
        cfg.drone.shaping = 0.25;
        let mut obs = Vec::new();
        for (id, direct) in [
            (
                DroneDistributed::ID,
                Box::new(DroneDistributed::new(cfg.drone_params()).unwrap()) as Box<dyn Env>,
            ),
            (
                DroneCentralized::ID,
                Box::new(DroneCentralized::new(cfg.drone_params()).unwrap()),
            ),
        ] {
            let mut made = make(id, &cfg.env_params()).unwrap();
            let mut direct = direct;
            assert_eq!(made.observation_space(), direct.observation_space(), "{id}");
            let mut want = vec![0.0f32; direct.observation_space().flat_len()];
            obs.resize(want.len(), 0.0);
            made.reset(Some(7), &mut obs);
            direct.reset(Some(7), &mut want);
            assert_eq!(obs, want, "{id}");
            let (mut a, mut b) = (Vec::new(), Vec::new());
            made.save_state(&mut a);
            direct.save_state(&mut b);
            assert_eq!(a, b, "{id}: the same world, generator and step");
        }
        // Not the default world: the section was read.
        let mut default = DroneDistributed::new(DroneParams::default()).unwrap();
        let mut d = vec![0.0f32; default.observation_space().flat_len()];
        default.reset(Some(7), &mut d);
        assert_ne!(d.len(), obs.len());
    }

    #[test]
    fn an_unknown_id_names_the_closest_and_every_known_one() {
        let e = refusal("CartPole-v0", &Config::defaults());
        let text = e.to_string();
        assert!(
            text.contains("`CartPole-v0`") && text.contains("did you mean `CartPole-v1`"),
            "{text}"
        );
        for id in ids() {
            assert!(text.contains(id), "{text}");
        }
        assert!(
            !refusal("Nothing-like-it", &Config::defaults())
                .to_string()
                .contains("did you mean")
        );
    }

    #[test]
    fn a_world_the_drone_cannot_build_is_refused_naming_the_env() {
        let mut cfg = Config::defaults();
        cfg.drone.drones = 5;
        cfg.drone.max_joint_actions = 10;
        let e = refusal(DroneCentralized::ID, &cfg);
        assert!(
            matches!(
                e,
                EnvError::Invalid {
                    id: DroneCentralized::ID,
                    ..
                }
            ),
            "{e}"
        );
    }
}
