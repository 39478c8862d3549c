//! Server configuration: command-line flags over an optional TOML file over built-in defaults,
//! parsed once, validated, and passed down as one `ServerConfig`.

use clap::Args;
use serde::Deserialize;
use shared::models::scene::Scene;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use thiserror::Error;

pub const DEFAULT_HTTP: &str = "127.0.0.1:8080";
pub const DEFAULT_VEHICLE_LISTEN: &str = "tcp/127.0.0.1:7448";
pub const DEFAULT_GROUND_LISTEN: &str = "tcp/127.0.0.1:7449";
pub const DEFAULT_DATA: &str = "./data";
/// Foxglove's default connection string is ws://localhost:8765.
pub const DEFAULT_FOXGLOVE: &str = "127.0.0.1:8765";
pub const LINK_PROFILES: [&str; 4] = ["direct", "leo", "geo", "acoustic"];

/// Flags of the server run mode (the default when no subcommand is given).
#[derive(Debug, Clone, Default, Args)]
pub struct ServeArgs {
    /// Address the HTTP API and the web console listen on (port 0: any free port; the chosen one is printed).
    #[arg(long, value_name = "ADDR:PORT")]
    pub http: Option<String>,
    /// Data folder: demonstrations, skills, recordings, the generated token.
    #[arg(long, value_name = "DIR")]
    pub data: Option<PathBuf>,
    /// Operator token; without it one is generated, printed and written to DATA/operator-token.
    #[arg(long, value_name = "TOKEN")]
    pub token: Option<String>,
    /// Where the vehicle-side zenoh network listens (rov-agents connect here).
    #[arg(long, value_name = "ZENOH_ENDPOINT")]
    pub vehicle_listen: Option<String>,
    /// Where the ground-side zenoh network listens (the link emulator's ground side).
    #[arg(long, value_name = "ZENOH_ENDPOINT")]
    pub ground_listen: Option<String>,
    /// Start no simulated ROV of our own (split deployment: run `rov-agent` separately).
    #[arg(long)]
    pub no_agent: bool,
    /// Number of simulated ROVs to run in-process (rov-1 ... rov-N); ignored with --no-agent.
    #[arg(long, value_name = "N")]
    pub vehicles: Option<u32>,
    /// Link profile at start-up: direct | leo | geo | acoustic.
    #[arg(long, value_name = "PROFILE")]
    pub link_profile: Option<String>,
    /// Do not record vehicle telemetry to MCAP.
    #[arg(long)]
    pub no_record: bool,
    /// Site secret (hex, >= 16 bytes) from which the key of any vehicle not provisioned with
    /// `occ-server vehicles add` is derived; vehicles are then started with the same
    /// `--site-secret HEX`. Without it, only provisioned vehicles are commandable.
    #[arg(long, value_name = "HEX")]
    pub site_secret: Option<String>,
    /// TOML configuration file (flags given on the command line win over it).
    #[arg(long, value_name = "FILE.toml")]
    pub config: Option<PathBuf>,
    /// Where Foxglove's live WebSocket protocol listens (watch only), or `off`. Default
    /// 127.0.0.1:8765, Foxglove's own default; when that port is taken the server starts without
    /// it and says so. An address given here must be free.
    #[arg(long, value_name = "ADDR:PORT|off")]
    pub foxglove: Option<String>,
    /// The work site (JSON: `panels`, `valves`, `vehicle_start`, `depth_m`, as `GET
    /// /api/v1/scene` shows it). It replaces the site kept in the data folder (`DATA/scene.json`,
    /// where valves moved with `PUT /api/v1/scene/valves/{id}` are kept); without it the data
    /// folder's site is used, or the default one.
    #[arg(long, value_name = "FILE.json")]
    pub scene: Option<PathBuf>,
    /// Join the ground network at this zenoh router instead of running the link emulator in this
    /// process (a standalone `occ-server link`, or a ground station's router before a real link).
    #[arg(long, value_name = "ZENOH_ENDPOINT")]
    pub ground_connect: Option<String>,
    /// This OCC's id in a standby pair (with --ground-connect; the pair's secret in
    /// DATA/occ-peer.key, `occ-server pair key`). Without it the OCC is a single OCC, as always.
    #[arg(long, value_name = "ID")]
    pub occ_id: Option<String>,
    /// Start as the standby of the pair (watches, takes over when the active OCC stops answering).
    #[arg(long)]
    pub standby: bool,
}

