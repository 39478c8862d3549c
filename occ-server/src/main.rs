//! `occ-server`: without a subcommand, the whole system (server, link emulator, simulated ROV);
//! with one, an offline tool.

use anyhow::Context;
use clap::{Parser, Subcommand};
use occ_server::config::ServeArgs;
use occ_server::experiment::cli::{self as experiment_cli, ExperimentArgs};
use occ_server::offline;
use std::process::ExitCode;

#[derive(Debug, Parser)]
#[command(
    name = "occ-server",
    version,
    about = "Operation control centre for learned ROV intervention skills"
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    /// Server flags (the run mode when no subcommand is given).
    #[command(flatten)]
    serve: ServeArgs,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the server (the default when no subcommand is given).
    Serve(ServeArgs),
    /// Learn a skill from demonstrations (UDMP or the dmp baseline).
    Learn(offline::LearnArgs),
    /// Roll a learned skill out to a trajectory, optionally to a new goal or from a new start.
    Rollout(offline::RolloutArgs),
    /// Generate a seeded set of noisy valve-grip demonstrations.
    SampleDemos(offline::SampleArgs),
    /// Experiments that measure the system (`experiment latency`).
    Experiment(ExperimentArgs),
    /// Provision vehicles: `vehicles add ID` prints the command that starts it; `list`, `revoke`.
    Vehicles(occ_server::vehicles_cli::VehiclesArgs),
    /// A standby OCC pair: `pair key` makes the secret the two OCCs share.
    Pair(occ_server::pair_cli::PairArgs),
    /// The link emulator as a process of its own: the ground network's router both OCCs of a
    /// pair join (--ground-connect), and the vehicle network.
    Link(occ_server::pair_cli::LinkArgs),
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
        Some(Command::Vehicles(args)) => occ_server::vehicles_cli::run(&args),
        Some(Command::Pair(args)) => occ_server::pair_cli::run(&args),
        Some(Command::Link(args)) => {
            init_log();
            occ_server::pair_cli::link(&args)
        }
        Some(Command::Serve(args)) => serve(args),
        None => serve(cli.serve),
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

fn init_log() {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "info,zenoh=warn".into()),
        )
        .init();
}

fn serve(args: ServeArgs) -> anyhow::Result<()> {
    let config = args.resolve()?;
    init_log();
    let runtime = tokio::runtime::Runtime::new().context("cannot start the async runtime")?;
    runtime.block_on(async move {
        let server = occ_server::server::start(config).await?;
        println!("OCC console: {}", server.console_url());
        // The token is printed for the person starting the server, never written to the log.
        println!("operator token: {}", server.token);
        if server.token_generated {
            println!(
                "(generated; also written to {})",
                server.state.config.data.join("operator-token").display()
            );
        }
        println!("vehicle network: {}", server.vehicle_endpoint);
        if let Some(pair) = server.state.gateway.ground.pair_view() {
            println!(
                "standby pair: this OCC is {} ({:?}), takeover after {:.1} s without the active's heartbeat",
                pair.occ, pair.role, pair.takeover_after_s
            );
        }
        match &server.foxglove {
            Ok(Some(addr)) => println!("Foxglove live (watch only): ws://{addr}"),
            Ok(None) => println!("Foxglove live: off"),
            Err(said) => println!("{said}"),
        }
        match &server.ros2 {
            Ok(endpoint) => println!("ROS 2 (rmw_zenoh, domain 0, publish only): {endpoint}"),
            Err(said) => println!("ROS 2: off ({said})"),
        }
        tokio::signal::ctrl_c()
            .await
            .context("cannot wait for Ctrl-C")?;
        println!("shutting down");
        server.shutdown().await
    })
}
