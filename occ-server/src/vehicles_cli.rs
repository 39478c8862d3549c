//! `occ-server vehicles add | list | revoke`: provisioning vehicles in the data folder
//! ([`crate::credentials`]). A running server on the same data folder picks the change up within a
//! second.

use crate::config::{DEFAULT_DATA, DEFAULT_VEHICLE_LISTEN};
use crate::credentials::{Credentials, Standing};
use crate::server::VEHICLE_NETWORK_FILE;
use crate::vehicle_tls::{self, VehicleTls};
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
        /// folder last listened on, else tcp/127.0.0.1:7448; with --tls, the router's
        /// tls/HOST:PORT, default tls/localhost:7447).
        #[arg(long)]
        connect: Option<String>,
        /// Also issue the vehicle a certificate (common name = its id) and write the zenoh router
        /// configuration (mutual TLS + access control) it joins through: DATA/tls/.
        #[arg(long)]
        tls: bool,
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
        VehiclesCommand::Add {
            id,
            data,
            connect,
            tls,
        } => {
            let connect = match (connect, tls) {
                (Some(c), _) => c.clone(),
                (None, false) => vehicle_network(data),
                (None, true) => DEFAULT_ROUTER.to_string(),
            };
            shared::wire::netcfg::validate_endpoint(&connect)
                .with_context(|| format!("--connect {connect}"))?;
            let router_host = match tls {
                true => Some(vehicle_tls::tls_host(&connect).context("--connect with --tls")?),
                false => None,
            };
            let path = Credentials::new(data).add(id)?;
            let path = std::fs::canonicalize(&path).unwrap_or(path);
            println!("vehicle {id} provisioned; its key is {}", path.display());
            println!(
                "(keep the key secret: copy it to the vehicle only. A server running on this data \
                 folder accepts the vehicle within a second.)"
            );
            let mode = match router_host {
                Some(host) => {
                    let endpoint = add_tls(data, id, &host, &connect)?;
                    format!(" --mode client --connect {}", shell_quote(&endpoint))
                }
                None => format!(" --connect {}", shell_quote(&connect)),
            };
            println!("start the vehicle with:");
            println!(
                "{} --id {}{mode} --key-file {}",
                agent_command(),
                shell_quote(id),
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
            let tls = VehicleTls::new(data);
            if tls.forget_vehicle(id)? {
                let (config, _) = tls.write_router_config(data, &provisioned(data)?)?;
                println!(
                    "its certificate is deleted and {} no longer lets it publish or receive \
                     anything: restart the router to apply it",
                    config.display()
                );
            }
        }
    }
    Ok(())
}

/// The router endpoint a `--tls` vehicle joins by default.
const DEFAULT_ROUTER: &str = "tls/localhost:7447";

/// Issues vehicle `id` its certificate, rewrites the router configuration, says how to run the
/// router and the OCC behind it, and returns the endpoint the vehicle joins with.
fn add_tls(data: &Path, id: &str, host: &str, router: &str) -> anyhow::Result<String> {
    let tls = VehicleTls::new(data);
    let (_, router_cert_new) = tls.ensure_router(host)?;
    let vehicle = tls.issue_vehicle(id)?;
    let (config, in_acl) = tls.write_router_config(data, &provisioned(data)?)?;
    println!(
        "its certificate (common name {id}) is {}; the router lets it publish only under \
         rov/{id}/** and receive only rov/{id}/cmd/**",
        vehicle.cert.display()
    );
    println!(
        "router configuration: {} (vehicles: {}){}",
        config.display(),
        in_acl.join(", "),
        if router_cert_new {
            "; the router has a new certificate"
        } else {
            ""
        }
    );
    let listen = router.split('#').next().unwrap_or(router);
    println!(
        "(re)start the router: zenohd -c {} -l {}",
        shell_quote(&config.display().to_string()),
        shell_quote(listen)
    );
    let data_abs = std::path::absolute(data).unwrap_or_else(|_| data.to_path_buf());
    println!(
        "the OCC behind it: occ-server --no-agent --data {} --vehicle-listen {}",
        shell_quote(&data_abs.display().to_string()),
        shell_quote(&format!(
            "unixsock-stream/{}",
            data_abs.join(vehicle_tls::ROUTER_SOCKET).display()
        ))
    );
    Ok(vehicle_tls::vehicle_endpoint(
        router,
        &tls.ca_cert(),
        &vehicle,
    ))
}

/// The ids provisioned (not revoked) in the data folder.
fn provisioned(data: &Path) -> anyhow::Result<Vec<String>> {
    Ok(Credentials::new(data)
        .list()?
        .into_iter()
        .filter(|e| e.standing == Standing::Provisioned)
        .map(|e| e.id)
        .collect())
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
