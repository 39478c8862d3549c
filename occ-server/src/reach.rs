//! Is a goal or target within the arm's reachable workspace? Checked before anything is stored or
//! sent, so an unreachable target is a 422 naming the problem instead of a failed command minutes
//! later over the satellite link.

use shared::models::kinematics::{is_reachable, ArmModel};
use shared::models::scene::Scene;
use shared::models::standoff::{approach, Approach};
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

/// A world-frame `execute` target, seen from where the vehicle's arm base is now, or else from
/// the standoff where the skill's demonstrations put the arm base relative to the valve
/// (`goal_in_base`, the skill's goal): [`approach`], the decision the vehicle makes with its own
/// mount, hull and site; the ground makes it with the work-class profile and its site (`GET
/// /scene`).
pub fn check_world_target(
    status: &Status,
    target: &Pose,
    goal_in_base: &Pose,
    scene: &Scene,
) -> Result<Approach, Unreachable> {
    let base = arm_base_in_world(status).to_isometry();
    let in_base = Pose::from_isometry(&(base.inverse() * target.to_isometry()));
    let arm = ArmModel::work_class();
    let reachable = is_reachable(&arm, &in_base);
    let profile = rov_agent::config::work_class();
    approach(
        target,
        &in_base,
        reachable,
        &status.pose,
        goal_in_base,
        profile.arm.mount_m,
        profile.size_m,
        &arm,
        scene,
    )
    .map_err(|why| {
        let [x, y, z] = target.position;
        let d = in_base.translation().norm();
        Unreachable(format!(
            "target [{x:.3}, {y:.3}, {z:.3}] (world) is outside {}'s reachable workspace ({d:.2} m \
             from the arm base, reach {:.2} m, or not reachable in that orientation), and no \
             station serves it: {why}",
            status.vehicle,
            arm.reach()
        ))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rov_agent::{SimConfig, Simulation};

    /// The vehicle at the scene's start, and the valve as its arm base sees it: the goal of a
    /// skill demonstrated from there.
    fn at_start() -> (Status, Pose) {
        let scene = Scene::default();
        let sim = Simulation::new(SimConfig::default(), scene.clone(), 1).unwrap();
        let goal =
            Pose::from_isometry(&(sim.arm_base_isometry().inverse() * scene.valve().to_isometry()));
        (sim.status("rov-1"), goal)
    }

    #[test]
    fn a_valve_beyond_reach_on_the_panel_is_reached_from_a_standoff_and_open_water_is_refused() {
        let (status, goal) = at_start();
        let scene = Scene::default();
        assert_eq!(
            check_world_target(&status, &scene.valve(), &goal, &scene),
            Ok(Approach::FromHere)
        );
        let mut across = scene.valve();
        across.position[1] += 0.9;
        match check_world_target(&status, &across, &goal, &scene) {
            Ok(Approach::FromStandoff(station)) => {
                assert!((station.position[1] - 0.9).abs() < 0.01, "{station:?}")
            }
            other => panic!("{other:?}"),
        }
        let mut open_water = scene.valve();
        open_water.position[0] += 20.0;
        let refused = check_world_target(&status, &open_water, &goal, &scene).unwrap_err();
        assert!(refused.0.contains("not a valve on a panel"), "{refused}");
    }
}
