//! The physical grip: jaws closed on the valve bar tie the arm, and the vehicle with it, to the
//! panel. Driven through the simulation directly: the arm servos its tool onto the valve's grasp
//! pose, the jaws close, and then the thrust is cut, pushed or the jaws opened.
#![allow(clippy::unwrap_used)]

use nalgebra::Vector3;
use rov_agent::sim::{ArmCommand, ControlInput, VehicleCommand, JAW_FRICTION};
use rov_agent::{SimConfig, Simulation};
use shared::models::scene::Scene;
use shared::models::vehicle::CurrentConfig;
use shared::wire::protocol::{GripperCommand, Mode};

fn run(sim: &mut Simulation, seconds: f64, input: &ControlInput) {
    let ticks = (seconds / sim.config().control_dt()).round() as u64;
    for _ in 0..ticks {
        sim.tick(input);
    }
}

/// A vehicle holding station whose jaws have closed on the valve bar.
fn gripping(config: SimConfig, seed: u64) -> Simulation {
    let scene = Scene::default();
    let valve = scene.valve();
    let mut sim = Simulation::new(config, scene, seed).unwrap();
    let reach = ControlInput {
        vehicle: VehicleCommand::HoldHere,
        arm: ArmCommand::EndEffectorWorld(valve),
        gripper: None,
        master: None,
        mode: Mode::StationKeeping,
    };
    run(&mut sim, 8.0, &reach);
    let close = ControlInput {
        gripper: Some(GripperCommand::Close),
        ..reach
    };
    for _ in 0..200 {
        sim.tick(&close);
        if sim.gripper().grasped {
            return sim;
        }
    }
    panic!(
        "the jaws did not close on the bar: {:?}, tool {:?}",
        sim.gripper(),
        sim.ee_pose_world()
    );
}

fn strong_current() -> SimConfig {
    SimConfig {
        current: CurrentConfig::named("strong").unwrap(),
        ..SimConfig::default()
    }
}

const THRUST_OFF: ControlInput = ControlInput {
    vehicle: VehicleCommand::ThrustersOff,
    arm: ArmCommand::Hold,
    gripper: None,
    master: None,
    mode: Mode::StationKeeping,
};

#[test]
fn with_the_thrust_cut_for_2_s_in_the_strong_current_the_jaws_stay_on_the_handle() {
    let mut sim = gripping(strong_current(), 3);
    let vehicle_at_grasp = sim.vehicle_isometry().translation.vector;
    let status = sim.status("rov-1");
    assert_eq!(status.gripper.grip_force_n, 4400.0);
    assert!(status.gripper.hold_wrench.is_some());

    let mut worst = 0.0f64;
    for _ in 0..100 {
        sim.tick(&THRUST_OFF);
        worst = worst.max(sim.grip_drift_m().unwrap_or(f64::INFINITY));
        assert!(sim.gripper().grasped, "the grip let go at {} s", sim.time());
    }
    let moved = (sim.vehicle_isometry().translation.vector - vehicle_at_grasp).norm();
    println!(
        "thrust off 2 s: jaws' grip point moved {:.3} mm, vehicle {:.1} mm, hold {:?}",
        worst * 1e3,
        moved * 1e3,
        sim.gripper().hold_wrench
    );
    assert!(worst < 0.002, "the jaws moved {worst} m on the handle");

    // The same 2 s without the grip: the current carries the jaws away.
    let mut free = Simulation::new(strong_current(), Scene::default(), 3).unwrap();
    run(&mut free, 8.0, &ControlInput::station_keeping());
    let before = free.ee_isometry_world().translation.vector;
    run(&mut free, 2.0, &THRUST_OFF);
    let drift = (free.ee_isometry_world().translation.vector - before).norm();
    println!("without the grip: the jaws drifted {:.1} mm", drift * 1e3);
    assert!(drift > 5.0 * worst.max(1e-3), "drift {drift} m");
}

