//! [`GroundCore`]: the OCC's side of the protocol as one synchronous state machine.
//!
//! Requests (`execute`, `upload_skill`, `abort`, `set_mode`, `teleop`) are checked and queued at
//! once and return their command id; [`GroundCore::step`] takes what arrived from the vehicle
//! network, runs the timers (retransmission, status freshness, the teleoperation dead-man) and
//! returns everything to publish and every event, in order. Time is an argument and nothing here
//! does I/O, so the server's zenoh adapter ([`super::Ground`]) and the latency experiment's
//! simulated clock run the same decisions.

use super::fleet::{Alert, AlertLevel, Fleet, VehicleInfo};
use super::teleop::{Admit, ClientId, Forwarder, TeleopTiming};
use super::trust::{AuthCounters, Belief, Trust};
use super::GroundEvent;
use shared::pose::Pose;
use shared::wire::keys::{self, KeyKind};
use shared::wire::protocol::{
    decode, decode_ref, skill_sha256, AuthKey, Command, CommandState, CommandTracker, Message,
    Mode, Reply, RetransmitPolicy, SignedCommand, Status, TeleopSample, Tolerance, TrackedCommand,
    VideoFrameMeta,
};
use std::collections::{HashMap, HashSet};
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
    #[error("invalid vehicle id `{0}`")]
    BadVehicle(String),
    #[error("unknown skill {0} (register or upload it first)")]
    UnknownSkill(String),
    #[error("invalid target pose: {0}")]
    BadTarget(String),
    #[error("invalid teleoperation input: {0}")]
    BadTeleop(String),
    #[error("zenoh: {0}")]
    Zenoh(String),
}

/// Where the vehicles' keys come from.
#[derive(Clone, Default)]
pub struct KeyStore {
    /// Keys provisioned per vehicle (`DATA/vehicles/<id>.key`).
    pub vehicles: HashMap<String, AuthKey>,
    /// Vehicles whose credentials were revoked: nothing from them is believed, nothing sent.
    pub revoked: HashSet<String>,
    /// A site secret from which the key of any other vehicle is derived ([`AuthKey::derive`]).
    pub site_secret: Option<Vec<u8>>,
}

impl std::fmt::Debug for KeyStore {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("KeyStore")
            .field("vehicles", &self.vehicles.keys().collect::<Vec<_>>())
            .field("revoked", &self.revoked)
            .field("site_secret", &self.site_secret.as_ref().map(|_| "<set>"))
            .finish()
    }
}

impl KeyStore {
    pub fn key_for(&self, vehicle: &str) -> Option<AuthKey> {
        if self.is_revoked(vehicle) {
            return None;
        }
        if let Some(k) = self.vehicles.get(vehicle) {
            return Some(k.clone());
        }
        self.site_secret
            .as_ref()
            .and_then(|s| AuthKey::derive(s, vehicle).ok())
    }

    /// Whether [`Self::key_for`] has a key for the vehicle, without deriving it.
    pub fn has_key(&self, vehicle: &str) -> bool {
        !self.is_revoked(vehicle)
            && (self.vehicles.contains_key(vehicle) || self.site_secret.is_some())
    }

    pub fn is_revoked(&self, vehicle: &str) -> bool {
        self.revoked.contains(vehicle)
    }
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
}

/// What arrives from the vehicle network.
#[derive(Debug, Clone)]
pub enum Incoming {
    /// A sample on `rov/<id>/status`, `reply` or `video`.
    Sample(Message),
    /// A vehicle's liveliness token appeared (`alive`) or went away.
    Liveliness { vehicle: String, alive: bool },
}

/// What one step produced, in the order it was decided.
#[derive(Debug, Default)]
pub struct GroundOutput {
    /// Signed commands and teleoperation samples to publish on their keys.
    pub messages: Vec<Message>,
    pub events: Vec<GroundEvent>,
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
    teleop: Forwarder,
    /// Skills known to the ground: id -> (sha256, document).
    skills: HashMap<String, (String, Arc<serde_json::Value>)>,
    /// Per (vehicle, skill id, sha256): where its upload stands.
    uploads: HashMap<(String, String, String), UploadState>,
    /// Executions waiting for an upload command to succeed: upload id -> execute ids.
    waiting: HashMap<String, Vec<String>>,
    /// The command of every tracked id, to retransmit it.
    commands: HashMap<String, (String, Arc<Command>)>,
    next_command: u64,
    /// Distinguishes this OCC run's command ids from an earlier run's.
    run_id: u64,
    next_seq: u64,
    out: GroundOutput,
}

