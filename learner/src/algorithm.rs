//! The `Algorithm` seam: what the one training loop ([`crate::driver::run`]) asks of PPO, DQN and
//! any algorithm to come. The driver owns the order of things (collect -> ingest -> update -> report
//! -> publish -> checkpoint / stop) and the run's clock; an algorithm owns its learner state, its
//! batches and its report's scalars, and says how much experience it wants next.

use std::time::Instant;

use rand_chacha::ChaCha8Rng;

use hive_common::nn::Adam;
use hive_common::normalize::RunningMeanStd;
use hive_common::shm::RolloutView;

use crate::LearnError;
use crate::checkpoint::{ActorPart, Checkpoint, CheckpointError};
use crate::report::EpisodeTracker;

/// One learning algorithm, driven by [`crate::driver::run`]. The driver calls, per round:
/// [`Self::next_collection`], then [`Self::ingest`] once per batch the feed hands it, then
/// [`Self::update`]; between rounds it reads [`Self::weights`] and may take a [`Self::checkpoint`].
pub trait Algorithm {
    /// A new collection starts: how many env steps it should bring (a feed of actor processes may
    /// bring more or fewer), or `None` once the run's budget is spent (the driver then calls
    /// [`Self::finish`]). Called once before each collection, after the previous round's update
    /// and publish, so per-collection state (annealed rates, ingest counters) is set here.
    fn next_collection(&mut self) -> Option<u64>;

    /// Take one batch of the collection, in the order the feed hands them; `slot` is its place in
    /// the update's batch (sync PPO: the actor's index). The view's layout was checked when it was
    /// made; what it says (actor id, shapes, values) came from another process and is the
    /// algorithm's to check. An error ends the run (no checkpoint).
    fn ingest(&mut self, slot: usize, view: &RolloutView<'_>) -> Result<(), LearnError>;

    /// A batch the feed dropped unused (stale: collected with weights older than the run allows).
    /// Nothing of it is trained on, but what it says about the run is taken — the episodes that ended
    /// in it, the rewards a normaliser follows — so the run's statistics do not depend on which
    /// batches were trained on. Checked as [`Self::ingest`] checks; the default takes nothing.
    fn account_dropped(&mut self, _view: &RolloutView<'_>) -> Result<(), LearnError> {
        Ok(())
    }

    /// The collection is complete: learn from it. Returns whether it trained (only then may the
    /// driver checkpoint) and, when a report is due, its scalars (the driver adds the episode
    /// columns and hands it to the caller).
    fn update(&mut self, ctx: &Context<'_>) -> Result<Update, LearnError>;

    /// The weights to collect with and their version. The driver publishes them before the first
    /// collection and after every update that changed the version (never twice the same version).
    fn weights(&self) -> (&[f32], u64);

    /// Env steps ingested so far (a resumed run's included): the feed's place on the schedules.
    fn env_steps(&self) -> u64;

    /// Updates done so far (a resumed run's included): the report's and checkpoint's counter.
    fn updates(&self) -> u64;

    /// The training episodes finished so far.
    fn tracker(&self) -> &EpisodeTracker;

    /// The learner's state as a checkpoint. The driver takes one after an update that trained, when
    /// the saver says it is due, and when a stop signal ends a collection (whose batches, ingested
    /// or not, the run then gives up: the checkpoint is of the updates done).
    fn checkpoint(&self) -> Result<Checkpoint, CheckpointError>;

    /// The run's budget is spent: evaluate the final policy and hand over the learner's state.
    fn finish(self) -> Result<Learned, LearnError>
    where
        Self: Sized;
}

/// What one [`Algorithm::update`] did.
pub struct Update {
    /// Gradient steps were taken (DQN skips rounds until its replay holds `learning_starts`).
    pub trained: bool,
    /// The report's scalars, when one is due, under CleanRL's TensorBoard names.
    pub report: Option<Vec<(&'static str, f64)>>,
}

/// What the driver tells an update about the round around it.
pub struct Context<'a> {
    /// Seconds the collection took, its ingests included.
    pub collect_s: f64,
    pub clock: &'a Clock,
    /// The feed's counters, read when the report is made.
    pub feed: &'a dyn FeedStats,
}

/// What a feed can say about its actors, for the reports.
pub trait FeedStats {
    /// Batches lost on the way (sent, never received) and dropped as stale, so far.
    fn lost_and_stale(&self) -> (u64, u64);
    /// Batches refused as they arrived (see `TransportStats::rejected`), so far.
    fn rejected(&self) -> u64;
    /// Actors alive now, as far as the learner can tell.
    fn actors_alive(&self) -> usize;
}

/// The run's wall clock, started by the driver before its first publish.
pub struct Clock {
    start: Instant,
    steps_at_start: u64,
}

impl Clock {
    /// A clock for a run that starts (or resumes) at `env_steps`.
    pub fn start(env_steps: u64) -> Clock {
        Clock {
            start: Instant::now(),
            steps_at_start: env_steps,
        }
    }

    /// Seconds since the start.
    pub fn wall_s(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    /// Env steps per second of this run (a resumed run's earlier steps not counted) in `wall_s`.
    pub fn steps_per_s(&self, env_steps: u64, wall_s: f64) -> f64 {
        (env_steps - self.steps_at_start) as f64 / wall_s
    }
}

/// What an algorithm ends with; the driver adds the run's counters, clock and episodes to make the
/// run's [`crate::Outcome`].
pub struct Learned {
    /// The deterministic evaluation of the final policy: each episode's return and length.
    pub eval_returns: Vec<f64>,
    pub eval_lengths: Vec<usize>,
    pub params: Vec<f32>,
    /// The observation normaliser the policy was trained behind (PPO with `norm_obs`).
    pub obs_stats: Option<RunningMeanStd>,
    pub adam: Option<Adam>,
    /// DQN's target network.
    pub target_params: Option<Vec<f32>>,
    pub rng: Option<ChaCha8Rng>,
    /// DQN's replay, encoded, when the run checkpoints it.
    pub replay: Option<Vec<u8>>,
    pub actors: Vec<ActorPart>,
    /// PPO's learning rate at the end.
    pub lr: Option<f64>,
}
