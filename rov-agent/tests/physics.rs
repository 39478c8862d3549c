//! The vehicle's physics against hand calculations and invariants, through the real rapier world.

use nalgebra::{UnitQuaternion, Vector3};
use rov_agent::config::{work_class, SimConfig};
use rov_agent::sim::{ArmCommand, ControlInput, IkStatus, Simulation, VehicleCommand};
use shared::models::scene::Scene;
use shared::models::vehicle::{CurrentConfig, Hydrodynamics, G, SEAWATER_DENSITY};
use shared::pose::Pose;
use shared::wire::protocol::{GripperCommand, Mode};

fn input(vehicle: VehicleCommand) -> ControlInput {
    ControlInput {
        vehicle,
        ..ControlInput::station_keeping()
    }
}

/// The work-class body alone (no arm), trimmed neutral, in still water.
fn bare_config() -> SimConfig {
    let mut p = work_class();
    p.displaced_volume_m3 = p.mass_kg / SEAWATER_DENSITY;
    p.centre_of_buoyancy_m = [0.0, 0.0, -0.15];
    let mut c = SimConfig::with_profile(p);
    c.arm_enabled = false;
    c.current = CurrentConfig::still();
    c
}

fn run(sim: &mut Simulation, cmd: &ControlInput, seconds: f64) {
    let n = (seconds * sim.config().control_hz).round() as usize;
    for _ in 0..n {
        sim.tick(cmd);
    }
}

/// Holds station at `target` for `seconds`; the largest position (m) and attitude (deg) error seen.
fn worst_hold_error(sim: &mut Simulation, target: Pose, seconds: f64) -> (f64, f64) {
    let (mut worst_pos, mut worst_ang) = (0.0f64, 0.0f64);
    for _ in 0..(seconds * sim.config().control_hz).round() as usize {
        sim.tick(&ControlInput::hold_at(target));
        worst_pos = worst_pos.max((sim.vehicle_pose().translation() - target.translation()).norm());
        worst_ang = worst_ang.max(
            sim.vehicle_pose()
                .rotation()
                .angle_to(&target.rotation())
                .to_degrees(),
        );
    }
    (worst_pos, worst_ang)
}

#[test]
fn neutral_body_stays_put_and_surplus_buoyancy_rises_at_the_damping_terminal_speed() {
    let cfg = bare_config();
    let scene = Scene::default();
    let mut sim = Simulation::new(cfg.clone(), scene.clone(), 1).unwrap();
    run(&mut sim, &input(VehicleCommand::ThrustersOff), 60.0);
    let drift = (sim.vehicle_pose().translation() - scene.vehicle_start.translation()).norm();
    assert!(drift < 1e-3, "neutral vehicle drifted {drift} m in 60 s");

    // 20 kg of extra buoyancy: it rises until heave damping balances 20 g newtons.
    let mut light = cfg.clone();
    light.profile.displaced_volume_m3 += 20.0 / SEAWATER_DENSITY;
    let hydro = Hydrodynamics::from_profile(&light.profile, SEAWATER_DENSITY);
    let surplus = hydro.buoyancy - hydro.weight;
    assert!((surplus - 20.0 * G).abs() < 1e-6);
    let expected = hydro.terminal_speed(2, -surplus);
    let mut sim = Simulation::new(light, scene, 1).unwrap();
    run(&mut sim, &input(VehicleCommand::ThrustersOff), 40.0);
    let w = sim.body_velocity()[2];
    assert!(w < 0.0, "rises (z down)");
    assert!(
        (w - expected).abs() / expected.abs() < 0.01,
        "heave {w} vs hand {expected}"
    );
}

