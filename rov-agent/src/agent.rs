//! The agent: one simulated vehicle on the vehicle zenoh network.
//!
//! [`run_agent`] is the whole process minus argument parsing, so the OCC server can run its bundled
//! vehicle in-process through the same code path. The control loop runs on a blocking thread at a
//! fixed step; it hands status and video frames to the zenoh task through a bounded channel with
//! `try_send` (a full channel drops the frame and counts it) and never awaits. Commands reach it the
//! same way, through the [`Autopilot`] the caller supplies.

use std::time::{Duration, Instant};

use anyhow::{anyhow, Context};
use serde::{Deserialize, Serialize};
use shared::keys;
use shared::scene::Scene;
use tokio::sync::{mpsc, watch};
use zenoh::bytes::Encoding;

use crate::camera::{self, CameraConfig};
use crate::config::SimConfig;
use crate::sim::{ControlInput, Simulation};

/// Decides the control input of every tick. The agent's default keeps station; the command and
/// skill layer supplies its own (reading its commands from channels with `try_recv`).
pub trait Autopilot: Send {
    fn control(&mut self, sim: &Simulation) -> ControlInput;
}

/// Keeps station at the scene's start pose with the arm and gripper as they are.
#[derive(Debug, Clone, Default)]
pub struct StationKeeper;