impl GroundCore {
    /// `first_seq` numbers the first signed message (and names this run in command ids).
    pub fn new(config: GroundConfig, first_seq: u64) -> Self {
        Self {
            tracker: CommandTracker::new(config.retransmit),
            teleop: Forwarder::new(config.teleop),
            config,
            fleet: Fleet::default(),
            trust: Trust::default(),
            skills: HashMap::new(),
            uploads: HashMap::new(),
            waiting: HashMap::new(),
            commands: HashMap::new(),
            next_command: 1,
            run_id: first_seq,
            next_seq: first_seq,
            out: GroundOutput::default(),
        }
    }

    pub fn config(&self) -> &GroundConfig {
        &self.config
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
            }
        }
        self.run_timers(now);
        std::mem::take(&mut self.out)
    }

    /// The earliest time at which [`step`](Self::step) has something to do without new input.
    pub fn next_wakeup(&self) -> Option<f64> {
        [
            self.tracker.next_deadline(),
            self.fleet.next_stale_check(self.config.status_timeout_s),
            self.teleop.next_deadline(),
        ]
        .into_iter()
        .flatten()
        .min_by(f64::total_cmp)
    }

    /// Makes a skill known so that `execute` can upload it when a vehicle lacks it. Returns its
    /// content hash.
    pub fn register_skill(&mut self, skill_id: &str, skill: serde_json::Value) -> String {
        let sha = skill_sha256(&skill);
        self.skills
            .insert(skill_id.to_string(), (sha.clone(), Arc::new(skill)));
        sha
    }

    /// Uploads a skill to a vehicle now (and registers it). Returns the upload's command id.
    pub fn upload_skill(
        &mut self,
        now: f64,
        vehicle: &str,
        skill_id: &str,
        skill: serde_json::Value,
    ) -> Result<String, GroundError> {
        self.check_vehicle(vehicle)?;
        let sha = self.register_skill(skill_id, skill);
        Ok(self.start_upload(now, vehicle, skill_id, &sha))
    }

    fn start_upload(&mut self, now: f64, vehicle: &str, skill_id: &str, sha: &str) -> String {
        let skill = self
            .skills
            .get(skill_id)
            .map(|(_, s)| (**s).clone())
            .unwrap_or(serde_json::Value::Null);
        let command = Command::UploadSkill {
            skill_id: skill_id.to_string(),
            sha256: sha.to_string(),
            skill,
        };
        let id = self.send(now, vehicle, command, Some(skill_id), true);
        self.uploads.insert(
            (vehicle.to_string(), skill_id.to_string(), sha.to_string()),
            UploadState::InFlight(id.clone()),
        );
        id
    }

    /// "Execute learned skill at target". Uploads the skill first when this vehicle does not have
    /// this version yet; the execution is sent once the vehicle confirms the upload.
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
        let sha = self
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
        let upload = match self.uploads.get(&upload_key).cloned() {
            Some(UploadState::Cached) => None,
            Some(UploadState::InFlight(id)) => Some(id),
            None => Some(self.start_upload(now, vehicle, &request.skill_id, &sha)),
        };
        match upload {
            None => Ok(self.send(now, vehicle, command, Some(&request.skill_id), true)),
            Some(upload_id) => {
                let id = self.send(now, vehicle, command, Some(&request.skill_id), false);
                self.waiting.entry(upload_id).or_default().push(id.clone());
                Ok(id)
            }
        }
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
        Ok(self.send(now, vehicle, command, None, true))
    }

    pub fn set_mode(&mut self, now: f64, vehicle: &str, mode: Mode) -> Result<String, GroundError> {
        self.check_vehicle(vehicle)?;
        Ok(self.send(now, vehicle, Command::SetMode { mode }, None, true))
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
            self.send(now, vehicle, Command::Teleop(sample), None, true);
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
            true,
        );
        self.send(
            now,
            vehicle,
            Command::SetMode { mode: Mode::Hold },
            None,
            true,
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
        if !keys::is_valid_vehicle_id(vehicle) {
            return Err(GroundError::BadVehicle(vehicle.to_string()));
        }
        if self.config.keys.is_revoked(vehicle) {
            return Err(GroundError::Revoked(vehicle.to_string()));
        }
        if !self.config.keys.has_key(vehicle) {
            return Err(GroundError::NotProvisioned(vehicle.to_string()));
        }
        Ok(())
    }

    /// Assigns an id, tracks it (tracked kinds), and transmits it unless deferred.
    fn send(
        &mut self,
        now: f64,
        vehicle: &str,
        command: Command,
        skill: Option<&str>,
        transmit_now: bool,
    ) -> String {
        let id = format!("c{:x}-{}", self.run_id, self.next_command);
        self.next_command += 1;
        let command = Arc::new(command);
        if command.is_tracked() {
            self.tracker
                .track(now, &id, vehicle, command.kind(), skill, transmit_now);
            self.commands
                .insert(id.clone(), (vehicle.to_string(), command.clone()));
            if let Some(c) = self.tracker.get(&id) {
                self.out.events.push(GroundEvent::Command(c.clone()));
            }
        }
        if transmit_now {
            self.transmit(vehicle, &id, &command);
        }
        id
    }

    /// Signs with the next sequence number (a retransmission is signed anew) and queues it.
    fn transmit(&mut self, vehicle: &str, command_id: &str, command: &Command) {
        let Some(key) = self.config.keys.key_for(vehicle) else {
            return;
        };
        let msg = SignedCommand::sign(&key, vehicle, command_id, self.next_seq, command.clone());
        self.next_seq += 1;
        self.out.messages.push(Message::new(
            keys::cmd(vehicle, command.kind()),
            msg.to_bytes(),
        ));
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

    fn run_timers(&mut self, now: f64) {
        let (resend, gave_up) = self.tracker.due(now);
        for id in resend {
            let Some((vehicle, command)) = self.commands.get(&id).cloned() else {
                continue;
            };
            // A vehicle that answers, but never with our key, is not going to accept this command
            // either: fail it at its first retransmission with the cause, not after the whole
            // retransmission budget.
            let sent_at = self.tracker.get(&id).map_or(now, |c| c.sent_at_s);
            if self.trust.speaks_with_another_key(&vehicle, sent_at) {
                let reason = format!(
                    "{vehicle} answers, but nothing it sent since the command authenticates with \
                     the key this OCC holds for it ({}): it holds other credentials. Provision it \
                     with `occ-server vehicles add {vehicle}` and start it with the printed command",
                    self.trust.summary(&vehicle)
                );
                if let Some(c) = self.tracker.fail(now, &id, &reason) {
                    self.fail_waiting(now, &c);
                    self.alert(Some(&vehicle), AlertLevel::Error, reason);
                    self.out.events.push(GroundEvent::Command(c));
                }
                continue;
            }
            self.transmit(&vehicle, &id, &command);
        }
        for c in gave_up {
            self.fail_waiting(now, &c);
            self.alert(
                Some(&c.vehicle),
                AlertLevel::Warning,
                c.reason.clone().unwrap_or_default(),
            );
            self.out.events.push(GroundEvent::Command(c));
        }
        let stale = self.fleet.stale(now, self.config.status_timeout_s);
        self.raise(stale);
        for vehicle in self.teleop.timed_out(now) {
            self.hold(now, &vehicle, "teleop input stopped");
        }
    }

    /// Executions waiting for an upload that failed fail too.
    fn fail_waiting(&mut self, now: f64, upload: &TrackedCommand) {
        self.uploads
            .retain(|_, u| *u != UploadState::InFlight(upload.command_id.clone()));
        for id in self.waiting.remove(&upload.command_id).unwrap_or_default() {
            let reason = format!(
                "skill upload failed: {}",
                upload
                    .reason
                    .clone()
                    .unwrap_or_else(|| "no reason given".into())
            );
            if let Some(c) = self.tracker.fail(now, &id, &reason) {
                self.out.events.push(GroundEvent::Command(c));
            }
        }
    }

    /// An upload's state changed: release or fail the executions waiting for it.
    fn on_upload_update(&mut self, now: f64, c: &TrackedCommand) {
        match c.state {
            CommandState::Succeeded => {
                for u in self.uploads.values_mut() {
                    if *u == UploadState::InFlight(c.command_id.clone()) {
                        *u = UploadState::Cached;
                    }
                }
                for id in self.waiting.remove(&c.command_id).unwrap_or_default() {
                    self.tracker.release(now, &id);
                    if let Some((vehicle, command)) = self.commands.get(&id).cloned() {
                        self.transmit(&vehicle, &id, &command);
                    }
                }
            }
            CommandState::Failed | CommandState::Aborted => self.fail_waiting(now, c),
            _ => {}
        }
    }

    fn apply_update(&mut self, now: f64, update: Option<TrackedCommand>) {
        if let Some(c) = update {
            if c.kind == "upload_skill" {
                self.on_upload_update(now, &c);
            }
            self.out.events.push(GroundEvent::Command(c));
        }
    }

    /// Judges a status or reply; false when it is to be dropped (counted, alerted).
    fn believe(&mut self, now: f64, vehicle: &str, m: &Message) -> Option<bool> {
        match self.trust.check(now, &self.config.keys, vehicle, m) {
            Belief::Believed => Some(true),
            Belief::Unverified => Some(false),
            Belief::Dropped { alert, .. } => {
                if let Some(text) = alert {
                    self.alert(Some(vehicle), AlertLevel::Warning, text);
                }
                None
            }
        }
    }

    fn on_sample(&mut self, now: f64, m: Message) {
        let Some((vehicle, kind)) = keys::parse(&m.key) else {
            return;
        };
        let vehicle = vehicle.to_string();
        match kind {
            KeyKind::Status => {
                if let Some(verified) = self.believe(now, &vehicle, &m) {
                    self.on_status(now, &vehicle, &m.payload, verified);
                }
            }
            // Replies move command states, so only authentic ones count.
            KeyKind::Reply if self.believe(now, &vehicle, &m) != Some(true) => {}
            KeyKind::Reply => match decode::<Reply>(&m.payload) {
                Ok(reply) if reply.vehicle == vehicle => {
                    let update = self.tracker.on_reply(now, &reply);
                    self.apply_update(now, update);
                }
                Ok(_) => tracing::debug!(key = m.key, "reply names another vehicle than its key"),
                Err(e) => tracing::debug!(key = m.key, error = %e, "undecodable reply"),
            },
            KeyKind::Video => {
                let meta = m
                    .attachment
                    .as_deref()
                    .and_then(|a| serde_json::from_slice::<VideoFrameMeta>(a).ok());
                let format = meta
                    .as_ref()
                    .map_or_else(|| "png".to_string(), |m| m.format.clone());
                self.out.events.push(GroundEvent::Video {
                    vehicle,
                    format,
                    meta,
                    data: Arc::new(m.payload),
                    received_s: now,
                });
            }
            _ => {}
        }
    }

    fn on_status(&mut self, now: f64, vehicle: &str, bytes: &[u8], verified: bool) {
        let raw: serde_json::Value = match serde_json::from_slice(bytes) {
            Ok(v) => v,
            Err(e) => {
                tracing::debug!(vehicle, error = %e, "status is not JSON");
                return;
            }
        };
        // Parsed once: the raw JSON is kept for the console and the recording.
        let status: Status = match decode_ref(&raw) {
            Ok(s) => s,
            Err(e) => {
                tracing::debug!(vehicle, error = %e, "status does not decode");
                return;
            }
        };
        if status.vehicle != vehicle {
            return;
        }
        let alerts = self.fleet.on_status(now, vehicle, &status, &raw, verified);
        // A vehicle without our credentials has no commands of ours, and says nothing about them.
        if verified {
            for report in &status.commands {
                let update = self.tracker.on_report(now, vehicle, report);
                self.apply_update(now, update);
            }
        }
        self.raise(alerts);
        self.out.events.push(GroundEvent::Status {
            vehicle: vehicle.to_string(),
            status: Box::new(status),
            raw: Arc::new(raw),
            received_s: now,
        });
    }

    fn on_alive(&mut self, now: f64, vehicle: &str, alive: bool) {
        self.fleet.on_alive(now, vehicle, alive);
        if !alive {
            // A vehicle that went away may come back without its skill cache.
            self.uploads
                .retain(|(v, _, _), u| v != vehicle || matches!(u, UploadState::InFlight(_)));
        }
        self.out.events.push(GroundEvent::Vehicle {
            vehicle: vehicle.to_string(),
            alive,
        });
        if !alive {
            self.alert(
                Some(vehicle),
                AlertLevel::Error,
                format!("vehicle {vehicle} lost (liveliness token gone)"),
            );
        }
    }
}
