//! The ground side of the protocol, on the ground-side zenoh network.
//!
//! [`Ground`] signs and sends commands (retransmitting each until the vehicle acknowledges it),
//! tracks every command's state from the vehicle's replies and status, uploads a skill to a vehicle
//! once before the first execution that needs it, and keeps the list of vehicles seen (liveliness)
//! with their latest status. Everything it learns is also pushed as a [`GroundEvent`] on a broadcast
//! channel, which the HTTP/WebSocket layer forwards to browsers.
//!
//! Inside: zenoh subscriber callbacks update the state under a short mutex and never publish; every
//! outgoing command goes through one sender task, which assigns sequence numbers and signs, so the
//! order on the wire is the order of the calls. A timer task retransmits (the shared
//! [`CommandTracker`] decides when) and watches for vehicles whose status stopped.

use shared::keys::{self, KeyKind};
use shared::pose::Pose;
use shared::protocol::{
    decode, AuthKey, Command, CommandTracker, GripperCommand, Mode, Reply, RetransmitPolicy, SignedCommand,
    Status, TeleopTarget, Tolerance, TrackedCommand, VideoFrameMeta,
};
use shared::protocol::{skill_sha256, CommandState};
use std::collections::{BTreeMap, HashMap};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};
use thiserror::Error;
use tokio::sync::{broadcast, mpsc, Notify};
use zenoh::pubsub::Subscriber;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::{Sample, SampleKind};
use zenoh::Session;

#[derive(Debug, Error, PartialEq)]
pub enum GroundError {
    #[error("no command key configured for vehicle {0}")]
    NoKey(String),
    #[error("invalid vehicle id `{0}`")]
    BadVehicle(String),
    #[error("unknown skill {0} (register or upload it first)")]
    UnknownSkill(String),
    #[error("invalid target pose: {0}")]
    BadTarget(String),
    #[error("invalid teleoperation input: {0}")]
    BadTeleop(String),
    #[error("the ground side has stopped")]
    Stopped,
    #[error("zenoh: {0}")]
    Zenoh(String),
}

/// Where the command keys come from.
#[derive(Clone, Default)]
pub struct KeyStore {
    /// Keys configured per vehicle.
    pub vehicles: HashMap<String, AuthKey>,
    /// A site secret from which the key of any other vehicle is derived ([`AuthKey::derive`]).
    pub site_secret: Option<Vec<u8>>,
}

impl std::fmt::Debug for KeyStore {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("KeyStore")
            .field("vehicles", &self.vehicles.keys().collect::<Vec<_>>())
            .field("site_secret", &self.site_secret.as_ref().map(|_| "<set>"))
            .finish()
    }
}

impl KeyStore {
    pub fn key_for(&self, vehicle: &str) -> Option<AuthKey> {
        if let Some(k) = self.vehicles.get(vehicle) {
            return Some(k.clone());
        }
        self.site_secret.as_ref().and_then(|s| AuthKey::derive(s, vehicle).ok())
    }
}

#[derive(Debug, Clone)]
pub struct GroundConfig {
    pub keys: KeyStore,
    pub retransmit: RetransmitPolicy,
    /// First sequence number. `None` = microseconds since the Unix epoch, so a restarted OCC keeps
    /// numbering above what the vehicle saw before.
    pub first_seq: Option<u64>,
    /// Capacity of the event channel (slow receivers miss the oldest events, never block us).
    pub event_capacity: usize,
    /// Alert when a live vehicle's status has not arrived for this long, seconds.
    pub status_timeout_s: f64,
}

impl Default for GroundConfig {
    fn default() -> Self {
        Self {
            keys: KeyStore::default(),
            retransmit: RetransmitPolicy::default(),
            first_seq: None,
            event_capacity: 1024,
            status_timeout_s: 3.0,
        }
    }
}

