//! `occ-server vehicles add | list | revoke`: provisioning vehicles in the data folder
//! ([`crate::credentials`]). A running server on the same data folder picks the change up within a
//! second.

use crate::config::{DEFAULT_DATA, DEFAULT_VEHICLE_LISTEN};
use crate::credentials::{Credentials, Standing};
use crate::server::VEHICLE_NETWORK_FILE;
use anyhow::Context;
use clap::{Args, Subcommand};
use std::path::{Path, PathBuf};

#[derive(Debug, Args)]
pub struct VehiclesArgs {
    #[command(subcommand)]
    pub command: VehiclesCommand,
}

#[derive(Debug, Subcommand)]
pub enum VehiclesCommand {
    /// Create a vehicle's credentials; the last line printed is the command that starts it.
    Add {
        /// Vehicle id (letters, digits, - _ . only): its keys are rov/<id>/...
        id: String,
        /// The server's data folder.
        #[arg(long, default_value = DEFAULT_DATA)]
        data: PathBuf,
        /// The vehicle network endpoint the vehicle joins (default: the one the server on this data
        /// folder last listened on, else tcp/127.0.0.1:7448).
        #[arg(long)]
        connect: Option<String>,
    },
    /// List provisioned and revoked vehicles.
    List {
        #[arg(long, default_value = DEFAULT_DATA)]
        data: PathBuf,
    },
    /// Revoke a vehicle: its traffic is dropped and commands to it refused.
    Revoke {
        id: String,
        #[arg(long, default_value = DEFAULT_DATA)]
        data: PathBuf,
    },
}

pub fn run(args: &VehiclesArgs) -> anyhow::Result<()> {
    match &args.command {
        VehiclesCommand::Add { id, data, connect } => {
            let path = Credentials::new(data).add(id)?;
            let path = std::fs::canonicalize(&path).unwrap_or(path);
            let connect = match connect {
                Some(c) => c.clone(),
                None => vehicle_network(data),
            };
            shared::wire::netcfg::validate_endpoint(&connect)
                .with_context(|| format!("--connect {connect}"))?;
            println!("vehicle {id} provisioned; its key is {}", path.display());
            println!(
                "(keep the key secret: copy it to the vehicle only. A server running on this data \
                 folder accepts the vehicle within a second.)"
            );
            println!("start the vehicle with:");
            println!(
                "{} --id {} --connect {} --key-file {}",
                agent_command(),
                shell_quote(id),
                shell_quote(&connect),
                shell_quote(&path.display().to_string())
            );
        }
        VehiclesCommand::List { data } => {
            let entries = Credentials::new(data).list()?;
            if entries.is_empty() {
                println!(
                    "no vehicles provisioned in {}",
                    Credentials::new(data).dir().display()
                );
            }
            for e in entries {
                let standing = match e.standing {
                    Standing::Provisioned => "provisioned",
                    Standing::Revoked => "revoked",
                };
                println!("{:<24} {:<12} {}", e.id, standing, e.path.display());
            }
        }
        VehiclesCommand::Revoke { id, data } => {
            let path = Credentials::new(data).revoke(id)?;
            println!(
                "vehicle {id} revoked ({}): a server running on this data folder drops its \
                 traffic and refuses commands to it within a second",
                path.display()
            );
        }
    }
    Ok(())
}

/// The endpoint the server on `data` wrote when it started, else the default.
fn vehicle_network(data: &Path) -> String {
    std::fs::read_to_string(data.join(VEHICLE_NETWORK_FILE))
        .ok()
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| DEFAULT_VEHICLE_LISTEN.to_string())
}

/// The rov-agent built beside this occ-server, by absolute path, else the cargo line that builds
/// and runs it (from the project root).
fn agent_command() -> String {
    std::env::current_exe()
        .ok()
        .map(|exe| exe.with_file_name("rov-agent"))
        .filter(|p| p.is_file())
        .map_or_else(
            || "cargo run --release -p rov-agent --".to_string(),
            |p| shell_quote(&p.display().to_string()),
        )
}

/// The word as a POSIX shell reads it back: as is when it has nothing special, else in single quotes.
fn shell_quote(word: &str) -> String {
    let plain = !word.is_empty()
        && word
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "/._-:+=@%,".contains(c));
    if plain {
        word.to_string()
    } else {
        format!("'{}'", word.replace('\'', r"'\''"))
    }
}

#[cfg(test)]
mod tests {
    use super::shell_quote;

    #[test]
    fn words_are_quoted_only_when_the_shell_would_split_or_expand_them() {
        assert_eq!(shell_quote("tcp/127.0.0.1:7448"), "tcp/127.0.0.1:7448");
        assert_eq!(shell_quote("/tmp/my data/x.key"), "'/tmp/my data/x.key'");
        assert_eq!(shell_quote("it's"), r"'it'\''s'");
        assert_eq!(shell_quote(""), "''");
    }
}
