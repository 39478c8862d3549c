//! The agent: one simulated vehicle on the vehicle zenoh network.
//!
//! [`run_agent`] is the whole process minus argument parsing, so the OCC server can run its bundled
//! vehicle in-process and the end-to-end tests can run it on their own session, through the same
//! code path. The vehicle-side command handling is [`AgentCore`], the same code the latency
//! experiment drives from its simulated clock:
//!
//! - a zenoh subscriber on `rov/<id>/cmd/**` hands every command to a bounded channel with
//!   `try_send` (a full channel drops the message and counts it; the ground retransmits);
//! - the control loop runs on a blocking thread at a fixed step; each tick drains the channel with
//!   `try_recv` into [`AgentCore::step`] and never blocks or awaits;
//! - what the step returns goes out through two bounded channels to publisher tasks: replies on
//!   their own channel (never queued behind video), status and video on the telemetry channel.
//!
//! At real time the loop measures its own tick overruns (a tick that finishes after the moment the
//! next tick is due) and reports them in the [`AgentSummary`].

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{anyhow, Context};
use shared::models::scene::Scene;
use shared::wire::keys;
use shared::wire::protocol::AuthKey;
use tokio::sync::{mpsc, watch};
use zenoh::bytes::Encoding;
use zenoh::sample::Sample;

use crate::camera::{self, CameraConfig};
use crate::config::SimConfig;
use crate::core::{AgentCore, CoreConfig, Message};
use crate::sim::Simulation;
use crate::vehicle_state;

#[derive(Debug, Clone)]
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
    /// Capacity of each channel between the control loop and the zenoh tasks (messages).
    pub channel_capacity: usize,
    /// This vehicle's key: it checks every command and signs every status and reply. There is
    /// no built-in one; `occ-server vehicles add ID` makes it.
    pub key: AuthKey,
    /// Where the highest command sequence number accepted is kept across restarts (written with
    /// temp, fsync, rename whenever it grows). `None`: kept in memory only, so a command captured
    /// before a restart could be replayed once after it.
    pub gate_state: Option<std::path::PathBuf>,
    /// Teleoperation input older than this makes the vehicle hold station (s).
    pub teleop_timeout_s: f64,
    /// Where the vehicle's physical state and its running command are kept across restarts
    /// ([`crate::vehicle_state`]); a start with one resumes from it. `None`: the vehicle starts at
    /// the scene's start pose every time.
    pub vehicle_state: Option<std::path::PathBuf>,
    /// Start at the scene's start pose even when a saved state exists (it is replaced).
    pub fresh: bool,
}

impl AgentConfig {
    /// Defaults for vehicle `id` with its key.
    pub fn new(id: &str, key: AuthKey) -> Self {
        Self {
            id: id.to_string(),
            sim: SimConfig::default(),
            scene: Scene::default(),
            seed: 1,
            status_hz: 20.0,
            camera: Some(CameraConfig::default()),
            rate: 1.0,
            channel_capacity: 64,
            key,
            gate_state: None,
            // ArduSub's pilot-input failsafe fires after 3 s without input.
            teleop_timeout_s: 3.0,
            vehicle_state: None,
            fresh: false,
        }
    }

    pub fn validate(&self) -> anyhow::Result<()> {
        if !keys::is_valid_vehicle_id(&self.id) {
            return Err(anyhow!(
                "vehicle id `{}` is not valid (letters, digits, - _ . only, up to 64)",
                self.id
            ));
        }
        self.sim.validate()?;
        self.scene.validate()?;
        if !(self.status_hz >= 1.0 && self.status_hz <= self.sim.control_hz) {
            return Err(anyhow!(
                "status_hz must be within 1..={} (the control rate), got {}",
                self.sim.control_hz,
                self.status_hz
            ));
        }
        if let Some(c) = &self.camera {
            c.validate()?;
        }
        if !(self.rate.is_finite() && self.rate >= 0.0) {
            return Err(anyhow!(
                "rate must be >= 0 (0 = as fast as possible), got {}",
                self.rate
            ));
        }
        if self.channel_capacity == 0 {
            return Err(anyhow!("channel_capacity must be at least 1"));
        }
        if !(self.teleop_timeout_s.is_finite() && self.teleop_timeout_s > 0.0) {
            return Err(anyhow!(
                "teleop_timeout_s must be > 0, got {}",
                self.teleop_timeout_s
            ));
        }
        Ok(())
    }
}

