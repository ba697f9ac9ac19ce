//! What a training run tells its caller after every update, and how it ends.

use std::collections::VecDeque;

use rand_chacha::ChaCha8Rng;

use hive_common::config::Config;
use hive_common::env::EpisodeStats;
use hive_common::nn::Adam;
use hive_common::normalize::RunningMeanStd;
use hive_common::shm::{ColumnKind, RolloutView};

use crate::LearnError;
use crate::checkpoint::{AdamState, Checkpoint, NetworkId, rng_bytes};

/// One update's metrics, under CleanRL's TensorBoard names.
#[derive(Debug, Clone)]
pub struct UpdateReport {
    pub update: u64,
    pub env_steps: u64,
    pub total_steps: u64,
    pub wall_s: f64,
    /// Mean return of the last 100 finished training episodes, once there is one.
    pub mean100: Option<f64>,
    pub scalars: Vec<(&'static str, f64)>,
    /// The curriculum stage the update's batches were collected in (`None`: no curriculum).
    pub stage: Option<crate::curriculum::StageNow>,
}

/// The end of a run: budget used, speed, and the deterministic evaluation.
#[derive(Debug, Clone)]
pub struct Outcome {
    pub env_steps: u64,
    pub wall_s: f64,
    pub steps_per_s: f64,
    pub first_step_mean100_at: Option<u64>,
    pub eval_returns: Vec<f64>,
    pub eval_lengths: Vec<usize>,
    pub final_params: Vec<f32>,
    /// The observation normaliser the policy was trained behind (PPO with `norm_obs`).
    pub obs_stats: Option<RunningMeanStd>,
    /// The learner's state at the end, for the final checkpoint: updates done, the optimiser, DQN's
    /// target network, the learner's generator (minibatch shuffling / replay sampling).
    pub updates: u64,
    pub adam: Option<Adam>,
    pub target_params: Option<Vec<f32>>,
    pub rng: Option<ChaCha8Rng>,
    /// DQN's replay, encoded, when the run checkpoints it (`dqn.checkpoint_replay`).
    pub replay: Option<Vec<u8>>,
    /// What continues each actor exactly (its state as of its last batch taken, the learner's stream).
    pub actors: Vec<crate::checkpoint::ActorPart>,
    /// The episode tracker ([`EpisodeTracker::to_bytes`]) and PPO's learning rate at the end, so a
    /// run extended from its final checkpoint (`--resume` with a larger `--steps`) continues them.
    pub tracker: Option<Vec<u8>>,
    pub lr: Option<f64>,
    /// The curriculum's progress at the end (`None`: no curriculum): the step each stage ended at.
    pub curriculum: Option<crate::curriculum::Progress>,
}

/// The last 100 training episodes and the first step at which their mean reached the threshold.
#[derive(Debug, Clone, Default, bincode::Encode, bincode::Decode)]
pub struct EpisodeTracker {
    recent: VecDeque<EpisodeStats>,
    pub threshold: Option<f64>,
    pub first_step_mean100_at: Option<u64>,
    pub episodes: u64,
}

impl EpisodeTracker {
    pub fn new(threshold: Option<f64>) -> EpisodeTracker {
        EpisodeTracker {
            threshold,
            ..Default::default()
        }
    }

    /// The tracker as bytes, for a checkpoint: a resumed run's episode columns and threshold crossing
    /// go on from it.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::new();
        hive_common::state::append(self, &mut out);
        out
    }

    /// What [`Self::to_bytes`] wrote, for a run with this reward threshold.
    pub fn from_bytes(bytes: &[u8], threshold: Option<f64>) -> Result<EpisodeTracker, String> {
        let t: EpisodeTracker =
            hive_common::state::read("the episode tracker", bytes).map_err(|e| e.to_string())?;
        Ok(EpisodeTracker { threshold, ..t })
    }

    /// The tracker a resumed run goes on with: the checkpoint's (a fresh one if it has none), for a run
    /// with `threshold`.
    pub fn resumed(
        c: &crate::checkpoint::Checkpoint,
        threshold: Option<f64>,
    ) -> Result<EpisodeTracker, crate::LearnError> {
        match &c.tracker {
            None => Ok(EpisodeTracker::new(threshold)),
            Some(b) => Self::from_bytes(b, threshold)
                .map_err(|e| crate::LearnError::Checkpoint(format!("cannot resume from it: {e}"))),
        }
    }

    /// Fold in episodes that finished by `env_steps`; checks the threshold after each one.
    pub fn record(&mut self, episodes: &[EpisodeStats], env_steps: u64) {
        for ep in episodes {
            self.episodes += 1;
            if self.recent.len() == 100 {
                self.recent.pop_front();
            }
            self.recent.push_back(*ep);
            if let (Some(t), None) = (self.threshold, self.first_step_mean100_at)
                && self.recent.len() == 100
                && self.mean_return().unwrap_or(f64::NEG_INFINITY) >= t
            {
                self.first_step_mean100_at = Some(env_steps);
            }
        }
    }

