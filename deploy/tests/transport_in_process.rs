//! The two ends of the shared-memory transport in one process (actor on a thread): credits bound the
//! batches in flight, nothing is lost or duplicated, goodbye is acknowledged, and a corrupt sample is
//! refused with a message saying what was expected.

use hive_actor::transport::{RolloutSink, SinkConfig};
use hive_common::shm::ports::{self, Services};
use hive_common::shm::{ColumnKind, DType, ObsFormat, Qos, RolloutLayout, RunId, ServiceNames, resources};
use hive_learner::transport::{RolloutSource, SourceConfig};
use std::time::{Duration, Instant};

fn layout() -> RolloutLayout {
    RolloutLayout::ppo(
        16,
        2,
        ObsFormat {
            len: 4,
            dtype: DType::F32,
        },
        1,
    )
}

fn source(run: &RunId, credits: usize) -> RolloutSource {
    RolloutSource::create(SourceConfig {
        run: run.clone(),
        qos: Qos {
            actors: 1,
            credits,
            max_held: 2,
        },
        weights_params: 8,
        max_policy_lag: None,
    })
    .unwrap()
}

fn sink_cfg(run: &RunId, credits: usize) -> SinkConfig {
    SinkConfig {
        run: run.clone(),
        actor_id: 0,
        incarnation: 0,
        credits,
        connect_timeout: Duration::from_secs(10),
        heartbeat_every: Duration::from_millis(100),
        spec_hash: 0,
    }
}

#[test]
fn credits_bound_in_flight_and_every_batch_arrives_in_order() {
    let run = RunId::generate();
    let mut src = source(&run, 2);
    src.publish_weights(&[0.5; 8], 0).unwrap();
    const N: u64 = 300;
    let run2 = run.clone();
    let actor = std::thread::spawn(move || {
        let never = || false;
        let mut sink = RolloutSink::connect(sink_cfg(&run2, 2), layout(), &never).unwrap();
        let mut max_in_flight = 0;
        let mut saw_weights = 0;
        for i in 0..N {
            if let Some((v, w)) = sink.weights().unwrap() {
                assert_eq!(w, &[0.5; 8]);
                saw_weights = v;
            }
            let mut r = sink.loan(&never).unwrap().unwrap();
            r.writer().f32_mut(ColumnKind::Rewards).fill(i as f32);
            max_in_flight = max_in_flight.max(sink.in_flight() + 1);
            sink.send(r, saw_weights).unwrap();
        }
        (
            sink.goodbye(Duration::from_secs(5)).unwrap(),
            max_in_flight,
            saw_weights,
        )
    });
    let never = || false;
    let mut got = 0;
    let t0 = Instant::now();
    while got < N && t0.elapsed() < Duration::from_secs(30) {
        if let Some(b) = src.recv(Duration::from_millis(100), &never).unwrap() {
            assert_eq!(b.seq(), got);
            let v = b.view().unwrap();
            assert!(
                v.f32s(ColumnKind::Rewards)
                    .unwrap()
                    .iter()
                    .all(|&x| x == got as f32)
            );
            assert_eq!(b.policy_version(), 1);
            got += 1;
            if got % 50 == 0 {
                std::thread::sleep(Duration::from_millis(20)); // a slow learner: the actor must wait
            }
        }
    }
    // keep serving until the actor's goodbye is acknowledged
    while !actor.is_finished() {
        let _ = src.recv(Duration::from_millis(20), &never).unwrap();
    }
    let (goodbye, max_in_flight, version) = actor.join().unwrap();
    assert_eq!(got, N);
    assert!(goodbye.acked, "{goodbye:?}");
    assert_eq!((goodbye.sent, goodbye.consumed), (N, N));
    assert!(max_in_flight <= 2, "credits exceeded: {max_in_flight}");
    assert_eq!(version, 1);
    let st = src.stats(true);
    assert_eq!(
        (st.actors[0].received, st.actors[0].lost, st.actors[0].duplicated),
        (N, 0, 0)
    );
    assert_eq!(st.actors[0].goodbyes, 1);
    drop(src);
    resources::remove_run_files(&run);
}

#[test]
fn a_corrupt_sample_is_refused_with_what_was_expected() {
    let run = RunId::generate();
    let mut src = source(&run, 2);
    // a foreign publisher on the same service: right types, wrong content
    let node = ports::node(&run, "intruder").unwrap();
    let never = || false;
    let s = Services::open(&node, &ServiceNames::new(&run), Duration::from_secs(5), &never).unwrap();
    let p = s
        .rollouts
        .publisher_builder()
        .initial_max_slice_len(4096)
        .create()
        .unwrap();
    let ev = s.rollouts_event.notifier_builder().create().unwrap();
    let mut smp = p.loan_slice_uninit(4096).unwrap().write_from_fn(|_| 0u8);
    let mut h = layout().header();
    h.magic = 0x1234_5678;
    *smp.user_header_mut() = h;
    smp.send().unwrap();
    ev.notify().unwrap();
    let t0 = Instant::now();
    while src.stats(false).actors[0].refused == 0 && t0.elapsed() < Duration::from_secs(5) {
        assert!(
            src.recv(Duration::from_millis(50), &never).unwrap().is_none(),
            "corrupt sample delivered"
        );
    }
    let st = src.stats(false);
    assert_eq!(st.actors[0].refused, 1);
    let e = st.first_error.unwrap();
    assert!(e.contains("bad magic 0x12345678, expected 0x"), "{e}");
    drop((ev, p, s, node, src));
    resources::remove_run_files(&run);
}
