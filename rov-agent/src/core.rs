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
//! Skill execution follows issue 4: the world target is re-expressed in the moving arm base frame
//! every tick and handed to the skill's online executor as its goal; past the skill's duration the
//! arm tracks that goal directly (terminal servoing) and the gripper closes once the jaws are within
//! half the tolerance (or at the settle timeout); the result carries the final error. A target out of reach is refused before the
//! arm moves.

use crate::sim::{ArmCommand, ControlInput, Simulation, VehicleCommand};
use nalgebra::Isometry3;
use shared::learning::skill::{Skill, SkillExecutor};
use shared::models::kinematics::solve_ik;
use shared::models::teleop::{MasterSample, TeleopTarget};
use shared::pose::Pose;
use shared::wire::keys;
pub use shared::wire::protocol::Message;
use shared::wire::protocol::{
    skill_sha256, AuthKey, Command, CommandGate, DownlinkSigner, FinalError, GripperCommand, Mode,
    Outcome, Reply, ReplyBody, Status, Tolerance, Verdict, VideoFrameMeta, PROTOCOL_VERSION,
};
use std::collections::HashMap;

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
}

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
        }
    }
}

/// Why an execute command is refused before the arm moves (the words go back in the result).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SkillRefusal {
    #[error("another skill is running")]
    Busy,
    #[error("skill {0} is not cached on this vehicle; upload it first")]
    NotCached(String),
    #[error("cached skill {skill} has another version (sha256 {cached})")]
    OtherVersion { skill: String, cached: String },
    #[error("target pose is not finite or has a zero quaternion")]
    BadTarget,
    #[error("target out of reach: {0}")]
    OutOfReach(String),
    #[error("skill cannot run: {0}")]
    CannotRun(String),
}

/// What one tick produced.
#[derive(Debug, Clone, Default)]
pub struct StepOutput {
    /// Replies and status, in the order they were made.
    pub messages: Vec<Message>,
    /// A video frame is due: render it (the camera) and publish it with this metadata.
    pub video: Option<VideoFrameMeta>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum SkillPhase {
    Moving,
    Closing { since: f64 },
}

struct RunningSkill {
    command_id: String,
    executor: SkillExecutor,
    target: Pose,
    tolerance: Tolerance,
    accepted_at: f64,
    deadline_s: f64,
    phase: SkillPhase,
    next_progress: f64,
    last_opening: f64,
}

struct TeleopState {
    sample: MasterSample,
    gripper: Option<GripperCommand>,
    /// When the latest input arrived; `None` until the first one (the failsafe waits for it).
    received_at: Option<f64>,
}

enum Activity {
    StationKeeping,
    Skill(Box<RunningSkill>),
    Teleop(TeleopState),
    Hold { reason: String },
}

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
}

fn final_error(ee: &Isometry3<f64>, target: &Isometry3<f64>) -> FinalError {
    FinalError {
        position_m: (ee.translation.vector - target.translation.vector).norm(),
        orientation_rad: ee.rotation.angle_to(&target.rotation),
    }
}

