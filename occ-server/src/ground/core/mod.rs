//! [`GroundCore`]: the OCC's side of the protocol as one synchronous state machine.
//!
//! Requests (`execute`, `upload_skill`, `abort`, `set_mode`, `teleop`) are checked and queued at
//! once and return their command id; [`GroundCore::step`] takes what arrived from the vehicle
//! network, runs the timers (retransmission, status freshness, the teleoperation dead-man) and
//! returns everything to publish and every event, in order. Time is an argument and nothing here
//! does I/O, so the server's zenoh adapter ([`super::Ground`]) and the latency experiment's
//! simulated clock run the same decisions.

mod downlink;
mod pair;
mod predict;
mod recovery;
mod ros2;
pub use ros2::{ros2_status, Ros2Refusals};
mod site;
mod tracking;
mod uploads;

pub use pair::{PairConfig, PairView};
pub use recovery::{CommandRecord, JOURNAL_VERSION};
pub use site::ValveMoved;

use super::fleet::{Alert, AlertLevel, Fleet, VehicleInfo, VehicleKind};
use super::keystore::KeyStore;
use super::teleop::{Admit, ClientId, Forwarder, TeleopTiming};
use super::trust::{AuthCounters, Trust};
use super::GroundEvent;
use shared::models::scene::{Scene, SceneError};
use shared::pose::Pose;
use shared::wire::keys;
use shared::wire::protocol::{
    ChunkSender, Command, CommandState, CommandTracker, LinkHint, Message, Mode, RetransmitPolicy,
    SkillUpload, TeleopSample, Tolerance, TrackedCommand, MAX_NUDGE_M,
};
use std::collections::HashMap;
use std::sync::Arc;
use thiserror::Error;

#[derive(Debug, Error, PartialEq)]
pub enum GroundError {
    #[error(
        "vehicle {0} is not provisioned by this OCC (watch only): run `occ-server vehicles add {0}` \
         and start the vehicle with the command it prints"
    )]
    NotProvisioned(String),
    #[error("vehicle {0}'s credentials are revoked: its traffic is dropped and commands refused")]
    Revoked(String),
    #[error(
        "vehicle {0} is a ROS 2 vehicle (its pose through rmw_zenoh): watch only, it takes no \
         commands from this OCC"
    )]
    Ros2WatchOnly(String),
    #[error("invalid vehicle id `{0}`")]
    BadVehicle(String),
    #[error("unknown skill {0} (register or upload it first)")]
    UnknownSkill(String),
    #[error("invalid target pose: {0}")]
    BadTarget(String),
    #[error("invalid teleoperation input: {0}")]
    BadTeleop(String),
    #[error("invalid supervision of a running skill: {0}")]
    BadSupervision(String),
    #[error("zenoh: {0}")]
    Zenoh(String),
    /// One of a standby pair, not the active one: it commands nothing.
    #[error("this OCC ({occ}) is the standby: {}", match active { Some(a) => format!("the active OCC is {a}; send commands there"), None => "no active OCC is heard now; it takes over when the lease says so".to_string() })]
    Standby { occ: String, active: Option<String> },
    /// The command journal could not be opened (see `crate::journal`).
    #[error("{0}")]
    Journal(String),
    /// A change of the site that the site refuses (unknown valve, no panel holds the pose).
    #[error("{0}")]
    Scene(#[from] SceneError),
}

#[derive(Debug, Clone)]
pub struct GroundConfig {
    pub keys: KeyStore,
    pub retransmit: RetransmitPolicy,
    /// First sequence number. `None` = microseconds since the Unix epoch (the adapter reads the
    /// clock), so a restarted OCC keeps numbering above what the vehicle saw before.
    pub first_seq: Option<u64>,
    /// Capacity of the adapter's event channel (slow receivers miss the oldest events, never block).
    pub event_capacity: usize,
    /// Alert when a live vehicle's status has not arrived for this long, seconds.
    pub status_timeout_s: f64,
    pub teleop: TeleopTiming,
    /// What the ground knows of its link at start (the emulator's configuration, when it runs
    /// one; later changes go through `GroundCore::set_link`): the retransmission timers wait for
    /// the uplink to carry each command and for the known round trip.
    pub link: LinkHint,
    /// The work site at start (the data folder's, a scenario file's or the default one).
    pub scene: Scene,
    /// One of a standby OCC pair (None: a single OCC, as always).
    pub pair: Option<PairConfig>,
}

