//! Where the vehicle must hold station for a skill at a target its arm cannot reach from where it
//! is: the standoff. The demonstrations say where the arm base stood relative to the goal (the
//! skill's goal in the base frame); the standoff puts the base there again relative to the new
//! target, level (a vehicle holds station with roll and pitch at zero), and checks that the arm
//! reaches the target from it, that the hull stays clear of the panel and above the seabed. The
//! ground checks an `execute` with it before sending; the vehicle flies to it before the skill.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use thiserror::Error;

use crate::models::kinematics::{is_reachable, ArmModel};
use crate::models::scene::{Scene, MAX_OFF_FACE_M};
use crate::pose::Pose;

/// Clearance the hull keeps from the panel and the seabed (m).
pub const HULL_CLEARANCE_M: f64 = 0.1;
/// How far a goal (base frame) may lie from the skill's demonstrated goal before the vehicle
/// repositions rather than reach for it from where it is. The skill is validated by the latency
/// experiment over targets up to 12 cm across, 8 cm up and down and 5 deg about the axis from the
/// default valve, which, seen from the vehicle's start, itself lies 0.34 m from the bundled
/// demonstrations' goal (0.2 m across, 0.28 m up and down): 0.5 m and 20 deg keep every validated
/// target reached from where the vehicle is, and a valve half a metre across the panel repositions.
pub const REPOSITION_BEYOND_M: f64 = 0.5;
pub const REPOSITION_BEYOND_RAD: f64 = 0.35;

/// Whether `goal` lies beyond that region around the `demonstrated` goal (both base frame).
pub fn beyond_demonstrated(goal: &Pose, demonstrated: &Pose) -> bool {
    (goal.translation() - demonstrated.translation()).norm() > REPOSITION_BEYOND_M
        || goal.rotation().angle_to(&demonstrated.rotation()) > REPOSITION_BEYOND_RAD
}

/// Why no standoff serves a target, in words for the operator.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum NoStandoff {
    #[error(
        "no level station lets the arm reach the target: it is tilted {tilt_deg:.0} deg from the \
         way the demonstrations approached the valve"
    )]
    Tilted { tilt_deg: f64 },
    #[error(
        "the target is not a valve on a panel: it must lie on the face of one of the site's \
         {panels} panels (within its width and height, up to {MAX_OFF_FACE_M} m in front of it) \
         and face into it"
    )]
    NotOnPanel { panels: usize },
    #[error(
        "the skill's goal is outside the arm's workspace: no station makes the target reachable"
    )]
    GoalOutOfReach,
    #[error("the vehicle would have to hold station inside the panel to reach the target")]
    InPanel,
    #[error(
        "the vehicle would have to hold station {depth:.2} m deep, below the seabed at {seabed:.2} m \
         (clearance {HULL_CLEARANCE_M} m)"
    )]
    BelowSeabed { depth: f64, seabed: f64 },
    #[error(
        "the straight transit to the station would take the hull through {panel}, {at_m:.1} m \
         along its {length_m:.1} m: fly the vehicle clear of it first"
    )]
    TransitThroughPanel {
        panel: String,
        at_m: f64,
        length_m: f64,
    },
}

/// How an execute at a world-frame target is carried out.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Approach {
    /// From where the vehicle holds station now.
    FromHere,
    /// The vehicle first flies to this standoff (its body pose, world frame), then runs the skill.
    FromStandoff(Pose),
}

