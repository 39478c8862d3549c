//! The vehicle-side command handling as one synchronous step per control tick: messages in,
//! messages out. The real agent (zenoh tasks around a fixed-step loop) and the latency experiment's
//! simulated-clock harness both drive this same code.
//!
//! One [`AgentCore::step`] per control tick:
//! 1. every message that arrived since the last tick goes through the protocol's [`CommandGate`]
//!    (tag, replay window, idempotence); accepted commands are acknowledged and acted on;
//! 2. the control input of the tick is decided (skill executor, teleoperation master sample, station
//!    keeping, or the hold failsafe) and the simulation ticks once;
//! 3. replies (progress, results), status at its rate, and the due video frame are returned.
//!
//! Skill execution: the world target is re-expressed in the moving arm base frame
//! every tick and handed to the skill's online executor as its goal; past the skill's duration the
//! arm tracks that goal directly (terminal servoing) and the gripper closes once the jaws are within
//! half the tolerance (or at the settle timeout); the result carries the final error. A target out of reach is refused before the
//! arm moves.

use crate::sim::{ControlInput, Simulation};
use shared::learning::skill::Skill;
use shared::models::teleop::MasterSample;
use shared::wire::keys::{self, KeyKind};
pub use shared::wire::protocol::Message;
use shared::wire::protocol::{
    AuthKey, CommandGate, DownlinkSigner, FinalError, GripperCommand, Mode, Outcome, Reply,
    ReplyBody, Status, VideoFrameMeta, PROTOCOL_VERSION,
};
use std::collections::HashMap;

mod commands;
mod reposition;
mod skill;
mod uploads;

use skill::{ParkedExecute, RunningSkill};
pub use skill::{SkillRefusal, SupervisionRefusal};

#[derive(Debug, Clone)]
pub struct CoreConfig {
    pub vehicle_id: String,
    pub key: AuthKey,
    /// Status messages per second (contracts: 10 Hz or more on a normal link; lower on a narrow one).
    pub status_hz: f64,
    /// Video frames per second (0 = none); the caller renders and sends the frame.
    pub video_hz: f64,
    /// A running skill reports progress this often (s).
    pub progress_period_s: f64,
    /// Teleoperation input older than this makes the vehicle hold station (failsafe, s).
    pub teleop_timeout_s: f64,
    /// Longest the jaws may take to close on the handle before the grasp counts as failed (s).
    pub grasp_timeout_s: f64,
    /// A skill whose jaws are not on the handle (within half the tolerance) this long past its
    /// nominal duration closes the gripper anyway (s).
    pub settle_timeout_s: f64,
    /// Sequence number of the first status or reply this run signs: the agent passes its clock in
    /// microseconds since the Unix epoch, so a restarted vehicle numbers above its earlier run
    /// (`DownlinkSigner`).
    pub downlink_first_seq: u64,
    /// The highest command sequence number accepted before this run (kept durably by the agent):
    /// the gate refuses it and everything older, so a command captured before a restart cannot be
    /// replayed after it.
    pub gate_floor: Option<u64>,
    /// The command this vehicle was running when its computer stopped (kept durably by the
    /// agent, [`crate::vehicle_state`]): reported failed, with [`INTERRUPTED`] as the reason.
    pub interrupted: Option<String>,
}

/// The reason given for the command a restart of the vehicle interrupted.
pub const INTERRUPTED: &str = "interrupted: the vehicle restarted while the skill ran; it holds \
                               station where it is, with the gripper as it was";

impl CoreConfig {
    pub fn new(vehicle_id: &str, key: AuthKey) -> Self {
        Self {
            vehicle_id: vehicle_id.to_string(),
            key,
            status_hz: 20.0,
            video_hz: 2.0,
            progress_period_s: 1.0,
            // ArduSub's pilot-input failsafe fires after 3 s without input.
            teleop_timeout_s: 3.0,
            grasp_timeout_s: 4.0,
            settle_timeout_s: 5.0,
            downlink_first_seq: 1,
            gate_floor: None,
            interrupted: None,
        }
    }
}

