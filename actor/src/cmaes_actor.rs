//! `hive train-actor` for CMA-ES: the actor scores candidates. The weights it receives are a
//! generation's candidate block (λ candidates of the policy head's parameters, candidate-major; the
//! version is the generation's number); for each candidate it plays `cmaes.episodes` greedy episodes
//! from the generation's seed (`hive_common::seed::fitness_seed`) with PPO's evaluation
//! ([`evaluate_actor_critic`]) and sends one batch ([`RolloutLayout::fitness`]): the candidate's
//! index and its episodes. The learner makes the fitness of them.
//!
//! Which candidates: first this actor's share of the generation (k = id, id + actors, ...), then the
//! others' from the last back, until the learner publishes the next generation. An actor that was
//! killed has its candidates scored by the others (or by its restart), so none is ever missing; one
//! scored twice is the same score, and the learner takes it once. New weights are looked at between
//! candidates, so an actor abandons the rest of a generation as soon as it is told.
//!
//! [`score_loop`] runs over any transport: the process runs it over the shared-memory sink, an
//! in-process run (`hive_deploy::in_process`) on threads over channel sinks.

use std::time::Duration;

use hive_common::config::Config;
use hive_common::env::registry;
use hive_common::eval::evaluate_actor_critic;
use hive_common::network::actor_critic;
use hive_common::nn::ActorCritic;
use hive_common::seed::fitness_seed;
use hive_common::shm::{ColumnKind, EpisodeRecord, RolloutLayout, RolloutWriter};
use hive_common::transport::shm::{RolloutSink, SinkConfig};
use hive_common::transport::{BatchSink, Loaned};

/// Run until `stop()` (the supervisor's SIGTERM) or the learner ends the run, then say goodbye.
pub fn run(cfg: &Config, sink: SinkConfig, stop: &dyn Fn() -> bool) -> Result<(), String> {
    let net = actor_critic(cfg)?;
    let (id, actors) = (sink.actor_id, cfg.run.actors);
    let layout = RolloutLayout::fitness(cfg.cmaes.episodes);
    let mut sink = RolloutSink::connect(sink, layout, stop).map_err(|e| e.to_string())?;
    score_loop(cfg, &net, id, actors, &mut sink, stop)?;
    // The learner may already be gone (it ends the run): do not wait long for its answer.
    sink.goodbye(Duration::from_millis(300))
        .map_err(|e| e.to_string())?;
    Ok(())
}

/// The actor loop of actor `id` of `actors`: score the candidates of each generation published (see
/// the module doc) until `stop()` or the learner closes the transport. The caller says goodbye.
pub fn score_loop<S: BatchSink>(
    cfg: &Config,
    net: &ActorCritic,
    id: u32,
    actors: usize,
    sink: &mut S,
    stop: &dyn Fn() -> bool,
) -> Result<(), String> {
    let policy = net.policy_params();
    let dim = policy.len();
    // The rest of the actor-critic (the value head, the log-std) is never read by the greedy policy.
    let mut params = net.init(cfg.run.seed);
    let mut generation = 0;
    'generations: while let Some(v) = sink.wait_weights(generation, stop).map_err(|e| e.to_string())? {
        generation = v;
        let lambda = match sink.current_weights() {
            Some((_, block)) if !block.is_empty() && block.len().is_multiple_of(dim) => block.len() / dim,
            Some((_, block)) => {
                return Err(format!(
                    "generation {generation}: a candidate block of {} values is not a whole number of \
                     candidates of the policy's {dim} parameters",
                    block.len()
                ));
            }
            None => break,
        };
        for k in order(id as usize, actors, lambda) {
            // A newer generation was published: this one is told, go on with that one.
            if sink
                .weights()
                .map_err(|e| e.to_string())?
                .is_some_and(|(v, _)| v != generation)
            {
                continue 'generations;
            }
            let Some(mut loan) = sink.loan(stop).map_err(|e| e.to_string())? else {
                break 'generations;
            };
            let Some((_, block)) = sink.current_weights() else {
                break 'generations;
            };
            params[policy.clone()].copy_from_slice(&block[k * dim..(k + 1) * dim]);
            score(cfg, net, &params, generation, k, &mut loan.writer())?;
            sink.send(loan, generation).map_err(|e| e.to_string())?;
        }
    }
    Ok(())
}

/// The order actor `id` of `actors` scores a generation of `lambda` candidates in: its share first,
/// then every other candidate from the last back (those their own actors reach last).
pub fn order(id: usize, actors: usize, lambda: usize) -> impl Iterator<Item = usize> {
    let actors = actors.max(1);
    let own = (id % actors..lambda).step_by(actors);
    let others = (0..lambda).rev().filter(move |k| k % actors != id % actors);
    own.chain(others)
}

/// Candidate `k` of `generation` (its policy in `params`) in `cfg.cmaes.episodes` greedy episodes
/// from the generation's seed, into `w`: its index, and episode i on row i.
fn score(
    cfg: &Config,
    net: &ActorCritic,
    params: &[f32],
    generation: u64,
    k: usize,
    w: &mut RolloutWriter<'_>,
) -> Result<(), String> {
    let env = registry::make(&cfg.run.env, &cfg.env_params()).map_err(|e| e.to_string())?;
    let seed = fitness_seed(cfg.run.seed, generation);
    let result = evaluate_actor_critic(
        env,
        net,
        params,
        None,
        cfg.cmaes.episodes,
        seed,
        false,
        &mut |_| {},
    );
    w.u32_mut(ColumnKind::Candidate)[0] = k as u32;
    w.clear_episodes();
    for (row, (&ret, &len)) in result.returns.iter().zip(&result.lengths).enumerate() {
        let e = EpisodeRecord {
            row: row as u32,
            ret,
            len: len as u64,
            success: None,
        };
        w.push_episode(&e).map_err(|e| e.to_string())?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::order;

    #[test]
    fn each_actor_scores_every_candidate_once_its_share_first() {
        let orders: Vec<Vec<usize>> = (0..3).map(|a| order(a, 3, 8).collect()).collect();
        assert_eq!(orders[0], vec![0, 3, 6, 7, 5, 4, 2, 1]);
        assert_eq!(orders[1], vec![1, 4, 7, 6, 5, 3, 2, 0]);
        for o in &orders {
            let mut sorted = o.clone();
            sorted.sort();
            assert_eq!(sorted, (0..8).collect::<Vec<_>>());
        }
        assert_eq!(order(0, 1, 3).collect::<Vec<_>>(), vec![0, 1, 2]);
    }
}