/// The TOML file: every key optional, unknown keys are an error (a typo must not pass silently).
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FileConfig {
    pub http: Option<String>,
    pub data: Option<PathBuf>,
    pub token: Option<String>,
    pub vehicle_listen: Option<String>,
    pub ground_listen: Option<String>,
    /// false = like --no-agent.
    pub agent: Option<bool>,
    pub vehicles: Option<u32>,
    pub link_profile: Option<String>,
    pub record_telemetry: Option<bool>,
    pub site_secret: Option<String>,
    /// Like --foxglove.
    pub foxglove: Option<String>,
    /// Like --scene.
    pub scene: Option<PathBuf>,
    pub ground_connect: Option<String>,
    pub occ_id: Option<String>,
    pub standby: Option<bool>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct ServerConfig {
    pub http: SocketAddr,
    pub data: PathBuf,
    pub token: Option<String>,
    pub vehicle_listen: String,
    pub ground_listen: String,
    pub agent: bool,
    pub vehicles: u32,
    pub link_profile: String,
    pub record_telemetry: bool,
    pub site_secret: Option<Vec<u8>>,
    pub foxglove: Foxglove,
    /// The site a scenario file gave (`--scene`), parsed and validated.
    pub scene: Option<Scene>,
    /// The ground network's router this OCC joins instead of running the link emulator.
    pub ground_connect: Option<String>,
    /// One of a standby pair.
    pub pair: Option<PairSettings>,
}

/// How this OCC is one of a standby pair (`--occ-id`, `--standby`).
#[derive(Debug, Clone, PartialEq)]
pub struct PairSettings {
    pub occ_id: String,
    pub standby: bool,
}

/// Where Foxglove's live connection listens.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Foxglove {
    Off,
    /// `required`: the address was asked for, so a port in use is an error; the default is not.
    Listen {
        addr: SocketAddr,
        required: bool,
    },
}

#[derive(Debug, Error)]
pub enum ConfigError {
    #[error("cannot read config file {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("config file {path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("--http {0:?} is not ADDR:PORT (e.g. 127.0.0.1:8080)")]
    Http(String),
    #[error("--token must be at least 8 printable ASCII characters without spaces")]
    Token,
    #[error("{flag} {value:?} is not a zenoh endpoint (e.g. tcp/127.0.0.1:7448)")]
    Endpoint { flag: &'static str, value: String },
    #[error("--vehicles must be between 1 and 64, got {0}")]
    Vehicles(u32),
    #[error("--site-secret must be hex of at least 16 bytes")]
    SiteSecret,
    #[error("--link-profile {0:?} is not one of direct, leo, geo, acoustic")]
    Profile(String),
    #[error("--foxglove {0:?} is neither ADDR:PORT (e.g. 127.0.0.1:8765) nor off")]
    Foxglove(String),
    #[error("--scene {path}: {message}")]
    Scene { path: PathBuf, message: String },
    #[error("--occ-id {0:?}: letters, digits, - _ . only, at most 64")]
    OccId(String),
    #[error("--standby needs --occ-id (the standby's id in the pair)")]
    StandbyWithoutId,
    #[error(
        "--occ-id needs --ground-connect: the two OCCs of a pair and the vehicles meet on a \
         router that outlives either OCC (docs/deployment.md, \"A standby OCC\")"
    )]
    PairWithoutRouter,
}