/// What the control loop hands to the telemetry publisher task.
#[derive(Debug)]
enum Telemetry {
    /// With its [`shared::wire::protocol::DownlinkAuth`] attachment.
    Status(Message),
    /// PNG payload with the frame's metadata as attachment ([`camera::video_frame`]).
    Video(Message),
}

/// How a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AgentSummary {
    pub ticks: u64,
    pub vehicle_time_s: f64,
    pub status_sent: u64,
    pub video_sent: u64,
    pub replies_sent: u64,
    /// Command messages handed to the control loop.
    pub commands_received: u64,
    /// Command messages dropped because the control loop's inbox was full.
    pub commands_dropped: u64,
    /// Outgoing messages dropped because a publisher task was behind (bounded channel full).
    pub dropped: u64,
    /// Real time only (rate > 0): ticks that finished after the next tick was due.
    pub late_ticks: u64,
    /// Real time only: the largest such lateness (s).
    pub max_lateness_s: f64,
    /// Compute time of one tick (core step, simulation, frame rendering): mean and max (s).
    pub mean_tick_s: f64,
    pub max_tick_s: f64,
}

/// Opens a zenoh session for the vehicle network: the given mode (`peer` or `client`), multicast
/// scouting off, one explicit endpoint to connect to, no listener.
pub async fn open_session(mode: &str, connect: &str) -> anyhow::Result<zenoh::Session> {
    let mode = shared::wire::netcfg::SessionMode::parse(mode)?;
    shared::wire::netcfg::validate_endpoint(connect)?;
    let text = shared::wire::netcfg::session_config_json5(mode, &[], &[connect]);
    let cfg = zenoh::Config::from_json5(&text).map_err(|e| anyhow!("zenoh config: {e}"))?;
    zenoh::open(cfg)
        .await
        .map_err(|e| anyhow!("cannot open zenoh session to {connect}: {e}"))
}

