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
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result: Result<(), Box<dyn std::error::Error>> = match cli.command {
        Command::Env(cmd) => hive_deploy::env_cmd::run(&cmd).map_err(Into::into),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