impl ServeArgs {
    /// Merges flags over the config file over defaults and validates the result.
    pub fn resolve(&self) -> Result<ServerConfig, ConfigError> {
        let file = match &self.config {
            Some(path) => read_file(path)?,
            None => FileConfig::default(),
        };
        let http_text = self
            .http
            .clone()
            .or(file.http)
            .unwrap_or_else(|| DEFAULT_HTTP.to_string());
        let http: SocketAddr = http_text
            .parse()
            .map_err(|_| ConfigError::Http(http_text.clone()))?;
        let token = self.token.clone().or(file.token);
        if let Some(t) = &token {
            if t.len() < 8 || !t.bytes().all(|b| b.is_ascii_graphic()) {
                return Err(ConfigError::Token);
            }
        }
        let vehicle_listen = self
            .vehicle_listen
            .clone()
            .or(file.vehicle_listen)
            .unwrap_or_else(|| DEFAULT_VEHICLE_LISTEN.to_string());
        check_endpoint("--vehicle-listen", &vehicle_listen)?;
        let ground_listen = self
            .ground_listen
            .clone()
            .or(file.ground_listen)
            .unwrap_or_else(|| DEFAULT_GROUND_LISTEN.to_string());
        check_endpoint("--ground-listen", &ground_listen)?;
        let vehicles = self.vehicles.or(file.vehicles).unwrap_or(1);
        if !(1..=64).contains(&vehicles) {
            return Err(ConfigError::Vehicles(vehicles));
        }
        let link_profile = self
            .link_profile
            .clone()
            .or(file.link_profile)
            .unwrap_or_else(|| "geo".to_string());
        if !LINK_PROFILES.contains(&link_profile.as_str()) {
            return Err(ConfigError::Profile(link_profile));
        }
        let site_secret = match self.site_secret.clone().or(file.site_secret) {
            Some(h) => Some(
                hex::decode(h.trim())
                    .ok()
                    .filter(|b| b.len() >= 16)
                    .ok_or(ConfigError::SiteSecret)?,
            ),
            None => None,
        };
        let foxglove = match self.foxglove.clone().or(file.foxglove) {
            None => Foxglove::Listen {
                addr: DEFAULT_FOXGLOVE
                    .parse()
                    .map_err(|_| ConfigError::Foxglove(DEFAULT_FOXGLOVE.into()))?,
                required: false,
            },
            Some(v) if v.trim() == "off" => Foxglove::Off,
            Some(v) => Foxglove::Listen {
                addr: v
                    .trim()
                    .parse()
                    .map_err(|_| ConfigError::Foxglove(v.clone()))?,
                required: true,
            },
        };
        let scene = match self.scene.clone().or(file.scene) {
            Some(path) => Some(read_scene(&path)?),
            None => None,
        };
        let ground_connect = self.ground_connect.clone().or(file.ground_connect);
        if let Some(g) = &ground_connect {
            check_endpoint("--ground-connect", g)?;
        }
        let standby = self.standby || file.standby.unwrap_or(false);
        let pair = match self.occ_id.clone().or(file.occ_id) {
            Some(id) if !shared::wire::keys::is_valid_vehicle_id(&id) => {
                return Err(ConfigError::OccId(id))
            }
            Some(_) if ground_connect.is_none() => return Err(ConfigError::PairWithoutRouter),
            Some(occ_id) => Some(PairSettings { occ_id, standby }),
            None if standby => return Err(ConfigError::StandbyWithoutId),
            None => None,
        };
        Ok(ServerConfig {
            ground_connect,
            pair,
            scene,
            foxglove,
            site_secret,
            http,
            data: self
                .data
                .clone()
                .or(file.data)
                .unwrap_or_else(|| PathBuf::from(DEFAULT_DATA)),
            token,
            vehicle_listen,
            ground_listen,
            agent: !self.no_agent && file.agent.unwrap_or(true),
            vehicles,
            link_profile,
            record_telemetry: !self.no_record && file.record_telemetry.unwrap_or(true),
        })
    }
}

/// A scenario file, parsed and validated (the error names what is wrong in it).
pub fn read_scene(path: &Path) -> Result<Scene, ConfigError> {
    let bad = |message: String| ConfigError::Scene {
        path: path.to_path_buf(),
        message,
    };
    let text = std::fs::read_to_string(path).map_err(|e| bad(e.to_string()))?;
    serde_json::from_str(&text).map_err(|e| bad(e.to_string()))
}

fn read_file(path: &Path) -> Result<FileConfig, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    toml::from_str(&text).map_err(|e| ConfigError::Parse {
        path: path.to_path_buf(),
        message: e.message().to_string(),
    })
}

