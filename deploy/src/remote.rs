//! Actors on other hosts (the `zenoh` feature): `hive actors --connect ADDR --count N` on a remote
//! host (the learner's end of `hive train --listen ADDR --remote-actors N` is in `train::roles::ppo`,
//! which this module uses, not the other way round).
//!
//! `hive actors` is a local supervisor like `hive train`'s: its "learner" child is the host's relay
//! (`hive actors-relay`), which joins the run at ADDR (run id, config, actor ids: nothing but the
//! address is given), writes the config where the actor processes read it, and bridges their shared
//! memory to the learner over Zenoh ([`hive_common::transport::zenoh::Relay`]). The supervisor itself
//! never opens Zenoh: it forks restarted actors, and Zenoh's runtime threads in the forking process
//! could hold a lock at fork time.

use std::path::PathBuf;
use std::time::Duration;

use hive_common::algorithm::Algorithm;
use hive_common::config;
use hive_common::shm::RunId;
use hive_common::transport::shm::{RolloutSource, SourceConfig};
use hive_common::transport::zenoh::{self, Relay};

use crate::supervisor::{Plan, RestartPolicy, StopReason, supervise};

/// `hive actors`: actor processes on this host for a run whose learner listens elsewhere.
#[derive(clap::Args, Debug, Clone)]
pub struct ActorsArgs {
    /// The learner's address, as `hive train --listen` was given it: `tcp/HOST:7447`.
    #[arg(long)]
    pub connect: String,
    /// Actor processes on this host.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=256))]
    pub count: u32,
    /// This host's name in the run (default: the host name); a host that joins again under the same
    /// name gets its actor ids back.
    #[arg(long)]
    pub host: Option<String>,
    /// Keep the run's config and the actors' files here (default: a directory under the temp dir).
    #[arg(long)]
    pub work_dir: Option<PathBuf>,
}

/// `hive actors-relay`: the relay process `hive actors` spawns.
#[derive(clap::Args, Debug, Clone)]
pub struct RelayArgs {
    #[arg(long)]
    pub connect: String,
    #[arg(long)]
    pub count: u32,
    #[arg(long)]
    pub host: String,
    /// The host's own run id (its shared-memory names), not the learner's.
    #[arg(long)]
    pub run: String,
    #[arg(long)]
    pub run_dir: PathBuf,
}

/// `hive actors-actor`: an actor process of `hive actors`; it starts once the relay wrote the run's
/// config (the supervisor spawns it beside the relay, which first has to join the run).
#[derive(clap::Args, Debug, Clone)]
pub struct RemoteActorArgs {
    #[command(flatten)]
    pub actor: crate::train::ActorRoleArgs,
}

/// How long a remote actor waits for its relay to join and write the config.
const CONFIG_WAIT: Duration = Duration::from_secs(30);

/// Run a remote actor; returns the exit status.
pub fn remote_actor(a: &RemoteActorArgs) -> i32 {
    let config = a.actor.run_dir.join("config.toml");
    let t0 = std::time::Instant::now();
    while !config.exists() {
        if t0.elapsed() > CONFIG_WAIT || crate::signals::stop_requested() {
            eprintln!(
                "hive actors-actor {}: error: no run config from the relay within {:.0} s",
                a.actor.id,
                CONFIG_WAIT.as_secs_f64()
            );
            return 1;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    crate::train::actor_role(&a.actor)
}

/// This host's name: `/proc/sys/kernel/hostname`, or `host` if it cannot be read.
fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|s| s.trim().to_string())
        .ok()
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| "host".into())
}

