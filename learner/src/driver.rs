//! The one training loop: collect -> ingest -> update -> report -> publish -> checkpoint / stop, for
//! any [`Algorithm`] over any [`Feed`]. PPO's rollout feeds and DQN's transition feeds present
//! themselves to it through the two adapters here ([`Rollouts`], [`Transitions`]).

use std::time::Instant;

use hive_common::config::Config;

use crate::LearnError;
use crate::algorithm::{Algorithm, Clock, Context, FeedStats, Learned};
use crate::checkpoint::{Checkpoint, Saver};
use crate::curriculum::Curriculum;
use crate::dqn_feed::TransitionFeed;
use crate::feed::{Ingest, RolloutFeed};
use crate::report::{Outcome, UpdateReport};

/// Where the driver's batches come from, seen from the learner: weights go out, batches come in.
pub trait Feed: FeedStats {
    /// Make `params` the weights of `version` (above every earlier one) for the collections to come.
    fn publish(&mut self, params: &[f32], version: u64) -> Result<(), LearnError>;
    /// Stamp the weights published from now on with curriculum stage `stage` (see
    /// [`hive_common::transport::BatchSource::set_stage`]).
    fn set_stage(&mut self, stage: u32);
    /// Hand the next collection's batches to `ingest(Some(slot), view)`, one call each, and those it
    /// drops unused as stale to `ingest(None, view)` ([`Algorithm::account_dropped`]). The run is at
    /// `env_steps` and the algorithm wants `want` more; ends with [`LearnError::Stopped`] when a
    /// signal stops the run.
    fn next(&mut self, env_steps: u64, want: u64, ingest: &mut Ingest<'_>) -> Result<(), LearnError>;
}

/// Run `algo` over `feed` until its budget is spent (or a signal stops it: then it checkpoints and
/// ends with [`LearnError::Stopped`]); `saver` writes the periodic checkpoints, `on_update` sees
/// every report. With a curriculum (`cfg.curriculum`) it also moves the run through its stages
/// (going on from `resume`'s): the weights carry their stage, the batches of a stage count towards
/// its end, and a stage ends after the update that reached its threshold or budget.
pub fn run<A: Algorithm>(
    cfg: &Config,
    mut algo: A,
    feed: &mut dyn Feed,
    resume: Option<&Checkpoint>,
    saver: &mut Saver,
    on_update: &mut dyn FnMut(&UpdateReport),
) -> Result<Outcome, LearnError> {
    let clock = Clock::start(algo.env_steps());
    let mut curriculum = Curriculum::new(cfg, resume)?;
    let (params, mut published) = algo.weights();
    if curriculum.active() {
        feed.set_stage(curriculum.stage());
    }
    feed.publish(params, published)?;
    while let Some(want) = algo.next_collection() {
        // 1. Collect, ingesting each batch as it is handed over.
        let t_collect = Instant::now();
        // A stale rollout's episodes were played all the same: the curriculum counts them too.
        let collected = feed.next(algo.env_steps(), want, &mut |slot, view| {
            match slot {
                Some(slot) => algo.ingest(slot, view)?,
                None => algo.account_dropped(view)?,
            }
            curriculum.observe(view)
        });
        if let Err(LearnError::Stopped) = collected {
            // A signal: keep what the finished updates learned.
            save(saver, &algo, &curriculum)?;
            return Err(LearnError::Stopped);
        }
        collected?;

        // 2. Update, and report when the algorithm says a report is due.
        let ctx = Context {
            collect_s: t_collect.elapsed().as_secs_f64(),
            clock: &clock,
            feed: &*feed,
        };
        let update = algo.update(&ctx)?;
        if let Some(mut scalars) = update.report {
            let tracker = algo.tracker();
            tracker.scalars(&mut scalars);
            curriculum.scalars(&mut scalars);
            on_update(&UpdateReport {
                update: algo.updates(),
                env_steps: algo.env_steps(),
                total_steps: cfg.run.total_steps,
                wall_s: clock.wall_s(),
                mean100: tracker.mean_return(),
                scalars,
                stage: curriculum.now(),
            });
        }

        // 3. End the stage if it is due (its next stage begins with the new weights), publish new
        //    weights, then checkpoint if due.
        let (params, version) = algo.weights();
        if update.trained && version != published && curriculum.advance(algo.env_steps(), version) {
            feed.set_stage(curriculum.stage());
        }
        if version != published {
            feed.publish(params, version)?;
            published = version;
        }
        if update.trained && saver.due() {
            save(saver, &algo, &curriculum)?;
        }
    }
    let wall_s = clock.wall_s();
    let (env_steps, updates) = (algo.env_steps(), algo.updates());
    let tracker = algo.tracker();
    let (first_step_mean100_at, tracker) = (tracker.first_step_mean100_at, tracker.to_bytes());
    let Learned {
        eval_returns,
        eval_lengths,
        params,
        obs_stats,
        adam,
        target_params,
        rng,
        replay,
        actors,
        lr,
    } = algo.finish()?;
    Ok(Outcome {
        env_steps,
        wall_s,
        steps_per_s: clock.steps_per_s(env_steps, wall_s),
        first_step_mean100_at,
        eval_returns,
        eval_lengths,
        final_params: params,
        obs_stats,
        updates,
        adam,
        target_params,
        rng,
        replay,
        actors,
        tracker: Some(tracker),
        lr,
        curriculum: curriculum.progress().cloned(),
    })
}

/// Write the algorithm's checkpoint, with the curriculum's progress, through the saver.
fn save(saver: &mut Saver, algo: &impl Algorithm, curriculum: &Curriculum<'_>) -> Result<(), LearnError> {
    saver
        .save(|| {
            let mut c = algo.checkpoint()?;
            c.curriculum = curriculum.progress().map(|p| p.to_bytes());
            Ok(c)
        })
        .map(|_| ())
        .map_err(|e| LearnError::Checkpoint(e.to_string()))
}

/// A [`RolloutFeed`] (PPO's actor threads or processes) as a [`Feed`]: it takes the weights with
/// each collection, so a publish keeps a copy of them until the next one. The copy is of the
/// weights, once per update, not of experience.
pub struct Rollouts<'f> {
    feed: &'f mut dyn RolloutFeed,
    params: Vec<f32>,
    version: u64,
}

