//! One command that passed the gate: acknowledged, then acted on (mode changes, teleoperation
//! input, skill upload, execute, abort).

use super::{Activity, AgentCore, StepOutput, TeleopState};
use crate::sim::Simulation;
use shared::learning::skill::Skill;
use shared::models::teleop::{MasterSample, TeleopTarget};
use shared::wire::keys;
use shared::wire::protocol::{
    skill_sha256, Command, Message, Mode, Outcome, Reply, ReplyBody, Verdict,
};

impl AgentCore {
    pub(super) fn handle(
        &mut self,
        sim: &Simulation,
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
}
