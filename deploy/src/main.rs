use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

use hive_deploy::{config_cmd, train};

/// Hive: actor processes stream experience through shared memory to one learner that trains PPO or DQN.
#[derive(Parser)]
#[command(name = "hive", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand)]
enum Command {
    /// Train a policy: `hive train configs/cartpole-ppo.toml --seed 2`. With no config, the built-in
    /// default (PPO on CartPole-v1). Prints one JSON summary line at the end.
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
    },
    /// Iterative adaptive hyper-parameter search: `hive sweep configs/drone-swarm-distributed.toml
    /// --param gamma=0.5..0.99 --param overlap_malus=-1..0 --rounds 3 --attempts 2 --parallel 2`.
    Sweep(hive_deploy::sweep::SweepArgs),
    /// Test a drone model: `hive drone-eval RUN_DIR --drones 1,2,3,4 --targets 1,2,3,4 --lookahead 1,2,3`.
    DroneEval(hive_deploy::drone_cmd::DroneEvalArgs),
    /// Draw learning curves of run directories: `hive plot runs/cartpole-ppo-*`.
    Plot(hive_deploy::plot::PlotArgs),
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
    }) {
        Command::Train {
            config,
            seed,
            steps,
            sets,
            run_dir,
            quiet,
        } => train::run(&train::TrainArgs {
            config,
            seed,
            steps,
            sets,
            run_dir,
            quiet,
        })
        .map(|_| ()),
        Command::Sweep(args) => hive_deploy::sweep::run(&args).map(|t| print!("{t}")),
        Command::DroneEval(args) => hive_deploy::drone_cmd::run(&args).map(|t| print!("{t}")),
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
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(1)
        }
    }
}
