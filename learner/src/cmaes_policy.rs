//! `algo = "cmaes"`: CMA-ES ([`crate::cmaes`]) on the flat parameters of a deterministic policy, the
//! policy head of the actor-critic `hive_common::network` builds for it (argmax or the Gaussian mean,
//! as PPO's evaluation acts), so evaluation, checkpoints and rendering are PPO's.
//!
//! A generation goes through the one driver as a round: its λ candidates are the weights published
//! (version = generation number, see [`crate::population_feed`]), the actors score them in
//! `cmaes.episodes` episodes each from the generation's seeds (`hive_common::seed::fitness_seed`),
//! the update tells the λ fitnesses in candidate order and asks the next generation. Whichever actors
//! scored which candidates, in whatever order they arrived, the strategy sees the same numbers: a run
//! is the same over threads and over any number of actor processes.
//!
//! The fitness is the mean return of a candidate's episodes (CMA-ES minimises its negative). The
//! weights of the run (checkpoints, the final evaluation) are the distribution's mean, which for
//! fitnesses measured on few episodes is a better estimate of a good policy than the best candidate.

use std::time::Instant;

use hive_common::config::Config;
use hive_common::env::EpisodeStats;
use hive_common::nn::ActorCritic;
use hive_common::shm::RolloutView;

use crate::LearnError;
use crate::algorithm::{Algorithm, Context, Learned, Update};
use crate::checkpoint::{Checkpoint, CheckpointError, NetworkId, Saver};
use crate::cmaes::{CmaEs, Settings};
use crate::driver::{self, Feed};
use crate::ppo::evaluate_ppo;
use crate::report::{EpisodeTracker, Outcome, UpdateReport};

/// The most policy parameters CMA-ES searches: its covariance is n × n `f64` (200 MB here) and is
/// decomposed in O(n³).
pub const MAX_DIM: usize = 5000;

/// The network CMA-ES searches for `cfg` (its policy head: [`ActorCritic::policy_params`]), refused
/// when it has more than [`MAX_DIM`] parameters.
pub fn network(cfg: &Config) -> Result<ActorCritic, LearnError> {
    let net = crate::ppo::network(cfg)?;
    let n = net.policy_params().len();
    if n > MAX_DIM {
        return Err(LearnError::Unsupported(format!(
            "config key `cmaes.hidden`: {:?} gives the policy {n} parameters; CMA-ES keeps an n x n \
             covariance and handles at most {MAX_DIM}: use smaller layers",
            cfg.cmaes.hidden
        )));
    }
    Ok(net)
}

/// λ of a run of `net`: `cmaes.popsize`, or the default for its policy's parameters. A
/// multi-process run sizes the weights it publishes (λ candidates) from it.
pub fn popsize(cfg: &Config, net: &ActorCritic) -> usize {
    match cfg.cmaes.popsize {
        0 => crate::cmaes::default_lambda(net.policy_params().len()),
        n => n,
    }
}

/// CMA-ES over `feed` (a [`crate::population_feed::PopulationFeed`] of actor threads or processes),
/// continuing from `resume` if given; checkpoints as PPO's through `saver`.
pub fn train_on(
    cfg: &Config,
    net: &ActorCritic,
    feed: &mut dyn Feed,
    resume: Option<&Checkpoint>,
    saver: &mut Saver,
    on_update: &mut dyn FnMut(&UpdateReport),
) -> Result<Outcome, LearnError> {
    let learner = CmaesPolicy::new(cfg, net, resume)?;
    driver::run(cfg, learner, feed, resume, saver, on_update)
}

/// One candidate's score: the mean return of its episodes, and the episodes.
struct Score {
    fitness: f64,
    episodes: Vec<EpisodeStats>,
}

/// The learner: the strategy, the generation it asked (as published), and the scores come in.
struct CmaesPolicy<'a> {
    cfg: &'a Config,
    net: &'a ActorCritic,
    network: NetworkId,
    es: CmaEs,
    /// The actor-critic's parameters with the distribution's mean in the policy head: the run's weights.
    params: Vec<f32>,
    /// The generation asked: λ candidates of the policy head's parameters, candidate-major.
    block: Vec<f32>,
    /// Scores of the generation asked, by candidate.
    scores: Vec<Option<Score>>,
    /// Generations told (the driver's updates); the one asked is `updates + 1`.
    updates: u64,
    env_steps: u64,
    tracker: EpisodeTracker,
    ingest_s: f64,
}

