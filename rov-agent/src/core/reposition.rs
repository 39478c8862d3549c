//! An execute whose target the arm cannot reach from where the vehicle holds station: the vehicle
//! first flies to the standoff the target needs (`shared::models::standoff`: where the arm base
//! stood relative to the valve in the demonstrations, level, clear of panel and seabed), settles
//! there, and only then starts the skill's motion. Dynamic positioning follows a setpoint that
//! moves from the old station to the standoff on a minimum-jerk path; the arm holds its joints and
//! the jaws stay open.

use nalgebra::{Isometry3, Translation3};
use shared::pose::Pose;
use shared::wire::protocol::{GripperCommand, Outcome};

use super::skill::{final_error, reachable_goal, SkillPhase};
use super::{Activity, AgentCore, StepOutput};
use crate::sim::{ArmCommand, ControlInput, Simulation, VehicleCommand};

/// Peak speed of the transit setpoint (m/s) and its peak turn rate (rad/s): slow enough that
/// dynamic positioning follows it in the strong current.
pub const TRANSIT_SPEED_M_S: f64 = 0.2;
pub const TRANSIT_TURN_RAD_S: f64 = 0.1;
/// Settled: within this of the standoff (m), slower than this (m/s), for this long (s).
pub const SETTLE_POSITION_M: f64 = 0.02;
pub const SETTLE_SPEED_M_S: f64 = 0.01;
pub const SETTLE_HOLD_S: f64 = 2.0;
/// After this long settling (s) the motion starts from wherever the vehicle is, if the arm can
/// reach the target from there.
pub const SETTLE_TIMEOUT_S: f64 = 20.0;

/// The flight from one station to the standoff.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Transit {
    from: Isometry3<f64>,
    pub(super) to: Isometry3<f64>,
    started: f64,
    duration: f64,
}

impl Transit {
    pub(super) fn new(sim: &Simulation, to: &Pose, now: f64) -> Self {
        let from = sim.vehicle_isometry();
        let to = to.to_isometry();
        // A minimum-jerk path peaks at 1.875 times its mean speed.
        let distance = (to.translation.vector - from.translation.vector).norm();
        let turn = from.rotation.angle_to(&to.rotation);
        let duration =
            (1.875 * (distance / TRANSIT_SPEED_M_S).max(turn / TRANSIT_TURN_RAD_S)).max(1.0);
        Self {
            from,
            to,
            started: now,
            duration,
        }
    }

    /// Where dynamic positioning holds the vehicle at `now`.
    fn setpoint(&self, now: f64) -> Pose {
        let tau = ((now - self.started) / self.duration).clamp(0.0, 1.0);
        let s = tau.powi(3) * (10.0 - 15.0 * tau + 6.0 * tau * tau);
        let p = self
            .from
            .translation
            .vector
            .lerp(&self.to.translation.vector, s);
        let q = self.from.rotation.slerp(&self.to.rotation, s);
        Pose::from_isometry(&Isometry3::from_parts(Translation3::from(p), q))
    }

    fn over(&self, now: f64) -> bool {
        now - self.started >= self.duration
    }
}

impl AgentCore {
    /// The control input of a tick while the running skill flies to its standoff or settles
    /// there; `None` once (or when) the skill's motion runs.
    pub(super) fn transit_control(
        &mut self,
        sim: &Simulation,
        now: f64,
        out: &mut StepOutput,
    ) -> Option<ControlInput> {
        let mode = self.mode();
        let period = self.config.progress_period_s;
        let Activity::Skill(run) = &mut self.activity else {
            return None;
        };
        let transit = run.transit.as_ref()?;
        let setpoint = match run.phase {
            SkillPhase::Transit => {
                if transit.over(now) {
                    run.phase = SkillPhase::Settle {
                        since: now,
                        still_since: None,
                    };
                }
                transit.setpoint(now)
            }
            SkillPhase::Settle { since, still_since } => {
                let off = (sim.vehicle_isometry().translation.vector
                    - transit.to.translation.vector)
                    .norm();
                let speed = sim.body_velocity().fixed_rows::<3>(0).norm();
                let still_since = if off < SETTLE_POSITION_M && speed < SETTLE_SPEED_M_S {
                    still_since.or(Some(now))
                } else {
                    None
                };
                let settled = still_since.is_some_and(|t| now - t >= SETTLE_HOLD_S);
                if settled || now - since > SETTLE_TIMEOUT_S {
                    return self.start_motion(sim, now, out);
                }
                run.phase = SkillPhase::Settle { since, still_since };
                Pose::from_isometry(&transit.to)
            }
            SkillPhase::Moving | SkillPhase::Closing { .. } => return None,
        };
        let error = final_error(&sim.ee_isometry_world(), &run.target.to_isometry());
        if let Some((id, body)) = run.progress_due(now, period, error) {
            self.reply(out, &id, now, body);
        }
        Some(ControlInput {
            vehicle: VehicleCommand::Hold(setpoint),
            arm: ArmCommand::Hold,
            gripper: Some(GripperCommand::Open),
            master: None,
            mode,
        })
    }

    /// Settled at the standoff: the skill's motion starts from where the arm is, or the execute
    /// fails when the arm still cannot reach the target.
    fn start_motion(
        &mut self,
        sim: &Simulation,
        now: f64,
        out: &mut StepOutput,
    ) -> Option<ControlInput> {
        let Activity::Skill(run) = &mut self.activity else {
            return None;
        };
        let dt = sim.config().control_dt();
        let started = reachable_goal(sim, &run.target).and_then(|goal| {
            let (_, skill) = self
                .skills
                .get(&run.skill_id)
                .ok_or_else(|| format!("skill {} left the cache", run.skill_id))?;
            skill
                .try_executor(sim.ee_pose_base(), goal, dt)
                .map_err(|e| e.to_string())
        });
        match started {
            Ok(executor) => {
                run.executor = executor;
                run.transit = None;
                run.phase = SkillPhase::Moving;
                run.next_progress = now;
                None
            }
            Err(why) => {
                let id = run.command_id.clone();
                let error = final_error(&sim.ee_isometry_world(), &run.target.to_isometry());
                self.activity = Activity::StationKeeping;
                self.result(
                    out,
                    &id,
                    now,
                    Outcome::Failed,
                    Some(error),
                    Some(format!(
                        "at the standoff the target is still out of reach: {why}"
                    )),
                );
                Some(ControlInput {
                    mode: self.mode(),
                    ..ControlInput::station_keeping()
                })
            }
        }
    }
}
