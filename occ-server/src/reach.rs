//! Is a goal or target within the arm's reachable workspace? Checked before anything is stored or
//! sent, so an unreachable target is a 422 naming the problem instead of a failed command minutes
//! later over the satellite link.

use shared::models::kinematics::{is_reachable, ArmModel};
use shared::pose::Pose;
use shared::wire::protocol::Status;
use thiserror::Error;

/// A goal or target the arm cannot reach, in words for the operator.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("{0}")]
pub struct Unreachable(pub String);

/// A goal in the manipulator base frame (skills, generalize).
pub fn check_base_goal(goal: &Pose) -> Result<(), Unreachable> {
    let arm = ArmModel::work_class();
    if is_reachable(&arm, goal) {
        Ok(())
    } else {
        let [x, y, z] = goal.position;
        Err(Unreachable(format!(
            "goal [{x:.3}, {y:.3}, {z:.3}] (base frame) is outside the arm's reachable workspace (reach {:.2} m) in that orientation",
            arm.reach()
        )))
    }
}

/// The manipulator base pose in the world, from a status: ee(world) * ee(base)^-1.
pub fn arm_base_in_world(status: &Status) -> Pose {
    let base = status.ee.to_isometry() * status.ee_base.to_isometry().inverse();
    Pose::from_isometry(&base)
}

/// A world-frame `execute` target, seen from where the vehicle's arm base is now.
pub fn check_world_target(status: &Status, target: &Pose) -> Result<(), Unreachable> {
    let base = arm_base_in_world(status).to_isometry();
    let in_base = Pose::from_isometry(&(base.inverse() * target.to_isometry()));
    let arm = ArmModel::work_class();
    if is_reachable(&arm, &in_base) {
        Ok(())
    } else {
        let [x, y, z] = target.position;
        let d = in_base.translation().norm();
        Err(Unreachable(format!(
            "target [{x:.3}, {y:.3}, {z:.3}] (world) is outside {}'s reachable workspace: {d:.2} m from the arm base (reach {:.2} m) or not reachable in that orientation",
            status.vehicle,
            arm.reach()
        )))
    }
}