impl AgentCore {
    pub fn new(config: CoreConfig) -> Self {
        let gate =
            CommandGate::new(&config.vehicle_id, config.key.clone()).with_floor(config.gate_floor);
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
            if keys::vehicle_of(&msg.key) != Some(self.config.vehicle_id.as_str()) {
                continue;
            }
            self.handle(sim, now, &msg.payload, &mut out);
        }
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
        if let Activity::Hold { reason } = &self.activity {
            status.alerts.push(reason.clone());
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

    fn handle(&mut self, sim: &Simulation, now: f64, payload: &[u8], out: &mut StepOutput) {
        let msg = match self.gate.check(payload) {
            Verdict::Execute(msg) => msg,
            Verdict::Duplicate {
                command_id,
                last_reply,
            } => {
                // A retransmission: say again what we said last, execute nothing.
                let payload = match last_reply {
                    Some(r) => r.to_bytes(),
                    None => Reply::new(
                        &self.config.vehicle_id,
                        &command_id,
                        now,
                        ReplyBody::Ack { duplicate: true },
                    )
                    .to_bytes(),
                };
                out.messages
                    .push(Message::new(keys::reply(&self.config.vehicle_id), payload));
                return;
            }
            // Counted by the gate and shown in status; no reply, so a forger learns nothing.
            Verdict::Rejected(_) => return,
        };
        let id = msg.command_id.clone();
        let tracked = msg.command.is_tracked();
        if tracked {
            self.reply(out, &id, now, ReplyBody::Ack { duplicate: false });
        }
        match msg.command {
            Command::UploadSkill {
                skill_id,
                sha256,
                skill,
            } => {
                let (outcome, reason) = if skill_sha256(&skill) != sha256 {
                    (
                        Outcome::Failed,
                        Some("skill content does not match its sha256".to_string()),
                    )
                } else {
                    match Skill::from_json(&skill.to_string()) {
                        Ok(parsed) => {
                            self.skills.insert(skill_id, (sha256, parsed));
                            (Outcome::Succeeded, None)
                        }
                        Err(e) => (Outcome::Failed, Some(format!("skill does not load: {e}"))),
                    }
                };
                self.result(out, &id, now, outcome, None, reason);
            }
            Command::Execute {
                skill_id,
                sha256,
                target,
                tolerance,
                deadline_s,
            } => {
                if let Err(refusal) = self.start_skill(
                    sim, now, &id, &skill_id, &sha256, target, tolerance, deadline_s,
                ) {
                    self.result(
                        out,
                        &id,
                        now,
                        Outcome::Failed,
                        None,
                        Some(refusal.to_string()),
                    );
                } else {
                    self.reply(
                        out,
                        &id,
                        now,
                        ReplyBody::Progress {
                            progress: 0.0,
                            error: None,
                        },
                    );
                }
            }
            Command::Abort { command_id } => {
                let running = match &self.activity {
                    Activity::Skill(s)
                        if command_id.as_ref().is_none_or(|c| *c == s.command_id) =>
                    {
                        Some(s.command_id.clone())
                    }
                    _ => None,
                };
                if let Some(running) = running {
                    let error = self.skill_error(sim);
                    self.activity = Activity::StationKeeping;
                    self.result(
                        out,
                        &running,
                        now,
                        Outcome::Aborted,
                        error,
                        Some("aborted by the operator".into()),
                    );
                }
                self.result(out, &id, now, Outcome::Succeeded, None, None);
            }
            Command::Teleop(input) => {
                if matches!(self.activity, Activity::Skill(_)) {
                    // A running skill owns the arm; the operator aborts it first.
                    return;
                }
                // The deadman (enabling) switch released = the clutch: the mapping goes idle and
                // the arm holds; teleoperation resumes from the next engaged sample.
                let sample = MasterSample {
                    position: input.master,
                    orientation: input.master_orientation,
                    target: input.target,
                    engaged: input.deadman,
                };
                self.activity = Activity::Teleop(TeleopState {
                    sample,
                    gripper: input.gripper,
                    received_at: Some(now),
                });
            }
            Command::SetMode { mode } => {
                match mode {
                    Mode::StationKeeping => self.activity = Activity::StationKeeping,
                    Mode::Hold => {
                        self.activity = Activity::Hold {
                            reason: "hold commanded by the operator".into(),
                        }
                    }
                    // Teleoperation is entered at once with the clutch released (the arm holds); the
                    // input-loss failsafe counts only from the first input that arrives, so an
                    // operator who switches mode and then reaches for the master is not put on hold.
                    Mode::Teleoperation => {
                        if !matches!(self.activity, Activity::Teleop(_) | Activity::Skill(_)) {
                            let sample = MasterSample {
                                position: [0.0; 3],
                                orientation: [1.0, 0.0, 0.0, 0.0],
                                target: TeleopTarget::Arm,
                                engaged: false,
                            };
                            self.activity = Activity::Teleop(TeleopState {
                                sample,
                                gripper: None,
                                received_at: None,
                            });
                        }
                    }
                    // A skill starts with its execute command.
                    Mode::Skill => {}
                }
                self.result(out, &id, now, Outcome::Succeeded, None, None);
            }
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn start_skill(
        &mut self,
        sim: &Simulation,
        now: f64,
        command_id: &str,
        skill_id: &str,
        sha256: &str,
        target: Pose,
        tolerance: Tolerance,
        deadline_s: f64,
    ) -> Result<(), SkillRefusal> {
        if matches!(self.activity, Activity::Skill(_)) {
            return Err(SkillRefusal::Busy);
        }
        let Some((hash, skill)) = self.skills.get(skill_id) else {
            return Err(SkillRefusal::NotCached(skill_id.to_string()));
        };
        if hash != sha256 {
            return Err(SkillRefusal::OtherVersion {
                skill: skill_id.to_string(),
                cached: hash.clone(),
            });
        }
        if !target.is_valid() {
            return Err(SkillRefusal::BadTarget);
        }
        let goal = Pose::from_isometry(&(sim.arm_base_isometry().inverse() * target.to_isometry()));
        // Refuse a target out of reach before the arm moves.
        let mut opts = sim.config().ik;
        opts.restarts = true;
        opts.max_iterations = opts.max_iterations.max(100);
        if let Err(e) = solve_ik(sim.arm_model(), &goal, &sim.joints(), &opts) {
            return Err(SkillRefusal::OutOfReach(e.to_string()));
        }
        let executor = skill
            .try_executor(sim.ee_pose_base(), goal, sim.config().control_dt())
            .map_err(|e| SkillRefusal::CannotRun(e.to_string()))?;
        self.gripper = Some(GripperCommand::Open);
        self.activity = Activity::Skill(Box::new(RunningSkill {
            command_id: command_id.to_string(),
            executor,
            target,
            tolerance,
            accepted_at: now,
            deadline_s: if deadline_s.is_finite() && deadline_s > 0.0 {
                deadline_s
            } else {
                f64::INFINITY
            },
            phase: SkillPhase::Moving,
            next_progress: now + self.config.progress_period_s,
            last_opening: 1.0,
        }));
        Ok(())
    }

    fn skill_error(&self, sim: &Simulation) -> Option<FinalError> {
        match &self.activity {
            Activity::Skill(s) => Some(final_error(
                &sim.ee_isometry_world(),
                &s.target.to_isometry(),
            )),
            _ => None,
        }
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
            Activity::Skill(run) => {
                // The target stays put in the world; the base drifts: re-express it every tick.
                let target = run.target.to_isometry();
                let goal = Pose::from_isometry(&(sim.arm_base_isometry().inverse() * target));
                // The jaws' error from the target as the vehicle measures it this tick: reported as
                // progress and used for the decision to close.
                let error = final_error(&sim.ee_isometry_world(), &target);
                // No goal-velocity feed-forward here (`SkillExecutor::step_moving`): the terminal servo
                // below removes the DMP's lag behind the drifting goal. (The feed-forward was taken out
                // for a runaway that turned out to be the elbow's mirrored branch, docs/vehicle.md; it
                // has not been tried on the vehicle since.)
                let step = run.executor.step(&goal);
                // Once past its nominal duration the motion is at the handle: from then on the
                // jaws track the handle itself (terminal servoing). The DMP's own spring-damper
                // would follow a goal that sways with the base only with its time-constant's lag,
                // which in a strong current keeps the jaws ~1 cm off.
                let past_duration = run.executor.time() >= run.executor.duration();
                let arm_pose = if past_duration || run.phase != SkillPhase::Moving {
                    goal
                } else {
                    step.pose
                };
                let mut progress = None;
                if now >= run.next_progress {
                    run.next_progress = now + self.config.progress_period_s;
                    let fraction = (run.executor.time() / run.executor.duration()).min(1.0);
                    progress = Some((
                        run.command_id.clone(),
                        ReplyBody::Progress {
                            progress: fraction,
                            error: Some(error),
                        },
                    ));
                }
                // Close when the jaws are on the handle by the vehicle's own measure (within half the
                // tolerance, so the ~1 s the jaws take to close leaves margin for the sway), or when
                // the settle timeout says waiting longer will not help.
                let on_handle = error.position_m <= 0.5 * run.tolerance.position_m
                    && error.orientation_rad <= 0.5 * run.tolerance.orientation_rad;
                if run.phase == SkillPhase::Moving
                    && ((past_duration && on_handle)
                        || run.executor.time()
                            > run.executor.duration() + self.config.settle_timeout_s)
                {
                    run.phase = SkillPhase::Closing { since: now };
                    self.gripper = Some(GripperCommand::Close);
                }
                if let Some((id, body)) = progress {
                    self.reply(out, &id, now, body);
                }
                ControlInput {
                    vehicle: VehicleCommand::HoldHere,
                    arm: ArmCommand::EndEffector(arm_pose),
                    gripper: self.gripper,
                    master: None,
                    mode,
                }
            }
        }
    }

    /// Ends a skill whose grasp is decided, or whose deadline passed.
    fn after_tick(&mut self, sim: &Simulation, out: &mut StepOutput) {
        let now = sim.time();
        let Activity::Skill(run) = &mut self.activity else {
            return;
        };
        let gripper = sim.gripper();
        let error = final_error(&sim.ee_isometry_world(), &run.target.to_isometry());
        let mut verdict: Option<(Outcome, Option<String>)> = None;
        if now - run.accepted_at > run.deadline_s {
            verdict = Some((
                Outcome::Failed,
                Some(format!("deadline of {:.0} s passed", run.deadline_s)),
            ));
        } else if let SkillPhase::Closing { since } = run.phase {
            // The jaws have stopped: on the handle (grasped) or on nothing (closed).
            let stopped = (gripper.opening - run.last_opening).abs() < 1e-12;
            run.last_opening = gripper.opening;
            if gripper.grasped || stopped || now - since > self.config.grasp_timeout_s {
                let within = error.position_m <= run.tolerance.position_m
                    && error.orientation_rad <= run.tolerance.orientation_rad;
                verdict = Some(if gripper.grasped && within {
                    (Outcome::Succeeded, None)
                } else if gripper.grasped {
                    (
                        Outcome::Failed,
                        Some(format!(
                            "gripped {:.1} mm / {:.2} deg from the target, outside the tolerance",
                            error.position_m * 1e3,
                            error.orientation_rad.to_degrees()
                        )),
                    )
                } else {
                    (
                        Outcome::Failed,
                        Some(format!(
                            "the jaws closed on nothing ({:.1} mm from the target)",
                            error.position_m * 1e3
                        )),
                    )
                });
            }
        }
        if let Some((outcome, reason)) = verdict {
            let id = run.command_id.clone();
            // The vehicle keeps holding what it gripped; station keeping, arm where it is.
            self.activity = Activity::StationKeeping;
            self.result(out, &id, now, outcome, Some(error), reason);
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