/// A vehicle as the ground sees it (`GET /api/v1/vehicles`).
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleInfo {
    pub id: String,
    /// Holds its liveliness token (as mirrored across the link).
    pub alive: bool,
    /// Ground time of the last status or liveliness change, seconds.
    pub last_seen_s: Option<f64>,
    pub status: Option<Status>,
    /// The latest status exactly as received (other vehicles may send more fields than we know).
    pub raw_status: Option<serde_json::Value>,
    /// Ground time the latest status arrived.
    pub status_received_s: Option<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum AlertLevel {
    Warning,
    Error,
}

/// What the ground learns, as it learns it.
#[derive(Debug, Clone)]
pub enum GroundEvent {
    Status { vehicle: String, status: Box<Status>, raw: Arc<serde_json::Value>, received_s: f64 },
    Video { vehicle: String, encoding: String, meta: Option<VideoFrameMeta>, data: Arc<Vec<u8>>, received_s: f64 },
    Command(TrackedCommand),
    Vehicle { vehicle: String, alive: bool },
    Alert { vehicle: Option<String>, level: AlertLevel, message: String },
}

/// "Execute skill at target".
#[derive(Debug, Clone, PartialEq)]
pub struct ExecuteRequest {
    pub skill_id: String,
    /// World frame.
    pub target: Pose,
    pub tolerance: Tolerance,
    pub deadline_s: f64,
}

/// Master-device input (see [`Command::Teleop`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TeleopInput {
    pub master: [f64; 3],
    pub master_orientation: [f64; 4],
    pub target: TeleopTarget,
    pub gripper: Option<GripperCommand>,
    pub deadman: bool,
}

#[derive(Debug, Clone, PartialEq)]
enum UploadState {
    InFlight(String),
    Cached,
}

struct Outgoing {
    vehicle: String,
    command_id: String,
    command: Arc<Command>,
}

#[derive(Default)]
struct VehicleState {
    info: Option<VehicleInfo>,
    stale_alerted: bool,
    rejected_seen: u64,
    alerts_seen: Vec<String>,
}

struct State {
    tracker: CommandTracker,
    vehicles: BTreeMap<String, VehicleState>,
    /// Skills known to the ground: id -> (sha256, document).
    skills: HashMap<String, (String, Arc<serde_json::Value>)>,
    /// Per (vehicle, skill id, sha256): where its upload stands.
    uploads: HashMap<(String, String, String), UploadState>,
    /// Executions waiting for an upload command to succeed: upload id -> execute ids.
    waiting: HashMap<String, Vec<String>>,
    /// The command of every tracked id, to retransmit it.
    commands: HashMap<String, (String, Arc<Command>)>,
    next_command: u64,
}

struct Inner {
    session: Session,
    config: GroundConfig,
    state: Mutex<State>,
    events: broadcast::Sender<GroundEvent>,
    outbox: mpsc::UnboundedSender<Outgoing>,
    timer: Notify,
    epoch: Instant,
    /// Distinguishes this OCC run's command ids from an earlier run's.
    run_id: u64,
}

impl Inner {
    fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn now(&self) -> f64 {
        self.epoch.elapsed().as_secs_f64()
    }

    fn emit(&self, e: GroundEvent) {
        // No receiver is fine: nobody watches.
        let _ = self.events.send(e);
    }

    fn alert(&self, vehicle: Option<&str>, level: AlertLevel, message: String) {
        tracing::warn!(vehicle, %message, "ground alert");
        self.emit(GroundEvent::Alert { vehicle: vehicle.map(str::to_string), level, message });
    }
}

/// The ground side. Cheap to clone; every clone is the same ground.
#[derive(Clone)]
pub struct Ground {
    inner: Arc<Inner>,
    _subscribers: Arc<Vec<Subscriber<()>>>,
}