/// At rest the forces on vehicle and arm sum to zero. In still water, dynamic positioning is told
/// to hold the gripping vehicle 4 cm from where the grip keeps it, so it pushes against the grip
/// with a force that grows slowly with its integrator. The hold wrench (the momentum balance of
/// vehicle and arm) must then be, with its sign reversed, what pushes them: the thrusters'
/// measured thrusts along their axes and the vehicle's buoyancy less its weight, both as the rigid
/// body integrator is given them (scaled per body axis by its mass over the axis' mass with added
/// mass: the integrator has one mass for all three axes), and the arm links' weight in water.
#[test]
fn the_hold_wrench_balances_the_thrust_of_a_vehicle_at_rest() {
    let still = SimConfig {
        current: CurrentConfig::still(),
        ..SimConfig::default()
    };
    let mut sim = gripping(still, 1);
    let mut station = sim.vehicle_pose();
    station.position[0] -= 0.03;
    station.position[1] += 0.03;
    let hold = ControlInput {
        vehicle: VehicleCommand::Hold(station),
        ..THRUST_OFF
    };
    run(&mut sim, 10.0, &hold);
    let profile = sim.config().profile.clone();
    let hydro = sim.hydrodynamics().clone();
    let rho = sim.config().water_density;
    let g = shared::models::vehicle::G;
    let scale =
        Vector3::from_fn(|i, _| hydro.integrator_mass() / (hydro.mass + hydro.added_mass[i]));
    let arm_weight = (profile.arm.mass_kg - rho * profile.arm.displaced_volume_m3) * g;
    let (mut held, mut pushed, mut speed, mut drift) =
        (Vector3::zeros(), Vector3::zeros(), 0.0f64, 0.0f64);
    let n = 250;
    for _ in 0..n {
        sim.tick(&hold);
        let w = sim.gripper().hold_wrench.expect("the grip let go");
        held += Vector3::new(w[0], w[1], w[2]) / f64::from(n);
        let r = sim.vehicle_isometry().rotation;
        let thrust: Vector3<f64> = profile
            .thrusters
            .iter()
            .zip(sim.thrusts())
            .map(|(t, f)| Vector3::from(t.direction).normalize() * *f)
            .sum();
        let restoring = r.inverse() * Vector3::z() * (hydro.weight - hydro.buoyancy);
        let on_vehicle = r * (thrust + restoring).component_mul(&scale);
        pushed += (on_vehicle + Vector3::z() * arm_weight) / f64::from(n);
        speed = speed.max(sim.body_velocity().fixed_rows::<3>(0).norm());
        drift = drift.max(sim.grip_drift_m().unwrap());
    }
    println!(
        "thrust, buoyancy and weight push {pushed:?} N, the bar holds {held:?} N; vehicle speed up \
         to {:.1} mm/s, grip point moved up to {:.3} mm",
        speed * 1e3,
        drift * 1e3
    );
    assert!(speed < 0.01, "the vehicle is not at rest: {speed} m/s");
    assert!(
        (held + pushed).norm() < 0.03 * pushed.norm(),
        "the bar held {held:?} N against {pushed:?} N"
    );
    assert!(drift < 1e-3, "the grip point moved {drift} m");
}

/// A pull along the bar beyond the jaws' friction slides them along it and off its end; the grip
/// is lost and the status says so. Opening the jaws clears it.
#[test]
fn a_pull_along_the_bar_beyond_the_friction_slides_the_jaws_off_it() {
    let mut weak = SimConfig {
        current: CurrentConfig::still(),
        ..SimConfig::default()
    };
    weak.profile.arm.grip_force_n = 200.0;
    let friction = 2.0 * JAW_FRICTION * weak.profile.arm.grip_force_n;
    let mut sim = gripping(weak, 1);
    // The bar is vertical (along z, down): heave down at four times the friction.
    let pull = ControlInput {
        vehicle: VehicleCommand::Wrench([0.0, 0.0, 4.0 * friction, 0.0, 0.0, 0.0]),
        ..THRUST_OFF
    };
    // While the jaws slide (faster than 1 mm/s), the bar holds them with the friction, no more.
    let (mut lost_at, mut last_slid) = (None, 0.0);
    let (mut sliding, mut sum, mut most) = (0u32, 0.0, 0.0f64);
    for _ in 0..500 {
        sim.tick(&pull);
        let g = sim.gripper();
        if !g.grasped {
            lost_at = Some(sim.time());
            break;
        }
        let (Some(w), Some(slid)) = (g.hold_wrench, g.slid_m) else {
            continue;
        };
        if (slid - last_slid).abs() / sim.config().control_dt() > 1e-3 {
            sliding += 1;
            sum += w[2].abs();
            most = most.max(w[2].abs());
        }
        last_slid = slid;
    }
    let lost_at = lost_at.expect("the grip held a pull of four times its friction");
    let mean = sum / f64::from(sliding.max(1));
    println!(
        "lost at {lost_at:.2} s after {sliding} ticks of sliding; the bar held {mean:.1} N on \
         average and {most:.1} N at most along it (friction {friction:.0} N)"
    );
    assert!(sliding > 10, "{sliding} ticks of sliding");
    assert!((mean - friction).abs() < 0.03 * friction, "mean {mean} N");
    assert!(most < 1.1 * friction, "at most {most} N");
    let status = sim.status("rov-1");
    assert!(
        status
            .alerts
            .iter()
            .any(|a| a.contains("slid out of the jaws")),
        "{:?}",
        status.alerts
    );
    assert_eq!(status.gripper.grip_force_n, 0.0);
    run(
        &mut sim,
        0.5,
        &ControlInput {
            gripper: Some(GripperCommand::Open),
            ..ControlInput::station_keeping()
        },
    );
    assert!(!sim
        .status("rov-1")
        .alerts
        .iter()
        .any(|a| a.contains("jaws")));
}

/// Opening the jaws releases the vehicle from the panel: with the thrust off it drifts again.
#[test]
fn opening_the_jaws_releases_the_hold() {
    let mut sim = gripping(strong_current(), 2);
    run(
        &mut sim,
        2.0,
        &ControlInput {
            gripper: Some(GripperCommand::Open),
            ..ControlInput::station_keeping()
        },
    );
    let g = sim.gripper();
    assert!(
        !g.grasped && g.hold_wrench.is_none() && g.opening > 0.9,
        "{g:?}"
    );
    let before = sim.vehicle_isometry().translation.vector;
    run(&mut sim, 2.0, &THRUST_OFF);
    let drift = (sim.vehicle_isometry().translation.vector - before).norm();
    assert!(drift > 0.01, "released vehicle moved only {drift} m");
}