/// Runs one vehicle until `shutdown` becomes true: holds `rov/<id>/alive`, takes commands on
/// `rov/<id>/cmd/**`, replies on `rov/<id>/reply`, publishes status on `rov/<id>/status` (JSON) and
/// video on `rov/<id>/video` (PNG, the [`shared::wire::protocol::VideoFrameMeta`] as attachment).
pub async fn run_agent(
    config: AgentConfig,
    session: zenoh::Session,
    shutdown: watch::Receiver<bool>,
) -> anyhow::Result<AgentSummary> {
    config.validate()?;
    let id = config.id.clone();
    let zerr = |what: &'static str| move |e: zenoh::Error| anyhow!("cannot declare {what}: {e}");
    let token = session
        .liveliness()
        .declare_token(keys::alive(&id))
        .await
        .map_err(zerr("liveliness token"))?;
    let status_pub = session
        .declare_publisher(keys::status(&id))
        .encoding(Encoding::APPLICATION_JSON)
        .await
        .map_err(zerr("status publisher"))?;
    let video_pub = session
        .declare_publisher(keys::video(&id))
        .encoding(Encoding::IMAGE_PNG)
        .await
        .map_err(zerr("video publisher"))?;
    let reply_pub = session
        .declare_publisher(keys::reply(&id))
        .encoding(Encoding::APPLICATION_JSON)
        .await
        .map_err(zerr("reply publisher"))?;

    let (cmd_tx, cmd_rx) = std::sync::mpsc::sync_channel::<Message>(config.channel_capacity);
    let inbox_drops = Arc::new(AtomicU64::new(0));
    let drops = inbox_drops.clone();
    let commands = session
        .declare_subscriber(keys::cmd_all(&id))
        .callback(move |sample: Sample| {
            let msg = Message::new(
                sample.key_expr().as_str().to_string(),
                sample.payload().to_bytes().into_owned(),
            );
            if cmd_tx.try_send(msg).is_err() {
                drops.fetch_add(1, Ordering::Relaxed);
            }
        })
        .await
        .map_err(zerr("command subscriber"))?;

    let (reply_tx, mut reply_rx) = mpsc::channel::<Message>(config.channel_capacity);
    let (tele_tx, mut tele_rx) = mpsc::channel::<Telemetry>(config.channel_capacity);
    let control = tokio::task::spawn_blocking(move || {
        control_loop(&config, &cmd_rx, &reply_tx, &tele_tx, &shutdown)
    });

    let replies = async {
        let mut n = 0u64;
        while let Some(m) = reply_rx.recv().await {
            with_attachment(reply_pub.put(m.payload), m.attachment)
                .await
                .map_err(|e| anyhow!("reply put: {e}"))?;
            n += 1;
        }
        anyhow::Ok(n)
    };
    let telemetry = async {
        let mut sent = (0u64, 0u64);
        while let Some(msg) = tele_rx.recv().await {
            match msg {
                Telemetry::Status(m) => {
                    with_attachment(status_pub.put(m.payload), m.attachment)
                        .await
                        .map_err(|e| anyhow!("status put: {e}"))?;
                    sent.0 += 1;
                }
                Telemetry::Video(frame) => {
                    with_attachment(video_pub.put(frame.payload), frame.attachment)
                        .await
                        .map_err(|e| anyhow!("video put: {e}"))?;
                    sent.1 += 1;
                }
            }
        }
        anyhow::Ok(sent)
    };
    let (replies, telemetry) = tokio::join!(replies, telemetry);
    let mut summary = control.await.context("control loop panicked")??;
    summary.replies_sent = replies?;
    (summary.status_sent, summary.video_sent) = telemetry?;
    summary.commands_dropped = inbox_drops.load(Ordering::Relaxed);
    commands
        .undeclare()
        .await
        .map_err(|e| anyhow!("undeclare command subscriber: {e}"))?;
    token
        .undeclare()
        .await
        .map_err(|e| anyhow!("undeclare liveliness token: {e}"))?;
    Ok(summary)
}

fn with_attachment<'a>(
    put: zenoh::pubsub::PublisherPutBuilder<'a>,
    attachment: Option<Vec<u8>>,
) -> zenoh::pubsub::PublisherPutBuilder<'a> {
    match attachment {
        Some(a) => put.attachment(a),
        None => put,
    }
}

