use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

use hive_deploy::{config_cmd, train};

/// Hive: actor processes stream experience through shared memory to one learner that trains PPO or DQN.
#[derive(Parser)]
#[command(
    name = "hive",
    version,
    about = "Hive: actors stream experience to one learner that trains PPO or DQN",
    long_about = "Hive: actors stream experience to one learner that trains PPO or DQN.\n\n\
                  Examples:\n  hive train                                # PPO on CartPole-v1, 2 actor processes (the default)\n  \
                  hive train configs/cartpole-dqn.toml --seed 2\n  hive config keys\n  \
                  hive env trace CartPole-v1 --seed 42 --actions 1,0,1\n  hive plot runs --out curves.png\n  \
                  hive bench --actors 4 --duration 10"
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand)]
enum Command {
    /// Train a policy: `hive train configs/cartpole-ppo.toml --seed 2 [--actors 4]`. With no config, the
    /// built-in default: PPO on CartPole-v1 with 2 actor processes. Prints one JSON summary line at the end.
    Train {
        /// Experiment file (TOML); see `hive config keys`.
        config: Option<PathBuf>,
        /// Seed of envs, networks and sampling.
        #[arg(long)]
        seed: Option<u64>,
        /// Total environment steps.
        #[arg(long)]
        steps: Option<u64>,
        /// Override a config key: `--set ppo.learning_rate=3e-4` (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        sets: Vec<String>,
        /// Write the run here instead of runs/<name>-<timestamp>.
        #[arg(long)]
        run_dir: Option<PathBuf>,
        /// Print only the final JSON line.
        #[arg(long, short)]
        quiet: bool,
        /// Run N actor processes that stream to the learner process through shared memory (PPO).
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..=256))]
        actors: Option<u64>,
        /// Envs stepped by each actor.
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..=65536))]
        envs_per_actor: Option<u64>,
        /// Continue a stopped run from its newest checkpoint, in its own directory, with any actor
        /// count: `hive train --resume runs/cartpole-ppo-20261215-101500 --actors 4` (PPO).
        #[arg(long, value_name = "RUN_DIR", conflicts_with_all = ["config", "run_dir"])]
        resume: Option<PathBuf>,
        /// Over processes: restart a learner that died from the newest checkpoint up to N times
        /// (default 5; 0: its death ends the run).
        #[arg(long, value_name = "N")]
        max_learner_restarts: Option<u32>,
        /// Let remote actors join over Zenoh, listening here: `--listen tcp/0.0.0.0:7447` (PPO; a
        /// hive built with `--features zenoh`). On the other hosts: `hive actors --connect ADDR`.
        #[arg(long, value_name = "ADDR", requires_all = ["actors", "remote_actors"])]
        listen: Option<String>,
        /// With --listen: this many of the run's actors are remote (beside the --actors local ones).
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..=256), requires = "listen")]
        remote_actors: Option<u64>,
    },
    /// Actor processes on this host for a run on another: `hive actors --connect tcp/LEARNER:7447
    /// --count 4` (they get the run, its config and the weights from the learner).
    #[cfg(feature = "zenoh")]
    Actors(hive_deploy::remote::ActorsArgs),
    /// Internal: the relay process of `hive actors`.
    #[cfg(feature = "zenoh")]
    #[command(hide = true)]
    ActorsRelay(hive_deploy::remote::RelayArgs),
    /// Internal: an actor process of `hive actors`.
    #[cfg(feature = "zenoh")]
    #[command(hide = true)]
    ActorsActor(hive_deploy::remote::RemoteActorArgs),
    /// Internal: the learner process of `hive train --actors N`.
    #[command(hide = true)]
    TrainLearner(hive_deploy::train::LearnerRoleArgs),
    /// Internal: an actor process of `hive train --actors N`.
    #[command(hide = true)]
    TrainActor(hive_deploy::train::ActorRoleArgs),
    /// Environments: list them, or trace one step by step (diffable against Gymnasium):
    /// `hive env trace CartPole-v1 --seed 42 --actions 1,0,1`.
    #[command(subcommand)]
    Env(hive_deploy::env_cmd::EnvCommand),
    /// Benchmark the actor -> learner transport (random policy, no training): `hive bench --actors 4`.
    Bench(hive_deploy::bench::BenchArgs),
    /// Internal: one actor process (spawned by the launcher).
    #[command(hide = true)]
    Actor(hive_deploy::roles::ActorArgs),
    /// Internal: the learner process (spawned by the launcher).
    #[command(hide = true)]
    Learner(hive_deploy::roles::LearnerArgs),
    /// Iterative adaptive hyper-parameter search: `hive sweep configs/drone-swarm-distributed.toml
    /// --param gamma=0.5..0.99 --param overlap_malus=-1..0 --rounds 3 --attempts 2 --parallel 2`.
    Sweep(hive_deploy::sweep::SweepArgs),
    /// Test a drone model: `hive drone-eval RUN_DIR --drones 1,2,3,4 --targets 1,2,3,4 --lookahead 1,2,3`.
    DroneEval(hive_deploy::drone_cmd::DroneEvalArgs),
    /// CMA-ES on a test function: `hive cmaes rosenbrock --dim 10 --seed 3 --json` (sphere, rosenbrock,
    /// rastrigin, ellipsoid; `--ipop` restarts with a doubled population).
    Cmaes(hive_deploy::cmaes_cmd::CmaesArgs),
    /// Check a config against seed 000's checklist of RL pitfalls on a short random rollout:
    /// `hive doctor configs/pendulum-ppo.toml [--steps 20000] [--json]`.
    Doctor(hive_deploy::doctor::DoctorArgs),
    /// Draw learning curves of run directories: `hive plot runs/cartpole-ppo-*`.
    Plot(hive_deploy::plot::PlotArgs),
    /// Train for a while killing actors and the learner, and report what held (one JSON line with
    /// --json): `hive soak configs/cartpole-ppo.toml --duration 600 --kill-actor-every 15 --kill-learner-at 300`.
    Soak(hive_deploy::soak::SoakArgs),
    /// Evaluate a saved policy and watch it: `hive eval runs/cartpole-ppo-* --episodes 3 --render frames/`.
    /// Prints one JSON summary line.
    Eval(hive_deploy::eval::EvalArgs),
    /// Play an FPS level in a window (arrows, space): `hive play Fps-Basic-v0 --record basic.json`,
    /// then `hive eval --replay basic.json`. Prints one JSON line.
    Play(hive_deploy::play::PlayArgs),
    /// Inspect configs: `hive config keys`, `hive config show configs/cartpole-dqn.toml`.
    Config {
        #[command(subcommand)]
        what: ConfigCommand,
    },
}

