//! Prints the free roll response of the bare vehicle (a diagnostic).
use nalgebra::UnitQuaternion;
use rov_agent::config::SimConfig;
use rov_agent::sim::{ControlInput, Simulation, VehicleCommand};
use shared::pose::Pose;
use shared::scene::Scene;
use shared::vehicle::CurrentConfig;

fn main() {
    let mut c = SimConfig::default();
    c.arm_enabled = std::env::args().nth(1).is_some();
    c.current = CurrentConfig::still();
    let q = UnitQuaternion::from_euler_angles(5f64.to_radians(), 0.0, 0.0);
    let mut scene = Scene::default();
    scene.vehicle_start = Pose::new([0.0, 0.0, 95.0], [q.w, q.i, q.j, q.k]);
    let mut sim = Simulation::new(c, scene, 1).unwrap();
    let cmd = ControlInput { vehicle: VehicleCommand::ThrustersOff, ..ControlInput::station_keeping() };
    println!("mass props {:?}", sim.vehicle_mass_properties());
    for k in 0..40 {
        sim.tick(&cmd);
        println!("{k} rpy {:?} nu {:?} joints {:?}", sim.rpy(), sim.body_velocity().as_slice(), sim.joints());
    }
}