impl Autopilot for StationKeeper {
    fn control(&mut self, sim: &Simulation) -> ControlInput {
        ControlInput::hold_at(sim.scene().vehicle_start)
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AgentConfig {
    pub id: String,
    pub sim: SimConfig,
    pub scene: Scene,
    pub seed: u64,
    /// Status messages per second of vehicle time (contracts: 10 or more).
    pub status_hz: f64,
    /// Video stand-in; `None` publishes no video.
    pub camera: Option<CameraConfig>,
    /// Vehicle seconds per wall-clock second: 1 is real time (operators), 0 runs as fast as the CPU
    /// allows (tests).
    pub rate: f64,
    /// Capacity of the channel from the control loop to the zenoh task (messages).
    pub channel_capacity: usize,
}

impl AgentConfig {
    pub fn new(id: &str) -> Self {
        Self {
            id: id.to_string(),
            sim: SimConfig::default(),
            scene: Scene::default(),
            seed: 1,
            status_hz: 20.0,
            camera: Some(CameraConfig::default()),
            rate: 1.0,
            channel_capacity: 64,
        }
    }

    pub fn validate(&self) -> anyhow::Result<()> {
        if !keys::is_valid_vehicle_id(&self.id) {
            return Err(anyhow!("vehicle id `{}` is not valid (letters, digits, - _ . only, up to 64)", self.id));
        }
        self.sim.validate()?;
        self.scene.validate()?;
        if !(self.status_hz >= 1.0 && self.status_hz <= self.sim.control_hz) {
            return Err(anyhow!("status_hz must be within 1..={} (the control rate), got {}", self.sim.control_hz, self.status_hz));
        }
        if let Some(c) = &self.camera {
            c.validate().map_err(|e| anyhow!(e))?;
        }
        if !(self.rate.is_finite() && self.rate >= 0.0) {
            return Err(anyhow!("rate must be >= 0 (0 = as fast as possible), got {}", self.rate));
        }
        if self.channel_capacity == 0 {
            return Err(anyhow!("channel_capacity must be at least 1"));
        }
        Ok(())
    }
}

/// What the control loop hands to the zenoh task.
#[derive(Debug)]
enum Outbound {
    Status(Vec<u8>),
    Video(Vec<u8>),
}

/// How a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AgentSummary {
    pub ticks: u64,
    pub vehicle_time_s: f64,
    pub status_sent: u64,
    pub video_sent: u64,
    /// Messages dropped because the zenoh task was behind (bounded channel full).
    pub dropped: u64,
}

/// Opens a zenoh session for the vehicle network: the given mode (`peer` or `client`), multicast
/// scouting off, one explicit endpoint to connect to, no listener.
pub async fn open_session(mode: &str, connect: &str) -> anyhow::Result<zenoh::Session> {
    if mode != "peer" && mode != "client" {
        return Err(anyhow!("zenoh mode must be `peer` or `client`, got `{mode}`"));
    }
    let mut cfg = zenoh::Config::default();
    let set = |cfg: &mut zenoh::Config, k: &str, v: String| {
        cfg.insert_json5(k, &v).map_err(|e| anyhow!("zenoh config {k} = {v}: {e}"))
    };
    set(&mut cfg, "mode", format!("\"{mode}\""))?;
    set(&mut cfg, "scouting/multicast/enabled", "false".into())?;
    set(&mut cfg, "connect/endpoints", serde_json::to_string(&[connect])?)?;
    if mode == "peer" {
        set(&mut cfg, "listen/endpoints", "[]".into())?;
    }
    zenoh::open(cfg).await.map_err(|e| anyhow!("cannot open zenoh session to {connect}: {e}"))
}

/// Runs one vehicle until `shutdown` becomes true: holds `rov/<id>/alive`, publishes status on
/// `rov/<id>/status` (JSON) and video on `rov/<id>/video` (PNG, encoding on the sample).
pub async fn run_agent(
    config: AgentConfig,
    session: zenoh::Session,
    autopilot: Box<dyn Autopilot>,
    shutdown: watch::Receiver<bool>,
) -> anyhow::Result<AgentSummary> {
    config.validate()?;
    let id = config.id.clone();
    let token = session
        .liveliness()
        .declare_token(keys::alive(&id))
        .await
        .map_err(|e| anyhow!("cannot declare liveliness token: {e}"))?;
    let status_pub = session
        .declare_publisher(keys::status(&id))
        .encoding(Encoding::APPLICATION_JSON)
        .await
        .map_err(|e| anyhow!("cannot declare status publisher: {e}"))?;
    let video_pub = session
        .declare_publisher(keys::video(&id))
        .encoding(Encoding::IMAGE_PNG)
        .await
        .map_err(|e| anyhow!("cannot declare video publisher: {e}"))?;

    let (tx, mut rx) = mpsc::channel::<Outbound>(config.channel_capacity);
    let sim_thread = tokio::task::spawn_blocking(move || control_loop(&config, autopilot, &tx, &shutdown));

    let mut sent = (0u64, 0u64);
    while let Some(msg) = rx.recv().await {
        match msg {
            Outbound::Status(bytes) => {
                status_pub.put(bytes).await.map_err(|e| anyhow!("status put: {e}"))?;
                sent.0 += 1;
            }
            Outbound::Video(bytes) => {
                video_pub.put(bytes).await.map_err(|e| anyhow!("video put: {e}"))?;
                sent.1 += 1;
            }
        }
    }
    let mut summary = sim_thread.await.context("control loop panicked")??;
    summary.status_sent = sent.0;
    summary.video_sent = sent.1;
    token.undeclare().await.map_err(|e| anyhow!("undeclare liveliness token: {e}"))?;
    Ok(summary)
}

fn control_loop(
    config: &AgentConfig,
    mut autopilot: Box<dyn Autopilot>,
    tx: &mpsc::Sender<Outbound>,
    shutdown: &watch::Receiver<bool>,
) -> anyhow::Result<AgentSummary> {
    let mut sim = Simulation::new(config.sim.clone(), config.scene.clone(), config.seed)?;
    let status_period = 1.0 / config.status_hz;
    let video_period = config.camera.map(|c| 1.0 / c.rate_hz);
    let mut next_status = 0.0;
    let mut next_video = 0.0;
    let mut summary = AgentSummary::default();
    let mut seq = 0u64;
    let started = Instant::now();
    loop {
        if *shutdown.borrow() {
            break;
        }
        let input = autopilot.control(&sim);
        sim.tick(&input);
        let t = sim.time();
        if t + 1e-9 >= next_status {
            next_status += status_period;
            seq += 1;
            let mut status = sim.status(&config.id);
            status.seq = seq;
            let bytes = serde_json::to_vec(&status)?;
            if tx.try_send(Outbound::Status(bytes)).is_err() {
                summary.dropped += 1;
            }
        }
        if let (Some(period), Some(cam)) = (video_period, &config.camera) {
            if t + 1e-9 >= next_video {
                next_video += period;
                let png = camera::encode_png(&camera::render(&sim, cam))?;
                if tx.try_send(Outbound::Video(png)).is_err() {
                    summary.dropped += 1;
                }
            }
        }
        if tx.is_closed() {
            break;
        }
        // Pacing happens between ticks, never inside one: sleep until the wall clock has caught up
        // with vehicle time divided by the rate.
        if config.rate > 0.0 {
            let due = started + Duration::from_secs_f64(t / config.rate);
            let now = Instant::now();
            if due > now {
                std::thread::sleep(due - now);
            }
        }
    }
    summary.ticks = sim.ticks();
    summary.vehicle_time_s = sim.time();
    Ok(summary)
}