#[test]
fn roll_oscillates_at_the_restoring_moment_natural_frequency() {
    // No damping: the period is 2 pi sqrt((I_xx + K_pdot) / (B BG)), which checks the restoring
    // moment and that the rotational added mass is in the inertia.
    let mut cfg = bare_config();
    cfg.profile.linear_damping = [0.0; 6];
    cfg.profile.quadratic_damping = [0.0; 6];
    let phi0 = 5f64.to_radians();
    let q = UnitQuaternion::from_euler_angles(phi0, 0.0, 0.0);
    let scene = Scene {
        vehicle_start: Pose::new([0.0, 0.0, 95.0], [q.w, q.i, q.j, q.k]),
        ..Scene::default()
    };
    let hydro = Hydrodynamics::from_profile(&cfg.profile, SEAWATER_DENSITY);
    // The hand calculation of the moment itself.
    let moment = hydro.restoring(&q.to_rotation_matrix())[3];
    let hand = -(SEAWATER_DENSITY * cfg.profile.displaced_volume_m3 * G) * 0.15 * phi0.sin();
    assert!(
        (moment - hand).abs() < 1e-6 * hand.abs(),
        "{moment} vs {hand}"
    );
    let period = std::f64::consts::TAU / hydro.roll_natural_frequency();
    let mut sim = Simulation::new(cfg, scene, 1).unwrap();
    let mut crossings = Vec::new();
    let mut last = sim.rpy()[0];
    for _ in 0..(4.5 * period * 50.0) as usize {
        sim.tick(&input(VehicleCommand::ThrustersOff));
        let roll = sim.rpy()[0];
        if last > 0.0 && roll <= 0.0 {
            // Linear interpolation of the downward zero crossing.
            crossings.push(sim.time() - 0.02 * roll / (roll - last));
        }
        last = roll;
    }
    assert!(crossings.len() >= 4, "{crossings:?}");
    let measured = (crossings[crossings.len() - 1] - crossings[0]) / (crossings.len() - 1) as f64;
    assert!(
        (measured - period).abs() / period < 0.01,
        "period {measured} vs hand {period}"
    );
    // No energy gain without damping: the amplitude stays at 5 deg (within 5 % after 5 periods;
    // rapier's f32 semi-implicit integration drifts by about 2 %).
    let mut peak: f64 = 0.0;
    for _ in 0..(period * 50.0) as usize {
        sim.tick(&input(VehicleCommand::ThrustersOff));
        peak = peak.max(sim.rpy()[0].abs());
    }
    assert!(
        (peak - phi0).abs() / phi0 < 0.05,
        "amplitude {peak} vs {phi0}"
    );
}

#[test]
fn constant_surge_thrust_reaches_the_terminal_speed_of_the_damping_model() {
    let cfg = bare_config();
    let hydro = Hydrodynamics::from_profile(&cfg.profile, SEAWATER_DENSITY);
    // Astern, away from the panel in front of the vehicle.
    let force = -2000.0;
    let expected = hydro.terminal_speed(0, force);
    let mut sim = Simulation::new(cfg, Scene::default(), 1).unwrap();
    // A box moving straight is directionally unstable (the Munk moment turns it broadside), so the
    // test holds the heading with a yaw moment; surge gets exactly `force`.
    for _ in 0..(60 * 50) {
        let yaw = sim.rpy()[2];
        let r = sim.body_velocity()[5];
        let n = -4000.0 * yaw - 6000.0 * r;
        sim.tick(&input(VehicleCommand::Wrench([
            force, 0.0, 0.0, 0.0, 0.0, n,
        ])));
    }
    let u = sim.body_velocity()[0];
    assert!(
        (u - expected).abs() / expected.abs() < 0.01,
        "surge {u} m/s vs hand {expected} m/s; nu {:?} rpy {:?} thrust {:?} pose {:?}",
        sim.body_velocity().as_slice(),
        sim.rpy(),
        sim.thrusts(),
        sim.vehicle_pose()
    );
    let thrust: f64 = sim
        .thrusts()
        .iter()
        .take(4)
        .map(|t| t * std::f64::consts::FRAC_1_SQRT_2)
        .sum();
    assert!(
        (thrust - force).abs() < 1.0,
        "allocated surge thrust {thrust}"
    );
}