impl Default for GroundConfig {
    fn default() -> Self {
        Self {
            keys: KeyStore::default(),
            retransmit: RetransmitPolicy::default(),
            first_seq: None,
            event_capacity: 1024,
            status_timeout_s: 3.0,
            teleop: TeleopTiming::default(),
            link: LinkHint::default(),
            scene: Scene::default(),
            pair: None,
        }
    }
}

/// "Execute skill at target".
#[derive(Debug, Clone, PartialEq)]
pub struct ExecuteRequest {
    pub skill_id: String,
    /// World frame.
    pub target: Pose,
    pub tolerance: Tolerance,
    pub deadline_s: f64,
    /// Bend the path off the panels (`reach::ExecutePlan::avoided`).
    pub avoid_panels: bool,
}

/// What arrives from the vehicle network.
#[derive(Debug, Clone)]
pub enum Incoming {
    /// A sample on `rov/<id>/status`, `reply` or `video`.
    Sample(Message),
    /// A vehicle's liveliness token appeared (`alive`) or went away.
    Liveliness { vehicle: String, alive: bool },
    /// A ROS 2 vehicle's pose publisher token (rmw_zenoh's, mirrored across the link) appeared
    /// or went away.
    Ros2Liveliness { vehicle: String, alive: bool },
    /// A message of the other OCC of a standby pair, on `occ/<id>/peer`.
    Peer(Message),
}

/// What one step produced, in the order it was decided.
#[derive(Debug, Default)]
pub struct GroundOutput {
    /// Signed commands and teleoperation samples to publish on their keys.
    pub messages: Vec<Message>,
    pub events: Vec<GroundEvent>,
    /// What the command journal must hold before the messages leave (a command accepted, a
    /// change of its state); see [`GroundCore::recover`].
    pub journal: Vec<CommandRecord>,
}

/// A tracked command as sent, kept until it is finished (to transmit it again).
#[derive(Debug, Clone)]
struct Sent {
    vehicle: String,
    command: Arc<Command>,
    /// The vehicle's run (`Status::boot`) when it was sent; None before its first status.
    boot: Option<u64>,
    /// The upload this execution waits for.
    after: Option<String>,
}

#[derive(Debug, Clone, PartialEq)]
enum UploadState {
    InFlight(String),
    Cached,
}

pub struct GroundCore {
    config: GroundConfig,
    tracker: CommandTracker,
    fleet: Fleet,
    trust: Trust,
    ros2_refused: ros2::Ros2Refused,
    teleop: Forwarder,
    /// Skills known to the ground: id -> (sha256, document).
    skills: HashMap<String, Arc<SkillUpload>>,
    /// Per (vehicle, skill id, sha256): where its upload stands.
    uploads: HashMap<(String, String, String), UploadState>,
    /// The chunks of every unfinished upload: upload id -> what the vehicle holds of it.
    chunks: HashMap<String, ChunkSender>,
    /// Executions waiting for an upload command to succeed: upload id -> execute ids.
    waiting: HashMap<String, Vec<String>>,
    /// Every unfinished tracked command, to transmit it again.
    commands: HashMap<String, Sent>,
    /// The latest run (`Status::boot`) of each vehicle, from its authenticated status.
    boots: HashMap<String, u64>,
    /// Commands recovered from the journal, per vehicle, until its first authenticated status.
    unreconciled: HashMap<String, Vec<String>>,
    /// When recovered commands stop waiting for their vehicle to report (ground time).
    reconcile_deadline: Option<f64>,
    /// The state last written to the journal, per command.
    journaled: HashMap<String, CommandState>,
    next_command: u64,
    /// Distinguishes this OCC run's command ids from an earlier run's.
    run_id: u64,
    next_seq: u64,
    /// The work site as the ground knows it: `GET /scene`, and what executes are checked against.
    scene: Scene,
    /// The predictive display's model of each vehicle (`predict`).
    flying: HashMap<String, predict::Flying>,
    /// The standby pair this OCC is one of, if any.
    pair: Option<pair::Pair>,
    out: GroundOutput,
}

