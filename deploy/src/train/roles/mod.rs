//! The processes of a multi-process run, which the launcher spawns from its own executable:
//! `hive train-learner` and `hive train-actor`. Each reads the run's config once and runs its
//! algorithm's role: [`ppo`], [`dqn`] (the drone DQN included) or [`cmaes`].

mod cmaes;
mod dqn;
mod ppo;

#[cfg(feature = "zenoh")]
pub(crate) use ppo::qos_of as ppo_qos;

use std::path::{Path, PathBuf};

use hive_common::algorithm::Algorithm;
use hive_common::config::{self, Config};
use hive_common::shm::RunId;
use hive_learner::checkpoint::{self, Checkpoint};

use super::exit::{actor_exit, learner_exit};

/// `hive train-learner`: the learner process of a multi-process run.
#[derive(clap::Args, Debug, Clone)]
pub struct LearnerRoleArgs {
    #[arg(long)]
    pub run_dir: PathBuf,
    #[arg(long)]
    pub run: String,
    /// No progress output.
    #[arg(long)]
    pub quiet: bool,
    /// Continue from this checkpoint.
    #[arg(long)]
    pub resume: Option<PathBuf>,
    /// Times the learner was restarted before this one: its services are this generation's.
    #[arg(long, default_value_t = 0)]
    pub generation: u32,
    /// Take remote actors' batches over Zenoh, listening here (`hive train --listen`).
    #[arg(long)]
    pub listen: Option<String>,
    /// Of the run's actors, this many are remote (the last ids).
    #[arg(long, default_value_t = 0)]
    pub remote_actors: usize,
}

/// `hive train-actor`: one actor process of a multi-process run.
#[derive(clap::Args, Debug, Clone)]
pub struct ActorRoleArgs {
    #[arg(long)]
    pub run_dir: PathBuf,
    #[arg(long)]
    pub run: String,
    #[arg(long)]
    pub id: u32,
    #[arg(long, default_value_t = 0)]
    pub incarnation: u64,
    /// The checkpoint a resumed run continues from: the actor continues from its saved state there,
    /// or (without one) seeds its envs anew by the checkpoint's update count.
    #[arg(long)]
    pub resume: Option<PathBuf>,
    /// The learner's generation this actor connects to first (see [`LearnerRoleArgs::generation`]).
    #[arg(long, default_value_t = 0)]
    pub generation: u32,
}

impl LearnerRoleArgs {
    /// The checkpoint the learner continues from, if this is a resumed run.
    fn checkpoint(&self) -> Result<Option<Checkpoint>, String> {
        read_checkpoint(self.resume.as_deref())
    }

    /// The run's id, in this learner's generation.
    fn run_id(&self) -> Result<RunId, String> {
        run_id(&self.run, self.generation)
    }
}

impl ActorRoleArgs {
    /// The resumed run's checkpoint, if this is one.
    fn checkpoint(&self) -> Result<Option<Checkpoint>, String> {
        read_checkpoint(self.resume.as_deref())
    }

    /// The run's id, in the learner's generation this actor connects to first.
    fn run_id(&self) -> Result<RunId, String> {
        run_id(&self.run, self.generation)
    }
}

fn run_id(run: &str, generation: u32) -> Result<RunId, String> {
    RunId::new(run)
        .map(|r| r.with_generation(generation))
        .map_err(|e| e.to_string())
}

/// A learner process's transport totals (`totals`, a JSON object) added to its summary; for a run
/// stopped by a signal, which has no summary, printed as a line of their own with `"stopped": true`
/// (what `hive soak` reads after it stopped the run).
fn with_totals(
    trained: Result<serde_json::Value, String>,
    totals: serde_json::Value,
) -> Result<serde_json::Value, String> {
    match trained {
        Ok(mut summary) => {
            if let (Some(s), serde_json::Value::Object(t)) = (summary.as_object_mut(), totals) {
                s.extend(t);
            }
            Ok(summary)
        }
        Err(e) => {
            if crate::signals::stop_requested() {
                let mut line = totals;
                line["stopped"] = true.into();
                println!("{line}");
            }
            Err(e)
        }
    }
}

fn read_checkpoint(path: Option<&Path>) -> Result<Option<Checkpoint>, String> {
    path.map(|p| checkpoint::read(p).map_err(|e| e.to_string()))
        .transpose()
}

/// The run's config as the launcher wrote it, and the algorithm it runs.
fn run_config(dir: &Path) -> Result<(Config, Algorithm), String> {
    let cfg = config::load(&dir.join("config.toml"), &[]).map_err(|e| e.to_string())?;
    let algorithm = Algorithm::of(&cfg).map_err(|e| e.to_string())?;
    Ok((cfg, algorithm))
}

/// The shared memory a multi-process run of `algorithm` plans to map and what it is, for the
/// `/dev/shm` check before anything is created.
pub(super) fn planned_shm(cfg: &Config, algorithm: Algorithm) -> Result<(u64, String), String> {
    match algorithm {
        Algorithm::Ppo | Algorithm::PpoCma => ppo::planned_shm(cfg),
        Algorithm::Dqn | Algorithm::DroneDqn => dqn::planned_shm(cfg),
        Algorithm::CmaEs => cmaes::planned_shm(cfg),
    }
}

/// Run the learner role; returns the exit status.
pub fn learner_role(a: &LearnerRoleArgs) -> i32 {
    let res = (|| {
        crate::roles::prologue()?;
        match run_config(&a.run_dir)? {
            (cfg, algorithm @ (Algorithm::Ppo | Algorithm::PpoCma)) => ppo::learner(a, &cfg, algorithm),
            (_, algorithm) if a.listen.is_some() => Err(format!(
                "remote actors (--listen) run PPO only so far; this run trains {}",
                algorithm.name()
            )),
            (cfg, algorithm @ (Algorithm::Dqn | Algorithm::DroneDqn)) => dqn::learner(a, cfg, algorithm),
            (cfg, Algorithm::CmaEs) => cmaes::learner(a, &cfg, Algorithm::CmaEs),
        }
    })();
    learner_exit(res)
}

/// Run an actor role; returns the exit status.
pub fn actor_role(a: &ActorRoleArgs) -> i32 {
    let res = (|| {
        crate::roles::prologue()?;
        match run_config(&a.run_dir)? {
            (cfg, Algorithm::Ppo | Algorithm::PpoCma) => ppo::actor(a, &cfg),
            (cfg, Algorithm::Dqn | Algorithm::DroneDqn) => dqn::actor(a, cfg),
            (cfg, Algorithm::CmaEs) => cmaes::actor(a, &cfg),
        }
    })();
    actor_exit(a.id, res)
}
