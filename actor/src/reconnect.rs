//! An actor process outlives its learner. When the learner dies, the supervisor starts another from
//! the run's newest checkpoint, its services under the next generation's names
//! (`hive_common::shm::names`); the actor connects to it and goes on with its envs as they are. Its
//! incarnation stays; the new connection numbers its batches from 0 again, as the new learner's
//! accounts expect. A rollout that was under way when the learner went is sent to nobody (it was
//! collected on the dead learner's weights, whose version the new learner would refuse).

use std::time::Duration;

use hive_common::shm::RolloutLayout;
use hive_common::transport::shm::{RolloutSink, SinkConfig};

/// Connect to the learner and run `body` (the actor loop) over the sink until it returns. If it
/// returned because the learner went, not for a stop, connect to the next generation's learner and
/// run `body` again; at the end say goodbye. A stop while reconnecting ends the actor quietly; a
/// learner that does not come back within the connect timeout is an error (the supervisor then
/// starts this actor anew).
pub fn serve(
    mut sink: SinkConfig,
    layout: &RolloutLayout,
    stop: &dyn Fn() -> bool,
    body: &mut dyn FnMut(&mut RolloutSink) -> Result<(), String>,
) -> Result<(), String> {
    let mut s = RolloutSink::connect(sink.clone(), layout.clone(), stop).map_err(|e| e.to_string())?;
    loop {
        body(&mut s)?;
        if stop() || !s.learner_gone() {
            // The learner may already be gone (it ends the run): do not wait long for its answer.
            s.goodbye(Duration::from_millis(300)).map_err(|e| e.to_string())?;
            return Ok(());
        }
        drop(s); // the dead learner's services go once nobody holds them
        sink.run = sink.run.with_generation(sink.run.generation() + 1);
        s = match RolloutSink::connect(sink.clone(), layout.clone(), stop) {
            Ok(s) => s,
            Err(_) if stop() => return Ok(()),
            Err(e) => return Err(format!("the learner went and no other came: {e}")),
        };
        eprintln!(
            "hive train-actor {}: connected to the restarted learner (generation {})",
            sink.actor_id,
            sink.run.generation()
        );
    }
}
