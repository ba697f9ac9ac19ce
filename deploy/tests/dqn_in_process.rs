//! The DQN actor and the DQN learner together: the Ape-X priorities an actor sends are the |TD errors|
//! of the learner's own loss, and the in-process run hands them to the learner's replay.

use hive_actor::dqn_actor::DqnActor;
use hive_common::config::Config;
use hive_common::network::q_network;
use hive_common::nn::{Activation, Gains, Spec};
use hive_common::shm::{ColumnKind, OwnedRollout};
use hive_deploy::in_process;
use hive_learner::dqn::TdLoss;
use hive_learner::replay::Batch;

/// The batch's transitions as a minibatch, and the priorities the actor sent with them.
fn as_batch(r: &OwnedRollout) -> (Batch, Vec<f32>) {
    let v = r.view().unwrap();
    let f = |k| v.f32s(k).unwrap().to_vec();
    let batch = Batch {
        obs: f(ColumnKind::Obs),
        next_obs: f(ColumnKind::NextObs),
        actions: f(ColumnKind::Actions).iter().map(|&a| a as usize).collect(),
        rewards: f(ColumnKind::Rewards),
        terminated: v
            .u8s(ColumnKind::Terminated)
            .unwrap()
            .iter()
            .map(|&t| t != 0)
            .collect(),
        indices: (0..v.f32s(ColumnKind::Rewards).unwrap().len()).collect(),
    };
    (batch, f(ColumnKind::Priorities))
}

/// Collect `calls` batches of `steps` vector steps with `actor`; every priority must be the |TD
/// error| the learner's TD loss gives the same transition with target = online and no double DQN
/// (Ape-X's actor-side priority). Returns how many rows were terminated and truncated.
fn check_actor_priorities(
    mut actor: DqnActor,
    spec: &Spec,
    gamma: f32,
    steps: usize,
    calls: usize,
    eps: f64,
) -> (usize, usize) {
    let params: Vec<f32> = spec.init(11, Gains::VALUE);
    let layout = actor.layout(steps);
    let (mut terminated, mut truncated) = (0, 0);
    for _ in 0..calls {
        let mut r = OwnedRollout::new(&layout);
        actor
            .collect(&params, steps, |_| eps, &mut r.writer(&layout))
            .unwrap();
        let (batch, prio) = as_batch(&r);
        let n = batch.rewards.len();
        let mut td = TdLoss::new(spec, n, gamma, false, true);
        let mut grads = vec![0.0; params.len()];
        td.loss_and_grad(spec, &params, &params, &batch, &mut grads)
            .unwrap();
        assert_eq!(prio.len(), n);
        for (j, (&p, &d)) in prio.iter().zip(td.td_errors()).enumerate() {
            assert!(
                (p - d.abs()).abs() <= 1e-4 * (1.0 + d.abs()),
                "row {j}: actor {p}, learner |{d}|"
            );
        }
        let v = r.view().unwrap();
        terminated += v
            .u8s(ColumnKind::Terminated)
            .unwrap()
            .iter()
            .filter(|&&t| t != 0)
            .count();
        truncated += v
            .u8s(ColumnKind::Truncated)
            .unwrap()
            .iter()
            .filter(|&&t| t != 0)
            .count();
        assert!(prio.iter().any(|&p| p != prio[0]), "priorities all {}", prio[0]);
    }
    (terminated, truncated)
}

#[test]
fn actor_priorities_are_the_td_errors_of_the_learners_loss() {
    let gamma = 0.9;
    // CartPole, 2 envs, half greedy: episodes end terminated, across two batches (the bootstrap
    // of a batch's last step comes from the observation the next batch starts with).
    let spec = Spec::mlp(4, &[16], 2, Activation::Relu).unwrap();
    let actor = DqnActor::new("CartPole-v1", 2, 5, spec.clone(), 2)
        .unwrap()
        .with_priorities(gamma);
    let (term, trunc) = check_actor_priorities(actor, &spec, gamma, 40, 2, 0.5);
    assert!(term >= 2 && trunc == 0, "{term} terminated, {trunc} truncated");
    // Acrobot at random: its 500-step time limit truncates the episode (true final observation).
    let spec = Spec::mlp(6, &[16], 3, Activation::Relu).unwrap();
    let actor = DqnActor::new("Acrobot-v1", 1, 3, spec.clone(), 3)
        .unwrap()
        .with_priorities(gamma);
    let (_, trunc) = check_actor_priorities(actor, &spec, gamma, 260, 2, 1.0);
    assert_eq!(trunc, 1, "one time limit in 520 steps");
    // A drone swarm (two drones moving at once, episodes of 3 steps): the drone path of the actor.
    let mut cfg = Config::defaults();
    cfg.run.env = "Drone-v0".into();
    (cfg.drone.grid, cfg.drone.drones, cfg.drone.targets) = (4, 2, 2);
    (cfg.drone.simultaneous, cfg.drone.episode_steps) = (true, 3);
    (cfg.replay.kind, cfg.dqn.gamma) = ("prioritized".into(), gamma as f64);
    let actor = DqnActor::for_config(&cfg, 9).unwrap();
    assert!(
        actor.sends_priorities(),
        "prioritized replay, initial_priority = actor by default"
    );
    let (spec, _) = q_network(&cfg).unwrap();
    let (_, trunc) = check_actor_priorities(actor, &spec, gamma, 7, 1, 0.3);
    assert_eq!(trunc, 2 * 2, "two episode ends of two drones");
    cfg.replay.initial_priority = "max".into();
    assert!(!DqnActor::for_config(&cfg, 9).unwrap().sends_priorities());
}

#[test]
fn the_actor_thread_hands_the_learner_initial_priorities() {
    let mut cfg = Config::defaults();
    cfg.run.algo = "dqn".into();
    (cfg.run.total_steps, cfg.run.num_envs, cfg.run.eval_episodes) = (700, 1, 1);
    (
        cfg.dqn.learning_starts,
        cfg.dqn.train_freq,
        cfg.dqn.gradient_steps,
    ) = (200, 100, 2);
    cfg.dqn.hidden = vec![16];
    cfg.replay.kind = "prioritized".into();
    let mut seen = Vec::new();
    in_process::train(&cfg, &mut |u| {
        let get = |k| u.scalars.iter().find(|(n, _)| *n == k).map(|s| s.1);
        seen.push((get("replay/initial_priority"), get("replay/max_priority")));
    })
    .unwrap();
    assert!(!seen.is_empty());
    for (initial, max) in &seen {
        let (initial, max) = (
            initial.expect("initial priority reported"),
            max.expect("max priority reported"),
        );
        assert!(
            initial > 0.0 && initial < max,
            "mean initial priority {initial}, max {max}"
        );
    }
    cfg.replay.initial_priority = "max".into();
    let mut reported = false;
    in_process::train(&cfg, &mut |u| {
        reported |= u.scalars.iter().any(|(n, _)| *n == "replay/initial_priority")
    })
    .unwrap();
    assert!(
        !reported,
        "max: the learner gives new transitions the largest priority"
    );
}
