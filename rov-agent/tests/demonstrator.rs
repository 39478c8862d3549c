//! The scripted operator grips the valve through the teleop mapping, and the recording is a valid
//! demonstration in the manipulator base frame.

use rov_agent::camera::{encode_png, render, CameraConfig};
use rov_agent::config::SimConfig;
use rov_agent::demonstrator::{record, record_set, OperatorConfig};
use rov_agent::sim::Simulation;
use rov_agent::world::{TAG_ARM, TAG_PANEL, TAG_VALVE};
use shared::models::scene::Scene;
use shared::pose::Pose;

#[test]
fn a_scripted_demonstration_ends_with_the_gripper_closed_on_the_valve() {
    let cfg = SimConfig::default();
    let scene = Scene::default();
    let rec = record(&cfg, &scene, 21, &OperatorConfig::default()).unwrap();
    assert!(
        rec.grasped,
        "not grasped; tool {} m from the valve",
        rec.final_distance_m
    );
    // On the 0.2 m bar, within the jaws' capture distance of its axis.
    assert!(
        rec.final_distance_m < 0.06,
        "tool {} m from the valve",
        rec.final_distance_m
    );
    rec.trajectory.validate(0).unwrap();
    let d = rec.trajectory.duration();
    assert!(d > 3.0 && d < 60.0, "duration {d} s");
    // The recording is in the base frame: it ends near the valve as seen from the base at start...
    let base = {
        let sim = Simulation::new(cfg.clone(), scene.clone(), 21).unwrap();
        sim.arm_base_isometry()
    };
    let valve_in_base = Pose::from_isometry(&(base.inverse() * scene.valve().to_isometry()));
    let last = rec.trajectory.position.last().copied().unwrap();
    let end_err = ((last[0] - valve_in_base.position[0]).powi(2)
        + (last[1] - valve_in_base.position[1]).powi(2)
        + (last[2] - valve_in_base.position[2]).powi(2))
    .sqrt();
    assert!(
        end_err < 0.1,
        "last sample {end_err} m from the valve in the base frame"
    );
    // ...and the current made the base sway while the operator worked.
    assert!(
        rec.max_base_sway_m > 1e-3,
        "no floating-base motion: {} m",
        rec.max_base_sway_m
    );

    // Another operator on another day: a different, equally successful demonstration.
    let other = record(&cfg, &scene, 22, &OperatorConfig::default()).unwrap();
    assert!(other.grasped);
    assert_ne!(other.trajectory.position, rec.trajectory.position);
}

#[test]
fn the_camera_sees_panel_valve_and_arm_and_encodes_png() {
    let sim = Simulation::new(SimConfig::default(), Scene::default(), 1).unwrap();
    let cam = CameraConfig::default();
    let img = render(&sim, &cam);
    assert_eq!(img.rgb.len(), (cam.width * cam.height * 3) as usize);
    // Count what the rays hit, through the same ray cast the renderer uses.
    let body = sim.vehicle_isometry();
    let p = &sim.config().profile;
    let origin = body * nalgebra::Point3::from(nalgebra::Vector3::from(p.camera_position_m));
    let tilt =
        nalgebra::UnitQuaternion::from_axis_angle(&nalgebra::Vector3::y_axis(), -p.camera_tilt_rad);
    let (mut panel, mut valve, mut arm) = (0, 0, 0);
    let half = (cam.fov_deg.to_radians() * 0.5).tan();
    for row in 0..cam.height {
        for col in 0..cam.width {
            let sx = (2.0 * (col as f64 + 0.5) / cam.width as f64 - 1.0) * half;
            let sy = (2.0 * (row as f64 + 0.5) / cam.height as f64 - 1.0) * half * 0.75;
            let dir = (body.rotation * tilt * nalgebra::Vector3::new(1.0, sx, sy)).normalize();
            match sim.cast_ray(&origin, &dir, cam.range_m).map(|h| h.0) {
                Some(TAG_PANEL) => panel += 1,
                Some(TAG_VALVE) => valve += 1,
                Some(t) if t >= TAG_ARM => arm += 1,
                _ => {}
            }
        }
    }
    assert!(
        panel > 100 && valve > 5 && arm > 20,
        "panel {panel}, valve {valve}, arm {arm} pixels"
    );
    let png = encode_png(&img).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    assert!(
        png.len() > 500 && png.len() < 100_000,
        "{} bytes",
        png.len()
    );
}

/// The demonstrator on thirty seeds (thirty operators and current realisations) in one run: every
/// demonstration ends grasped, with the tool on the bar, and every recorded pose is finite and
/// within the arm's reach of its base. This is the case that diverged ("tool 6.7e14 m from the
/// valve") when the vehicle's torques were never reset between physics steps.
#[test]
fn thirty_seeds_all_grasp_and_stay_physical() {
    let cfg = SimConfig::default();
    let scene = Scene::default();
    let reach = rov_agent::sim::Simulation::new(cfg.clone(), scene.clone(), 0)
        .unwrap()
        .arm_model()
        .reach();
    let (set, recs) = record_set(&cfg, &scene, 30, 1, &OperatorConfig::default()).unwrap();
    assert_eq!(set.demonstrations.len(), 30);
    for (k, r) in recs.iter().enumerate() {
        let seed = k + 1;
        assert!(r.grasped, "seed {seed}: not grasped");
        assert!(
            r.final_distance_m < rov_agent::sim::GRASP_CAPTURE_M,
            "seed {seed}: {} m",
            r.final_distance_m
        );
        assert!(
            r.max_base_sway_m < 1.0,
            "seed {seed}: base sway {} m",
            r.max_base_sway_m
        );
        for p in &r.trajectory.position {
            let n = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
            assert!(
                n.is_finite() && n <= reach * 1.01,
                "seed {seed}: tool at {p:?} ({n} m from the base, reach {reach} m)"
            );
        }
        assert!(
            r.trajectory
                .orientation
                .iter()
                .flatten()
                .all(|v| v.is_finite()),
            "seed {seed}"
        );
    }
}