/// A zenoh locator is `<protocol>/<address>`; zenoh itself checks the rest when it listens.
fn check_endpoint(flag: &'static str, value: &str) -> Result<(), ConfigError> {
    let ok = value.split_once('/').is_some_and(|(proto, addr)| {
        !proto.is_empty()
            && proto
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'-')
            && !addr.is_empty()
    });
    if ok {
        Ok(())
    } else {
        Err(ConfigError::Endpoint {
            flag,
            value: value.to_string(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_all_in_one_system() {
        let c = ServeArgs::default().resolve().unwrap();
        assert_eq!(c.http.to_string(), DEFAULT_HTTP);
        assert_eq!(c.vehicle_listen, DEFAULT_VEHICLE_LISTEN);
        assert!(c.agent);
        assert_eq!(c.vehicles, 1);
        assert_eq!(c.link_profile, "geo");
        assert!(c.record_telemetry);
        assert_eq!(
            c.foxglove,
            Foxglove::Listen {
                addr: DEFAULT_FOXGLOVE.parse().unwrap(),
                required: false
            }
        );
    }

    #[test]
    fn foxglove_is_an_address_or_off() {
        let with = |v: &str| {
            ServeArgs {
                foxglove: Some(v.into()),
                ..Default::default()
            }
            .resolve()
        };
        assert_eq!(with("off").unwrap().foxglove, Foxglove::Off);
        assert_eq!(
            with("127.0.0.1:0").unwrap().foxglove,
            Foxglove::Listen {
                addr: "127.0.0.1:0".parse().unwrap(),
                required: true
            }
        );
        let e = with("8765").unwrap_err().to_string();
        assert!(
            e.contains("--foxglove \"8765\"") && e.contains("off"),
            "{e}"
        );
    }

    #[test]
    fn flags_win_over_the_file_and_typos_in_the_file_are_errors() {
        let dir = std::env::temp_dir().join(format!("occ-config-{}", rand::random::<u64>()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("c.toml");
        std::fs::write(
            &file,
            "http = \"127.0.0.1:9000\"\nagent = false\nvehicles = 3\n",
        )
        .unwrap();
        let args = ServeArgs {
            config: Some(file.clone()),
            http: Some("127.0.0.1:0".into()),
            ..Default::default()
        };
        let c = args.resolve().unwrap();
        assert_eq!(c.http.port(), 0);
        assert!(!c.agent);
        assert_eq!(c.vehicles, 3);
        std::fs::write(&file, "htp = \"127.0.0.1:9000\"\n").unwrap();
        let err = ServeArgs {
            config: Some(file),
            ..Default::default()
        }
        .resolve()
        .unwrap_err();
        assert!(err.to_string().contains("htp"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn bad_values_name_the_flag() {
        let bad = [
            ServeArgs {
                http: Some("localhost".into()),
                ..Default::default()
            },
            ServeArgs {
                token: Some("short".into()),
                ..Default::default()
            },
            ServeArgs {
                vehicle_listen: Some("127.0.0.1:7448".into()),
                ..Default::default()
            },
            ServeArgs {
                vehicles: Some(0),
                ..Default::default()
            },
            ServeArgs {
                link_profile: Some("mars".into()),
                ..Default::default()
            },
        ];
        for (args, word) in bad.iter().zip([
            "--http",
            "--token",
            "--vehicle-listen",
            "--vehicles",
            "--link-profile",
        ]) {
            let err = args.resolve().unwrap_err().to_string();
            assert!(err.contains(word), "{err}");
        }
    }

    #[test]
    fn a_pair_needs_an_id_and_a_router() {
        let args = |occ: Option<&str>, standby: bool, connect: Option<&str>| ServeArgs {
            occ_id: occ.map(str::to_string),
            standby,
            ground_connect: connect.map(str::to_string),
            ..Default::default()
        };
        let c = args(Some("occ-b"), true, Some("tcp/127.0.0.1:7449"))
            .resolve()
            .unwrap();
        assert_eq!(
            c.pair,
            Some(PairSettings {
                occ_id: "occ-b".into(),
                standby: true
            })
        );
        assert_eq!(ServeArgs::default().resolve().unwrap().pair, None);
        for (a, word) in [
            (args(None, true, Some("tcp/127.0.0.1:7449")), "--standby"),
            (args(Some("occ-a"), false, None), "--ground-connect"),
            (
                args(Some("occ/a"), false, Some("tcp/127.0.0.1:7449")),
                "--occ-id",
            ),
            (args(Some("occ-a"), false, Some("7449")), "--ground-connect"),
        ] {
            let e = a.resolve().unwrap_err().to_string();
            assert!(e.contains(word), "{e}");
        }
    }

    #[test]
    fn a_scenario_file_is_parsed_and_checked_when_the_flags_are() {
        let dir = std::env::temp_dir().join(format!("occ-config-scene-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("site.json");
        let mut site = Scene::default();
        site.valves.truncate(1);
        std::fs::write(&path, serde_json::to_string(&site).unwrap()).unwrap();
        let args = ServeArgs {
            scene: Some(path.clone()),
            ..Default::default()
        };
        assert_eq!(args.resolve().unwrap().scene, Some(site));
        std::fs::write(&path, "{\"panels\": []}").unwrap();
        let err = args.resolve().unwrap_err().to_string();
        assert!(
            err.starts_with("--scene ") && err.contains("vehicle_start"),
            "{err}"
        );
        let missing = ServeArgs {
            scene: Some(dir.join("missing.json")),
            ..Default::default()
        };
        assert!(missing
            .resolve()
            .unwrap_err()
            .to_string()
            .contains("missing.json"));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
