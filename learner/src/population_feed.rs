//! Where CMA-ES's fitnesses come from: one feed, [`PopulationFeed`], over either end of the transport
//! seam (actor processes over shared memory, actor threads over channels). The weights it publishes
//! are a generation's candidate block (λ candidates of `dim` parameters, candidate-major) under the
//! generation's number as version; each batch back scores one candidate ([`RolloutLayout::fitness`]:
//! its index and its episodes).
//!
//! Actors take candidates in their own order and may score one another's (a killed actor's are taken
//! over by the others), so a candidate can arrive more than once, or late from a generation already
//! told: the feed hands the first score of each candidate of the current generation to the algorithm
//! and every other one as dropped. A generation is complete when every candidate has one score, and
//! since a score is a pure function of the candidate and the generation's seeds, it does not matter
//! which actor's came first.
//!
//! [`RolloutLayout::fitness`]: hive_common::shm::RolloutLayout::fitness

use std::time::{Duration, Instant};

use hive_common::shm::{ColumnKind, RolloutView, TransportError};
use hive_common::transport::{BatchSource, Received};

use crate::LearnError;
use crate::algorithm::FeedStats;
use crate::driver::Feed;
use crate::feed::Ingest;

/// Candidate scores over a transport, one generation per [`Feed::next`].
pub struct PopulationFeed<'a, S: BatchSource> {
    source: S,
    actors: usize,
    spec_hash: u64,
    /// Parameters per candidate: λ is the published block's length over it.
    dim: usize,
    /// Give up when a generation waits longer than this for its scores.
    timeout: Duration,
    stop: &'a dyn Fn() -> bool,
    /// The generation published last and its λ.
    version: u64,
    lambda: usize,
    /// Scores dropped: second scores of a candidate, scores of a generation already told.
    dropped: u64,
}

impl<'a, S: BatchSource> PopulationFeed<'a, S> {
    pub fn new(
        source: S,
        actors: usize,
        spec_hash: u64,
        dim: usize,
        timeout: Duration,
        stop: &'a dyn Fn() -> bool,
    ) -> PopulationFeed<'a, S> {
        PopulationFeed {
            source,
            actors,
            spec_hash,
            dim: dim.max(1),
            timeout,
            stop,
            version: 0,
            lambda: 0,
            dropped: 0,
        }
    }

    /// Lost and dropped scores at the run's end, complete ([`BatchSource::final_stats`]).
    pub fn final_lost_and_dropped(&mut self) -> (u64, u64) {
        let stats = self.source.final_stats(Duration::from_millis(200));
        (stats.lost(), self.dropped + stats.stale())
    }
}

/// The candidate a score is for, as its batch says (checked against the generation by the caller).
fn candidate_of(view: &RolloutView<'_>) -> Result<usize, String> {
    match view.u32s(ColumnKind::Candidate).map_err(|e| e.to_string())? {
        [k] => Ok(*k as usize),
        other => Err(format!("a score names {} candidates, expected 1", other.len())),
    }
}

impl<S: BatchSource> Feed for PopulationFeed<'_, S> {
    fn publish(&mut self, params: &[f32], version: u64) -> Result<(), LearnError> {
        if params.is_empty() || !params.len().is_multiple_of(self.dim) {
            return Err(LearnError::Unsupported(format!(
                "a candidate block of {} values is not a whole number of candidates of {}",
                params.len(),
                self.dim
            )));
        }
        self.source
            .publish_weights_as(params, self.spec_hash, version)
            .map_err(|e| LearnError::Transport(e.to_string()))?;
        (self.version, self.lambda) = (version, params.len() / self.dim);
        Ok(())
    }

    fn set_stage(&mut self, stage: u32) {
        self.source.set_stage(stage);
    }

    /// Every candidate of the generation published last, each once, in the order they arrive
    /// (`ingest(Some(candidate), view)`); the rest as dropped (`ingest(None, view)`).
    fn next(&mut self, _env_steps: u64, _want: u64, ingest: &mut Ingest<'_>) -> Result<(), LearnError> {
        let transport = |e: TransportError| LearnError::Transport(e.to_string());
        let mut scored = vec![false; self.lambda];
        let mut left = self.lambda;
        let started = Instant::now();
        while left > 0 {
            if (self.stop)() {
                return Err(LearnError::Stopped);
            }
            if started.elapsed() > self.timeout {
                let missing: Vec<usize> = (0..self.lambda).filter(|&k| !scored[k]).collect();
                return Err(LearnError::Transport(format!(
                    "no score of candidates {missing:?} of generation {} within {:.0} s",
                    self.version,
                    self.timeout.as_secs_f64()
                )));
            }
            let Some(b) = self
                .source
                .recv(Duration::from_millis(100), self.stop)
                .map_err(transport)?
            else {
                continue;
            };
            let a = b.actor_id() as usize;
            if a >= self.actors {
                self.dropped += 1;
                continue; // dropping the batch returns the actor's credit
            }
            let view = b.view().map_err(|e| LearnError::Rollout(a, e.to_string()))?;
            let k = candidate_of(&view).map_err(|e| LearnError::Rollout(a, e))?;
            if b.policy_version() != self.version || scored.get(k) == Some(&true) {
                self.dropped += 1;
                ingest(None, &view)?;
                continue;
            }
            if k >= self.lambda {
                return Err(LearnError::Rollout(
                    a,
                    format!(
                        "a score of candidate {k} of generation {}, which has {}",
                        self.version, self.lambda
                    ),
                ));
            }
            ingest(Some(k), &view)?;
            scored[k] = true;
            left -= 1;
        }
        Ok(())
    }
}

impl<S: BatchSource> FeedStats for PopulationFeed<'_, S> {
    /// Batches lost on the way, and scores dropped (see the module doc) as the stale ones.
    fn lost_and_stale(&self) -> (u64, u64) {
        let stats = self.source.stats(false);
        (stats.lost(), self.dropped + stats.stale())
    }

    fn rejected(&self) -> u64 {
        self.source.stats(false).rejected()
    }

    fn actors_alive(&self) -> usize {
        self.source.actors_alive()
    }
}
