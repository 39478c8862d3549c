//! `occ-server`: the operation control centre.

use clap::{Parser, Subcommand};
use occ_server::experiment::cli::{self, ExperimentArgs};

#[derive(Debug, Parser)]
#[command(name = "occ-server", about = "Operation control centre for underwater intervention ROVs")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Experiments that measure the system (issue 7: `experiment latency`).
    Experiment(ExperimentArgs),
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Experiment(args) => cli::run(args),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("occ-server: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