impl<'a> CmaesPolicy<'a> {
    /// A new run starts at the network's initial weights (σ0 around them); a resumed one continues
    /// the checkpoint's strategy, an asked generation included.
    fn new(cfg: &'a Config, net: &'a ActorCritic, resume: Option<&Checkpoint>) -> Result<Self, LearnError> {
        let network = NetworkId::actor_critic(net);
        let c = &cfg.cmaes;
        let params = net.init(cfg.run.seed);
        let threshold = hive_common::env::make(&cfg.run.env)?.reward_threshold();
        let refuse = |e: String| LearnError::Checkpoint(format!("cannot resume from it: {e}"));
        let (es, params, env_steps, updates, tracker) = match resume {
            None => {
                let x0 = params[net.policy_params()].iter().map(|&x| x as f64).collect();
                let es = CmaEs::new(Settings {
                    x0,
                    sigma0: c.sigma0,
                    lambda: Some(popsize(cfg, net)),
                    ipop: false,
                    active: c.active,
                    seed: cfg.run.seed,
                })
                .map_err(|e| LearnError::Unsupported(format!("config section [cmaes]: {e}")))?;
                (es, params, 0, 0, EpisodeTracker::new(threshold))
            }
            Some(ckpt) => {
                if ckpt.algo != cfg.run.algo {
                    return Err(refuse(format!(
                        "it is a {} checkpoint, this run is {}",
                        ckpt.algo, cfg.run.algo
                    )));
                }
                ckpt.check_network(&network).map_err(|e| refuse(e.to_string()))?;
                let state = ckpt
                    .replay
                    .as_deref()
                    .ok_or_else(|| refuse("it has no CMA-ES state".into()))?;
                let es = CmaEs::load(state).map_err(|e| refuse(e.to_string()))?;
                if es.mean().len() != net.policy_params().len() {
                    return Err(refuse(format!(
                        "its CMA-ES searches {} parameters, the policy has {}",
                        es.mean().len(),
                        net.policy_params().len()
                    )));
                }
                let tracker = EpisodeTracker::resumed(ckpt, threshold)?;
                (es, ckpt.weights.clone(), ckpt.env_steps, ckpt.updates, tracker)
            }
        };
        let mut learner = CmaesPolicy {
            cfg,
            net,
            network,
            es,
            params,
            block: Vec::new(),
            scores: Vec::new(),
            updates,
            env_steps,
            tracker,
            ingest_s: 0.0,
        };
        learner.ask();
        Ok(learner)
    }

    /// Ask the generation to publish (the same one again after a resume: the strategy keeps it) and
    /// put the distribution's mean into the run's weights.
    fn ask(&mut self) {
        let candidates = self.es.ask();
        self.block.clear();
        for x in &candidates {
            self.block.extend(x.iter().map(|&v| v as f32));
        }
        self.scores = candidates.iter().map(|_| None).collect();
        let policy = self.net.policy_params();
        for (p, &m) in self.params[policy].iter_mut().zip(self.es.mean()) {
            *p = m as f32;
        }
    }

    /// Per generation: the best and mean fitness, the strategy's step size and evaluations, and what
    /// the actors lost or scored twice.
    fn report(&self, ctx: &Context<'_>, fitness: &[f64], learn_s: f64) -> Vec<(&'static str, f64)> {
        let best = fitness.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let mean = fitness.iter().sum::<f64>() / fitness.len().max(1) as f64;
        let (lost, dropped) = ctx.feed.lost_and_stale();
        vec![
            ("cmaes/best_fitness", best),
            ("cmaes/mean_fitness", mean),
            ("cmaes/best_ever_fitness", -self.es.best().1),
            ("cmaes/sigma", self.es.sigma()),
            ("cmaes/evaluations", self.es.evaluations() as f64),
            ("cmaes/popsize", fitness.len() as f64),
            ("charts/lost_batches", lost as f64),
            ("charts/stale_batches", dropped as f64),
            ("charts/rejected_batches", ctx.feed.rejected() as f64),
            ("charts/actors_alive", ctx.feed.actors_alive() as f64),
            (
                "charts/SPS",
                ctx.clock.steps_per_s(self.env_steps, ctx.clock.wall_s()),
            ),
            ("time/rollout_s", ctx.collect_s - self.ingest_s),
            ("time/learn_s", learn_s + self.ingest_s),
        ]
    }
}

