//! Where a run stands in its curriculum (`[[curriculum.stage]]`, `hive_common::config::curriculum`):
//! the stage, the episodes collected in it, and when it ends. The driver keeps one: it shows it every
//! batch, asks it after every update that trained, and stamps its stage on the weights it publishes
//! (the actors rebuild their envs for the stage of the weights they act with).
//!
//! Which stage a batch was collected in follows from its weights version: every version is published
//! for one stage, so the versions at which the stages began say it, and a batch needs no field of its
//! own. A batch of an earlier stage (async PPO's lagged rollouts, or an actor that had not rebuilt yet)
//! does not count towards the current stage's episodes.

use std::collections::VecDeque;

use hive_common::config::Config;
use hive_common::config::curriculum::Stage;
use hive_common::shm::RolloutView;

use crate::LearnError;
use crate::checkpoint::Checkpoint;

/// A curriculum's progress: what a checkpoint keeps of it (bincode, the `curriculum` section).
#[derive(Debug, Clone, Default, PartialEq, bincode::Encode, bincode::Decode)]
pub struct Progress {
    /// The stage the run is in (from 0).
    pub stage: u32,
    /// The first weights version published for each stage entered so far (stage 0: 0).
    pub first_versions: Vec<u64>,
    /// The env step the current stage began at.
    pub since_step: u64,
    /// Per actor id, the stage of the newest batch taken from it: the stage of the envs in the state
    /// it sent with it, which a resumed run's actor continues from.
    pub actors: Vec<u32>,
    /// Return and success of the current stage's newest episodes, at most its `over_episodes`.
    recent: VecDeque<(f64, Option<bool>)>,
    /// The env step at which each finished stage ended.
    pub ended_at: Vec<u64>,
}

impl Progress {
    /// The stage the batches of weights `version` were collected in.
    fn stage_of(&self, version: u64) -> u32 {
        self.first_versions
            .iter()
            .rposition(|&first| first <= version)
            .unwrap_or(0) as u32
    }

    /// What a checkpoint holds of it (`None`: no curriculum section).
    pub fn saved(c: &Checkpoint) -> Result<Option<Progress>, LearnError> {
        c.curriculum
            .as_ref()
            .map(|b| {
                hive_common::state::read("the curriculum's progress", b)
                    .map_err(|e| LearnError::Checkpoint(format!("cannot resume from it: {e}")))
            })
            .transpose()
    }

    /// Its bytes, for a checkpoint's `curriculum` section.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::new();
        hive_common::state::append(self, &mut out);
        out
    }
}

/// The stage the run is in, for its report and progress line.
#[derive(Debug, Clone, PartialEq)]
pub struct StageNow {
    /// From 0.
    pub index: usize,
    pub of: usize,
    pub label: String,
}

/// The curriculum of a run: its stages (none: the run has no curriculum, and every call does
/// nothing) and its progress.
pub struct Curriculum<'a> {
    stages: &'a [Stage],
    progress: Progress,
}

