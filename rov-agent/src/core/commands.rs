//! One command that passed the gate: acknowledged, then acted on (mode changes, teleoperation
//! input, skill upload, execute, abort, the supervision of a running skill: nudge, pause,
//! resume, and a valve of the simulated site moved).

use super::skill::{ExecuteOrder, ParkedExecute, SupervisionRefusal};
use super::{Activity, AgentCore, SkillRefusal, StepOutput, TeleopState};
use crate::sim::Simulation;
use shared::models::teleop::{MasterSample, TeleopTarget};
use shared::wire::keys;
use shared::wire::protocol::{Command, Message, Mode, Outcome, Reply, ReplyBody, Verdict};

impl AgentCore {
    pub(super) fn handle(
        &mut self,
        sim: &mut Simulation,
        now: f64,
        payload: &[u8],
        out: &mut StepOutput,
    ) {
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
        // An upload's header is answered at the end of the tick, with the chunks held (or at once
        // with the verdict): never with a bare acknowledgement.
        let tracked =
            msg.command.is_tracked() && !matches!(msg.command, Command::UploadSkill { .. });
        self.act(sim, now, &id, msg.command, out);
        // A command that was answered in the same tick (a result, or a skill's first progress)
        // needs no acknowledgement besides: on a 9.6 kbit/s link each reply is a quarter second.
        if tracked && !self.gate.has_replied(&id) {
            self.reply(out, &id, now, ReplyBody::Ack { duplicate: false });
        }
    }

    fn act(
        &mut self,
        sim: &mut Simulation,
        now: f64,
        id: &str,
        command: Command,
        out: &mut StepOutput,
    ) {
        let id = id.to_string();
        match command {
            Command::UploadSkill {
                skill_id,
                sha256,
                bytes,
                chunks,
            } => self.upload_header(sim, now, &id, (skill_id, sha256, bytes, chunks), out),
            Command::Execute {
                skill_id,
                sha256,
                target,
                tolerance,
                deadline_s,
                upload,
                avoid_panels,
            } => {
                let order = ExecuteOrder {
                    command_id: id.clone(),
                    skill_id,
                    sha256,
                    target,
                    tolerance,
                    deadline_s,
                    accepted_at: now,
                    avoid_panels,
                };
                match (self.start_skill(sim, now, &order), upload) {
                    (Ok(()), _) => self.started(out, &id, now),
                    // Sent right behind its upload, which has not landed (lost, or the ground's
                    // retransmission is on its way): wait for it rather than refuse.
                    (
                        Err(SkillRefusal::NotCached(_) | SkillRefusal::OtherVersion { .. }),
                        Some(upload),
                    ) => {
                        if let Some(older) = self.parked.replace(ParkedExecute { order, upload }) {
                            let reason = format!("superseded by command {id}");
                            self.result(
                                out,
                                &older.order.command_id,
                                now,
                                Outcome::Failed,
                                None,
                                Some(reason),
                            );
                        }
                    }
                    (Err(refusal), _) => self.result(
                        out,
                        &id,
                        now,
                        Outcome::Failed,
                        None,
                        Some(refusal.to_string()),
                    ),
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
            Command::Nudge { command_id, offset } => {
                let done = self.nudge(sim, command_id.as_deref(), offset);
                self.supervision_result(out, &id, now, done);
            }
            Command::Pause { command_id } => {
                let done = self.pause(now, command_id.as_deref());
                self.supervision_result(out, &id, now, done);
            }
            Command::Resume { command_id } => {
                let done = self.resume(now, command_id.as_deref());
                self.supervision_result(out, &id, now, done);
            }
            Command::Teleop(input) => {
                if matches!(self.activity, Activity::Skill(_)) {
                    // A running skill owns the arm; the operator aborts it first.
                    return;
                }
                // The deadman (enabling) switch released = the clutch: the mapping goes idle and
                // the arm holds; teleoperation resumes from the next engaged sample.
                self.activity = Activity::Teleop(TeleopState {
                    sample: input.master_sample(),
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
            // The simulated site changes (a valve moved by the operator's `PUT /scene/valves`);
            // a skill running at that valve finds its target gone, as it would at sea.
            Command::MoveValve { valve_id, pose } => match sim.move_valve(&valve_id, pose) {
                Ok(()) => self.result(out, &id, now, Outcome::Succeeded, None, None),
                Err(e) => self.result(out, &id, now, Outcome::Failed, None, Some(e.to_string())),
            },
            // The gate raised its fence on accepting it: nothing else to do.
            Command::Fence => self.result(out, &id, now, Outcome::Succeeded, None, None),
        }
    }
}

impl AgentCore {
    /// The result of a nudge, pause or resume: done, or refused with the reason.
    fn supervision_result(
        &mut self,
        out: &mut StepOutput,
        id: &str,
        now: f64,
        done: Result<(), SupervisionRefusal>,
    ) {
        match done {
            Ok(()) => self.result(out, id, now, Outcome::Succeeded, None, None),
            Err(e) => self.result(out, id, now, Outcome::Failed, None, Some(e.to_string())),
        }
    }

    /// A skill started: its first progress says so (the state `running` on the ground).
    fn started(&mut self, out: &mut StepOutput, id: &str, now: f64) {
        let phase = match &self.activity {
            Activity::Skill(run) => Some(run.phase.reported()),
            _ => None,
        };
        self.reply(
            out,
            id,
            now,
            ReplyBody::Progress {
                progress: 0.0,
                error: None,
                paused: false,
                phase,
            },
        );
    }

    /// An upload of `skill_id` was handled (`failure` is why it was refused): the execute waiting
    /// for it starts, or fails with the upload's reason.
    pub(super) fn upload_landed(
        &mut self,
        sim: &Simulation,
        now: f64,
        skill_id: &str,
        sha256: &str,
        failure: Option<String>,
        out: &mut StepOutput,
    ) {
        let waits = self
            .parked
            .as_ref()
            .is_some_and(|p| p.order.skill_id == skill_id && p.order.sha256 == sha256);
        let Some(parked) = self.parked.take_if(|_| waits) else {
            return;
        };
        let id = parked.order.command_id.clone();
        let refused = match failure {
            Some(reason) => Some(format!("skill upload failed: {reason}")),
            None => self
                .start_skill(sim, now, &parked.order)
                .err()
                .map(|r| r.to_string()),
        };
        match refused {
            None => self.started(out, &id, now),
            Some(reason) => self.result(out, &id, now, Outcome::Failed, None, Some(reason)),
        }
    }

    /// An execute that waited for its upload past its deadline fails.
    pub(super) fn expire_parked(&mut self, now: f64, out: &mut StepOutput) {
        let late = self
            .parked
            .as_ref()
            .is_some_and(|p| now - p.order.accepted_at > p.order.deadline_s);
        if let Some(p) = self.parked.take_if(|_| late) {
            let reason = format!(
                "its skill's upload (command {}) did not arrive within the deadline ({} s)",
                p.upload, p.order.deadline_s
            );
            self.result(
                out,
                &p.order.command_id,
                now,
                Outcome::Failed,
                None,
                Some(reason),
            );
        }
    }
}