/// Run `hive actors`; returns the exit status.
pub fn actors(a: &ActorsArgs) -> Result<(), String> {
    crate::signals::install().map_err(|e| format!("installing signal handlers: {e}"))?;
    let host = a.host.clone().unwrap_or_else(host_name);
    let run = RunId::generate();
    let dir = a
        .work_dir
        .clone()
        .unwrap_or_else(|| std::env::temp_dir().join(format!("hive-actors-{run}")));
    std::fs::create_dir_all(&dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    let d = dir.display().to_string();
    let learner_args = [
        "actors-relay",
        "--connect",
        &a.connect,
        "--count",
        &a.count.to_string(),
        "--host",
        &host,
        "--run",
        &run.to_string(),
        "--run-dir",
        &d,
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let run_s = run.to_string();
    let plan = Plan {
        learner_args,
        actor_args: Box::new(move |id, incarnation, _generation| {
            [
                "actors-actor",
                "--run-dir",
                &d,
                "--run",
                &run_s,
                "--id",
                &id.to_string(),
            ]
            .iter()
            .map(|s| s.to_string())
            .chain(["--incarnation".into(), incarnation.to_string()])
            .collect()
        }),
        run,
        actors: a.count,
        restart: RestartPolicy {
            max_restarts: 5,
            initial_backoff: Duration::from_millis(100),
            max_backoff: Duration::from_secs(5),
        },
        heartbeat_timeout: Duration::from_secs(5),
        connect_timeout: Duration::from_secs(10),
        run_for: Duration::from_secs(365 * 86_400),
        learner_finishes: true,
        rss_mark: Duration::from_secs(10),
        cpu_from: Duration::ZERO,
        learner_grace: Duration::from_secs(2),
        // the relay is this host's "learner": when it goes, so does the host's part of the run
        learner_restart: None,
        chaos: None,
    };
    let report = supervise(plan, &crate::signals::stop_requested)?;
    let result = match report.reason {
        StopReason::Finished => {
            eprintln!("hive actors: the run ended; {} actors stopped", a.count);
            Ok(())
        }
        StopReason::Signal => Err("stopped by a signal; every process ended".into()),
        StopReason::Fatal(e) => Err(format!(
            "{e} (the relay to {} says why above)",
            zenoh::endpoint(&a.connect)
        )),
    };
    if a.work_dir.is_none() {
        let _ = std::fs::remove_dir_all(&dir);
    }
    result
}

/// Run the relay role; returns the exit status.
pub fn relay_role(a: &RelayArgs) -> i32 {
    let res = (|| -> Result<(), String> {
        crate::roles::prologue()?;
        let link = zenoh::join(&a.connect, &a.host, a.count).map_err(|e| e.to_string())?;
        let j = link.joined.clone();
        // The actors seed their envs from the run's seed and their ids, which restart at 0 on every
        // host: the seed is moved by this host's first actor id, so no two hosts repeat episodes.
        let learner_cfg =
            config::from_str(&j.config, "the learner's config", &[]).map_err(|e| e.to_string())?;
        let seed = (learner_cfg.run.seed + 7919 * u64::from(j.first_actor)) % (1 << 32);
        let cfg = config::from_str(
            &j.config,
            "the learner's config",
            &[format!("seed={seed}"), format!("actors={}", j.count)],
        )
        .map_err(|e| e.to_string())?;
        match Algorithm::of(&cfg).map_err(|e| e.to_string())? {
            Algorithm::Ppo | Algorithm::PpoCma => {}
            other => {
                return Err(format!(
                    "remote actors run PPO only so far; this run trains {}",
                    other.name()
                ));
            }
        }
        // written whole, then renamed: the actors start when it appears
        let tmp = a.run_dir.join("config.toml.part");
        std::fs::write(&tmp, cfg.to_toml())
            .and_then(|()| std::fs::rename(&tmp, a.run_dir.join("config.toml")))
            .map_err(|e| format!("cannot write the config into {}: {e}", a.run_dir.display()))?;
        let net = hive_learner::ppo::network(&cfg).map_err(|e| e.to_string())?;
        let local = RolloutSource::create(SourceConfig {
            run: RunId::new(&a.run).map_err(|e| e.to_string())?,
            qos: crate::train::ppo_qos(&cfg, j.count as usize),
            weights_params: net.num_params(),
            max_policy_lag: None,
        })
        .map_err(|e| e.to_string())?;
        eprintln!(
            "hive actors: joined run {} at {} as host {} (actors {}..{})",
            j.run,
            link.addr,
            a.host,
            j.first_actor,
            j.first_actor + j.count
        );
        let mut relay = Relay::new(link, local);
        relay
            .run(&crate::signals::stop_requested)
            .map_err(|e| e.to_string())
    })();
    match res {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("error: {e}");
            1
        }
    }
}