impl<'f> Rollouts<'f> {
    pub fn new(feed: &'f mut dyn RolloutFeed) -> Rollouts<'f> {
        Rollouts {
            feed,
            params: Vec::new(),
            version: 0,
        }
    }
}

impl Feed for Rollouts<'_> {
    fn publish(&mut self, params: &[f32], version: u64) -> Result<(), LearnError> {
        self.params.clear();
        self.params.extend_from_slice(params);
        self.version = version;
        Ok(())
    }

    fn set_stage(&mut self, stage: u32) {
        self.feed.set_stage(stage);
    }

    /// One rollout per actor slot, all collected with the published weights (sync) or at most
    /// `max_policy_lag` versions behind them (async); `want` is the whole batch and not needed.
    fn next(&mut self, _env_steps: u64, _want: u64, ingest: &mut Ingest<'_>) -> Result<(), LearnError> {
        self.feed.collect(&self.params, self.version, ingest)
    }
}

impl FeedStats for Rollouts<'_> {
    fn lost_and_stale(&self) -> (u64, u64) {
        self.feed.lost_and_stale()
    }

    fn rejected(&self) -> u64 {
        self.feed.rejected()
    }

    fn actors_alive(&self) -> usize {
        self.feed.actors_alive()
    }
}

/// A [`TransitionFeed`] (DQN's actor threads or processes) as a [`Feed`]: its batches have no slots
/// (each goes into the replay), so all are slot 0.
pub struct Transitions<'f>(pub &'f mut dyn TransitionFeed);

impl Feed for Transitions<'_> {
    fn publish(&mut self, params: &[f32], version: u64) -> Result<(), LearnError> {
        self.0.publish(params, version)
    }

    fn set_stage(&mut self, stage: u32) {
        self.0.set_stage(stage);
    }

    fn next(&mut self, env_steps: u64, want: u64, ingest: &mut Ingest<'_>) -> Result<(), LearnError> {
        self.0.next(env_steps, want, &mut |view| ingest(Some(0), view))
    }
}

impl FeedStats for Transitions<'_> {
    fn lost_and_stale(&self) -> (u64, u64) {
        self.0.lost_and_stale()
    }

    fn rejected(&self) -> u64 {
        self.0.rejected()
    }

    fn actors_alive(&self) -> usize {
        self.0.actors_alive()
    }
}