    pub fn mean_return(&self) -> Option<f64> {
        (!self.recent.is_empty())
            .then(|| self.recent.iter().map(|e| e.ret).sum::<f64>() / self.recent.len() as f64)
    }

    pub fn mean_length(&self) -> Option<f64> {
        (!self.recent.is_empty())
            .then(|| self.recent.iter().map(|e| e.len as f64).sum::<f64>() / self.recent.len() as f64)
    }

    /// Min and max return over the last 100 episodes.
    pub fn return_range(&self) -> Option<(f64, f64)> {
        let it = self.recent.iter().map(|e| e.ret);
        (!self.recent.is_empty()).then(|| {
            (
                it.clone().fold(f64::INFINITY, f64::min),
                it.fold(f64::NEG_INFINITY, f64::max),
            )
        })
    }

    /// The usual episode scalars for a report; NaN (an empty CSV cell) before the first episode, so
    /// the columns are the same in every row.
    pub fn scalars(&self, out: &mut Vec<(&'static str, f64)>) {
        let (lo, hi) = self.return_range().unwrap_or((f64::NAN, f64::NAN));
        out.push(("charts/episodic_return", self.mean_return().unwrap_or(f64::NAN)));
        out.push(("charts/episodic_return_min", lo));
        out.push(("charts/episodic_return_max", hi));
        out.push(("charts/episodic_length", self.mean_length().unwrap_or(f64::NAN)));
        out.push(("charts/episodes", self.episodes as f64));
    }
}

/// Append the episodes that ended in a batch to `out`: its `Episodes` column, which the actor's
/// `VecEnv` counted from the env's own rewards, is the only episode record the learner has. Another
/// process wrote it: the view checks each record, and here each must sit on a row whose terminated or
/// truncated flag is set; a batch with a bad record adds none.
pub fn batch_episodes(view: &RolloutView<'_>, out: &mut Vec<EpisodeStats>) -> Result<(), LearnError> {
    let actor = view.header().actor_id as usize;
    let bad = |why: String| LearnError::Rollout(actor, why);
    let episodes = view.episodes().map_err(|e| bad(e.to_string()))?;
    if episodes.is_empty() {
        return Ok(());
    }
    let flag = |kind| view.u8s(kind).map_err(|e| bad(e.to_string()));
    let (terminated, truncated) = (flag(ColumnKind::Terminated)?, flag(ColumnKind::Truncated)?);
    let set = |flags: &[u8], row: usize| flags.get(row).is_some_and(|&f| f != 0);
    for (i, e) in episodes.iter().enumerate() {
        let row = e.row as usize;
        if !(set(terminated, row) || set(truncated, row)) {
            return Err(bad(format!(
                "rollout: episode record {i}: its row {row} ends no episode (neither terminated nor truncated)"
            )));
        }
    }
    out.extend(episodes.iter().map(|e| EpisodeStats {
        ret: e.ret,
        // at most 2^53 (checked by the view)
        len: usize::try_from(e.len).unwrap_or(usize::MAX),
    }));
    Ok(())
}

// Here, not in `checkpoint`, so that the run's outcome points to the checkpoint record and never the
// other way round (no module cycle).
impl Checkpoint {
    /// The checkpoint of a finished run of `network`: weights, Adam, DQN's target, the observation
    /// normaliser, the learner's generator (`rng.learner`) and each actor's part.
    pub fn from_outcome(cfg: &Config, network: &NetworkId, outcome: &Outcome) -> Checkpoint {
        let mut c = Checkpoint::new(
            cfg,
            network,
            outcome.final_params.clone(),
            outcome.env_steps,
            outcome.updates,
        );
        c.adam = outcome.adam.as_ref().map(AdamState::from);
        c.target = outcome.target_params.clone();
        c.obs_norm = outcome.obs_stats.clone();
        if let Some(rng) = &outcome.rng {
            c.rngs.push(("learner".into(), rng_bytes(rng)));
        }
        c.replay = outcome.replay.clone();
        c.actors = outcome.actors.clone();
        (c.tracker, c.lr) = (outcome.tracker.clone(), outcome.lr);
        c.curriculum = outcome
            .curriculum
            .as_ref()
            .map(crate::curriculum::Progress::to_bytes);
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crossing_needs_a_full_window() {
        let mut t = EpisodeTracker::new(Some(10.0));
        t.record(&[EpisodeStats { ret: 20.0, len: 20 }; 50], 1000);
        assert_eq!(t.first_step_mean100_at, None, "only 50 episodes");
        t.record(&[EpisodeStats { ret: 20.0, len: 20 }; 50], 2000);
        assert_eq!(t.first_step_mean100_at, Some(2000));
        t.record(&[EpisodeStats { ret: 0.0, len: 1 }; 100], 3000);
        assert_eq!(t.first_step_mean100_at, Some(2000), "the first crossing stays");
        assert_eq!(t.mean_return(), Some(0.0));
    }
}
