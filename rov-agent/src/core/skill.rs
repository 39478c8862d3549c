//! A running skill: starting one (refused before the arm moves when it cannot run), the operator's
//! supervision of it (nudge its target, pause, resume), its control input every tick (the world target re-expressed in the moving base frame, terminal servoing past
//! the skill's duration, closing the jaws on the handle) and its verdict after the tick.

use super::{Activity, AgentCore, StepOutput};
use crate::sim::{ArmCommand, ControlInput, Simulation, VehicleCommand};
use nalgebra::Isometry3;
use shared::learning::skill::SkillExecutor;
use shared::models::avoidance::{bent_path_done, PanelAvoidance};
use shared::models::kinematics::solve_ik;
use shared::pose::Pose;
use shared::wire::protocol::{
    ExecutePhase, FinalError, GripperCommand, Outcome, ReplyBody, Tolerance, MAX_NUDGE_M,
};

use super::reposition::Transit;
use shared::models::standoff::{approach, Approach};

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

#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum SkillPhase {
    /// Flying to the standoff the target needs (`RunningSkill::transit`).
    Transit,
    /// At the standoff, until the vehicle has been still there for a while.
    Settle {
        since: f64,
        still_since: Option<f64>,
    },
    Moving,
    Closing {
        since: f64,
    },
}

impl SkillPhase {
    pub(super) fn reported(self) -> ExecutePhase {
        match self {
            SkillPhase::Transit => ExecutePhase::Transit,
            SkillPhase::Settle { .. } => ExecutePhase::Settle,
            SkillPhase::Moving => ExecutePhase::Skill,
            SkillPhase::Closing { .. } => ExecutePhase::Grasp,
        }
    }

    /// Pause and nudge act on the skill's motion only.
    fn supervisable(self) -> Result<(), SupervisionRefusal> {
        match self {
            SkillPhase::Moving => Ok(()),
            SkillPhase::Closing { .. } => Err(SupervisionRefusal::Closing),
            SkillPhase::Transit | SkillPhase::Settle { .. } => {
                Err(SupervisionRefusal::Repositioning)
            }
        }
    }
}

#[derive(Clone)]
pub(super) struct RunningSkill {
    pub(super) command_id: String,
    pub(super) skill_id: String,
    pub(super) executor: SkillExecutor,
    /// The flight to the standoff, when the target was out of reach from where the vehicle was.
    pub(super) transit: Option<Transit>,
    pub(super) target: Pose,
    pub(super) tolerance: Tolerance,
    pub(super) accepted_at: f64,
    pub(super) deadline_s: f64,
    pub(super) phase: SkillPhase,
    pub(super) next_progress: f64,
    pub(super) last_opening: f64,
    /// The motion has reached its duration (and `StepOutput::motion_end_error` was given).
    pub(super) motion_ended: bool,
    /// Paused by the operator since this time, holding the arm at `held` (base frame).
    pub(super) paused: Option<Paused>,
    /// Seconds spent paused before the current pause: the deadline does not count them.
    pub(super) paused_s: f64,
    /// The arm pose the last tick commanded (base frame): what a pause holds.
    pub(super) last_arm: Pose,
    /// The obstacle coupling that bends the path off the panels, when the execute asked for it.
    pub(super) avoidance: Option<PanelAvoidance>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Paused {
    pub(super) since: f64,
    pub(super) held: Pose,
}

impl RunningSkill {
    /// The progress reply when one is due (every `period` s): the share of the motion done, the
    /// jaws' error, and whether the skill is paused.
    pub(super) fn progress_due(
        &mut self,
        now: f64,
        period: f64,
        error: FinalError,
    ) -> Option<(String, ReplyBody)> {
        if now < self.next_progress {
            return None;
        }
        self.next_progress = now + period;
        let fraction = match self.phase {
            SkillPhase::Transit | SkillPhase::Settle { .. } => 0.0,
            _ => (self.executor.time() / self.executor.duration()).min(1.0),
        };
        Some((
            self.command_id.clone(),
            ReplyBody::Progress {
                progress: fraction,
                error: Some(error),
                paused: self.paused.is_some(),
                phase: Some(self.phase.reported()),
            },
        ))
    }