impl Ground {
    /// Starts the ground side on `session` (a session of the ground-side network).
    pub async fn start(session: Session, config: GroundConfig) -> Result<Ground, GroundError> {
        let first_seq = config.first_seq.unwrap_or_else(|| {
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_micros() as u64)
                .unwrap_or(1)
        });
        let (events, _) = broadcast::channel(config.event_capacity.max(16));
        let (outbox, outbox_rx) = mpsc::unbounded_channel();
        let inner = Arc::new(Inner {
            session: session.clone(),
            state: Mutex::new(State {
                tracker: CommandTracker::new(config.retransmit),
                vehicles: BTreeMap::new(),
                skills: HashMap::new(),
                uploads: HashMap::new(),
                waiting: HashMap::new(),
                commands: HashMap::new(),
                next_command: 1,
            }),
            config,
            events,
            outbox,
            timer: Notify::new(),
            epoch: Instant::now(),
            run_id: first_seq,
        });
        let zerr = |e: zenoh::Error| GroundError::Zenoh(e.to_string());
        let mut subscribers = Vec::new();
        for key in [keys::ALL_STATUS, keys::ALL_REPLY, keys::ALL_VIDEO] {
            let weak = Arc::downgrade(&inner);
            let sub = session
                .declare_subscriber(key)
                .callback(move |sample: Sample| {
                    if let Some(inner) = weak.upgrade() {
                        on_sample(&inner, &sample);
                    }
                })
                .await
                .map_err(zerr)?;
            subscribers.push(sub);
        }
        let weak = Arc::downgrade(&inner);
        let alive = session
            .liveliness()
            .declare_subscriber(keys::ALL_ALIVE)
            .history(true)
            .callback(move |sample: Sample| {
                if let Some(inner) = weak.upgrade() {
                    on_alive(&inner, &sample);
                }
            })
            .await
            .map_err(zerr)?;
        subscribers.push(alive);
        tokio::spawn(sender_task(Arc::downgrade(&inner), outbox_rx, first_seq));
        tokio::spawn(timer_task(Arc::downgrade(&inner)));
        Ok(Ground { inner, _subscribers: Arc::new(subscribers) })
    }

    /// Receives every event from now on.
    pub fn subscribe(&self) -> broadcast::Receiver<GroundEvent> {
        self.inner.events.subscribe()
    }

    /// Ground time, seconds since start (the time base of every `*_s` field).
    pub fn now_s(&self) -> f64 {
        self.inner.now()
    }

    /// Makes a skill known to the ground so that `execute` can upload it when a vehicle lacks it.
    /// Returns its content hash.
    pub fn register_skill(&self, skill_id: &str, skill: serde_json::Value) -> String {
        let sha = skill_sha256(&skill);
        self.inner.lock().skills.insert(skill_id.to_string(), (sha.clone(), Arc::new(skill)));
        sha
    }

    /// Uploads a skill to a vehicle now (and registers it). Returns the upload's command id.
    pub fn upload_skill(&self, vehicle: &str, skill_id: &str, skill: serde_json::Value) -> Result<String, GroundError> {
        self.check_vehicle(vehicle)?;
        let sha = self.register_skill(skill_id, skill);
        let mut st = self.inner.lock();
        Ok(self.start_upload(&mut st, vehicle, skill_id, &sha))
    }

    fn start_upload(&self, st: &mut State, vehicle: &str, skill_id: &str, sha: &str) -> String {
        let skill = st.skills.get(skill_id).map(|(_, s)| (**s).clone()).unwrap_or(serde_json::Value::Null);
        let command = Command::UploadSkill { skill_id: skill_id.to_string(), sha256: sha.to_string(), skill };
        let id = self.send(st, vehicle, command, Some(skill_id), true);
        st.uploads.insert((vehicle.to_string(), skill_id.to_string(), sha.to_string()), UploadState::InFlight(id.clone()));
        id
    }

    /// "Execute learned skill at target". Uploads the skill first when this vehicle does not have
    /// this version yet; the execution is sent once the vehicle confirms the upload.
    pub fn execute(&self, vehicle: &str, request: ExecuteRequest) -> Result<String, GroundError> {
        self.check_vehicle(vehicle)?;
        if !request.target.is_valid() {
            return Err(GroundError::BadTarget("position and orientation must be finite, orientation non-zero".into()));
        }
        if !(request.deadline_s.is_finite() && request.deadline_s > 0.0) {
            return Err(GroundError::BadTarget(format!("deadline must be > 0 s, got {}", request.deadline_s)));
        }
        let mut st = self.inner.lock();
        let sha = st
            .skills
            .get(&request.skill_id)
            .map(|(sha, _)| sha.clone())
            .ok_or_else(|| GroundError::UnknownSkill(request.skill_id.clone()))?;
        let command = Command::Execute {
            skill_id: request.skill_id.clone(),
            sha256: sha.clone(),
            target: request.target,
            tolerance: request.tolerance,
            deadline_s: request.deadline_s,
        };
        let upload_key = (vehicle.to_string(), request.skill_id.clone(), sha.clone());
        let upload = match st.uploads.get(&upload_key).cloned() {
            Some(UploadState::Cached) => None,
            Some(UploadState::InFlight(id)) => Some(id),
            None => Some(self.start_upload(&mut st, vehicle, &request.skill_id, &sha)),
        };
        match upload {
            None => Ok(self.send(&mut st, vehicle, command, Some(&request.skill_id), true)),
            Some(upload_id) => {
                let id = self.send(&mut st, vehicle, command, Some(&request.skill_id), false);
                st.waiting.entry(upload_id).or_default().push(id.clone());
                Ok(id)
            }
        }
    }

    /// Aborts the running skill (or only `command_id`, if that is what runs).
    pub fn abort(&self, vehicle: &str, command_id: Option<&str>) -> Result<String, GroundError> {
        self.check_vehicle(vehicle)?;
        let mut st = self.inner.lock();
        let command = Command::Abort { command_id: command_id.map(str::to_string) };
        Ok(self.send(&mut st, vehicle, command, None, true))
    }

    pub fn set_mode(&self, vehicle: &str, mode: Mode) -> Result<String, GroundError> {
        self.check_vehicle(vehicle)?;
        let mut st = self.inner.lock();
        Ok(self.send(&mut st, vehicle, Command::SetMode { mode }, None, true))
    }

    /// Sends one teleoperation sample (not tracked, not retransmitted: the next one replaces it).
    pub fn send_teleop(&self, vehicle: &str, input: TeleopInput) -> Result<(), GroundError> {
        self.check_vehicle(vehicle)?;
        let finite = input.master.iter().chain(input.master_orientation.iter()).all(|v| v.is_finite());
        let norm2: f64 = input.master_orientation.iter().map(|v| v * v).sum();
        if !finite || norm2 < 1e-12 {
            return Err(GroundError::BadTeleop("master position/orientation must be finite, orientation non-zero".into()));
        }
        let command = Command::Teleop {
            master: input.master,
            master_orientation: input.master_orientation,
            target: input.target,
            gripper: input.gripper,
            deadman: input.deadman,
        };
        let mut st = self.inner.lock();
        self.send(&mut st, vehicle, command, None, true);
        Ok(())
    }

    pub fn command(&self, command_id: &str) -> Option<TrackedCommand> {
        self.inner.lock().tracker.get(command_id).cloned()
    }

    /// Every command, newest first.
    pub fn commands(&self) -> Vec<TrackedCommand> {
        self.inner.lock().tracker.list()
    }

    /// Every vehicle seen (liveliness or status), by id.
    pub fn vehicles(&self) -> Vec<VehicleInfo> {
        self.inner.lock().vehicles.values().filter_map(|v| v.info.clone()).collect()
    }

    pub fn vehicle(&self, id: &str) -> Option<VehicleInfo> {
        self.inner.lock().vehicles.get(id).and_then(|v| v.info.clone())
    }

    /// The smoothed command round trip measured so far, seconds.
    pub fn round_trip_s(&self) -> Option<f64> {
        self.inner.lock().tracker.srtt()
    }

    fn check_vehicle(&self, vehicle: &str) -> Result<(), GroundError> {
        if !keys::is_valid_vehicle_id(vehicle) {
            return Err(GroundError::BadVehicle(vehicle.to_string()));
        }
        if self.inner.config.keys.key_for(vehicle).is_none() {
            return Err(GroundError::NoKey(vehicle.to_string()));
        }
        Ok(())
    }

    /// Assigns an id, tracks it (tracked kinds), and queues it for sending unless deferred.
    fn send(&self, st: &mut State, vehicle: &str, command: Command, skill: Option<&str>, transmit_now: bool) -> String {
        let id = format!("c{:x}-{}", self.inner.run_id, st.next_command);
        st.next_command += 1;
        let command = Arc::new(command);
        let now = self.inner.now();
        if command.is_tracked() {
            st.tracker.track(now, &id, vehicle, command.kind(), skill, transmit_now);
            st.commands.insert(id.clone(), (vehicle.to_string(), command.clone()));
            if let Some(c) = st.tracker.get(&id) {
                self.inner.emit(GroundEvent::Command(c.clone()));
            }
            self.inner.timer.notify_one();
        }
        if transmit_now {
            let _ = self.inner.outbox.send(Outgoing { vehicle: vehicle.to_string(), command_id: id.clone(), command });
        }
        id
    }
}

