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
    /// Benchmark the actor -> learner transport (random policy, no training).
    Bench(hive_deploy::bench::BenchArgs),
    /// Internal: one actor process (spawned by the launcher).
    #[command(hide = true)]
    Actor(hive_deploy::roles::ActorArgs),
    /// Internal: the learner process (spawned by the launcher).
    #[command(hide = true)]
    Learner(hive_deploy::roles::LearnerArgs),
}

fn main() {
    let cli = Cli::parse();
    let code = match cli.command {
        Command::Bench(a) => run_bench(&a),
        Command::Actor(a) => hive_deploy::roles::actor(a),
        Command::Learner(a) => hive_deploy::roles::learner(a),
    };
    std::process::exit(code);
}

fn run_bench(a: &hive_deploy::bench::BenchArgs) -> i32 {
    if let Err(e) = hive_deploy::signals::install() {
        eprintln!("hive bench: installing signal handlers: {e}");
        return 1;
    }
    match hive_deploy::bench::bench(a, &hive_deploy::signals::stop_requested) {
        Ok(o) => {
            if a.json {
                println!("{}", o.json);
            } else {
                hive_deploy::bench::print_table(&o.json);
            }
            o.exit_code
        }
        Err(e) => {
            eprintln!("hive bench: error: {e}");
            1
        }
    }
}
