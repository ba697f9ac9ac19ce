use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Hive: actor processes stream experience through shared memory to one learner.
#[derive(Parser)]
#[command(name = "hive", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Environments: list them, or trace one step by step (diffable against Gymnasium).
    #[command(subcommand)]
    Env(hive_deploy::env_cmd::EnvCommand),
    /// Benchmark the actor -> learner transport (random policy, no training).
    Bench(hive_deploy::bench::BenchArgs),
    /// Internal: one actor process (spawned by the launcher).
    #[command(hide = true)]
    Actor(hive_deploy::roles::ActorArgs),
    /// Internal: the learner process (spawned by the launcher).
    #[command(hide = true)]
    Learner(hive_deploy::roles::LearnerArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result: Result<(), Box<dyn std::error::Error>> = match cli.command {
        Command::Env(cmd) => hive_deploy::env_cmd::run(&cmd).map_err(Into::into),
        // these three own their exit status (130 after SIGINT, 1 on error)
        Command::Bench(a) => exit(hive_deploy::bench::run_cli(&a)),
        Command::Actor(a) => exit(hive_deploy::roles::actor(a)),
        Command::Learner(a) => exit(hive_deploy::roles::learner(a)),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn exit(code: i32) -> ! {
    std::process::exit(code)
}
