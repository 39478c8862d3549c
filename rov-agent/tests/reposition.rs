//! An execute at a valve the arm cannot reach from where the vehicle holds station: the vehicle
//! flies to the standoff the demonstrations imply, settles, runs the skill and grips; a target no
//! station serves is refused before anything moves. Through `AgentCore`, the code the agent runs.
#![allow(clippy::unwrap_used)]

use rov_agent::core::{AgentCore, CoreConfig, Message};
use rov_agent::{SimConfig, Simulation};
use shared::learning::demo::DemonstrationSet;
use shared::learning::skill::{learn, LearnParams};
use shared::models::scene::Scene;
use shared::pose::Pose;
use shared::wire::keys;
use shared::wire::protocol::{
    AuthKey, Command, ExecutePhase, Outcome, Reply, ReplyBody, SignedCommand, SkillUpload,
    Tolerance,
};

const SECRET: &[u8] = b"reposition test site secret.....";
const VEHICLE: &str = "rov-1";

struct Run {
    outcome: Outcome,
    reason: Option<String>,
    phases: Vec<ExecutePhase>,
    took_s: f64,
    moved_m: [f64; 3],
    /// Where the vehicle ended (world), and the standoff the skill implies for the target.
    end: Pose,
    standoff: Option<Pose>,
    grasped: bool,
    /// The valve the jaws hold at the end.
    held: Option<String>,
    position_error_m: f64,
}

/// The bundled skill executed at `target` on a vehicle in `scene`; returns the execute's result.
fn execute(scene: Scene, target: Pose, seed: u64) -> Run {
    execute_after_moves(scene, &[], target, seed)
}

/// The same, after valves were moved by `MoveValve` commands (each must succeed).
fn execute_after_moves(scene: Scene, moves: &[(&str, Pose)], target: Pose, seed: u64) -> Run {
    let demos = DemonstrationSet::bundled().unwrap();
    let (skill, _) = learn(&demos, &LearnParams::default()).unwrap();
    let upload = SkillUpload::of(&skill).unwrap();
    let sha256 = upload.sha256.clone();
    let key = AuthKey::derive(SECRET, VEHICLE).unwrap();
    let mut sim = Simulation::new(SimConfig::default(), scene, seed).unwrap();
    let mut core = AgentCore::new(CoreConfig::new(VEHICLE, key.clone()));
    for _ in 0..100 {
        core.step(&mut sim, Vec::new());
    }
    let msg = |id: &str, seq: u64, c: Command| {
        Message::new(
            keys::cmd(VEHICLE, c.kind()),
            SignedCommand::sign(&key, VEHICLE, id, seq, c).to_bytes(),
        )
    };
    core.step(&mut sim, upload.messages(&key, VEHICLE, "grip", "u", 1));
    for (k, (valve, pose)) in moves.iter().enumerate() {
        let id = format!("m{k}");
        let moved = Command::MoveValve {
            valve_id: valve.to_string(),
            pose: *pose,
        };
        let out = core.step(&mut sim, vec![msg(&id, 10 + k as u64, moved)]);
        let done = out.messages.iter().any(|m| {
            serde_json::from_slice::<Reply>(&m.payload).is_ok_and(|r| {
                r.command_id == id
                    && matches!(
                        r.body,
                        ReplyBody::Result {
                            outcome: Outcome::Succeeded,
                            ..
                        }
                    )
            })
        });
        assert!(done, "moving {valve} did not succeed");
    }
    let start = sim.vehicle_pose().position;
    let t0 = sim.time();
    let exec = Command::Execute {
        skill_id: "grip".into(),
        sha256,
        target,
        tolerance: Tolerance::default(),
        deadline_s: 120.0,
        upload: None,
        avoid_panels: false,
    };
    let mut out = core.step(&mut sim, vec![msg("x", 100, exec)]);
    let mut phases = Vec::new();
    while sim.time() - t0 < 125.0 {
        for m in &out.messages {
            let Ok(r) = serde_json::from_slice::<Reply>(&m.payload) else {
                continue;
            };
            if r.command_id != "x" {
                continue;
            }
            match r.body {
                ReplyBody::Progress {
                    phase: Some(phase), ..
                } if phases.last() != Some(&phase) => phases.push(phase),
                ReplyBody::Result {
                    outcome,
                    final_error,
                    reason,
                } => {
                    let now = sim.vehicle_pose().position;
                    let profile = &sim.config().profile;
                    let standoff = shared::models::standoff::standoff(
                        &target,
                        &skill.goal(),
                        profile.arm.mount_m,
                        profile.size_m,
                        sim.arm_model(),
                        sim.scene(),
                    )
                    .ok();
                    return Run {
                        end: sim.vehicle_pose(),
                        standoff,
                        outcome,
                        reason,
                        phases,
                        took_s: sim.time() - t0,
                        moved_m: std::array::from_fn(|i| now[i] - start[i]),
                        grasped: sim.gripper().grasped,
                        held: sim.gripper().valve,
                        position_error_m: final_error.map_or(f64::NAN, |e| e.position_m),
                    };
                }
                _ => {}
            }
        }
        out = core.step(&mut sim, Vec::new());
    }
    panic!("no result in 125 s; phases {phases:?}");
}

