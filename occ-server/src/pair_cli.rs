//! The standby OCC pair's command line: `occ-server pair key` (the shared secret the two OCCs
//! authenticate each other with, `DATA/occ-peer.key`) and `occ-server link` (the link emulator as
//! a process of its own, whose ground side is the router both OCCs join, so that neither OCC's
//! death cuts the vehicles off). docs/deployment.md, "A standby OCC".

use crate::config::{DEFAULT_DATA, DEFAULT_GROUND_LISTEN, DEFAULT_VEHICLE_LISTEN, LINK_PROFILES};
use crate::link_emulator::{EmulatorConfig, LinkEmulator};
use anyhow::Context;
use clap::{Args, Subcommand};
use shared::wire::protocol::AuthKey;
use std::path::{Path, PathBuf};

/// The pair's shared secret in the data folder (hex, 32 bytes, owner-only).
pub const PEER_KEY_FILE: &str = "occ-peer.key";

#[derive(Debug, Args)]
pub struct PairArgs {
    #[command(subcommand)]
    pub command: PairCommand,
}

#[derive(Debug, Subcommand)]
pub enum PairCommand {
    /// Create the pair's shared secret in DATA/occ-peer.key (kept if it exists) and copy it, with
    /// the vehicles' credentials, into the other OCC's data folder (--to).
    Key {
        #[arg(long, default_value = DEFAULT_DATA)]
        data: PathBuf,
        /// The other OCC's data folder: gets the same secret and a copy of DATA/vehicles/.
        #[arg(long, value_name = "DIR")]
        to: Option<PathBuf>,
    },
}

/// `occ-server link`: the link emulator alone.
#[derive(Debug, Args)]
pub struct LinkArgs {
    /// Where the ground network's router listens (both OCCs join it with --ground-connect).
    #[arg(long, default_value = DEFAULT_GROUND_LISTEN)]
    pub ground_listen: String,
    /// Where the vehicles join.
    #[arg(long, default_value = DEFAULT_VEHICLE_LISTEN)]
    pub vehicle_listen: String,
    /// direct | leo | geo | acoustic.
    #[arg(long, default_value = "geo")]
    pub link_profile: String,
}

pub fn run(args: &PairArgs) -> anyhow::Result<()> {
    match &args.command {
        PairCommand::Key { data, to } => {
            let path = ensure_peer_key(data)?;
            println!("pair secret: {}", path.display());
            if let Some(to) = to {
                std::fs::create_dir_all(to)
                    .with_context(|| format!("cannot create {}", to.display()))?;
                let text = std::fs::read_to_string(&path)
                    .with_context(|| format!("cannot read {}", path.display()))?;
                crate::credentials::write_private(&to.join(PEER_KEY_FILE), &text)?;
                let vehicles = data.join("vehicles");
                if vehicles.is_dir() {
                    let into = to.join("vehicles");
                    std::fs::create_dir_all(&into)
                        .with_context(|| format!("cannot create {}", into.display()))?;
                    for entry in std::fs::read_dir(&vehicles)
                        .with_context(|| format!("cannot read {}", vehicles.display()))?
                    {
                        let entry = entry?;
                        if entry.file_type()?.is_file() {
                            let text = std::fs::read_to_string(entry.path())?;
                            crate::credentials::write_private(
                                &into.join(entry.file_name()),
                                &text,
                            )?;
                        }
                    }
                }
                println!(
                    "copied to {} (with the vehicles' credentials)",
                    to.display()
                );
            }
            Ok(())
        }
    }
}

/// Creates the pair secret if the data folder has none; returns its path.
pub fn ensure_peer_key(data: &Path) -> anyhow::Result<PathBuf> {
    let path = data.join(PEER_KEY_FILE);
    if !path.exists() {
        std::fs::create_dir_all(data)
            .with_context(|| format!("cannot create {}", data.display()))?;
        let bytes: [u8; 32] = rand::random();
        crate::credentials::write_private(&path, &format!("{}\n", hex::encode(bytes)))?;
    }
    Ok(path)
}

/// Reads the pair secret (an error naming the command that makes it).
pub fn read_peer_key(data: &Path) -> anyhow::Result<AuthKey> {
    let path = data.join(PEER_KEY_FILE);
    let text = std::fs::read_to_string(&path).with_context(|| {
        format!(
            "--occ-id needs the pair's secret {}: make it with `occ-server pair key --data {} --to \
             OTHER_DATA`",
            path.display(),
            data.display()
        )
    })?;
    AuthKey::from_hex(text.trim()).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

/// Runs the link emulator until Ctrl-C.
pub fn link(args: &LinkArgs) -> anyhow::Result<()> {
    if !LINK_PROFILES.contains(&args.link_profile.as_str()) {
        anyhow::bail!(
            "--link-profile {:?} is not one of direct, leo, geo, acoustic",
            args.link_profile
        );
    }
    let link = shared::wire::link::Profile::parse(&args.link_profile)
        .map_err(|e| anyhow::anyhow!("{e}"))?
        .config();
    let runtime = tokio::runtime::Runtime::new().context("cannot start the async runtime")?;
    runtime.block_on(async move {
        let emulator = LinkEmulator::start(EmulatorConfig {
            vehicle_listen: args.vehicle_listen.clone(),
            ground_listen: args.ground_listen.clone(),
            link,
            seed: rand::random(),
            record_deliveries: false,
        })
        .await
        .context("cannot start the link emulator")?;
        println!(
            "ground network (OCCs join with --ground-connect): {}",
            emulator.ground_endpoint()
        );
        println!("vehicle network: {}", emulator.vehicle_endpoint());
        tokio::signal::ctrl_c()
            .await
            .context("cannot wait for Ctrl-C")?;
        emulator.stop().await;
        Ok(())
    })
}