#[test]
fn ten_minutes_of_aggressive_commands_do_not_pump_energy() {
    let cfg = SimConfig {
        current: CurrentConfig {
            speed: 0.5,
            ..CurrentConfig::default()
        },
        ..SimConfig::default()
    };
    let hydro = Hydrodynamics::from_profile(&cfg.profile, SEAWATER_DENSITY);
    let mut sim = Simulation::new(cfg.clone(), Scene::default(), 3).unwrap();
    // Bang-bang wrenches far beyond the thrusters on every axis, switching every 2 s, and the arm
    // slewing between two far-apart configurations.
    let big = [1e5, -1e5, 1e5, -3e4, 3e4, -3e4];
    let far_a = [1.2, 0.8, -2.0, 2.0, 1.5, 2.5];
    let far_b = [-1.2, -1.0, -0.3, -2.0, -1.5, -2.5];
    let mut max_first = 0.0f64;
    let mut max_second = 0.0f64;
    let mut max_speed = 0.0f64;
    let ticks = 600 * 50;
    for k in 0..ticks {
        let phase = (k / 100) % 6;
        let mut w = [0.0; 6];
        w[phase] = if (k / 600) % 2 == 0 {
            big[phase]
        } else {
            -big[phase]
        };
        let arm = if (k / 150) % 2 == 0 { far_a } else { far_b };
        sim.tick(&ControlInput {
            vehicle: VehicleCommand::Wrench(w),
            arm: ArmCommand::Joints(arm),
            gripper: None,
            master: None,
            mode: Mode::StationKeeping,
        });
        let e = sim.kinetic_energy();
        assert!(e.is_finite(), "energy not finite at tick {k}");
        if k < ticks / 2 {
            max_first = max_first.max(e);
        } else {
            max_second = max_second.max(e);
        }
        let nu = sim.body_velocity();
        max_speed = max_speed.max(Vector3::new(nu[0], nu[1], nu[2]).norm());
    }
    assert!(
        max_second <= 1.25 * max_first,
        "energy grew: first half {max_first} J, second half {max_second} J"
    );
    // Bound from the damping model: full thrust on one axis cannot drive the vehicle faster than
    // the terminal speed at the whole fleet's thrust, plus the current.
    let total_thrust: f64 = cfg.profile.thrusters.iter().map(|t| t.max_forward_n).sum();
    let bound = hydro.terminal_speed(0, total_thrust) + 0.5 + 0.2;
    assert!(
        max_speed < bound,
        "speed {max_speed} above the damping bound {bound}"
    );
    // Let go: with thrusters off and the arm held, the damping takes the energy out.
    let at_release = sim.kinetic_energy();
    run(&mut sim, &input(VehicleCommand::ThrustersOff), 60.0);
    let later = sim.kinetic_energy();
    assert!(
        later < 0.05 * at_release.max(1.0) + 50.0,
        "energy {at_release} J -> {later} J after 60 s"
    );
}

#[test]
fn dynamic_positioning_holds_within_5_cm_and_2_degrees_in_the_default_current() {
    let cfg = SimConfig::default();
    assert!(
        cfg.current.speed > 0.2,
        "the default current is a real current"
    );
    let scene = Scene::default();
    let target = scene.vehicle_start;
    let mut sim = Simulation::new(cfg, scene, 5).unwrap();
    run(&mut sim, &ControlInput::hold_at(target), 30.0);
    let (worst_pos, worst_ang) = worst_hold_error(&mut sim, target, 90.0);
    assert!(worst_pos < 0.05, "position error up to {worst_pos} m");
    assert!(worst_ang < 2.0, "attitude error up to {worst_ang} deg");
    assert!(sim.current().norm() > 0.1, "current {}", sim.current());
}

#[test]
fn arm_tracks_reachable_targets_within_a_millimetre_and_reports_unreachable_ones() {
    let mut sim = Simulation::new(SimConfig::default(), Scene::default(), 2).unwrap();
    let target = Pose::new([1.1, 0.1, 0.3], [1.0, 0.0, 0.0, 0.0]);
    let cmd = ControlInput {
        arm: ArmCommand::EndEffector(target),
        ..ControlInput::station_keeping()
    };
    run(&mut sim, &cmd, 15.0);
    assert!(
        matches!(sim.ik_status(), IkStatus::Converged { .. }),
        "{:?}",
        sim.ik_status()
    );
    let reached = sim.ee_pose_base();
    let err = (reached.translation() - target.translation()).norm();
    assert!(err < 1e-3, "tool {err} m from its target");
    assert!(reached.rotation().angle_to(&target.rotation()) < 5e-3);
    // Shared FK of the measured joints agrees with the physics tool pose (f32 physics).
    let fk = sim.arm_model().forward(&sim.joints());
    assert!((fk.translation.vector - reached.translation()).norm() < 2e-4);

    let far = Pose::new([2.6, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]);
    let cmd = ControlInput {
        arm: ArmCommand::EndEffector(far),
        ..ControlInput::station_keeping()
    };
    run(&mut sim, &cmd, 2.0);
    match sim.ik_status() {
        IkStatus::NotConverged { position_error, .. } => assert!(position_error > 0.5),
        other => panic!("expected not converged, got {other:?}"),
    }
    assert!(sim
        .status("rov-1")
        .alerts
        .iter()
        .any(|a| a.contains("out of reach")));
}

