//! `rov-agent`: one simulated vehicle on the vehicle zenoh network, or the scripted demonstrator.
//!
//! ```text
//! rov-agent --id rov-1 --connect tcp/127.0.0.1:7448 [--config FILE] [--profile work-class|bluerov2-heavy|FILE]
//!           [--seed N] [--rate 1.0] [--mode peer|client] [--depth 95 | --scene FILE.json] [--status-hz 20]
//!           [--video 160x120] [--video-hz 2] [--no-video] [--current moderate|strong|still] [--current-speed M_S]
//!           (--key-file FILE | --site-secret HEX) [--gate-state FILE] [--teleop-timeout S]
//!           [--vehicle-state FILE] [--fresh]
//! rov-agent demonstrate --count 6 --out demos.json [--seed N] [--profile ...]
//! ```

use std::path::PathBuf;

use anyhow::{anyhow, Context};
use clap::{Parser, Subcommand};
use rov_agent::agent::{open_session, run_agent, AgentConfig};
use rov_agent::camera::CameraConfig;
use rov_agent::config::{load_profile, SimConfig};
use rov_agent::demonstrator::{record_set, OperatorConfig};
use serde::Deserialize;
use shared::models::scene::Scene;
use shared::models::vehicle::CurrentConfig;
use shared::wire::protocol::AuthKey;

#[derive(Parser, Debug)]
#[command(
    name = "rov-agent",
    about = "A simulated intervention ROV on the vehicle zenoh network",
    version
)]
struct Cli {
    /// Vehicle id: every key of the vehicle starts with rov/<id>/.
    #[arg(long)]
    id: Option<String>,
    /// Zenoh endpoint of the vehicle network, e.g. tcp/127.0.0.1:7448.
    #[arg(long)]
    connect: Option<String>,
    /// TOML config file (fields as the flags); flags override it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Vehicle profile: a built-in name or a path to a profile TOML file.
    #[arg(long)]
    profile: Option<String>,
    #[arg(long)]
    seed: Option<u64>,
    /// Vehicle seconds per wall-clock second (1 = real time, 0 = as fast as possible).
    #[arg(long)]
    rate: Option<f64>,
    /// Zenoh mode: peer or client.
    #[arg(long)]
    mode: Option<String>,
    /// Working depth (m) of the default site.
    #[arg(long)]
    depth: Option<f64>,
    /// The work site to simulate (JSON, as the OCC's `GET /api/v1/scene` shows it; its depth is
    /// the site's own, so not with --depth).
    #[arg(long, value_name = "FILE.json")]
    scene: Option<PathBuf>,
    #[arg(long)]
    status_hz: Option<f64>,
    /// Video size WIDTHxHEIGHT.
    #[arg(long)]
    video: Option<String>,
    #[arg(long)]
    video_hz: Option<f64>,
    #[arg(long)]
    no_video: bool,
    /// The current: moderate (0.25 m/s, the default), strong (0.5 m/s, more variation) or still,
    /// in place of a config file's `[current]`; --current-speed then sets its mean speed.
    #[arg(long)]
    current: Option<String>,
    /// Mean current speed (m/s).
    #[arg(long)]
    current_speed: Option<f64>,
    /// This vehicle's key, as `occ-server vehicles add ID` writes it (hex). It checks every
    /// command and signs every status and reply.
    #[arg(long)]
    key_file: Option<PathBuf>,
    /// Instead of a key file: the OCC's site secret (hex, as given to `occ-server --site-secret`);
    /// the vehicle's key is derived from it and the id.
    #[arg(long)]
    site_secret: Option<String>,
    /// Where the highest accepted command sequence number is kept across restarts (default: the
    /// key file's path with `.gate` appended; with --site-secret, none: memory only).
    #[arg(long)]
    gate_state: Option<PathBuf>,
    /// Seconds without teleoperation input before the vehicle holds station.
    #[arg(long)]
    teleop_timeout: Option<f64>,
    /// Where the vehicle's pose, arm, gripper and running command are kept across restarts; a
    /// start finds the vehicle there (default: the key file's path with `.vehicle` appended; with
    /// --site-secret, none: every start is at the scene's start pose).
    #[arg(long)]
    vehicle_state: Option<PathBuf>,
    /// Start at the scene's start pose, replacing a saved vehicle state.
    #[arg(long)]
    fresh: bool,
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Record valve-grip demonstrations with the scripted operator (contracts' JSON format).
    Demonstrate {
        #[arg(long, default_value_t = 6)]
        count: usize,
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        #[arg(long, default_value = "work-class")]
        profile: String,
    },
}

/// The config file: every field optional, flags win.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileConfig {
    id: Option<String>,
    connect: Option<String>,
    profile: Option<String>,
    seed: Option<u64>,
    rate: Option<f64>,
    mode: Option<String>,
    depth_m: Option<f64>,
    scene: Option<PathBuf>,
    status_hz: Option<f64>,
    camera: Option<CameraConfig>,
    video: Option<bool>,
    current: Option<CurrentConfig>,
    control_hz: Option<f64>,
    substeps: Option<u32>,
    key_file: Option<PathBuf>,
    site_secret: Option<String>,
    gate_state: Option<PathBuf>,
    teleop_timeout_s: Option<f64>,
    vehicle_state: Option<PathBuf>,
}