impl<'a> Curriculum<'a> {
    /// The curriculum of `cfg`, at its start or where `resume`'s checkpoint left it (a checkpoint
    /// without one starts the first stage at its step).
    pub fn new(cfg: &'a Config, resume: Option<&Checkpoint>) -> Result<Curriculum<'a>, LearnError> {
        let saved = match resume {
            Some(c) => Progress::saved(c)?,
            None => None,
        };
        let progress = saved.unwrap_or_else(|| Progress {
            first_versions: vec![0],
            since_step: resume.map_or(0, |c| c.env_steps),
            ..Progress::default()
        });
        if !cfg.curriculum.is_empty() && progress.stage as usize >= cfg.curriculum.len() {
            return Err(LearnError::Checkpoint(format!(
                "cannot resume from it: its curriculum is in stage {}, this run has {}",
                progress.stage + 1,
                cfg.curriculum.len()
            )));
        }
        Ok(Curriculum {
            stages: &cfg.curriculum,
            progress,
        })
    }

    /// Whether the run has a curriculum.
    pub fn active(&self) -> bool {
        !self.stages.is_empty()
    }

    /// The stage to stamp on the weights published now.
    pub fn stage(&self) -> u32 {
        self.progress.stage
    }

    /// The stage the run is in, if it has a curriculum.
    pub fn now(&self) -> Option<StageNow> {
        let index = self.progress.stage as usize;
        self.stages.get(index).map(|s| StageNow {
            index,
            of: self.stages.len(),
            label: s.label(),
        })
    }

    /// A batch the algorithm took (so its episode records were checked): note which stage its actor's
    /// envs are in, and its episodes if they are of the current stage.
    pub fn observe(&mut self, view: &RolloutView<'_>) -> Result<(), LearnError> {
        if !self.active() {
            return Ok(());
        }
        let h = view.header();
        let (actor, stage) = (h.actor_id as usize, self.progress.stage_of(h.policy_version));
        let p = &mut self.progress;
        if p.actors.len() <= actor {
            p.actors.resize(actor + 1, 0);
        }
        p.actors[actor] = stage;
        if stage != p.stage {
            return Ok(());
        }
        let keep = self.stages[p.stage as usize].end.over_episodes;
        let episodes = view
            .episodes()
            .map_err(|e| LearnError::Rollout(actor, e.to_string()))?;
        for e in episodes {
            if p.recent.len() == keep {
                p.recent.pop_front();
            }
            p.recent.push_back((e.ret, e.success));
        }
        Ok(())
    }

    /// An update that trained is done, at `env_steps`: end the stage if its threshold or budget is
    /// reached (the last stage runs to the end), the next stage beginning with weights `next_version`.
    /// Whether it ended.
    pub fn advance(&mut self, env_steps: u64, next_version: u64) -> bool {
        let p = &mut self.progress;
        let s = p.stage as usize;
        if s + 1 >= self.stages.len() {
            return false;
        }
        let end = &self.stages[s].end;
        let n = p.recent.len();
        let full = n >= end.over_episodes;
        let mean_return = p.recent.iter().map(|e| e.0).sum::<f64>() / n.max(1) as f64;
        let success_rate = p.recent.iter().filter(|e| e.1 == Some(true)).count() as f64 / n.max(1) as f64;
        let due = (end.max_steps > 0 && env_steps - p.since_step >= end.max_steps)
            || (full && mean_return >= end.until_return)
            || (full && success_rate >= end.until_success);
        if !due {
            return false;
        }
        p.ended_at.push(env_steps);
        p.stage += 1;
        p.first_versions.push(next_version);
        p.since_step = env_steps;
        p.recent.clear();
        true
    }

    /// Its report columns (none without a curriculum): the stage, from 1, and the mean return its
    /// `until_return` is measured on (NaN before the stage's first episode).
    pub fn scalars(&self, out: &mut Vec<(&'static str, f64)>) {
        use hive_common::metrics::names;
        if !self.active() {
            return;
        }
        let recent = &self.progress.recent;
        let mean = recent.iter().map(|e| e.0).sum::<f64>() / recent.len() as f64;
        out.push((names::CURRICULUM_STAGE, f64::from(self.progress.stage + 1)));
        out.push((names::CURRICULUM_RETURN, mean));
    }

    /// Its progress, for a checkpoint (`None` without a curriculum).
    pub fn progress(&self) -> Option<&Progress> {
        self.active().then_some(&self.progress)
    }
}

/// The config actor `actor`'s saved state in `c` belongs to: the stage its envs were in (`cfg` itself
/// without a curriculum).
pub fn actor_config(cfg: &Config, c: &Checkpoint, actor: u32) -> Result<Config, LearnError> {
    if cfg.curriculum.is_empty() {
        return Ok(cfg.clone());
    }
    let stage = Progress::saved(c)?
        .and_then(|p| p.actors.get(actor as usize).copied())
        .unwrap_or(0);
    Ok(cfg.stage(stage as usize))
}