impl Algorithm for CmaesPolicy<'_> {
    fn next_collection(&mut self) -> Option<u64> {
        if self.env_steps >= self.cfg.run.total_steps {
            return None;
        }
        self.ingest_s = 0.0;
        Some((self.scores.len() * self.cfg.cmaes.episodes) as u64)
    }

    /// A candidate's score: exactly `cmaes.episodes` episodes (the view checked each record).
    fn ingest(&mut self, slot: usize, view: &RolloutView<'_>) -> Result<(), LearnError> {
        let t = Instant::now();
        let a = view.header().actor_id as usize;
        let bad = |why: String| LearnError::Rollout(a, why);
        let episodes = view.episodes().map_err(|e| bad(e.to_string()))?;
        if episodes.len() != self.cfg.cmaes.episodes {
            return Err(bad(format!(
                "a score of {} episodes, expected cmaes.episodes = {}",
                episodes.len(),
                self.cfg.cmaes.episodes
            )));
        }
        let score = self.scores.get_mut(slot).ok_or_else(|| {
            bad(format!(
                "a score of candidate {slot}, which is not of this generation"
            ))
        })?;
        let fitness = episodes.iter().map(|e| e.ret).sum::<f64>() / episodes.len() as f64;
        *score = Some(Score {
            fitness,
            episodes: episodes
                .iter()
                .map(|e| EpisodeStats {
                    ret: e.ret,
                    // at most 2^53 (checked by the view)
                    len: usize::try_from(e.len).unwrap_or(usize::MAX),
                })
                .collect(),
        });
        self.ingest_s += t.elapsed().as_secs_f64();
        Ok(())
    }

    /// Tell the generation's fitnesses in candidate order (its episodes counted in that order too),
    /// then ask the next one.
    fn update(&mut self, ctx: &Context<'_>) -> Result<Update, LearnError> {
        let t = Instant::now();
        let scores = std::mem::take(&mut self.scores);
        let mut fitness = Vec::with_capacity(scores.len());
        let mut episodes = Vec::new();
        for (k, s) in scores.into_iter().enumerate() {
            let s = s.ok_or_else(|| LearnError::Transport(format!("candidate {k} was never scored")))?;
            fitness.push(s.fitness);
            episodes.extend(s.episodes);
        }
        self.env_steps += episodes.iter().map(|e| e.len as u64).sum::<u64>();
        self.tracker.record(&episodes, self.env_steps);
        let minimised: Vec<f64> = fitness.iter().map(|f| -f).collect();
        self.es
            .tell(&minimised)
            .map_err(|e| LearnError::Unsupported(e.to_string()))?;
        self.updates += 1;
        self.ask();
        let report = self.report(ctx, &fitness, t.elapsed().as_secs_f64());
        Ok(Update {
            trained: true,
            report: Some(report),
        })
    }

    fn weights(&self) -> (&[f32], u64) {
        (&self.block, self.updates + 1)
    }

    fn env_steps(&self) -> u64 {
        self.env_steps
    }

    fn updates(&self) -> u64 {
        self.updates
    }

    fn tracker(&self) -> &EpisodeTracker {
        &self.tracker
    }

    /// The mean's weights, the tracker, and the strategy's whole state in the record's replay section
    /// (as PPO-CMA keeps its history there): a resumed run asks the same generation again.
    fn checkpoint(&self) -> Result<Checkpoint, CheckpointError> {
        let mut c = Checkpoint::new(
            self.cfg,
            &self.network,
            self.params.clone(),
            self.env_steps,
            self.updates,
        );
        c.replay = Some(self.es.save());
        c.tracker = Some(self.tracker.to_bytes());
        Ok(c)
    }

    fn finish(self) -> Result<Learned, LearnError> {
        let eval = evaluate_ppo(self.cfg, self.net, &self.params, None, self.cfg.run.eval_episodes)?;
        Ok(Learned {
            eval_returns: eval.returns,
            eval_lengths: eval.lengths,
            // The final checkpoint keeps the strategy too: a longer run continues from it.
            replay: Some(self.es.save()),
            params: self.params,
            obs_stats: None,
            adam: None,
            target_params: None,
            rng: None,
            actors: Vec::new(),
            lr: None,
        })
    }
}