/// The vehicle's decision for an execute at `target`, which the ground makes too before it sends.
/// `here` is the target in the arm base frame now and `reachable_here` whether the arm reaches it
/// from there; `body` the vehicle's pose now (where a transit starts), `skill_goal` the skill's goal
/// in the base frame, `mount` and `hull` as for [`standoff`].
///
/// Within reach and near where the demonstrations approached the valve from
/// ([`beyond_demonstrated`]): from here. Otherwise from the standoff, when one serves and the
/// straight transit to it keeps the hull off every panel ([`transit_clear`]); else from here if the
/// arm reaches it; else refused with the reason no station serves it.
#[allow(clippy::too_many_arguments)]
pub fn approach(
    target: &Pose,
    here: &Pose,
    reachable_here: bool,
    body: &Pose,
    skill_goal: &Pose,
    mount: [f64; 3],
    hull: [f64; 3],
    arm: &ArmModel,
    scene: &Scene,
) -> Result<Approach, NoStandoff> {
    if reachable_here && !beyond_demonstrated(here, skill_goal) {
        return Ok(Approach::FromHere);
    }
    let station = standoff(target, skill_goal, mount, hull, arm, scene).and_then(|station| {
        transit_clear(body, &station, hull, scene)?;
        Ok(station)
    });
    match station {
        Ok(station) => Ok(Approach::FromStandoff(station)),
        Err(_) if reachable_here => Ok(Approach::FromHere),
        Err(why) => Err(why),
    }
}

/// Where a transit is checked: at most this far (m) and this turn (rad) apart.
const TRANSIT_STEP_M: f64 = 0.05;
const TRANSIT_STEP_RAD: f64 = 0.035;

/// Whether the hull stays clear of every panel on the straight transit from `from` to `to`
/// (body poses, world frame), as the vehicle flies it: position along the line, heading turned
/// evenly. The hull keeps half the station's clearance on the way; a panel the hull is already
/// that close to at the start does not stop it leaving.
pub fn transit_clear(
    from: &Pose,
    to: &Pose,
    hull: [f64; 3],
    scene: &Scene,
) -> Result<(), NoStandoff> {
    let (a, b) = (from.to_isometry(), to.to_isometry());
    let length = (b.translation.vector - a.translation.vector).norm();
    let turn = a.rotation.angle_to(&b.rotation);
    let steps = ((length / TRANSIT_STEP_M)
        .max(turn / TRANSIT_STEP_RAD)
        .ceil() as usize)
        .max(1);
    let half_hull = Vector3::from(hull) * 0.5 + Vector3::repeat(0.5 * HULL_CLEARANCE_M);
    let touches = |at: &Isometry3<f64>, p: &crate::models::scene::Panel| {
        boxes_overlap(
            at,
            &half_hull,
            &p.pose.to_isometry(),
            &(Vector3::from(p.size_m) * 0.5),
        )
    };
    for p in &scene.panels {
        if touches(&a, p) {
            continue;
        }
        for k in 1..=steps {
            #[allow(clippy::cast_precision_loss)]
            let s = k as f64 / steps as f64;
            let at = Isometry3::from_parts(
                Translation3::from(a.translation.vector.lerp(&b.translation.vector, s)),
                a.rotation.slerp(&b.rotation, s),
            );
            if touches(&at, p) {
                return Err(NoStandoff::TransitThroughPanel {
                    panel: p.id.clone(),
                    at_m: s * length,
                    length_m: length,
                });
            }
        }
    }
    Ok(())
}