/// Signs and publishes commands in call order.
async fn sender_task(weak: std::sync::Weak<Inner>, mut rx: mpsc::UnboundedReceiver<Outgoing>, first_seq: u64) {
    let mut seq = first_seq;
    while let Some(out) = rx.recv().await {
        let Some(inner) = weak.upgrade() else { return };
        let Some(key) = inner.config.keys.key_for(&out.vehicle) else { continue };
        let msg = SignedCommand::sign(&key, &out.vehicle, &out.command_id, seq, (*out.command).clone());
        seq += 1;
        let key_expr = keys::cmd(&out.vehicle, out.command.kind());
        let teleop = !out.command.is_tracked();
        // Commands block rather than vanish in a local queue; teleop samples may drop (the next
        // one replaces them). Both go ahead of bulk traffic.
        let put = inner
            .session
            .put(key_expr, msg.to_bytes())
            .encoding(zenoh::bytes::Encoding::APPLICATION_JSON)
            .priority(if teleop { Priority::RealTime } else { Priority::InteractiveHigh })
            .congestion_control(if teleop { CongestionControl::Drop } else { CongestionControl::Block })
            .express(true);
        if let Err(e) = put.await {
            inner.alert(Some(&out.vehicle), AlertLevel::Error, format!("could not send {} command: {e}", out.command.kind()));
        }
    }
}