impl GroundCore {
    /// `first_seq` numbers the first signed message (and names this run in command ids).
    pub fn new(config: GroundConfig, first_seq: u64) -> Self {
        let mut tracker = CommandTracker::new(config.retransmit);
        tracker.set_link(config.link);
        let scene = config.scene.clone();
        let pair = config.pair.clone().map(pair::Pair::new);
        Self {
            pair,
            tracker,
            teleop: Forwarder::new(config.teleop),
            config,
            fleet: Fleet::default(),
            ros2_refused: Default::default(),
            trust: Trust::default(),
            skills: HashMap::new(),
            uploads: HashMap::new(),
            chunks: HashMap::new(),
            waiting: HashMap::new(),
            commands: HashMap::new(),
            boots: HashMap::new(),
            unreconciled: HashMap::new(),
            reconcile_deadline: None,
            journaled: HashMap::new(),
            next_command: 1,
            run_id: first_seq,
            next_seq: first_seq,
            scene,
            flying: HashMap::new(),
            out: GroundOutput::default(),
        }
    }

    pub fn config(&self) -> &GroundConfig {
        &self.config
    }

    /// The link changed (`PUT /api/v1/link`): timers set from now on use it. (The tracker holds
    /// it; `config().link` stays what the ground started with.)
    pub fn set_link(&mut self, link: LinkHint) {
        self.tracker.set_link(link);
    }

    /// New credentials (a vehicle provisioned or revoked while the server runs). A vehicle whose
    /// key changed starts a new replay window.
    pub fn set_keys(&mut self, keys: KeyStore) {
        let changed: Vec<String> = self
            .config
            .keys
            .vehicles
            .keys()
            .chain(keys.vehicles.keys())
            .chain(keys.revoked.iter())
            .filter(|v| self.config.keys.key_for(v) != keys.key_for(v))
            .cloned()
            .collect();
        for v in changed {
            self.trust.forget_key(&v);
        }
        self.config.keys = keys;
    }

    /// Handles what arrived, runs every timer due at `now`, and returns what to publish and report.
    pub fn step(&mut self, now: f64, inbox: Vec<Incoming>) -> GroundOutput {
        for incoming in inbox {
            match incoming {
                Incoming::Sample(m) => self.on_sample(now, m),
                Incoming::Liveliness { vehicle, alive } => self.on_alive(now, &vehicle, alive),
                Incoming::Ros2Liveliness { vehicle, alive } => {
                    self.on_ros2_alive(now, &vehicle, alive)
                }
                Incoming::Peer(m) => self.on_peer(now, &m),
            }
        }
        self.run_timers(now);
        self.run_pair(now);
        std::mem::take(&mut self.out)
    }

    /// The earliest time at which [`step`](Self::step) has something to do without new input.
    pub fn next_wakeup(&self) -> Option<f64> {
        [
            self.tracker.next_deadline(),
            self.chunks
                .values()
                .filter_map(ChunkSender::next_deadline)
                .min_by(f64::total_cmp),
            self.fleet.next_stale_check(self.config.status_timeout_s),
            self.teleop.next_deadline(),
            self.reconcile_deadline,
            self.pair_wakeup(),
        ]
        .into_iter()
        .flatten()
        .min_by(f64::total_cmp)
    }

    /// Makes a skill known so that `execute` can upload it when a vehicle lacks it. Returns its
    /// content hash.
    pub fn register_skill(&mut self, skill_id: &str, skill: SkillUpload) -> String {
        let sha = skill.sha256.clone();
        self.skills.insert(skill_id.to_string(), Arc::new(skill));
        sha
    }