/// The vehicle's body pose (world frame) from which the arm base sees `target` as the skill's
/// goal saw the valve, made level.
///
/// `goal_in_base` is the skill's goal in the manipulator base frame, `mount` the base frame's
/// origin in the body frame (its axes are the body axes), `hull` the hull's box size (m).
pub fn standoff(
    target: &Pose,
    goal_in_base: &Pose,
    mount: [f64; 3],
    hull: [f64; 3],
    arm: &ArmModel,
    scene: &Scene,
) -> Result<Pose, NoStandoff> {
    if scene.panel_holding(target).is_none() {
        return Err(NoStandoff::NotOnPanel {
            panels: scene.panels.len(),
        });
    }
    let t = target.to_isometry();
    let base = t * goal_in_base.to_isometry().inverse();
    // Level: keep the heading of the base's x axis, drop roll and pitch.
    let x = base.rotation * Vector3::x();
    let tilt_deg = (base.rotation.angle_to(&UnitQuaternion::from_axis_angle(
        &Vector3::z_axis(),
        x.y.atan2(x.x),
    )))
    .to_degrees();
    if x.xy().norm() < 0.1 {
        // The base would look straight up or down: no heading to hold.
        return Err(NoStandoff::Tilted { tilt_deg });
    }
    let yaw = x.y.atan2(x.x);
    let level = Isometry3::from_parts(
        base.translation,
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
    );
    let in_base = Pose::from_isometry(&(level.inverse() * t));
    if !is_reachable(arm, &in_base) {
        return Err(if tilt_deg < 1.0 {
            NoStandoff::GoalOutOfReach
        } else {
            NoStandoff::Tilted { tilt_deg }
        });
    }
    let body = level * Translation3::from(-Vector3::from(mount));
    let half_hull = Vector3::from(hull) * 0.5;
    let bottom = body.translation.z + half_hull.z;
    if bottom > scene.seabed_depth_m - HULL_CLEARANCE_M {
        return Err(NoStandoff::BelowSeabed {
            depth: bottom,
            seabed: scene.seabed_depth_m,
        });
    }
    let margin = Vector3::repeat(HULL_CLEARANCE_M);
    let in_a_panel = scene.panels.iter().any(|p| {
        boxes_overlap(
            &body,
            &(half_hull + margin),
            &p.pose.to_isometry(),
            &(Vector3::from(p.size_m) * 0.5),
        )
    });
    if in_a_panel {
        return Err(NoStandoff::InPanel);
    }
    Ok(Pose::from_isometry(&body))
}

/// Whether two boxes (centre poses and half extents) overlap: the separating axis test over the
/// 3 + 3 face normals and the 9 edge cross products.
pub fn boxes_overlap(
    a: &Isometry3<f64>,
    ha: &Vector3<f64>,
    b: &Isometry3<f64>,
    hb: &Vector3<f64>,
) -> bool {
    let ra = a.rotation.to_rotation_matrix();
    let rb = b.rotation.to_rotation_matrix();
    let axes_a = [ra * Vector3::x(), ra * Vector3::y(), ra * Vector3::z()];
    let axes_b = [rb * Vector3::x(), rb * Vector3::y(), rb * Vector3::z()];
    let d = b.translation.vector - a.translation.vector;
    let radius = |axes: &[Vector3<f64>; 3], h: &Vector3<f64>, n: &Vector3<f64>| {
        (0..3).map(|i| h[i] * axes[i].dot(n).abs()).sum::<f64>()
    };
    let separates = |n: Vector3<f64>| {
        let len = n.norm();
        if len < 1e-9 {
            return false; // parallel edges: the face normals decide
        }
        let n = n / len;
        d.dot(&n).abs() > radius(&axes_a, ha, &n) + radius(&axes_b, hb, &n)
    };
    let faces = axes_a.iter().chain(axes_b.iter()).any(|n| separates(*n));
    let edges = axes_a
        .iter()
        .any(|u| axes_b.iter().any(|v| separates(u.cross(v))));
    !(faces || edges)
}

#[cfg(test)]
mod tests {
    use super::*;

    const MOUNT: [f64; 3] = [1.2, 0.0, 0.5];
    const HULL: [f64; 3] = [2.3, 1.3, 1.5];

    /// The default valve as the arm base sees it from the vehicle's start.
    fn demonstrated_goal(scene: &Scene) -> Pose {
        let base = scene.vehicle_start.to_isometry() * Translation3::from(Vector3::from(MOUNT));
        Pose::from_isometry(&(base.inverse() * scene.valve().to_isometry()))
    }

    fn close(a: &Pose, b: &Pose) -> bool {
        (a.translation() - b.translation()).norm() < 1e-9
            && a.rotation().angle_to(&b.rotation()) < 1e-9
    }

