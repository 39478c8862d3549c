//! `occ-server`: the operation control centre. Subcommands run offline tools; without a subcommand
//! the server itself runs (its run mode lands with the server issue).

use clap::{Parser, Subcommand};
use occ_server::experiment::cli::{self as experiment_cli, ExperimentArgs};
use occ_server::offline;
use std::process::ExitCode;

#[derive(Debug, Parser)]
#[command(name = "occ-server", version, about = "Operation control centre for learned ROV intervention skills")]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Learn a skill from demonstrations (UDMP or the dmp baseline).
    Learn(offline::LearnArgs),
    /// Roll a learned skill out to a trajectory, optionally to a new goal or from a new start.
    Rollout(offline::RolloutArgs),
    /// Generate a seeded set of noisy valve-grip demonstrations.
    SampleDemos(offline::SampleArgs),
    /// Experiments that measure the system (`experiment latency`).
    Experiment(ExperimentArgs),
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) if !e.use_stderr() => {
            // --help and --version.
            let _ = e.print();
            return ExitCode::SUCCESS;
        }
        Err(e) => {
            // Bad arguments: clap's first line names the problem; the usage hints are dropped so
            // every failure is one line.
            let text = e.to_string();
            eprintln!("{}", text.lines().next().unwrap_or("error: bad arguments"));
            return ExitCode::from(2);
        }
    };
    let result = match cli.command {
        Some(Command::Learn(args)) => offline::learn_command(&args),
        Some(Command::Rollout(args)) => offline::rollout_command(&args),
        Some(Command::SampleDemos(args)) => offline::sample_command(&args),
        Some(Command::Experiment(args)) => experiment_cli::run(&args),
        None => {
            println!("occ-server: the server run mode is not built yet; offline commands: learn, rollout, sample-demos (see --help)");
            Ok(())
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // One line naming the problem: the context chain joined by ": ".
            eprintln!("error: {}", format!("{e:#}").replace('\n', " "));
            ExitCode::FAILURE
        }
    }
}
