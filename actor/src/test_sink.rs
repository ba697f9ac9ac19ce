//! A sink for the actor loops' tests: one weights version, a given number of loans, and a count of
//! the heartbeat calls made while each batch was being filled.

use std::cell::Cell;
use std::time::Duration;

use hive_common::shm::{OwnedRollout, RolloutLayout, RolloutWriter, TransportError};
use hive_common::transport::{BatchSink, Goodbye, Loaned};

pub struct CountingSink {
    layout: RolloutLayout,
    params: Vec<f32>,
    loans_left: usize,
    beats: Cell<u64>,
    /// Heartbeat calls between each loan and its send.
    pub beats_per_batch: Vec<u64>,
}

impl CountingSink {
    pub fn new(layout: RolloutLayout, params: Vec<f32>, loans: usize) -> CountingSink {
        CountingSink {
            layout,
            params,
            loans_left: loans,
            beats: Cell::new(0),
            beats_per_batch: Vec::new(),
        }
    }
}

pub struct Loan(OwnedRollout, RolloutLayout);

impl Loaned for Loan {
    fn writer(&mut self) -> RolloutWriter<'_> {
        self.0.writer(&self.1)
    }
}

impl BatchSink for CountingSink {
    type Loan = Loan;

    fn loan(&mut self, _: &dyn Fn() -> bool) -> Result<Option<Loan>, TransportError> {
        if self.loans_left == 0 {
            return Ok(None);
        }
        self.loans_left -= 1;
        self.beats.set(0);
        Ok(Some(Loan(OwnedRollout::new(&self.layout), self.layout.clone())))
    }

    fn send(&mut self, _: Loan, _: u64) -> Result<(), TransportError> {
        self.beats_per_batch.push(self.beats.get());
        Ok(())
    }

    fn weights(&mut self) -> Result<Option<(u64, &[f32])>, TransportError> {
        Ok(self.current_weights())
    }

    fn current_weights(&self) -> Option<(u64, &[f32])> {
        Some((1, &self.params))
    }

    fn stage(&self) -> u32 {
        0
    }

    /// Version 1 only: a sync PPO loop ends after its one rollout.
    fn wait_weights(&mut self, after: u64, _: &dyn Fn() -> bool) -> Result<Option<u64>, TransportError> {
        Ok((after < 1).then_some(1))
    }

    fn beat_if_due(&self) -> Result<(), TransportError> {
        self.beats.set(self.beats.get() + 1);
        Ok(())
    }

    fn goodbye(self, _: Duration) -> Result<Goodbye, TransportError> {
        let sent = self.beats_per_batch.len() as u64;
        Ok(Goodbye {
            sent,
            consumed: sent,
            acked: true,
        })
    }
}