    /// Seconds since the vehicle accepted the command that count towards its deadline.
    pub(super) fn active_time(&self, now: f64) -> f64 {
        let pausing = self.paused.map_or(0.0, |p| now - p.since);
        now - self.accepted_at - self.paused_s - pausing
    }
}

/// Why a supervision command (nudge, pause, resume) is refused (the words go back in its result).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SupervisionRefusal {
    #[error("no skill is running")]
    NothingRunning,
    #[error("command {asked} is not the running skill (that is {running})")]
    OtherCommand { asked: String, running: String },
    #[error("the jaws are already closing on the handle: abort and execute again")]
    Closing,
    #[error(
        "a nudge of {got:.3} m is over the {max} m allowed (send a new execute for a new target)"
    )]
    TooFar { got: f64, max: f64 },
    #[error("the nudged target is out of reach: {0}")]
    OutOfReach(String),
    #[error("the skill is not paused")]
    NotPaused,
    #[error(
        "the vehicle is flying to the station the target needs: pause and nudge act once the \
         skill's motion runs (abort stops it now)"
    )]
    Repositioning,
}

pub(super) fn final_error(ee: &Isometry3<f64>, target: &Isometry3<f64>) -> FinalError {
    FinalError {
        position_m: (ee.translation.vector - target.translation.vector).norm(),
        orientation_rad: ee.rotation.angle_to(&target.rotation),
    }
}

/// An execute command as the vehicle accepted it.
#[derive(Debug, Clone)]
pub(super) struct ExecuteOrder {
    pub(super) command_id: String,
    pub(super) skill_id: String,
    pub(super) sha256: String,
    pub(super) target: Pose,
    pub(super) tolerance: Tolerance,
    pub(super) deadline_s: f64,
    /// When the gate accepted it: the deadline counts from here.
    pub(super) accepted_at: f64,
    /// Bend the path off the panels (`Command::Execute::avoid_panels`).
    pub(super) avoid_panels: bool,
}

/// An execute that arrived before its skill: the ground sent it right behind the upload `upload`
/// (pipelined, to save a round trip), and the upload was lost or is still arriving.
#[derive(Debug, Clone)]
pub(super) struct ParkedExecute {
    pub(super) order: ExecuteOrder,
    pub(super) upload: String,
}

/// A world target as the arm's goal from where its base is now, if the arm can reach it (IK with
/// restarts); else why not.
pub(super) fn reachable_goal(sim: &Simulation, target: &Pose) -> Result<Pose, String> {
    let goal = Pose::from_isometry(&(sim.arm_base_isometry().inverse() * target.to_isometry()));
    let mut opts = sim.config().ik;
    opts.restarts = true;
    opts.max_iterations = opts.max_iterations.max(100);
    solve_ik(sim.arm_model(), &goal, &sim.joints(), &opts).map_err(|e| e.to_string())?;
    Ok(goal)
}

