//! Is a goal or target within the arm's reachable workspace? Checked before anything is stored or
//! sent, so an unreachable target is a 422 naming the problem instead of a failed command minutes
//! later over the satellite link.

use nalgebra::{Translation3, Vector3};
use shared::learning::demo::Trajectory;
use shared::learning::skill::{RolloutSpec, Skill};
use shared::math::{norm3, sub3};
use shared::models::avoidance::{bent_path_done, PanelAvoidance, MAX_STRETCH, REACHED_M};
use shared::models::clearance::{site_clearance, Clearance, Conflict};
use shared::models::kinematics::{is_reachable, ArmModel, Joints, N_JOINTS};
use shared::models::scene::Scene;
use shared::models::standoff::approach;
pub use shared::models::standoff::Approach;
use shared::pose::Pose;
use shared::wire::protocol::Status;
use thiserror::Error;

/// Time step of the path checked against the panels (s).
pub const PATH_DT_S: f64 = 0.02;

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

/// What an execute will do, as the ground foresees it: from where, the skill's generalised path,
/// and how close that path comes to the site's panels.
#[derive(Debug, Clone)]
pub struct ExecutePlan {
    pub approach: Approach,
    /// The arm base in the world when the motion starts (now, or at the standoff).
    pub base: Pose,
    /// The target in that base frame: the skill's goal.
    pub goal: Pose,
    /// The generalised path in the base frame, from where the arm's tool is now.
    pub path: Trajectory,
    /// The path's clearance from every panel, or where it runs into one.
    pub clearance: Result<Clearance, Conflict>,
    /// Whether the path had to bend off the panels, and if it could.
    pub avoidance: Avoidance,
}

/// The obstacle coupling ([`PanelAvoidance`]) of an execute's path.
#[derive(Debug, Clone, PartialEq)]
pub enum Avoidance {
    /// The skill's own path keeps clear: the execute runs it unbent.
    NotNeeded,
    /// The skill's own path would run into a panel (this conflict); the bent one keeps every part
    /// clear and reaches the goal within `MAX_STRETCH` times the skill's duration. The execute asks the vehicle to bend it
    /// the same way (`avoid_panels`).
    Bent(Conflict),
    /// The skill's own path would run into a panel and the bent one does not serve either: why,
    /// in words (the plan's `clearance` keeps the unbent path's conflict).
    Failed(String),
}

impl ExecutePlan {
    /// Whether the execute must ask the vehicle to bend the path.
    pub fn bends(&self) -> bool {
        matches!(self.avoidance, Avoidance::Bent(_))
    }
}