/// What one tick produced.
#[derive(Debug, Clone, Default)]
pub struct StepOutput {
    /// Replies and status, in the order they were made.
    pub messages: Vec<Message>,
    /// A video frame is due: render it (the camera) and publish it with this metadata.
    pub video: Option<VideoFrameMeta>,
    /// On the tick a running skill's motion (its DMP) reaches its duration: the jaws' error from
    /// the target then, before terminal servoing takes over. A measurement for the experiment,
    /// which tells the learning methods apart by it; it is not sent.
    pub motion_end_error: Option<FinalError>,
}

#[derive(Clone)]
struct TeleopState {
    sample: MasterSample,
    gripper: Option<GripperCommand>,
    /// When the latest input arrived; `None` until the first one (the failsafe waits for it).
    received_at: Option<f64>,
}

#[derive(Clone)]
enum Activity {
    StationKeeping,
    Skill(Box<RunningSkill>),
    Teleop(TeleopState),
    Hold { reason: String },
}

#[derive(Clone)]
pub struct AgentCore {
    config: CoreConfig,
    gate: CommandGate,
    signer: DownlinkSigner,
    skills: HashMap<String, (String, Skill)>,
    activity: Activity,
    /// The gripper command that persists across ticks (teleop button, skill close).
    gripper: Option<GripperCommand>,
    next_status: f64,
    next_video: f64,
    status_seq: u64,
    video_seq: u64,
    /// A problem of the agent's own that status reports as an alert (the vehicle state cannot be
    /// saved).
    agent_alert: Option<String>,
    /// An execute waiting for the upload it was sent behind.
    parked: Option<ParkedExecute>,
    /// Skill uploads whose chunks are arriving.
    uploads: uploads::Uploads,
}

impl AgentCore {
    pub fn new(config: CoreConfig) -> Self {
        let mut gate =
            CommandGate::new(&config.vehicle_id, config.key.clone()).with_floor(config.gate_floor);
        if let Some(id) = &config.interrupted {
            gate.restore(Reply::new(
                &config.vehicle_id,
                id,
                0.0,
                ReplyBody::Result {
                    outcome: Outcome::Failed,
                    final_error: None,
                    reason: Some(INTERRUPTED.to_string()),
                },
            ));
        }
        let signer = DownlinkSigner::new(config.key.clone(), config.downlink_first_seq);
        Self {
            config,
            gate,
            signer,
            skills: HashMap::new(),
            activity: Activity::StationKeeping,
            gripper: None,
            next_status: 0.0,
            next_video: 0.0,
            status_seq: 0,
            video_seq: 0,
            agent_alert: None,
            parked: None,
            uploads: uploads::Uploads::default(),
        }
    }

    pub fn config(&self) -> &CoreConfig {
        &self.config
    }

    /// The mode reported in status.
    pub fn mode(&self) -> Mode {
        match self.activity {
            Activity::StationKeeping => Mode::StationKeeping,
            Activity::Skill(_) => Mode::Skill,
            Activity::Teleop(_) => Mode::Teleoperation,
            Activity::Hold { .. } => Mode::Hold,
        }
    }

    pub fn gate(&self) -> &CommandGate {
        &self.gate
    }

    /// The id of the command running now (a skill), if any.
    pub fn running_command(&self) -> Option<&str> {
        match &self.activity {
            Activity::Skill(run) => Some(run.command_id.as_str()),
            _ => None,
        }
    }

    /// Sets or clears the agent's own alert shown in status.
    pub fn set_agent_alert(&mut self, alert: Option<String>) {
        self.agent_alert = alert;
    }

    /// True when a skill with this id and hash is cached.
    pub fn has_skill(&self, skill_id: &str, sha256: &str) -> bool {
        self.skills.get(skill_id).is_some_and(|(h, _)| h == sha256)
    }