impl AgentCore {
    pub(super) fn start_skill(
        &mut self,
        sim: &Simulation,
        now: f64,
        order: &ExecuteOrder,
    ) -> Result<(), SkillRefusal> {
        let ExecuteOrder {
            command_id,
            skill_id,
            sha256,
            target,
            tolerance,
            deadline_s,
            accepted_at,
            avoid_panels,
        } = order;
        let (target, tolerance, deadline_s) = (*target, *tolerance, *deadline_s);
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
        // A target out of reach from here needs a standoff; one that no standoff serves is
        // refused before anything moves (the decision the ground checked before it sent).
        let here = Pose::from_isometry(&(sim.arm_base_isometry().inverse() * target.to_isometry()));
        let reach = reachable_goal(sim, &target);
        let profile = &sim.config().profile;
        let (goal, transit) = match approach(
            &target,
            &here,
            reach.is_ok(),
            &sim.vehicle_pose(),
            &skill.goal(),
            profile.arm.mount_m,
            profile.size_m,
            sim.arm_model(),
            sim.scene(),
        ) {
            Ok(Approach::FromHere) => (here, None),
            Ok(Approach::FromStandoff(station)) => {
                (skill.goal(), Some(Transit::new(sim, &station, now)))
            }
            Err(why) => {
                let here = reach.err().unwrap_or_default();
                return Err(SkillRefusal::OutOfReach(format!(
                    "{here}, and no station serves it: {why}"
                )));
            }
        };
        // During a transit this executor only stands ready: the motion's starts from where the
        // arm is once the vehicle has settled.
        let executor = skill
            .try_executor(sim.ee_pose_base(), goal, sim.config().control_dt())
            .map_err(|e| SkillRefusal::CannotRun(e.to_string()))?;
        let phase = if transit.is_some() {
            SkillPhase::Transit
        } else {
            SkillPhase::Moving
        };
        self.gripper = Some(GripperCommand::Open);
        self.activity = Activity::Skill(Box::new(RunningSkill {
            command_id: command_id.to_string(),
            skill_id: skill_id.to_string(),
            executor,
            transit,
            target,
            tolerance,
            accepted_at: *accepted_at,
            deadline_s: if deadline_s.is_finite() && deadline_s > 0.0 {
                deadline_s
            } else {
                f64::INFINITY
            },
            phase,
            next_progress: now + self.config.progress_period_s,
            last_opening: 1.0,
            motion_ended: false,
            paused: None,
            paused_s: 0.0,
            last_arm: sim.ee_pose_base(),
            avoidance: avoid_panels.then(|| {
                PanelAvoidance::new(
                    sim.scene(),
                    &Pose::from_isometry(&sim.arm_base_isometry()),
                    sim.arm_model(),
                )
            }),
        }));
        Ok(())
    }

    /// The running skill that `command_id` names (any running skill when `None`).
    fn supervised(
        &mut self,
        command_id: Option<&str>,
    ) -> Result<&mut RunningSkill, SupervisionRefusal> {
        let Activity::Skill(run) = &mut self.activity else {
            return Err(SupervisionRefusal::NothingRunning);
        };
        match command_id {
            Some(asked) if asked != run.command_id => Err(SupervisionRefusal::OtherCommand {
                asked: asked.to_string(),
                running: run.command_id.clone(),
            }),
            _ => Ok(run),
        }
    }

    /// Moves the running skill's world target by `offset`: the DMP's goal follows from the next
    /// tick (the path bends towards it; nothing restarts). Refused, with the skill left as it
    /// was, when the new target cannot be reached or the jaws are closing.
    pub(super) fn nudge(
        &mut self,
        sim: &Simulation,
        command_id: Option<&str>,
        offset: [f64; 3],
    ) -> Result<(), SupervisionRefusal> {
        // (JSON carries no NaN or infinity: a command with one never passes the gate.)
        let length = offset.iter().map(|v| v * v).sum::<f64>().sqrt();
        if length > MAX_NUDGE_M {
            return Err(SupervisionRefusal::TooFar {
                got: length,
                max: MAX_NUDGE_M,
            });
        }
        let run = self.supervised(command_id)?;
        run.phase.supervisable()?;
        let mut target = run.target;
        for (p, d) in target.position.iter_mut().zip(offset) {
            *p += d;
        }
        reachable_goal(sim, &target).map_err(SupervisionRefusal::OutOfReach)?;
        run.target = target;
        Ok(())
    }

    /// Pauses the running skill (a second pause changes nothing).
    pub(super) fn pause(
        &mut self,
        now: f64,
        command_id: Option<&str>,
    ) -> Result<(), SupervisionRefusal> {
        let run = self.supervised(command_id)?;
        run.phase.supervisable()?;
        if run.paused.is_none() {
            run.paused = Some(Paused {
                since: now,
                held: run.last_arm,
            });
            // Say so now rather than at the next progress period.
            run.next_progress = now;
        }
        Ok(())
    }

