//! Prints the scripted operator's progress once a second (a diagnostic for the demonstrator).
use rov_agent::config::SimConfig;
use rov_agent::demonstrator::{record, OperatorConfig};
use shared::scene::Scene;

fn main() {
    let seed = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(21);
    let op = OperatorConfig { timeout_s: 8.0, ..OperatorConfig::default() };
    match record(&SimConfig::default(), &Scene::default(), seed, &op) {
        Ok(r) => println!("ok: grasped {} dist {} dur {}", r.grasped, r.final_distance_m, r.trajectory.duration()),
        Err(e) => println!("error: {e}"),
    }
}