#[test]
fn the_arms_load_is_fed_forward_so_the_vehicle_holds_its_start_pose_from_the_first_tick() {
    let cfg = SimConfig {
        current: CurrentConfig::still(),
        ..SimConfig::default()
    };
    let arm = cfg.profile.arm.clone();
    let scene = Scene::default();
    let start = scene.vehicle_start;
    let mut sim = Simulation::new(cfg, scene, 4).unwrap();
    // The feed-forward's heave force is the arm's weight less its buoyancy (level vehicle).
    let w = sim.arm_static_wrench_body();
    let net = (arm.mass_kg - SEAWATER_DENSITY * arm.displaced_volume_m3) * G;
    assert!(
        (w[2] - net).abs() < 1e-3 * net.abs().max(1.0),
        "heave {} N vs {net} N",
        w[2]
    );
    // Without it the vehicle sank ~22 cm and pitched ~8.6 degrees in its first 5 s while the DP's
    // slow integral took the load up.
    let (worst_pos, worst_ang) = worst_hold_error(&mut sim, start, 10.0);
    println!(
        "first 10 s: worst {:.1} mm, {:.2} deg",
        worst_pos * 1e3,
        worst_ang
    );
    assert!(worst_pos < 0.02, "position error up to {worst_pos} m");
    assert!(worst_ang < 1.0, "attitude error up to {worst_ang} deg");
}

#[test]
fn arm_motion_pushes_the_base_and_dynamic_positioning_brings_it_back() {
    let cfg = SimConfig {
        current: CurrentConfig::still(),
        ..SimConfig::default()
    };
    let scene = Scene::default();
    let start = scene.vehicle_start;
    let mut sim = Simulation::new(cfg, scene, 4).unwrap();
    run(&mut sim, &ControlInput::hold_at(start), 10.0);
    let before = sim.vehicle_pose().translation();
    // Swing the arm out to starboard and up, fast.
    let swing = ControlInput {
        arm: ArmCommand::Joints([1.5, 0.9, -0.6, 0.0, 0.5, 0.0]),
        ..ControlInput::hold_at(start)
    };
    let mut max_disp = 0.0f64;
    let mut max_tilt = 0.0f64;
    for _ in 0..(6 * 50) {
        sim.tick(&swing);
        max_disp = max_disp.max((sim.vehicle_pose().translation() - before).norm());
        max_tilt = max_tilt.max(sim.vehicle_pose().rotation().angle_to(&start.rotation()));
    }
    assert!(
        max_disp > 0.005 || max_tilt > 0.005,
        "the base did not move: {max_disp} m, {max_tilt} rad"
    );
    run(&mut sim, &swing, 40.0);
    let after = (sim.vehicle_pose().translation() - start.translation()).norm();
    assert!(after < 0.01, "DP left the base {after} m off station");
    assert!(
        sim.vehicle_pose()
            .rotation()
            .angle_to(&start.rotation())
            .to_degrees()
            < 1.0
    );
}

#[test]
fn one_seed_one_trajectory_bit_for_bit() {
    let run_once = |seed: u64| {
        let mut sim = Simulation::new(SimConfig::default(), Scene::default(), seed).unwrap();
        let target = Pose::new([1.0, -0.1, 0.2], [1.0, 0.0, 0.0, 0.0]);
        let cmd = ControlInput {
            arm: ArmCommand::EndEffector(target),
            ..ControlInput::station_keeping()
        };
        let mut log = Vec::new();
        for _ in 0..(20 * 50) {
            sim.tick(&cmd);
            let p = sim.vehicle_pose();
            let e = sim.ee_pose_world();
            log.extend(
                p.position
                    .iter()
                    .chain(p.orientation.iter())
                    .chain(e.position.iter())
                    .map(|v| v.to_bits()),
            );
        }
        log
    };
    let a = run_once(9);
    let b = run_once(9);
    assert_eq!(a, b, "same seed, different trajectory");
    assert_ne!(a, run_once(10), "the seed has no effect");
}