    /// Uploads a skill to a vehicle now (and registers it). Returns the upload's command id.
    pub fn upload_skill(
        &mut self,
        now: f64,
        vehicle: &str,
        skill_id: &str,
        skill: SkillUpload,
    ) -> Result<String, GroundError> {
        self.check_vehicle(vehicle)?;
        let upload = Arc::new(skill);
        self.skills.insert(skill_id.to_string(), upload.clone());
        Ok(self.start_upload(now, vehicle, skill_id, &upload))
    }

    /// "Execute learned skill at target". Uploads the skill first when this vehicle does not have
    /// this version yet, and sends the execution right behind it (it fails if the upload does).
    pub fn execute(
        &mut self,
        now: f64,
        vehicle: &str,
        request: ExecuteRequest,
    ) -> Result<String, GroundError> {
        self.check_vehicle(vehicle)?;
        if !request.target.is_valid() {
            return Err(GroundError::BadTarget(
                "position and orientation must be finite, orientation non-zero".into(),
            ));
        }
        if !(request.deadline_s.is_finite() && request.deadline_s > 0.0) {
            return Err(GroundError::BadTarget(format!(
                "deadline must be > 0 s, got {}",
                request.deadline_s
            )));
        }
        let upload = self
            .skills
            .get(&request.skill_id)
            .cloned()
            .ok_or_else(|| GroundError::UnknownSkill(request.skill_id.clone()))?;
        let sha = upload.sha256.clone();
        let upload_key = (vehicle.to_string(), request.skill_id.clone(), sha.clone());
        let upload = match self.uploads.get(&upload_key).cloned() {
            Some(UploadState::Cached) => None,
            Some(UploadState::InFlight(id)) => Some(id),
            None => Some(self.start_upload(now, vehicle, &request.skill_id, &upload)),
        };
        // Sent right behind the upload, not after its result: the vehicle keeps an execute that
        // names its upload until the skill has landed, so a first use costs one round trip.
        let command = Command::Execute {
            skill_id: request.skill_id.clone(),
            sha256: sha.clone(),
            target: request.target,
            tolerance: request.tolerance,
            deadline_s: request.deadline_s,
            upload: upload.clone(),
            avoid_panels: request.avoid_panels,
        };
        let id = self.send(
            now,
            vehicle,
            command,
            Some(&request.skill_id),
            upload.as_deref(),
        );
        if let Some(upload_id) = upload {
            self.waiting.entry(upload_id).or_default().push(id.clone());
        }
        Ok(id)
    }

    /// Aborts the running skill (or only `command_id`, if that is what runs).
    pub fn abort(
        &mut self,
        now: f64,
        vehicle: &str,
        command_id: Option<&str>,
    ) -> Result<String, GroundError> {
        self.check_vehicle(vehicle)?;
        let command = Command::Abort {
            command_id: command_id.map(str::to_string),
        };
        Ok(self.send(now, vehicle, command, None, None))
    }

    /// Supervised autonomy: a nudge of the running skill's target, a pause or a resume
    /// ([`Command::Nudge`], [`Command::Pause`], [`Command::Resume`]); the vehicle decides, and
    /// says why when it refuses.
    pub fn supervise(
        &mut self,
        now: f64,
        vehicle: &str,
        command: Command,
    ) -> Result<String, GroundError> {
        self.check_vehicle(vehicle)?;
        if !matches!(
            command,
            Command::Nudge { .. } | Command::Pause { .. } | Command::Resume { .. }
        ) {
            return Err(GroundError::BadSupervision(format!(
                "{} is not a supervision command",
                command.kind()
            )));
        }
        if let Command::Nudge { offset, .. } = &command {
            let length = offset.iter().map(|v| v * v).sum::<f64>().sqrt();
            if !length.is_finite() || length > MAX_NUDGE_M {
                return Err(GroundError::BadSupervision(format!(
                    "a nudge moves the target by at most {MAX_NUDGE_M} m (got {length:.3} m): send a new execute for a new target"
                )));
            }
        }
        Ok(self.send(now, vehicle, command, None, None))
    }

    pub fn set_mode(&mut self, now: f64, vehicle: &str, mode: Mode) -> Result<String, GroundError> {
        self.check_vehicle(vehicle)?;
        Ok(self.send(now, vehicle, Command::SetMode { mode }, None, None))
    }