/// [`check_world_target`], then the skill's path from there: rolled out from where the arm's tool
/// is now (the arm holds its configuration through a transit) to the target seen from the base,
/// followed by the arm from its reported joints and checked against every panel
/// (`shared::models::clearance`).
pub fn plan_execute(
    status: &Status,
    target: &Pose,
    skill: &Skill,
    scene: &Scene,
) -> Result<ExecutePlan, Unreachable> {
    let approach = check_world_target(status, target, &skill.goal(), scene)?;
    let arm = ArmModel::work_class();
    let base = match approach {
        Approach::FromHere => arm_base_in_world(status),
        Approach::FromStandoff(station) => {
            let mount = rov_agent::config::work_class().arm.mount_m;
            Pose::from_isometry(&(station.to_isometry() * Translation3::from(Vector3::from(mount))))
        }
    };
    let goal = Pose::from_isometry(&(base.to_isometry().inverse() * target.to_isometry()));
    let spec = RolloutSpec {
        start: Some(status.ee_base),
        goal: Some(goal),
        dt: PATH_DT_S,
        ..RolloutSpec::default()
    };
    let path = skill.rollout(&spec);
    let start: Joints = if status.joints.len() == N_JOINTS {
        std::array::from_fn(|i| status.joints[i])
    } else {
        arm.ready
    };
    let clearance = site_clearance(&path, &base, &arm, &start, scene);
    let plan = |path, clearance, avoidance| ExecutePlan {
        approach,
        base,
        goal,
        path,
        clearance,
        avoidance,
    };
    let Err(conflict) = clearance else {
        return Ok(plan(path, clearance, Avoidance::NotNeeded));
    };
    // The skill's own path runs into a panel: bend it off with the obstacle coupling term, and
    // take the bent path if the whole arm then keeps clear and it still gets to the goal in time.
    let mut bent = skill.rollout_coupled(&spec, &PanelAvoidance::new(scene, &base, &arm));
    // The vehicle's terminal servo takes the jaws onto the target at the end, wherever the bent
    // path stands then: the check ends there too.
    if let Some(&t) = bent.t.last() {
        bent.t.push(t + PATH_DT_S);
        bent.position.push(goal.position);
        bent.orientation.push(goal.orientation);
    }
    // The first sample where the vehicle would hand over to its terminal servo.
    let handover = bent
        .t
        .iter()
        .zip(&bent.position)
        .find(|(t, p)| bent_path_done(p, &goal.position, **t, skill.duration()))
        .map_or(f64::INFINITY, |(_, p)| norm3(&sub3(p, &goal.position)));
    let why = if handover > REACHED_M {
        format!(
            "bent off the panels, the path is still {:.0} mm from the target after {MAX_STRETCH} \
             times the skill's {:.1} s (a panel stands in the way of the target itself)",
            1e3 * handover,
            skill.duration()
        )
    } else {
        match site_clearance(&bent, &base, &arm, &start, scene) {
            Err(still) => format!("bent off the panels, {still}"),
            Ok(kept) => return Ok(plan(bent, Ok(kept), Avoidance::Bent(conflict))),
        }
    };
    Ok(plan(path, Err(conflict), Avoidance::Failed(why)))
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

/// Sites for tests of paths that must bend.
#[cfg(test)]
pub(crate) mod test_sites {
    use shared::models::scene::{Panel, Scene};
    use shared::pose::Pose;

    /// The default site with a box on panel-1's face under valve-1, standing out to `front`
    /// (world north) with its top at `top` (world down): a bracket or a junction box.
    pub(crate) fn with_bracket(front: f64, top: f64) -> Scene {
        let mut scene = Scene::default();
        let (face, bottom) = (2.40, 95.90);
        scene.panels.push(Panel {
            id: "bracket".into(),
            pose: Pose::new(
                [0.5 * (front + face), 0.0, 0.5 * (top + bottom)],
                [1.0, 0.0, 0.0, 0.0],
            ),
            size_m: [face - front, 0.3, bottom - top],
        });
        scene
    }
}

#[cfg(test)]
mod plan_tests {
    use super::*;
    use rov_agent::{SimConfig, Simulation};
    use shared::learning::demo::DemonstrationSet;
    use shared::learning::skill::{learn, LearnParams};
    use shared::models::scene::Panel;

    #[test]
    fn a_path_that_would_run_into_a_panel_is_found_and_a_clear_one_keeps_its_distance() {
        let (scene, status, skill) = default_site_and_skill();
        let here = plan_execute(&status, &scene.valve(), &skill, &scene).unwrap();
        assert_eq!(here.approach, Approach::FromHere);
        let least = here.clearance.unwrap().min_m;
        assert!(least > 0.02 && least < 0.1, "{least}");
        // valve-4 on the other panel: from a standoff, and clear of both panels.
        let far = plan_execute(&status, &scene.valves[3].pose, &skill, &scene).unwrap();
        assert!(matches!(far.approach, Approach::FromStandoff(_)));
        assert!(far.clearance.is_ok(), "{:?}", far.clearance);
        // A small plate (20 x 20 cm) standing where the path to valve-1 runs halfway along it.
        let mid = here.path.position[here.path.position.len() / 2];
        let at = here.base.to_isometry() * nalgebra::Point3::from(mid);
        let mut blocked = scene.clone();
        blocked.panels.push(Panel {
            id: "plate".into(),
            pose: Pose::new([at.x, at.y, at.z], [1.0, 0.0, 0.0, 0.0]),
            size_m: [0.02, 0.2, 0.2],
        });
        let conflict = plan_execute(&status, &blocked.valve(), &skill, &blocked)
            .unwrap()
            .clearance
            .unwrap_err();
        let said = conflict.to_string();
        assert!(
            said.contains("would come") && said.contains("the panel"),
            "{said}"
        );
        assert!(
            conflict.sample < here.path.position.len() / 2 + 1,
            "{conflict:?}"
        );
    }

    /// The default site, rov-1's status where it starts, and the skill of the bundled set.
    fn default_site_and_skill() -> (Scene, Status, Skill) {
        let scene = Scene::default();
        let sim = Simulation::new(SimConfig::default(), scene.clone(), 1).unwrap();
        let status = sim.status("rov-1");
        let (skill, _) = learn(
            &DemonstrationSet::bundled().unwrap(),
            &LearnParams::default(),
        )
        .unwrap();
        (scene, status, skill)
    }

    use super::test_sites::with_bracket;
    use shared::models::clearance::{ArmShape, PanelBox};
    use shared::models::kinematics::{solve_ik, IkOptions};

    /// How deep (m, positive inside) any part of the arm following `path` from the ready pose
    /// gets into `panel`.
    fn deepest_into(path: &Trajectory, base: &Pose, panel: &Panel) -> f64 {
        let arm = ArmModel::work_class();
        let shape = ArmShape::of(&arm);
        let panel = PanelBox::new(&panel.pose, panel.size_m);
        let mut q = arm.ready;
        let mut deepest = f64::NEG_INFINITY;
        for (p, o) in path.position.iter().zip(&path.orientation) {
            if let Ok(s) = solve_ik(&arm, &Pose::new(*p, *o), &q, &IkOptions::default()) {
                q = s.joints;
            }
            let (d, _) = shape.clearance(&arm, &q, &base.to_isometry(), &panel);
            deepest = deepest.max(-d);
        }
        deepest
    }

    #[test]
    fn a_path_that_would_graze_a_box_bends_clear_of_it_and_a_box_in_front_of_the_valve_is_refused()
    {
        let (scene, status, skill) = default_site_and_skill();
        let plain = plan_execute(&status, &scene.valve(), &skill, &scene).unwrap();
        assert_eq!(plain.avoidance, Avoidance::NotNeeded);
        // The skill's approach runs level into valve-1 at about 95.68 m; a box 9 cm under the
        // handle, out to 20 cm off the face, is grazed by the jaws' sphere.
        let site = with_bracket(2.20, 95.74);
        let bent = plan_execute(&status, &site.valve(), &skill, &site).unwrap();
        let Avoidance::Bent(would) = &bent.avoidance else {
            panic!("{:?}", bent.avoidance)
        };
        assert_eq!(would.part, shared::models::clearance::Part::Tool, "{would}");
        // Unbent, the jaws would not only break the margin but run into the box.
        let deepest = deepest_into(&plain.path, &plain.base, &site.panels[2]);
        println!(
            "unbent, the jaws reach {:.0} mm into the box",
            1e3 * deepest
        );
        assert!(deepest > 0.005, "{deepest}");
        let kept = bent.clearance.as_ref().unwrap();
        assert!(kept.min_m >= 0.01, "{kept:?}");
        // Bent, not replaced: it keeps near the skill's own path and still ends on the valve.
        let end = bent.path.position.last().unwrap();
        assert!(norm3(&sub3(end, &bent.goal.position)) < 1e-3, "{end:?}");
        let most = bent
            .path
            .position
            .iter()
            .zip(&plain.path.position)
            .map(|(a, b)| norm3(&sub3(a, b)))
            .fold(0.0, f64::max);
        println!("the bent path departs from the skill's by at most {most:.3} m");
        assert!(most > 0.005 && most < 0.1, "{most}");
        // A box up to the handle's own height: no bending reaches the valve in time.
        let site = with_bracket(2.20, 95.64);
        let blocked = plan_execute(&status, &site.valve(), &skill, &site).unwrap();
        assert!(blocked.clearance.is_err());
        let Avoidance::Failed(why) = &blocked.avoidance else {
            panic!("{:?}", blocked.avoidance)
        };
        assert!(why.contains("from the target after 2 times"), "{why}");
    }
}
