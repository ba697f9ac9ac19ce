//! The weights a learner publishes carry its network's spec hash, and an actor that builds another
//! network refuses them, saying which hash it expected and which it got: a different network with the
//! same parameter count is no longer taken for the same one.

use hive_actor::transport::{RolloutSink, SinkConfig};
use hive_common::nn::{Activation, ActorCritic, PolicyHead};
use hive_common::shm::{DType, ObsFormat, Qos, RolloutLayout, RunId, resources};
use hive_learner::transport::{RolloutSource, SourceConfig};
use std::time::{Duration, Instant};

fn net(act: Activation) -> ActorCritic {
    ActorCritic::mlp(4, &[8], act, PolicyHead::Categorical { actions: 2 }, false).unwrap()
}

#[test]
fn weights_of_another_network_with_as_many_parameters_are_refused_naming_both_hashes() {
    let (learner_net, actor_net) = (net(Activation::Tanh), net(Activation::Relu));
    let n = learner_net.num_params();
    assert_eq!(actor_net.num_params(), n);
    let run = RunId::generate();
    let mut src = RolloutSource::create(SourceConfig {
        run: run.clone(),
        qos: Qos {
            actors: 1,
            credits: 1,
            max_held: 1,
        },
        weights_params: n,
        max_policy_lag: None,
    })
    .unwrap();
    let run2 = run.clone();
    let expected = actor_net.spec_hash();
    let actor = std::thread::spawn(move || {
        let never = || false;
        let cfg = SinkConfig {
            run: run2,
            actor_id: 0,
            incarnation: 0,
            credits: 1,
            connect_timeout: Duration::from_secs(10),
            heartbeat_every: Duration::from_millis(100),
            spec_hash: expected,
        };
        let obs = ObsFormat {
            len: 4,
            dtype: DType::F32,
        };
        let mut sink = RolloutSink::connect(cfg, RolloutLayout::ppo(8, 1, obs, 1), &never).unwrap();
        let t0 = Instant::now();
        while sink.weights_refused == 0 && t0.elapsed() < Duration::from_secs(10) {
            assert!(
                sink.weights().unwrap().is_none(),
                "weights of another network taken"
            );
            std::thread::sleep(Duration::from_millis(10));
        }
        (sink.weights_refused, sink.weights_refusal.take())
    });
    // Serve the actor's hello while publishing until it has seen the weights.
    let never = || false;
    let found = learner_net.spec_hash();
    while !actor.is_finished() {
        src.publish_weights(&vec![0.5; n], found).unwrap();
        let _ = src.recv(Duration::from_millis(20), &never).unwrap();
    }
    let (refused, why) = actor.join().unwrap();
    assert!(refused >= 1);
    let why = why.expect("a refusal names its reason").to_string();
    assert!(
        why.contains(&format!("{found:#018x}")) && why.contains(&format!("{expected:#018x}")),
        "{why}"
    );
    drop(src);
    resources::remove_run_files(&run);
}