    /// One teleoperation sample from `client` (not tracked, not retransmitted: the next one
    /// replaces it). Rate-limited per vehicle and client; the dead-man watches the stream.
    pub fn teleop(
        &mut self,
        now: f64,
        client: ClientId,
        vehicle: &str,
        sample: TeleopSample,
    ) -> Result<Admit, GroundError> {
        self.check_vehicle(vehicle)?;
        sample
            .check()
            .map_err(|e| GroundError::BadTeleop(e.to_string()))?;
        let admit = self.teleop.admit(now, client, vehicle, sample.deadman);
        if admit == Admit::Forward {
            self.send(now, vehicle, Command::Teleop(sample), None, None);
        }
        Ok(admit)
    }

    /// A teleoperation client went away: whatever it was flying holds.
    pub fn client_gone(&mut self, now: f64, client: ClientId) {
        for vehicle in self.teleop.client_gone(client) {
            self.hold(now, &vehicle, "console disconnected");
        }
    }

    /// Tells a vehicle to hold: a released teleoperation sample, then the hold mode.
    fn hold(&mut self, now: f64, vehicle: &str, reason: &str) {
        if self.check_vehicle(vehicle).is_err() {
            return;
        }
        self.send(
            now,
            vehicle,
            Command::Teleop(TeleopSample::released()),
            None,
            None,
        );
        self.send(
            now,
            vehicle,
            Command::SetMode { mode: Mode::Hold },
            None,
            None,
        );
        self.out.events.push(GroundEvent::Held {
            vehicle: vehicle.to_string(),
            reason: reason.to_string(),
        });
    }

    pub fn command(&self, command_id: &str) -> Option<&TrackedCommand> {
        self.tracker.get(command_id)
    }

    /// Every command, newest first.
    pub fn commands(&self) -> Vec<TrackedCommand> {
        self.tracker.list()
    }

    /// Every vehicle seen (liveliness or status), by id.
    pub fn vehicles(&self) -> Vec<VehicleInfo> {
        self.fleet
            .list()
            .into_iter()
            .map(|v| self.with_trust(v))
            .collect()
    }

    pub fn vehicle(&self, id: &str) -> Option<VehicleInfo> {
        self.fleet.get(id).cloned().map(|v| self.with_trust(v))
    }

    fn with_trust(&self, mut v: VehicleInfo) -> VehicleInfo {
        v.auth = self.trust.counters(&v.id);
        v.ros2_refused = self.ros2_refused.get(&v.id);
        v.verified = v.verified && self.config.keys.has_key(&v.id);
        v
    }

    /// Status and replies believed and dropped for one vehicle.
    pub fn auth_counters(&self, vehicle: &str) -> AuthCounters {
        self.trust.counters(vehicle)
    }

    /// The smoothed command round trip measured so far, seconds.
    pub fn round_trip_s(&self) -> Option<f64> {
        self.tracker.srtt()
    }

    fn check_vehicle(&self, vehicle: &str) -> Result<(), GroundError> {
        self.check_active()?;
        if !keys::is_valid_vehicle_id(vehicle) {
            return Err(GroundError::BadVehicle(vehicle.to_string()));
        }
        if self.config.keys.is_revoked(vehicle) {
            return Err(GroundError::Revoked(vehicle.to_string()));
        }
        if self
            .fleet
            .get(vehicle)
            .is_some_and(|v| v.kind == VehicleKind::Ros2)
        {
            return Err(GroundError::Ros2WatchOnly(vehicle.to_string()));
        }
        if !self.config.keys.has_key(vehicle) {
            return Err(GroundError::NotProvisioned(vehicle.to_string()));
        }
        Ok(())
    }

    fn alert(&mut self, vehicle: Option<&str>, level: AlertLevel, message: String) {
        self.out.events.push(GroundEvent::Alert {
            vehicle: vehicle.map(str::to_string),
            level,
            message,
        });
    }

    fn raise(&mut self, alerts: Vec<Alert>) {
        for a in alerts {
            self.alert(Some(&a.vehicle), a.level, a.message);
        }
    }
}
