//! A learned skill executed by the vehicle's command handling (`AgentCore`, the code the real agent
//! runs) on the simulated vehicle, in process: the grip must end well inside the task tolerance.
//! Before the goal's velocity was fed forward into the executor it ended 7-10.5 mm off (the DMP
//! trailed the goal of the drifting base by (D/K) tau |g'|), and the jaws closed only at the settle
//! timeout; see docs/vehicle.md, "Grip accuracy on a drifting base".
#![allow(clippy::unwrap_used)]

use rov_agent::core::{AgentCore, CoreConfig, Message};
use rov_agent::{SimConfig, Simulation};
use shared::demo::DemonstrationSet;
use shared::keys;
use shared::protocol::{skill_sha256, AuthKey, Command, FinalError, Outcome, Reply, ReplyBody, SignedCommand, Tolerance, DEFAULT_SITE_SECRET};
use shared::scene::Scene;
use shared::skill::{learn, LearnParams};

const VEHICLE: &str = "rov-1";

/// Runs one execution; returns the outcome, the final error and the time from the command to the result.
fn execute(seed: u64) -> (Outcome, FinalError, f64, f64) {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../examples/valve-grip-demos.json");
    let demos: DemonstrationSet = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let (skill, _) = learn(&demos, &LearnParams::default()).unwrap();
    let document: serde_json::Value = serde_json::from_str(&skill.without_band().to_json()).unwrap();
    let sha256 = skill_sha256(&document);
    let key = AuthKey::derive(DEFAULT_SITE_SECRET.as_bytes(), VEHICLE).unwrap();
    let scene = Scene::default();
    let target = scene.valve;
    let mut sim = Simulation::new(SimConfig::default(), scene, seed).unwrap();
    let mut core = AgentCore::new(CoreConfig::new(VEHICLE, key.clone()));
    for _ in 0..100 {
        core.step(&mut sim, Vec::new());
    }
    let msg = |id: &str, seq: u64, c: Command| Message {
        key: keys::cmd(VEHICLE, c.kind()),
        payload: SignedCommand::sign(&key, VEHICLE, id, seq, c).to_bytes(),
    };
    core.step(&mut sim, vec![msg("u", 1, Command::UploadSkill { skill_id: "grip".into(), sha256: sha256.clone(), skill: document })]);
    let t0 = sim.time();
    let exec = Command::Execute { skill_id: "grip".into(), sha256, target, tolerance: Tolerance::default(), deadline_s: 60.0 };
    let mut out = core.step(&mut sim, vec![msg("x", 2, exec)]);
    while sim.time() - t0 < 65.0 {
        for m in &out.messages {
            let Ok(r) = serde_json::from_slice::<Reply>(&m.payload) else { continue };
            if let ReplyBody::Result { outcome, final_error, .. } = r.body {
                if r.command_id == "x" {
                    return (outcome, final_error.unwrap(), sim.time() - t0, skill.duration());
                }
            }
        }
        out = core.step(&mut sim, Vec::new());
    }
    panic!("seed {seed}: no result");
}

#[test]
fn a_learned_skill_grips_the_valve_well_inside_the_tolerance_and_closes_before_the_settle_timeout() {
    let settle_timeout = CoreConfig::new(VEHICLE, AuthKey::derive(DEFAULT_SITE_SECRET.as_bytes(), VEHICLE).unwrap()).settle_timeout_s;
    for seed in 1..=3 {
        let (outcome, err, took, duration) = execute(seed);
        println!("seed {seed}: {outcome:?} {:.2} mm {:.3} deg after {took:.2} s (skill {duration:.2} s)", err.position_m * 1e3, err.orientation_rad.to_degrees());
        assert_eq!(outcome, Outcome::Succeeded, "seed {seed}");
        assert!(err.position_m < 0.004, "seed {seed}: {err:?}");
        assert!(err.orientation_rad < 0.01, "seed {seed}: {err:?}");
        // The jaws start closing before the settle timeout would force them: a forced close ends
        // later than duration + timeout + the jaws' travel to the bar (~1.2 s of the 2 s stroke).
        assert!(took < duration + settle_timeout + 0.5, "seed {seed}: result after {took} s");
    }
}