#[test]
fn a_valve_half_a_metre_across_the_panel_is_reached_by_repositioning_and_gripped() {
    let default = Scene::default();
    let mut valve = default.valve();
    valve.position[1] += 0.5;
    let run = execute(default.with_valve(valve), valve, 2);
    println!(
        "{:?} after {:.1} s, phases {:?}, vehicle moved {:?} m, grip error {:.1} mm",
        run.outcome,
        run.took_s,
        run.phases,
        run.moved_m,
        run.position_error_m * 1e3
    );
    assert_eq!(run.outcome, Outcome::Succeeded, "{:?}", run.reason);
    assert_eq!(
        run.phases,
        [
            ExecutePhase::Transit,
            ExecutePhase::Settle,
            ExecutePhase::Skill,
            ExecutePhase::Grasp
        ]
    );
    // It went to the standoff the demonstrations imply (where the arm base stood relative to the
    // valve), half a metre across and wherever the demonstrated relation puts it.
    let standoff = run.standoff.unwrap();
    let off = (run.end.translation() - standoff.translation()).norm();
    println!("ended {off:.3} m from the standoff {:?}", standoff.position);
    assert!(off < 0.05, "ended {off} m from the standoff");
    assert!(run.moved_m[1] > 0.4, "moved {:?}", run.moved_m);
    assert!(run.grasped);
    assert!(run.position_error_m < 0.01, "{} m", run.position_error_m);
}

#[test]
fn a_target_no_station_serves_is_refused_before_anything_moves() {
    let scene = Scene::default();
    // 3 m in front of the panel, in open water: out of reach, and not a valve on the panel.
    let mut target = scene.valve();
    target.position[0] -= 3.0;
    let run = execute(scene, target, 1);
    assert_eq!(run.outcome, Outcome::Failed);
    let reason = run.reason.unwrap_or_default();
    assert!(
        reason.contains("no station serves it") && reason.contains("not a valve on a panel"),
        "{reason}"
    );
    assert!(run.took_s < 0.1, "refused after {} s", run.took_s);
    let moved = run.moved_m.iter().map(|x| x * x).sum::<f64>().sqrt();
    assert!(moved < 0.01, "the vehicle moved {moved} m");
    assert!(run.phases.is_empty(), "{:?}", run.phases);
}

#[test]
fn a_valve_moved_on_the_second_panel_is_reached_by_turning_to_it_and_gripped() {
    let scene = Scene::default();
    // valve-4 stands on panel-2, west of the vehicle's start and facing east: the vehicle must
    // turn 90 deg and cross 2 m. Moved first by a MoveValve command, 0.3 m along that panel.
    let mut target = scene.valves[3].pose;
    target.position[0] += 0.3;
    let run = execute_after_moves(scene, &[("valve-4", target)], target, 3);
    println!(
        "{:?} after {:.1} s, phases {:?}, vehicle moved {:?} m, grip error {:.1} mm, holding {:?}",
        run.outcome,
        run.took_s,
        run.phases,
        run.moved_m,
        run.position_error_m * 1e3,
        run.held
    );
    assert_eq!(run.outcome, Outcome::Succeeded, "{:?}", run.reason);
    assert_eq!(run.phases[0], ExecutePhase::Transit);
    assert_eq!(run.held.as_deref(), Some("valve-4"));
    let heading = run.end.rotation() * nalgebra::Vector3::x();
    assert!(heading.y < -0.95, "the vehicle heads {heading:?}, not west");
    assert!(run.position_error_m < 0.01, "{} m", run.position_error_m);
}
