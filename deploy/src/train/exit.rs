//! How a run ends when it does not finish: exit statuses of the roles, and what a stopped or failed
//! run tells the user about continuing it.

use std::path::Path;

use hive_learner::checkpoint;

/// What a stopped or failed run tells the user about continuing it.
pub(super) fn resume_hint(dir: &Path) -> String {
    match checkpoint::latest(dir).and_then(|p| Ok((checkpoint::read_summary(&p)?, p))) {
        Ok((s, p)) => format!(
            "newest checkpoint {} (step {}); continue with: hive train --resume {}",
            p.display(),
            s.env_steps,
            dir.display()
        ),
        Err(_) => format!("no checkpoint was written in {}", dir.display()),
    }
}

/// End `hive train` after a signal stopped the run in `dir`: `what` happened, then the resume hint,
/// with the signal's exit status.
pub(super) fn stopped(what: &str, dir: &Path) -> ! {
    eprintln!("hive train: {what}; {}", resume_hint(dir));
    std::process::exit(crate::signals::exit_code());
}

/// A learner role's exit status: the signal's after a stop (130 for SIGINT, 0 for SIGTERM), else 0 or 1
/// with the error on stderr.
pub(super) fn learner_exit(res: Result<(), String>) -> i32 {
    match res {
        Ok(()) => 0,
        Err(e) if crate::signals::stop_requested() => {
            eprintln!("hive train-learner: stopped ({e})");
            crate::signals::exit_code()
        }
        Err(e) => {
            eprintln!("hive train-learner: error: {e}");
            1
        }
    }
}

/// An actor role's exit status: 0, or 1 with the error on stderr.
pub(super) fn actor_exit(id: u32, res: Result<(), String>) -> i32 {
    res.map_or_else(
        |e| {
            eprintln!("hive train-actor {id}: error: {e}");
            1
        },
        |()| 0,
    )
}
