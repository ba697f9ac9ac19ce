//! Run ids, service names and the per-run iceoryx2 configuration.
//!
//! Every service name carries the run id, and every run uses its own iceoryx2 file prefix
//! (`hive_u<uid>_<run>_`), so runs — and tests running in parallel — never see each other, and the
//! files a run left in `/dev/shm` can be found (and checked to be gone) by name. The uid keeps users
//! apart: `/dev/shm` and iceoryx2's root `/tmp/iceoryx2` are shared by every user of the host, and
//! the stale cleanup only ever walks the files of the user running it.
//!
//! A run id also carries the learner's generation: a learner the supervisor restarted after it died
//! creates its services under new names (`hive/<run>/g<N>/…`), so actors never reopen the dead one's
//! (which live on while any actor still holds them); the files stay the run's, under its prefix.

use iceoryx2::prelude::*;

/// A run's id: 1..=24 characters of `[a-z0-9]` (it becomes part of file names), and the generation
/// of its learner (0 until the supervisor restarted it; see the module comment).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct RunId(String, u32);

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BadRunId(pub String);

impl std::fmt::Display for BadRunId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "run id `{}`: expected 1 to 24 characters of a-z and 0-9",
            self.0
        )
    }
}

impl std::error::Error for BadRunId {}

impl RunId {
    pub fn new(s: &str) -> Result<Self, BadRunId> {
        let ok =
            (1..=24).contains(&s.len()) && s.bytes().all(|b| b.is_ascii_lowercase() || b.is_ascii_digit());
        if ok {
            Ok(RunId(s.to_string(), 0))
        } else {
            Err(BadRunId(s.to_string()))
        }
    }

    /// A fresh id from the pid and the clock (unique on one host).
    pub fn generate() -> Self {
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos());
        RunId(
            format!("{:x}{:x}", std::process::id(), (nanos as u64) & 0xffff_ffff_ffff),
            0,
        )
    }

    /// The same run with its learner in `generation` (the number of times it was restarted).
    pub fn with_generation(&self, generation: u32) -> Self {
        RunId(self.0.clone(), generation)
    }

    pub fn generation(&self) -> u32 {
        self.1
    }

    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// The prefix of every iceoryx2 file of this run: the user's prefix ([`user_prefix`]), the id, `_`.
    pub fn file_prefix(&self) -> String {
        format!("{}{}_", user_prefix(), self.0)
    }
}

impl std::fmt::Display for RunId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

/// What every Hive iceoryx2 file name starts with (followed by `u<uid>_`, the run id and `_`).
pub const FILE_PREFIX: &str = "hive_";

/// What the iceoryx2 files of this user's runs start with: `hive_u<uid>_`.
pub fn user_prefix() -> String {
    // SAFETY: getuid(2) has no preconditions and cannot fail.
    let uid = unsafe { libc::getuid() };
    format!("{FILE_PREFIX}u{uid}_")
}

/// Failure to build an iceoryx2 name or config.
#[derive(Debug, Clone)]
pub struct NameError(pub String);

impl std::fmt::Display for NameError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for NameError {}

/// The iceoryx2 configuration of one run: defaults plus the run's file prefix. Built in code, so no
/// config file is searched for (and nothing is logged about one).
pub fn iox_config(run: &RunId) -> Result<Config, NameError> {
    let mut cfg = Config::default();
    cfg.global.prefix = FileName::new(run.file_prefix().as_bytes())
        .map_err(|e| NameError(format!("file prefix for run `{run}`: {e:?}")))?;
    Ok(cfg)
}

/// The names of a run's services.
#[derive(Debug, Clone)]
pub struct ServiceNames {
    run: RunId,
}

impl ServiceNames {
    pub fn new(run: &RunId) -> Self {
        ServiceNames { run: run.clone() }
    }

    pub fn run(&self) -> &RunId {
        &self.run
    }

    fn name(&self, tail: &str) -> Result<ServiceName, NameError> {
        let s = match self.run.generation() {
            0 => format!("hive/{}/{tail}", self.run),
            g => format!("hive/{}/g{g}/{tail}", self.run),
        };
        ServiceName::new(&s).map_err(|e| NameError(format!("service name `{s}`: {e:?}")))
    }

    /// Rollouts, all actors → learner (pub/sub, and an event service of the same name for wake-ups).
    pub fn rollouts(&self) -> Result<ServiceName, NameError> {
        self.name("rollouts")
    }

    /// Weights, learner → all actors (pub/sub with history 1, plus an event of the same name).
    pub fn weights(&self) -> Result<ServiceName, NameError> {
        self.name("weights")
    }

    /// Hello / heartbeat / goodbye, actors → learner and supervisor (pub/sub + event).
    pub fn control(&self) -> Result<ServiceName, NameError> {
        self.name("control")
    }

    /// Acks (credits, goodbye) learner → actor `id` (pub/sub with history 1 + event).
    pub fn ack(&self, actor_id: u32) -> Result<ServiceName, NameError> {
        self.name(&format!("ack/{actor_id}"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_ids_are_checked_and_generated_ones_are_valid() {
        assert!(RunId::new("abc123").is_ok());
        for bad in ["", "ABC", "a_b", "a/b", "0123456789012345678901234"] {
            let e = RunId::new(bad).unwrap_err();
            assert!(e.to_string().contains("expected 1 to 24"), "{e}");
        }
        let g = RunId::generate();
        assert_eq!(RunId::new(g.as_str()).unwrap(), g);
        // SAFETY: getuid(2) has no preconditions.
        let uid = unsafe { libc::getuid() };
        assert_eq!(g.file_prefix(), format!("hive_u{uid}_{g}_"));
    }

    #[test]
    fn names_carry_the_run_id() {
        let n = ServiceNames::new(&RunId::new("r1").unwrap());
        assert_eq!(n.rollouts().unwrap().as_str(), "hive/r1/rollouts");
        assert_eq!(n.ack(3).unwrap().as_str(), "hive/r1/ack/3");
        assert!(iox_config(n.run()).is_ok());
        // a restarted learner's services are new ones; its files stay the run's
        let g = RunId::new("r1").unwrap().with_generation(2);
        assert_eq!(
            ServiceNames::new(&g).rollouts().unwrap().as_str(),
            "hive/r1/g2/rollouts"
        );
        assert_eq!(g.file_prefix(), RunId::new("r1").unwrap().file_prefix());
        assert_eq!(g.to_string(), "r1");
    }
}