#[test]
fn a_resumed_simulation_starts_where_the_vehicle_was_and_holds_station_there() {
    let cfg = SimConfig::default();
    let scene = Scene::default();
    let mut sim = Simulation::new(cfg.clone(), scene.clone(), 3).unwrap();
    // The arm off its ready pose, the jaws closing on nothing.
    let mut joints = sim.joint_targets();
    joints[0] += 0.3;
    joints[1] -= 0.2;
    let work = ControlInput {
        arm: ArmCommand::Joints(joints),
        gripper: Some(GripperCommand::Close),
        ..ControlInput::station_keeping()
    };
    run(&mut sim, &work, 1.0);
    let state = sim.physical_state();
    assert!(state.gripper_closing && state.gripper_opening < 0.9 && state.gripper_opening > 0.0);

    let mut resumed = Simulation::resume(cfg.clone(), scene.clone(), 3, &state).unwrap();
    let start = resumed.physical_state();
    assert!((start.pose.translation() - state.pose.translation()).norm() < 1e-9);
    assert!(start.pose.rotation().angle_to(&state.pose.rotation()) < 1e-9);
    for (a, b) in start.joints.iter().zip(&state.joints) {
        assert!(
            (a - b).abs() < 1e-6,
            "joints {:?} resumed as {:?}",
            state.joints,
            start.joints
        );
    }
    assert_eq!(
        (start.gripper_opening, start.gripper_closing),
        (state.gripper_opening, true)
    );
    assert_eq!(resumed.hold_position(), Some(state.pose.position));
    // Left alone (station keeping, no gripper command) for 10 s in the default current: it stays,
    // the arm stays, the jaws go on closing as they were told before the restart.
    let mut worst_pos = 0.0f64;
    let mut worst_joint = 0.0f64;
    for _ in 0..(10.0 * cfg.control_hz) as usize {
        resumed.tick(&ControlInput::station_keeping());
        worst_pos =
            worst_pos.max((resumed.vehicle_pose().translation() - state.pose.translation()).norm());
        for (a, b) in resumed.joints().iter().zip(&state.joints) {
            worst_joint = worst_joint.max((a - b).abs());
        }
    }
    assert!(worst_pos < 0.05, "moved {worst_pos} m from where it was");
    assert!(worst_joint < 0.02, "a joint moved {worst_joint} rad");
    assert_eq!(
        resumed.physical_state().gripper_opening,
        0.0,
        "the jaws closed"
    );

    // A saved state that is not physical is refused, with what is wrong with it.
    let mut broken = state;
    broken.gripper_opening = 2.0;
    let err = Simulation::resume(cfg, scene, 3, &broken)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("not physical"), "{err}");
}

#[test]
fn flying_in_the_strong_current_keeps_its_course_and_the_hold_after_it_stays_within_75_mm() {
    let cfg = SimConfig {
        current: CurrentConfig::named("strong").unwrap(),
        ..SimConfig::default()
    };
    let scene = Scene::default();
    let mut sim = Simulation::new(cfg, scene.clone(), 7).unwrap();
    run(&mut sim, &ControlInput::hold_at(scene.vehicle_start), 40.0);
    // An operator flies back from the panel at 7.5 cm/s for 6 s, then lets go (the dead-man: hold
    // here).
    let fly = input(VehicleCommand::Velocity {
        linear: [-0.075, 0.0, 0.0],
        yaw_rate: 0.0,
    });
    run(&mut sim, &fly, 6.0);
    let flying = sim.body_velocity();
    assert!(sim.hold_position().is_none(), "no hold point while flying");
    // The velocity loop's integral keeps the course in the cross current (a P loop alone flew
    // -0.036 m/s surge and 0.058 m/s sway here).
    assert!(
        (flying[0] + 0.075).abs() < 0.01 && flying[1].abs() < 0.01 && flying[2].abs() < 0.01,
        "flying at {flying:?} m/s for -0.075 surge"
    );
    let mut worst = 0.0f64;
    let mut point = None;
    for _ in 0..(20.0 * sim.config().control_hz) as usize {
        sim.tick(&ControlInput::station_keeping());
        let p = sim.hold_position().expect("a hold point while holding");
        assert_eq!(*point.get_or_insert(p), p, "the hold point stays");
        let d = Vector3::from(p) - sim.vehicle_pose().translation();
        worst = worst.max(d.norm());
    }
    assert!(sim.current().norm() > 0.35, "current {}", sim.current());
    // Measured 52 mm (2026-12-20): about 34 mm of it is the braking of a critically damped
    // 0.8 rad/s loop from 7.5 cm/s (v / omega / e), the rest the current's changes, which the
    // slow integral follows (38 mm worst over 20 s of hold from rest in the same current).
    assert!(worst < 0.075, "{worst} m from the hold point");
}