    /// One control tick at simulation time `sim.time()`: handle `inbox`, tick `sim` once, and return
    /// what to publish.
    pub fn step(&mut self, sim: &mut Simulation, inbox: Vec<Message>) -> StepOutput {
        let mut out = StepOutput::default();
        let now = sim.time();
        for msg in inbox {
            match keys::parse(&msg.key) {
                Some((id, _)) if id != self.config.vehicle_id => continue,
                Some((_, KeyKind::Command(keys::CHUNK_KIND))) => {
                    self.upload_chunk(sim, now, &msg.payload, &mut out)
                }
                Some(_) => self.handle(sim, now, &msg.payload, &mut out),
                None => continue,
            }
        }
        self.uploads_advanced(now, &mut out);
        self.expire_parked(now, &mut out);
        let input = self.control(sim, now, &mut out);
        sim.tick(&input);
        self.after_tick(sim, &mut out);
        let t = sim.time();
        if self.config.status_hz > 0.0 && t + 1e-9 >= self.next_status {
            self.next_status = next_due(self.next_status, t, 1.0 / self.config.status_hz);
            let status = self.status(sim);
            out.messages.push(Message::new(
                keys::status(&self.config.vehicle_id),
                serde_json::to_vec(&status).unwrap_or_default(),
            ));
        }
        if self.config.video_hz > 0.0 && t + 1e-9 >= self.next_video {
            self.next_video = next_due(self.next_video, t, 1.0 / self.config.video_hz);
            self.video_seq += 1;
            out.video = Some(VideoFrameMeta {
                v: PROTOCOL_VERSION,
                vehicle: self.config.vehicle_id.clone(),
                seq: self.video_seq,
                t,
                format: "png".into(),
                width: 0,
                height: 0,
            });
        }
        // Every status and reply is authenticated with this vehicle's key: the ground believes
        // nothing else under its keys.
        out.messages = std::mem::take(&mut out.messages)
            .into_iter()
            .map(|m| self.signer.sign(m))
            .collect();
        out
    }

    /// The status the vehicle publishes now.
    pub fn status(&mut self, sim: &Simulation) -> Status {
        let mut status = sim.status(&self.config.vehicle_id);
        self.status_seq += 1;
        status.seq = self.status_seq;
        status.mode = self.mode();
        status.commands = self.gate.reports(4);
        status.command_gate = self.gate.counters();
        status.obeys = self.gate.obeys().cloned();
        status.boot = self.config.downlink_first_seq;
        if let Activity::Hold { reason } = &self.activity {
            status.alerts.push(reason.clone());
        }
        if let Some(alert) = &self.agent_alert {
            status.alerts.push(alert.clone());
        }
        status
    }

    fn reply(&mut self, out: &mut StepOutput, command_id: &str, t: f64, body: ReplyBody) {
        let reply = Reply::new(&self.config.vehicle_id, command_id, t, body);
        self.gate.record_reply(&reply);
        out.messages.push(Message::new(
            keys::reply(&self.config.vehicle_id),
            reply.to_bytes(),
        ));
    }

    fn result(
        &mut self,
        out: &mut StepOutput,
        command_id: &str,
        t: f64,
        outcome: Outcome,
        error: Option<FinalError>,
        reason: Option<String>,
    ) {
        self.reply(
            out,
            command_id,
            t,
            ReplyBody::Result {
                outcome,
                final_error: error,
                reason,
            },
        );
    }

    /// The control input of this tick.
    fn control(&mut self, sim: &Simulation, now: f64, out: &mut StepOutput) -> ControlInput {
        let mode = self.mode();
        match &mut self.activity {
            Activity::StationKeeping => ControlInput {
                gripper: self.gripper,
                mode,
                ..ControlInput::station_keeping()
            },
            Activity::Hold { .. } => ControlInput {
                mode,
                ..ControlInput::station_keeping()
            },
            Activity::Teleop(state) => {
                if state
                    .received_at
                    .is_some_and(|t| now - t > self.config.teleop_timeout_s)
                {
                    self.activity = Activity::Hold {
                        reason: format!(
                            "teleoperation input lost for {:.1} s: holding station",
                            self.config.teleop_timeout_s
                        ),
                    };
                    return ControlInput {
                        mode: Mode::Hold,
                        ..ControlInput::station_keeping()
                    };
                }
                if state.gripper.is_some() {
                    self.gripper = state.gripper;
                }
                ControlInput {
                    master: Some(state.sample),
                    gripper: self.gripper,
                    mode,
                    ..ControlInput::station_keeping()
                }
            }
            Activity::Skill(_) => self.skill_control(sim, now, out),
        }
    }
}

/// The next due time of a periodic message. Adding the period to the previous due time keeps the
/// average rate exact when the period is not a whole number of control ticks (20 Hz status on a 50 Hz
/// tick alternates 2 and 3 ticks); after a stall it restarts from now instead of bursting to catch up.
fn next_due(previous_due: f64, now: f64, period: f64) -> f64 {
    let next = previous_due + period;
    if next + period <= now {
        now + period
    } else {
        next
    }
}