#[derive(Subcommand)]
enum ConfigCommand {
    /// Every key with its default, what it allows, and what it does.
    Keys,
    /// The fully resolved config (file + --set), every key present.
    Show {
        config: Option<PathBuf>,
        #[arg(long = "set", value_name = "KEY=VALUE")]
        sets: Vec<String>,
    },
    /// The free /dev/shm bytes `hive train` with these arguments needs, alone on stdout (what they are
    /// on stderr): `docker run --shm-size=$(hive config shm CONFIG --actors 2) …`.
    Shm {
        config: Option<PathBuf>,
        #[arg(long = "set", value_name = "KEY=VALUE")]
        sets: Vec<String>,
        /// As `hive train --actors N`: N actor processes.
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..=256))]
        actors: Option<u64>,
        /// As `hive train --envs-per-actor K`.
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..=65536))]
        envs_per_actor: Option<u64>,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command.unwrap_or(Command::Train {
        config: None,
        seed: None,
        steps: None,
        sets: Vec::new(),
        run_dir: None,
        quiet: false,
        actors: None,
        envs_per_actor: None,
        resume: None,
        max_learner_restarts: None,
        listen: None,
        remote_actors: None,
    }) {
        Command::Train {
            config,
            seed,
            steps,
            sets,
            run_dir,
            quiet,
            actors,
            envs_per_actor,
            resume,
            max_learner_restarts,
            listen,
            remote_actors,
        } => {
            let args = train::TrainArgs {
                config,
                seed,
                steps,
                sets,
                run_dir,
                quiet,
                actor_processes: actors.map(|n| n as usize),
                envs_per_actor: envs_per_actor.map(|k| k as usize),
                resume,
                max_learner_restarts,
                listen,
                remote_actors: remote_actors.unwrap_or(0) as usize,
            };
            train::run(&args).map(|_| ())
        }
        Command::TrainLearner(a) => std::process::exit(train::learner_role(&a)),
        Command::TrainActor(a) => std::process::exit(train::actor_role(&a)),
        #[cfg(feature = "zenoh")]
        Command::Actors(a) => hive_deploy::remote::actors(&a),
        #[cfg(feature = "zenoh")]
        Command::ActorsRelay(a) => std::process::exit(hive_deploy::remote::relay_role(&a)),
        #[cfg(feature = "zenoh")]
        Command::ActorsActor(a) => std::process::exit(hive_deploy::remote::remote_actor(&a)),
        Command::Eval(args) => hive_deploy::eval::run(&args).map(|_| ()),
        Command::Soak(args) => hive_deploy::soak::run(&args).map(|line| println!("{line}")),
        Command::Play(args) => hive_deploy::play::run(&args).map(|_| ()),
        // These three own their exit status (130 after SIGINT, 1 on error).
        Command::Bench(a) => std::process::exit(hive_deploy::bench::run_cli(&a)),
        Command::Actor(a) => std::process::exit(hive_deploy::roles::actor(a)),
        Command::Learner(a) => std::process::exit(hive_deploy::roles::learner(a)),
        Command::Env(cmd) => hive_deploy::env_cmd::run(&cmd).map_err(|e| e.to_string()),
        Command::Sweep(args) => hive_deploy::sweep::run(&args).map(|t| print!("{t}")),
        Command::DroneEval(args) => hive_deploy::drone_cmd::run(&args).map(|t| print!("{t}")),
        Command::Cmaes(args) => hive_deploy::cmaes_cmd::run(&args).map(|line| println!("{line}")),
        Command::Doctor(args) => train::resolve(&train::TrainArgs {
            config: args.config.clone(),
            sets: args.sets.clone(),
            ..Default::default()
        })
        .and_then(|cfg| hive_deploy::doctor::run(&cfg, &args))
        .map(|text| print!("{text}")),
        Command::Plot(args) => hive_deploy::plot::plot(&args)
            .map(|report| println!("{report}"))
            .map_err(|e| e.to_string()),
        Command::Config {
            what: ConfigCommand::Keys,
        } => {
            print!("{}", config_cmd::keys_table());
            Ok(())
        }
        Command::Config {
            what: ConfigCommand::Show { config, sets },
        } => train::resolve(&train::TrainArgs {
            config,
            sets,
            ..Default::default()
        })
        .map(|c| print!("{}", c.to_toml())),
        Command::Config {
            what:
                ConfigCommand::Shm {
                    config,
                    sets,
                    actors,
                    envs_per_actor,
                },
        } => train::resolve(&train::TrainArgs {
            config,
            sets,
            actor_processes: actors.map(|n| n as usize),
            envs_per_actor: envs_per_actor.map(|k| k as usize),
            ..Default::default()
        })
        .and_then(|c| config_cmd::shm(&c))
        .map(|(bytes, what)| {
            eprintln!("{what}");
            println!("{bytes}");
        }),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(1)
        }
    }
}
