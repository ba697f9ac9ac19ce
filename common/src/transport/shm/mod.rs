//! The iceoryx2 transport between processes: [`source::RolloutSource`] is the learner's end (it
//! creates the run's services), [`sink::RolloutSink`] an actor's (it opens them). Batches are samples
//! in shared memory, written and read in place.

pub mod sink;
pub mod source;

pub use sink::{LoanedRollout, RolloutSink, SinkConfig};
pub use source::{Batch, RolloutSource, SourceConfig};
