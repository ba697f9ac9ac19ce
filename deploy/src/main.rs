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
    Plot(hive_deploy::plot::PlotArgs),
}

fn main() {
    let cli = Cli::parse();
    match cli.command {
        Command::Plot(args) => match hive_deploy::plot::plot(&args) {
            Ok(report) => println!("{report}"),
            Err(e) => exit_with(&e),
        },
    }
}

/// A failed command prints its error on stderr and exits 1; argument errors are clap's (exit 2).
fn exit_with(e: &dyn std::error::Error) -> ! {
    eprintln!("error: {e}");
    std::process::exit(1)
}