fn control_loop(
    config: &AgentConfig,
    commands: &std::sync::mpsc::Receiver<Message>,
    replies: &mpsc::Sender<Message>,
    telemetry: &mpsc::Sender<Telemetry>,
    shutdown: &watch::Receiver<bool>,
) -> anyhow::Result<AgentSummary> {
    let saved = match &config.vehicle_state {
        Some(path) if !config.fresh => vehicle_state::load(path)?,
        _ => None,
    };
    let (sim_config, scene) = (config.sim.clone(), config.scene.clone());
    let mut sim = match &saved {
        Some(s) => Simulation::resume(sim_config, scene, config.seed, &s.physical)?,
        None => Simulation::new(sim_config, scene, config.seed)?,
    };
    let state_writer = config
        .vehicle_state
        .as_deref()
        .map(vehicle_state::StateWriter::start)
        .transpose()?;
    let mut core_config = CoreConfig::new(&config.id, config.key.clone());
    core_config.interrupted = saved.and_then(|s| s.running);
    core_config.downlink_first_seq = crate::gate_state::clock_seq();
    let gate_state = config.gate_state.as_deref();
    if let Some(path) = gate_state {
        core_config.gate_floor = crate::gate_state::load(path)?;
    }
    let gate_writer = match gate_state {
        Some(path) => Some(crate::gate_state::GateWriter::start(
            path,
            core_config.gate_floor.unwrap_or(0),
        )?),
        None => None,
    };
    let mut handed_floor = core_config.gate_floor;
    // Replies held until the high-water mark they need is on disk: (mark, reply).
    let mut held: std::collections::VecDeque<(u64, shared::wire::protocol::Message)> =
        Default::default();
    core_config.status_hz = config.status_hz;
    core_config.video_hz = config.camera.map_or(0.0, |c| c.rate_hz);
    core_config.teleop_timeout_s = config.teleop_timeout_s;
    let mut core = AgentCore::new(core_config);
    let status_key = keys::status(&config.id);
    let mut summary = AgentSummary::default();
    let mut busy_s = 0.0;
    let mut next_save = 0.0;
    let mut saved_running: Option<String> = None;
    let started = Instant::now();
    loop {
        if *shutdown.borrow() {
            break;
        }
        let tick_start = Instant::now();
        // Everything that arrived since the last tick; bounded by the channel's capacity.
        let inbox: Vec<Message> = commands.try_iter().collect();
        summary.commands_received += inbox.len() as u64;
        let out = core.step(&mut sim, inbox);
        if let Some(writer) = &state_writer {
            let running = core.running_command();
            if sim.time() >= next_save || running != saved_running.as_deref() {
                next_save = sim.time() + vehicle_state::SAVE_PERIOD_S;
                saved_running = running.map(str::to_string);
                writer.write(vehicle_state::SavedVehicle {
                    v: vehicle_state::VERSION,
                    t: sim.time(),
                    physical: sim.physical_state(),
                    running: saved_running.clone(),
                });
                core.set_agent_alert(
                    writer
                        .failure()
                        .map(|e| format!("the vehicle's state is not saved: {e}")),
                );
            }
        }
        // The highest accepted sequence number is on disk before the replies of the tick that
        // accepted it leave; the writer thread does the fsync, the replies wait in `held`. (A crash
        // before it is on disk can still let that command be replayed once.)
        let mut needed = 0;
        if let Some(writer) = &gate_writer {
            writer.check()?;
            let highest = core.gate().highest_seq();
            if highest != handed_floor {
                if let Some(h) = highest {
                    writer.write(h)?;
                    needed = h;
                }
                handed_floor = highest;
            }
        }
        for m in out.messages {
            if m.key == status_key {
                if telemetry.try_send(Telemetry::Status(m)).is_err() {
                    summary.dropped += 1;
                }
            } else {
                held.push_back((needed, m));
            }
        }
        let durable = gate_writer.as_ref().map_or(u64::MAX, |w| w.durable());
        while held.front().is_some_and(|(mark, _)| *mark <= durable) {
            if let Some((_, m)) = held.pop_front() {
                if replies.try_send(m).is_err() {
                    summary.dropped += 1;
                }
            }
        }
        if let (Some(meta), Some(cam)) = (out.video, &config.camera) {
            let frame = camera::video_frame(&sim, cam, meta)?;
            if telemetry.try_send(Telemetry::Video(frame)).is_err() {
                summary.dropped += 1;
            }
        }
        let tick_s = tick_start.elapsed().as_secs_f64();
        busy_s += tick_s;
        summary.max_tick_s = summary.max_tick_s.max(tick_s);
        if replies.is_closed() || telemetry.is_closed() {
            break;
        }
        // Pacing happens between ticks, never inside one: sleep until the wall clock has caught up
        // with vehicle time divided by the rate. A tick that ends after that moment has overrun
        // its period (the next tick starts late).
        if config.rate > 0.0 {
            let due = started + Duration::from_secs_f64(sim.time() / config.rate);
            let now = Instant::now();
            if due > now {
                std::thread::sleep(due - now);
            } else {
                let late = (now - due).as_secs_f64();
                // Sub-microsecond lateness is the clock's resolution, not an overrun.
                if late > 1e-6 {
                    summary.late_ticks += 1;
                    summary.max_lateness_s = summary.max_lateness_s.max(late);
                }
            }
        }
    }
    // Stopping: the writer finishes its last write, then what it held may leave.
    let durable = match gate_writer {
        Some(writer) => writer.finish()?,
        None => u64::MAX,
    };
    for (mark, m) in held {
        if mark <= durable && replies.try_send(m).is_err() {
            summary.dropped += 1;
        }
    }
    summary.ticks = sim.ticks();
    summary.vehicle_time_s = sim.time();
    summary.mean_tick_s = if summary.ticks > 0 {
        busy_s / summary.ticks as f64
    } else {
        0.0
    };
    Ok(summary)
}
