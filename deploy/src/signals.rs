//! SIGINT / SIGTERM as flags (signal-hook), checked by every loop. iceoryx2's own signal handling is
//! disabled on every node and WaitSet (see `hive_common::shm::ports`), so these flags are the only
//! place a termination request shows up.

use std::sync::atomic::{AtomicBool, Ordering};

static TERM: AtomicBool = AtomicBool::new(false);
static INT: AtomicBool = AtomicBool::new(false);

pub fn install() -> std::io::Result<()> {
    signal_hook::flag::register(signal_hook::consts::SIGTERM, &TERM)?;
    signal_hook::flag::register(signal_hook::consts::SIGINT, &INT)?;
    Ok(())
}

pub fn stop_requested() -> bool {
    TERM.load(Ordering::SeqCst) || INT.load(Ordering::SeqCst)
}

pub fn interrupted() -> bool {
    INT.load(Ordering::SeqCst)
}

/// Exit status for a run ended by a signal: 130 for SIGINT (shell convention), 0 for SIGTERM.
pub fn exit_code() -> i32 {
    if interrupted() { 130 } else { 0 }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hive_common::shm::ports::{Qos, Services, node};
    use hive_common::shm::{RunId, ServiceNames};

    /// iceoryx2 installs its own SIGINT/SIGTERM handlers in some code paths (shared-memory zeroing);
    /// after creating and using every kind of object a run uses, our flags must still fire.
    #[test]
    fn flags_survive_iceoryx2_objects() {
        install().unwrap();
        let run = RunId::generate();
        let n = node(&run, "t").unwrap();
        let s = Services::create(
            &n,
            &ServiceNames::new(&run),
            &Qos {
                actors: 1,
                credits: 2,
                max_held: 2,
            },
        )
        .unwrap();
        let sub = s.rollouts.subscriber_builder().create().unwrap();
        let p = s
            .rollouts
            .publisher_builder()
            .initial_max_slice_len(1 << 16)
            .create()
            .unwrap();
        let smp = p.loan_slice_uninit(1 << 16).unwrap();
        let smp = smp.write_from_fn(|_| 0u8);
        smp.send().unwrap();
        assert!(sub.receive().unwrap().is_some());
        let wp = s
            .weights
            .publisher_builder()
            .initial_max_slice_len(1000)
            .create()
            .unwrap();
        wp.loan_slice_uninit(1000)
            .unwrap()
            .write_from_fn(|_| 0.0)
            .send()
            .unwrap();
        let l = s.rollouts_event.listener_builder().create().unwrap();
        l.timed_wait(|_| {}, std::time::Duration::from_millis(1)).unwrap();
        assert!(!stop_requested());
        // SAFETY: raising a signal we handle.
        unsafe { libc::raise(libc::SIGTERM) };
        assert!(
            stop_requested(),
            "SIGTERM no longer reaches signal-hook once iceoryx2 objects exist"
        );
        assert_eq!(exit_code(), 0);
        TERM.store(false, Ordering::SeqCst);
        drop((l, wp, sub, p, s, n));
        hive_common::shm::resources::remove_run_files(&run);
        assert!(hive_common::shm::resources::run_files(&run).is_empty());
    }
}
