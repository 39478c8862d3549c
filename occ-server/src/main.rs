//! `occ-server`: without a subcommand, the whole system (server, link emulator, simulated ROV);
//! with one, an offline tool.

use anyhow::Context;
use clap::{Parser, Subcommand};
use occ_server::config::ServeArgs;

#[derive(Parser)]
#[command(name = "occ-server", version, about = "Operation control centre of the UDMP ROV system")]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    serve: ServeArgs,
}

#[derive(Subcommand)]
enum Command {
    /// Run the server (the default when no subcommand is given).
    Serve(ServeArgs),
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        None => serve(cli.serve),
        Some(Command::Serve(args)) => serve(args),
    }
}

fn serve(args: ServeArgs) -> anyhow::Result<()> {
    let config = args.resolve()?;
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info,zenoh=warn".into()),
        )
        .init();
    let runtime = tokio::runtime::Runtime::new().context("cannot start the async runtime")?;
    runtime.block_on(async move {
        let server = occ_server::server::start(config).await?;
        println!("OCC console: {}", server.console_url());
        // The token is printed for the person starting the server, never written to the log.
        println!("operator token: {}", server.token);
        if server.token_generated {
            println!("(generated; also written to {})", server.state.config.data.join("operator-token").display());
        }
        println!("vehicle network: {}", server.vehicle_endpoint);
        tokio::signal::ctrl_c().await.context("cannot wait for Ctrl-C")?;
        println!("shutting down");
        server.shutdown().await
    })
}