    /// Resumes a paused skill where it stopped.
    pub(super) fn resume(
        &mut self,
        now: f64,
        command_id: Option<&str>,
    ) -> Result<(), SupervisionRefusal> {
        let run = self.supervised(command_id)?;
        let Some(p) = run.paused.take() else {
            return Err(SupervisionRefusal::NotPaused);
        };
        run.paused_s += now - p.since;
        run.next_progress = now;
        Ok(())
    }

    pub(super) fn skill_error(&self, sim: &Simulation) -> Option<FinalError> {
        match &self.activity {
            Activity::Skill(s) => Some(final_error(
                &sim.ee_isometry_world(),
                &s.target.to_isometry(),
            )),
            _ => None,
        }
    }

    /// The control input of a tick while a skill runs.
    pub(super) fn skill_control(
        &mut self,
        sim: &Simulation,
        now: f64,
        out: &mut StepOutput,
    ) -> ControlInput {
        if let Some(input) = self.transit_control(sim, now, out) {
            return input;
        }
        let mode = self.mode();
        let Activity::Skill(run) = &mut self.activity else {
            return ControlInput::station_keeping();
        };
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
        let period = self.config.progress_period_s;
        // Paused: the executor stands still (its time, phase and state wait), the arm holds
        // where it was relative to the vehicle, nothing closes.
        if let Some(p) = run.paused {
            if let Some((id, body)) = run.progress_due(now, period, error) {
                self.reply(out, &id, now, body);
            }
            return ControlInput {
                vehicle: VehicleCommand::HoldHere,
                arm: ArmCommand::EndEffector(p.held),
                gripper: self.gripper,
                master: None,
                mode,
            };
        }
        let step = match &mut run.avoidance {
            Some(avoid) => {
                // The panels stay put in the world while the base sways.
                avoid.set_base(&sim.arm_base_isometry());
                run.executor.step_coupled(&goal, &[0.0; 3], avoid)
            }
            None => run.executor.step(&goal),
        };
        // Once past its nominal duration the motion is at the handle: from then on the
        // jaws track the handle itself (terminal servoing). The DMP's own spring-damper
        // would follow a goal that sways with the base only with its time-constant's lag,
        // which in a strong current keeps the jaws ~1 cm off.
        // A path bent off the panels runs longer than the skill: followed until it is at the goal.
        let past_duration = match run.avoidance {
            Some(_) => {
                run.motion_ended
                    || bent_path_done(
                        &step.pose.position,
                        &goal.position,
                        run.executor.time(),
                        run.executor.duration(),
                    )
            }
            None => run.executor.time() >= run.executor.duration(),
        };
        if past_duration && !run.motion_ended {
            run.motion_ended = true;
            out.motion_end_error = Some(error);
        }
        let arm_pose = if past_duration || run.phase != SkillPhase::Moving {
            goal
        } else {
            step.pose
        };
        run.last_arm = arm_pose;
        let progress = run.progress_due(now, period, error);
        // Close when the jaws are on the handle by the vehicle's own measure (within half the
        // tolerance, so the ~1 s the jaws take to close leaves margin for the sway), or when
        // the settle timeout says waiting longer will not help.
        let on_handle = error.position_m <= 0.5 * run.tolerance.position_m
            && error.orientation_rad <= 0.5 * run.tolerance.orientation_rad;
        if run.phase == SkillPhase::Moving
            && ((past_duration && on_handle)
                || run.executor.time() > run.executor.duration() + self.config.settle_timeout_s)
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

    /// Ends a skill whose grasp is decided, or whose deadline passed.
    pub(super) fn after_tick(&mut self, sim: &Simulation, out: &mut StepOutput) {
        let now = sim.time();
        let Activity::Skill(run) = &mut self.activity else {
            return;
        };
        let gripper = sim.gripper();
        let error = final_error(&sim.ee_isometry_world(), &run.target.to_isometry());
        let mut verdict: Option<(Outcome, Option<String>)> = None;
        if run.active_time(now) > run.deadline_s {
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