/// The vehicle's key from a key file or a site secret; there is no built-in one.
fn credentials(
    id: &str,
    key_file: Option<PathBuf>,
    site_secret: Option<String>,
) -> anyhow::Result<(AuthKey, Option<PathBuf>)> {
    match (key_file, site_secret) {
        (Some(_), Some(_)) => Err(anyhow!("give --key-file or --site-secret, not both")),
        (Some(path), None) => {
            let text = std::fs::read_to_string(&path)
                .with_context(|| format!("cannot read the key file {}", path.display()))?;
            let key = AuthKey::from_hex(&text)
                .with_context(|| format!("key file {}", path.display()))?;
            Ok((key, Some(path)))
        }
        (None, Some(secret)) => {
            let bytes = hex::decode(secret.trim())
                .map_err(|_| anyhow!("--site-secret must be hex (as given to occ-server)"))?;
            let key = AuthKey::derive(&bytes, id).context("--site-secret")?;
            Ok((key, None))
        }
        (None, None) => Err(anyhow!(
            "no credentials for vehicle {id}: run `occ-server vehicles add {id}` on the OCC and              start the vehicle with the command it prints (--key-file), or give the OCC's              --site-secret HEX"
        )),
    }
}

fn parse_size(s: &str) -> anyhow::Result<(u32, u32)> {
    let (w, h) = s
        .split_once('x')
        .ok_or_else(|| anyhow!("--video must be WIDTHxHEIGHT, got `{s}`"))?;
    Ok((
        w.parse().context("--video width")?,
        h.parse().context("--video height")?,
    ))
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .init();
    let cli = Cli::parse();
    if let Some(Command::Demonstrate {
        count,
        out,
        seed,
        profile,
    }) = &cli.command
    {
        let sim = SimConfig::with_profile(load_profile(profile)?);
        let (set, recs) = record_set(
            &sim,
            &Scene::default(),
            *count,
            *seed,
            &OperatorConfig::default(),
        )?;
        for (i, r) in recs.iter().enumerate() {
            eprintln!(
                "demonstration {i}: {:.1} s, {} samples, grasped {}, final distance {:.4} m, base sway up to {:.3} m, {} re-clutches",
                r.trajectory.duration(),
                r.trajectory.len(),
                r.grasped,
                r.final_distance_m,
                r.max_base_sway_m,
                r.clutches
            );
        }
        let tmp = out.with_extension("json.tmp");
        std::fs::write(&tmp, serde_json::to_vec(&set)?)
            .with_context(|| format!("writing {}", tmp.display()))?;
        std::fs::rename(&tmp, out).with_context(|| format!("writing {}", out.display()))?;
        return Ok(());
    }

    let file: FileConfig = match &cli.config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading config {}", path.display()))?;
            toml::from_str(&text)
                .with_context(|| format!("config {} is not valid", path.display()))?
        }
        None => FileConfig::default(),
    };
    let id = cli
        .id
        .or(file.id)
        .ok_or_else(|| anyhow!("--id is required"))?;
    let connect = cli
        .connect
        .or(file.connect)
        .ok_or_else(|| anyhow!("--connect is required"))?;
    let profile = load_profile(
        cli.profile
            .or(file.profile)
            .as_deref()
            .unwrap_or("work-class"),
    )?;
    let mut sim = SimConfig::with_profile(profile);
    if let Some(c) = file.current {
        sim.current = c;
    }
    if let Some(name) = &cli.current {
        sim.current = CurrentConfig::named(name)?;
    }
    if let Some(s) = cli.current_speed {
        sim.current.speed = s;
    }
    if let Some(hz) = file.control_hz {
        sim.control_hz = hz;
    }
    if let Some(n) = file.substeps {
        sim.substeps = n;
    }
    let (key, key_path) = credentials(
        &id,
        cli.key_file.or(file.key_file),
        cli.site_secret.or(file.site_secret),
    )?;
    let mut config = AgentConfig::new(&id, key);
    let beside_key = |suffix: &str| {
        key_path.as_ref().map(|p| {
            let mut name = p.clone().into_os_string();
            name.push(suffix);
            PathBuf::from(name)
        })
    };
    config.gate_state = cli
        .gate_state
        .or(file.gate_state)
        .or_else(|| beside_key(".gate"));
    config.vehicle_state = cli
        .vehicle_state
        .or(file.vehicle_state)
        .or_else(|| beside_key(".vehicle"));
    config.fresh = cli.fresh;
    config.sim = sim;
    let depth = cli.depth.or(file.depth_m);
    config.scene = match (cli.scene.or(file.scene), depth) {
        (Some(_), Some(_)) => {
            return Err(anyhow!(
                "--scene and --depth both given: a site file sets its own depth"
            ))
        }
        (Some(path), None) => {
            let text = std::fs::read_to_string(&path)
                .with_context(|| format!("cannot read the site file {}", path.display()))?;
            serde_json::from_str(&text)
                .with_context(|| format!("the site file {} does not load", path.display()))?
        }
        (None, depth) => Scene::at_depth(depth.unwrap_or(shared::models::scene::DEFAULT_DEPTH_M)),
    };
    config.seed = cli.seed.or(file.seed).unwrap_or(1);
    config.rate = cli.rate.or(file.rate).unwrap_or(1.0);
    config.status_hz = cli.status_hz.or(file.status_hz).unwrap_or(20.0);
    let mut camera = file.camera.unwrap_or_default();
    if let Some(size) = &cli.video {
        (camera.width, camera.height) = parse_size(size)?;
    }
    if let Some(hz) = cli.video_hz {
        camera.rate_hz = hz;
    }
    if let Some(t) = cli.teleop_timeout.or(file.teleop_timeout_s) {
        config.teleop_timeout_s = t;
    }
    config.camera = if cli.no_video || file.video == Some(false) {
        None
    } else {
        Some(camera)
    };
    config.validate()?;

    let mode = cli.mode.or(file.mode).unwrap_or_else(|| "peer".to_string());
    let session = open_session(&mode, &connect).await?;
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    tokio::spawn(async move {
        let _ = tokio::signal::ctrl_c().await;
        let _ = stop_tx.send(true);
    });
    let kept = |path: &Option<PathBuf>| {
        path.as_ref()
            .map_or_else(|| "memory only".to_string(), |p| p.display().to_string())
    };
    eprintln!(
        "rov-agent {id}: joined {connect} ({mode}), profile {}; accepted command numbers kept in {}; \
         the vehicle's state kept in {}{}",
        config.sim.profile.name,
        kept(&config.gate_state),
        kept(&config.vehicle_state),
        if config.fresh { " (started fresh)" } else { "" }
    );
    let summary = run_agent(config, session.clone(), stop_rx).await?;
    eprintln!(
        "rov-agent {id}: stopped after {:.1} s vehicle time, {} ticks: {} status, {} video, {} replies sent, {} commands received ({} dropped at the inbox), {} outgoing dropped; tick compute mean {:.2} ms, max {:.2} ms; {} late ticks (max lateness {:.2} ms)",
        summary.vehicle_time_s,
        summary.ticks,
        summary.status_sent,
        summary.video_sent,
        summary.replies_sent,
        summary.commands_received,
        summary.commands_dropped,
        summary.dropped,
        summary.mean_tick_s * 1e3,
        summary.max_tick_s * 1e3,
        summary.late_ticks,
        summary.max_lateness_s * 1e3
    );
    session
        .close()
        .await
        .map_err(|e| anyhow!("closing zenoh session: {e}"))?;
    Ok(())
}