/// Retransmits what is due and watches status freshness.
async fn timer_task(weak: std::sync::Weak<Inner>) {
    loop {
        let Some(inner) = weak.upgrade() else { return };
        let now = inner.now();
        let (resend, gave_up, deadline) = {
            let mut st = inner.lock();
            let (ids, gave_up) = st.tracker.due(now);
            let resend: Vec<Outgoing> = ids
                .into_iter()
                .filter_map(|id| {
                    st.commands.get(&id).map(|(v, c)| Outgoing { vehicle: v.clone(), command_id: id.clone(), command: c.clone() })
                })
                .collect();
            let mut gave_up_msgs = Vec::new();
            for c in &gave_up {
                gave_up_msgs.push(c.clone());
                fail_waiting(&inner, &mut st, c);
            }
            check_staleness(&inner, &mut st, now);
            (resend, gave_up_msgs, st.tracker.next_deadline())
        };
        for out in resend {
            let _ = inner.outbox.send(out);
        }
        for c in gave_up {
            inner.alert(Some(&c.vehicle), AlertLevel::Warning, c.reason.clone().unwrap_or_default());
            inner.emit(GroundEvent::Command(c));
        }
        // Wake for the next retransmission, a new command, or the 0.5 s freshness check.
        let check = Duration::from_millis(500);
        let wait = deadline.map_or(check, |d| Duration::from_secs_f64((d - inner.now()).clamp(0.0, 0.5)));
        let notified = inner.timer.notified();
        tokio::select! {
            _ = tokio::time::sleep(wait) => {}
            _ = notified => {}
        }
    }
}

fn check_staleness(inner: &Inner, st: &mut State, now: f64) {
    for (id, v) in st.vehicles.iter_mut() {
        let Some(info) = &v.info else { continue };
        let Some(t) = info.status_received_s else { continue };
        if info.alive && !v.stale_alerted && now - t > inner.config.status_timeout_s {
            v.stale_alerted = true;
            inner.alert(Some(id), AlertLevel::Warning, format!("no status from {id} for {:.1} s", now - t));
        }
    }
}

/// Executions waiting for an upload that failed fail too.
fn fail_waiting(inner: &Inner, st: &mut State, upload: &TrackedCommand) {
    st.uploads.retain(|_, u| *u != UploadState::InFlight(upload.command_id.clone()));
    let now = inner.now();
    for id in st.waiting.remove(&upload.command_id).unwrap_or_default() {
        let reason = format!("skill upload failed: {}", upload.reason.clone().unwrap_or_else(|| "no reason given".into()));
        if let Some(c) = st.tracker.fail(now, &id, &reason) {
            inner.emit(GroundEvent::Command(c));
        }
    }
}

/// An upload's state changed: release or fail the executions waiting for it.
fn on_upload_update(inner: &Inner, st: &mut State, c: &TrackedCommand) {
    match c.state {
        CommandState::Succeeded => {
            for u in st.uploads.values_mut() {
                if *u == UploadState::InFlight(c.command_id.clone()) {
                    *u = UploadState::Cached;
                }
            }
            let now = inner.now();
            for id in st.waiting.remove(&c.command_id).unwrap_or_default() {
                st.tracker.release(now, &id);
                if let Some((vehicle, command)) = st.commands.get(&id) {
                    let _ = inner.outbox.send(Outgoing { vehicle: vehicle.clone(), command_id: id.clone(), command: command.clone() });
                }
            }
            inner.timer.notify_one();
        }
        CommandState::Failed | CommandState::Aborted => fail_waiting(inner, st, c),
        _ => {}
    }
}

fn apply_update(inner: &Inner, st: &mut State, update: Option<TrackedCommand>) {
    if let Some(c) = update {
        if c.kind == "upload_skill" {
            on_upload_update(inner, st, &c);
        }
        inner.emit(GroundEvent::Command(c));
    }
}

