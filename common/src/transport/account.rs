//! Accounting per actor and incarnation, shared by the sources that receive from other processes
//! (shared memory, Zenoh): an actor restarted by a supervisor starts a new incarnation whose sequence
//! numbers start at 0; each counts received, lost (sequence gaps, and batches it reported as sent that
//! never arrived), duplicated and stale batches.

use crate::transport::ActorStats;
use std::collections::BTreeMap;

/// One incarnation's counters.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Incarnation {
    pub(crate) next_seq: u64,
    pub(crate) received: u64,
    pub(crate) lost: u64,
    pub(crate) duplicated: u64,
    pub(crate) stale: u64,
    /// The most the actor said it had sent (heartbeat / goodbye).
    pub(crate) reported_sent: u64,
    pub(crate) goodbye: Option<u64>,
    pub(crate) goodbye_acked: bool,
    pub(crate) consumed: u64,
    /// `consumed` at the last wake-up sent to the actor.
    pub(crate) notified_at: u64,
}

/// Incarnations of one actor counted apart: the newest and the one before it (whose batches in flight
/// when it died may still arrive). Older ones are folded into [`Account::retired`], so an actor's
/// account stays this small however often it restarts (or a forged header says it did).
pub(crate) const KEPT_INCARNATIONS: usize = 2;

#[derive(Default)]
pub(crate) struct Account {
    pub(crate) incarnations: BTreeMap<u64, Incarnation>,
    /// The totals of the incarnations forgotten (their unarrived batches counted as lost).
    pub(crate) retired: ActorStats,
    pub(crate) refused: u64,
    /// Whether a refusal of this actor's batches was printed (the first one is; the rest are counted).
    pub(crate) warned: bool,
}

impl Account {
    pub(crate) fn current(&self) -> Option<u64> {
        self.incarnations.keys().next_back().copied()
    }

    /// The counters of `incarnation`, made when it is first seen (retiring the oldest kept one);
    /// `None` for an incarnation older than every one kept, whose batches are refused.
    pub(crate) fn incarnation(&mut self, incarnation: u64) -> Option<&mut Incarnation> {
        if !self.incarnations.contains_key(&incarnation) {
            let oldest = self.incarnations.keys().next().copied();
            if self.incarnations.len() >= KEPT_INCARNATIONS && oldest.is_some_and(|o| incarnation < o) {
                return None;
            }
            self.incarnations.insert(incarnation, Incarnation::default());
            while self.incarnations.len() > KEPT_INCARNATIONS {
                if let Some((_, old)) = self.incarnations.pop_first() {
                    self.retire(&old);
                }
            }
        }
        self.incarnations.get_mut(&incarnation)
    }

    pub(crate) fn retire(&mut self, old: &Incarnation) {
        let r = &mut self.retired;
        r.received = r.received.saturating_add(old.received);
        r.duplicated = r.duplicated.saturating_add(old.duplicated);
        r.stale = r.stale.saturating_add(old.stale);
        // nothing more is taken from it: what it said it sent and never arrived is lost
        let unarrived = old.reported_sent.saturating_sub(old.next_seq);
        r.lost = r.lost.saturating_add(old.lost).saturating_add(unarrived);
        r.incarnations += 1;
        r.goodbyes += u64::from(old.goodbye.is_some());
    }

    /// Account a batch numbered `seq` from `incarnation` (`stale`: older than the allowed policy lag):
    /// `Ok(true)` to deliver it, `Ok(false)` for a duplicate or a stale one (counted), or why it is
    /// refused.
    pub(crate) fn receive(&mut self, incarnation: u64, seq: u64, stale: bool) -> Result<bool, String> {
        if seq == u64::MAX {
            return Err("sequence number u64::MAX, expected one below it (no successor)".into());
        }
        let Some(inc) = self.incarnation(incarnation) else {
            return Err(format!(
                "incarnation {incarnation}, expected one of the newest {KEPT_INCARNATIONS} seen"
            ));
        };
        if seq < inc.next_seq {
            inc.duplicated += 1;
            return Ok(false);
        }
        inc.lost += seq - inc.next_seq;
        inc.next_seq = seq + 1;
        inc.received += 1;
        inc.stale += u64::from(stale);
        Ok(!stale)
    }

    pub(crate) fn stats(&self, actor_id: u32, closing: bool) -> ActorStats {
        let mut s = ActorStats {
            actor_id,
            refused: self.refused,
            ..self.retired
        };
        for inc in self.incarnations.values() {
            s.received = s.received.saturating_add(inc.received);
            s.duplicated = s.duplicated.saturating_add(inc.duplicated);
            s.stale = s.stale.saturating_add(inc.stale);
            s.lost = s.lost.saturating_add(inc.lost);
            if closing {
                // batches the incarnation said it sent but never arrived
                s.lost = s
                    .lost
                    .saturating_add(inc.reported_sent.saturating_sub(inc.next_seq));
            }
            s.incarnations += 1;
            s.goodbyes += u64::from(inc.goodbye.is_some());
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A forged sequence number at the end of the range is refused, not overflowed into 0; gaps and
    /// repeats are counted as before.
    #[test]
    fn seq_u64_max_is_refused_and_gaps_and_repeats_are_counted() {
        let mut a = Account::default();
        assert_eq!(a.receive(0, 0, false), Ok(true));
        assert_eq!(a.receive(0, 3, false), Ok(true));
        assert_eq!(a.receive(0, 2, false), Ok(false));
        assert_eq!(a.receive(0, 4, true), Ok(false));
        let e = a.receive(0, u64::MAX, false).unwrap_err();
        assert!(e.contains("u64::MAX"), "{e}");
        assert_eq!(a.receive(0, u64::MAX - 1, false), Ok(true));
        let s = a.stats(0, false);
        assert_eq!(
            (s.received, s.lost, s.duplicated, s.stale),
            (4, 2 + (u64::MAX - 1 - 5), 1, 1)
        );
    }

    /// However often an actor restarts, its account keeps two incarnations; the older ones' counts
    /// stay in the totals (with what they said they sent and never arrived as lost), and a batch of
    /// an incarnation older than those kept is refused.
    #[test]
    fn old_incarnations_are_forgotten_once_newer_ones_are_seen_and_their_counts_kept() {
        let mut a = Account::default();
        for inc in 0..1000u64 {
            assert_eq!(a.receive(inc, 0, false), Ok(true));
            a.incarnation(inc).expect("kept").reported_sent = 2;
            assert!(a.incarnations.len() <= KEPT_INCARNATIONS);
        }
        assert_eq!(a.incarnations.keys().copied().collect::<Vec<_>>(), vec![998, 999]);
        assert_eq!(a.current(), Some(999));
        let s = a.stats(0, true);
        assert_eq!((s.received, s.incarnations, s.lost), (1000, 1000, 1000));
        let e = a.receive(5, 1, false).unwrap_err();
        assert!(e.contains("incarnation 5"), "{e}");
        assert_eq!(
            a.receive(998, 1, false),
            Ok(true),
            "the one before the newest still counts"
        );
        assert!(a.incarnations.len() <= KEPT_INCARNATIONS);
    }
}