    #[test]
    fn the_demonstrated_valve_gives_the_start_and_a_shifted_valve_the_shifted_start() {
        let scene = Scene::default();
        let arm = ArmModel::work_class();
        let goal = demonstrated_goal(&scene);
        let here = standoff(&scene.valve(), &goal, MOUNT, HULL, &arm, &scene).unwrap();
        assert!(close(&here, &scene.vehicle_start), "{here:?}");
        // 0.5 m across the panel and 0.3 m up: the station moves by exactly that.
        let mut moved = scene.valve();
        moved.position[1] += 0.5;
        moved.position[2] -= 0.3;
        let there = standoff(&moved, &goal, MOUNT, HULL, &arm, &scene).unwrap();
        let mut expected = scene.vehicle_start;
        expected.position[1] += 0.5;
        expected.position[2] -= 0.3;
        assert!(close(&there, &expected), "{there:?}");
    }

    #[test]
    fn a_valve_turned_about_its_axis_keeps_the_station_level_and_within_reach() {
        let scene = Scene::default();
        let arm = ArmModel::work_class();
        let goal = demonstrated_goal(&scene);
        // 30 deg about the valve's x (its stem, into the panel): the bar tilts, the station does
        // not roll; the arm's tool roll takes the 30 deg.
        let turn = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 30f64.to_radians());
        let valve = scene.valve().to_isometry();
        let turned = Pose::from_isometry(&Isometry3::from_parts(
            valve.translation,
            valve.rotation * turn,
        ));
        let station = standoff(&turned, &goal, MOUNT, HULL, &arm, &scene).unwrap();
        let r = station.rotation();
        let up = r * Vector3::z();
        assert!(up.z > 1.0 - 1e-12, "not level: body z {up:?}");
        // The whole site turned 90 deg about the vertical through the vehicle's start (the
        // panel now east of it, facing west): the station stays at the start and heads east.
        let turned_site = Scene::single(scene.panel().clone(), scene.valve(), &scene)
            .turned(std::f64::consts::FRAC_PI_2);
        let station =
            standoff(&turned_site.valve(), &goal, MOUNT, HULL, &arm, &turned_site).unwrap();
        assert!((station.translation() - scene.vehicle_start.translation()).norm() < 1e-9);
        let heading = station.rotation() * Vector3::x();
        assert!(
            (heading - Vector3::new(0.0, 1.0, 0.0)).norm() < 1e-9,
            "{heading:?}"
        );
    }

    #[test]
    fn targets_no_station_serves_are_refused_with_the_reason() {
        let scene = Scene::default();
        let arm = ArmModel::work_class();
        let goal = demonstrated_goal(&scene);
        // A skill demonstrated with the tool pointing straight down at the valve: a level base
        // would have to look straight down to see it so.
        let mut steep = goal;
        steep.orientation = Pose::from_isometry(&Isometry3::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -std::f64::consts::FRAC_PI_2),
        ))
        .orientation;
        assert!(matches!(
            standoff(&scene.valve(), &steep, MOUNT, HULL, &arm, &scene),
            Err(NoStandoff::Tilted { .. })
        ));
        // Facing up (turned 90 deg about the lateral axis): not a valve on the panel.
        let valve = scene.valve().to_isometry();
        let tip = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 90f64.to_radians());
        let tipped = Pose::from_isometry(&Isometry3::from_parts(
            valve.translation,
            valve.rotation * tip,
        ));
        assert!(matches!(
            standoff(&tipped, &goal, MOUNT, HULL, &arm, &scene),
            Err(NoStandoff::NotOnPanel { .. })
        ));
        // A seabed 0.8 m below the vehicle's start: its hull (0.75 m below its origin) would be
        // inside the clearance.
        let shallow = Scene {
            seabed_depth_m: scene.vehicle_start.position[2] + 0.8,
            ..scene.clone()
        };
        assert!(matches!(
            standoff(&scene.valve(), &goal, MOUNT, HULL, &arm, &shallow),
            Err(NoStandoff::BelowSeabed { .. })
        ));
        // Behind the panel, or in open water 20 m off: not a valve on the panel.
        for dx in [1.5, -20.0] {
            let mut off = scene.valve();
            off.position[0] += dx;
            assert!(matches!(
                standoff(&off, &goal, MOUNT, HULL, &arm, &scene),
                Err(NoStandoff::NotOnPanel { .. })
            ));
        }
        // A hull reaching 1 m ahead of the arm base, and a skill demonstrated with the valve
        // 0.8 m in front of the base: the hull would stand in the panel.
        let mut close_goal = goal;
        close_goal.position[0] = 0.8;
        assert_eq!(
            standoff(
                &scene.valve(),
                &close_goal,
                MOUNT,
                [4.4, 1.3, 1.5],
                &arm,
                &scene
            ),
            Err(NoStandoff::InPanel)
        );
        // A goal 3 m in front of the base: out of the arm's reach from any station.
        let mut far_goal = goal;
        far_goal.position[0] = 3.0;
        assert_eq!(
            standoff(&scene.valve(), &far_goal, MOUNT, HULL, &arm, &scene),
            Err(NoStandoff::GoalOutOfReach)
        );
    }

    #[test]
    fn a_transit_through_a_panel_is_refused_and_one_around_it_is_not() {
        let scene = Scene::default();
        let arm = ArmModel::work_class();
        let goal = demonstrated_goal(&scene);
        // From behind panel-1 (north of it) to the station of valve-1 (south of it): straight
        // through the panel.
        let station = standoff(&scene.valve(), &goal, MOUNT, HULL, &arm, &scene).unwrap();
        let mut behind = station;
        behind.position[0] = 4.5;
        let refused = transit_clear(&behind, &station, HULL, &scene).unwrap_err();
        match &refused {
            NoStandoff::TransitThroughPanel {
                panel,
                at_m,
                length_m,
            } => {
                assert_eq!(panel, "panel-1");
                assert!((length_m - 4.5).abs() < 1e-9);
                // Half the hull (1.15 m) and 5 cm behind its centre, its stern reaches the panel's
                // back (x 2.5 m) with the centre at 3.7 m: 0.8 m along.
                assert!((at_m - 0.8).abs() < 0.06, "{at_m}");
            }
            other => panic!("{other:?}"),
        }
        assert!(refused.to_string().contains("through panel-1"), "{refused}");
        // From the start to valve-4's station on panel-2, turning to the west: clear.
        let v4 = scene.valves[3].pose;
        let to_v4 = standoff(&v4, &goal, MOUNT, HULL, &arm, &scene).unwrap();
        assert_eq!(
            transit_clear(&scene.vehicle_start, &to_v4, HULL, &scene),
            Ok(())
        );
        // Already within the clearance of a panel at the start (the bow 3 cm off its face):
        // leaving is allowed.
        let mut close = scene.vehicle_start;
        close.position[0] = 1.22;
        assert_eq!(
            transit_clear(&close, &scene.vehicle_start, HULL, &scene),
            Ok(())
        );
    }

    #[test]
    fn boxes_overlap_by_the_separating_axis_test() {
        let unit = Vector3::repeat(0.5);
        let at = |x: f64, y: f64, yaw_deg: f64| {
            Isometry3::from_parts(
                Translation3::new(x, y, 0.0),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_deg.to_radians()),
            )
        };
        assert!(boxes_overlap(
            &at(0.0, 0.0, 0.0),
            &unit,
            &at(0.99, 0.0, 0.0),
            &unit
        ));
        assert!(!boxes_overlap(
            &at(0.0, 0.0, 0.0),
            &unit,
            &at(1.01, 0.0, 0.0),
            &unit
        ));
        // Turned 45 deg, its corner reaches 0.707 towards the other box.
        assert!(boxes_overlap(
            &at(0.0, 0.0, 0.0),
            &unit,
            &at(1.2, 0.0, 45.0),
            &unit
        ));
        assert!(!boxes_overlap(
            &at(0.0, 0.0, 0.0),
            &unit,
            &at(1.22, 0.0, 45.0),
            &unit
        ));
        // Diagonal, 45 deg each about z: only the corner directions matter.
        assert!(!boxes_overlap(
            &at(0.0, 0.0, 45.0),
            &unit,
            &at(1.0, 1.0, 45.0),
            &unit
        ));
    }
}