fn on_sample(inner: &Inner, sample: &Sample) {
    if sample.kind() != SampleKind::Put {
        return;
    }
    let key = sample.key_expr().as_str();
    let Some((vehicle, kind)) = keys::parse(key) else { return };
    let now = inner.now();
    let bytes = sample.payload().to_bytes();
    match kind {
        KeyKind::Status => on_status(inner, vehicle, &bytes, now),
        KeyKind::Reply => match decode::<Reply>(&bytes) {
            Ok(reply) if reply.vehicle == vehicle => {
                let mut st = inner.lock();
                let update = st.tracker.on_reply(now, &reply);
                apply_update(inner, &mut st, update);
            }
            Ok(_) => tracing::debug!(key, "reply names another vehicle than its key"),
            Err(e) => tracing::debug!(key, error = %e, "undecodable reply"),
        },
        KeyKind::Video => {
            let meta = sample
                .attachment()
                .and_then(|a| serde_json::from_slice::<VideoFrameMeta>(&a.to_bytes()).ok());
            inner.emit(GroundEvent::Video {
                vehicle: vehicle.to_string(),
                encoding: sample.encoding().to_string(),
                meta,
                data: Arc::new(bytes.into_owned()),
                received_s: now,
            });
        }
        _ => {}
    }
}

fn on_status(inner: &Inner, vehicle: &str, bytes: &[u8], now: f64) {
    let raw: serde_json::Value = match serde_json::from_slice(bytes) {
        Ok(v) => v,
        Err(e) => {
            tracing::debug!(vehicle, error = %e, "status is not JSON");
            return;
        }
    };
    let status: Status = match decode(bytes) {
        Ok(s) => s,
        Err(e) => {
            tracing::debug!(vehicle, error = %e, "status does not decode");
            return;
        }
    };
    if status.vehicle != vehicle {
        return;
    }
    let raw = Arc::new(raw);
    let mut alerts = Vec::new();
    {
        let mut st = inner.lock();
        let v = st.vehicles.entry(vehicle.to_string()).or_default();
        let info = v.info.get_or_insert_with(|| VehicleInfo {
            id: vehicle.to_string(),
            alive: false,
            last_seen_s: None,
            status: None,
            raw_status: None,
            status_received_s: None,
        });
        info.last_seen_s = Some(now);
        info.status = Some(status.clone());
        info.raw_status = Some((*raw).clone());
        info.status_received_s = Some(now);
        v.stale_alerted = false;
        let rejected = status.command_gate.rejected();
        if rejected > v.rejected_seen {
            alerts.push((
                AlertLevel::Warning,
                format!("{vehicle} refused {} command(s) that failed authentication or replay checks", rejected - v.rejected_seen),
            ));
        }
        v.rejected_seen = rejected;
        for a in &status.alerts {
            if !v.alerts_seen.contains(a) {
                alerts.push((AlertLevel::Warning, a.clone()));
            }
        }
        v.alerts_seen = status.alerts.clone();
        let updates: Vec<_> = status.commands.iter().map(|r| st.tracker.on_report(now, vehicle, r)).collect();
        for u in updates {
            apply_update(inner, &mut st, u);
        }
    }
    for (level, message) in alerts {
        inner.alert(Some(vehicle), level, message);
    }
    inner.emit(GroundEvent::Status { vehicle: vehicle.to_string(), status: Box::new(status), raw, received_s: now });
}

fn on_alive(inner: &Inner, sample: &Sample) {
    let Some((vehicle, KeyKind::Alive)) = keys::parse(sample.key_expr().as_str()) else { return };
    let alive = sample.kind() == SampleKind::Put;
    let now = inner.now();
    {
        let mut st = inner.lock();
        let v = st.vehicles.entry(vehicle.to_string()).or_default();
        let info = v.info.get_or_insert_with(|| VehicleInfo {
            id: vehicle.to_string(),
            alive,
            last_seen_s: None,
            status: None,
            raw_status: None,
            status_received_s: None,
        });
        info.alive = alive;
        info.last_seen_s = Some(now);
        if !alive {
            // A vehicle that went away may come back without its skill cache.
            st.uploads.retain(|(v, _, _), u| v != vehicle || matches!(u, UploadState::InFlight(_)));
        }
    }
    inner.emit(GroundEvent::Vehicle { vehicle: vehicle.to_string(), alive });
    if !alive {
        inner.alert(Some(vehicle), AlertLevel::Error, format!("vehicle {vehicle} lost (liveliness token gone)"));
    }
}
