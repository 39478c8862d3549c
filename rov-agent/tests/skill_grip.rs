//! A learned skill executed by the vehicle's command handling (`AgentCore`, the code the real agent
//! runs) on the simulated vehicle, in process: the grip must end well inside the task tolerance.
//! Before the terminal servo it ended 7-10.5 mm off (the DMP trailed the goal of the drifting base
//! by (D/K) tau |g'|), and the jaws closed only at the settle timeout; see docs/vehicle.md, "Grip
//! accuracy on a drifting base" and "A skill after teleoperation at the reach limit".
#![allow(clippy::unwrap_used)]

use rov_agent::core::{AgentCore, CoreConfig, Message};
use rov_agent::{SimConfig, Simulation};
use shared::learning::demo::DemonstrationSet;
use shared::learning::skill::{learn, LearnParams};
use shared::models::scene::Scene;
use shared::wire::keys;
use shared::wire::protocol::{
    AuthKey, Command, FinalError, GripperCommand, Mode, Outcome, Reply, ReplyBody, SignedCommand,
    SkillUpload, TeleopSample, Tolerance,
};

const TEST_SECRET: &[u8] = b"skill grip test site secret.....";
const VEHICLE: &str = "rov-1";

/// Runs one execution; returns the outcome, the final error and the time from the command to the result.
fn execute(seed: u64) -> (Outcome, FinalError, f64, f64) {
    execute_after(seed, |_, _, _| {})
}

/// Runs one execution after `before` has driven the vehicle (with the core, the simulation and a
/// signer for commands); returns what [`execute`] does.
fn execute_after(
    seed: u64,
    before: impl FnOnce(&mut AgentCore, &mut Simulation, &dyn Fn(&str, u64, Command) -> Message),
) -> (Outcome, FinalError, f64, f64) {
    let demos = DemonstrationSet::bundled().unwrap();
    let (skill, _) = learn(&demos, &LearnParams::default()).unwrap();
    let upload = SkillUpload::of(&skill).unwrap();
    let sha256 = upload.sha256.clone();
    let key = AuthKey::derive(TEST_SECRET, VEHICLE).unwrap();
    let scene = Scene::default();
    let target = scene.valve();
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
    before(&mut core, &mut sim, &msg);
    core.step(
        &mut sim,
        upload.messages(&key, VEHICLE, "grip", "u", 999_999),
    );
    let t0 = sim.time();
    let exec = Command::Execute {
        skill_id: "grip".into(),
        sha256,
        target,
        tolerance: Tolerance::default(),
        deadline_s: 60.0,
        upload: None,
        avoid_panels: false,
    };
    let mut out = core.step(&mut sim, vec![msg("x", 1_000_000, exec)]);
    while sim.time() - t0 < 65.0 {
        for m in &out.messages {
            let Ok(r) = serde_json::from_slice::<Reply>(&m.payload) else {
                continue;
            };
            if let ReplyBody::Result {
                outcome,
                final_error,
                ..
            } = r.body
            {
                if r.command_id == "x" {
                    return (
                        outcome,
                        final_error.unwrap(),
                        sim.time() - t0,
                        skill.duration(),
                    );
                }
            }
        }
        out = core.step(&mut sim, Vec::new());
    }
    panic!("seed {seed}: no result");
}

#[test]
fn a_learned_skill_grips_the_valve_well_inside_the_tolerance_and_closes_before_the_settle_timeout()
{
    let settle_timeout =
        CoreConfig::new(VEHICLE, AuthKey::derive(TEST_SECRET, VEHICLE).unwrap()).settle_timeout_s;
    for seed in 1..=3 {
        let (outcome, err, took, duration) = execute(seed);
        println!(
            "seed {seed}: {outcome:?} {:.2} mm {:.3} deg after {took:.2} s (skill {duration:.2} s)",
            err.position_m * 1e3,
            err.orientation_rad.to_degrees()
        );
        assert_eq!(outcome, Outcome::Succeeded, "seed {seed}");
        assert!(err.position_m < 0.004, "seed {seed}: {err:?}");
        assert!(err.orientation_rad < 0.01, "seed {seed}: {err:?}");
        // The jaws start closing before the settle timeout would force them: a forced close ends
        // later than duration + timeout + the jaws' travel to the bar (~1.2 s of the 2 s stroke).
        assert!(
            took < duration + settle_timeout + 0.5,
            "seed {seed}: result after {took} s"
        );
    }
}

/// The console's end-to-end run, replayed: the operator flies the arm by keyboard (master +x for
/// 1.2 s, then +y for 0.8 s at 8 cm/s) and by gamepad (master at 6.0 / 5.0 / 2.6 cm with the gripper
/// closing), lets go, returns to station keeping, and ~12 s later sends the skill. This left the arm
/// at its reach limit, and the skill then ran the jaws 849 mm away from the valve.
#[test]
fn a_learned_skill_grips_the_valve_after_teleoperation_left_the_arm_at_its_reach_limit() {
    let (outcome, err, took, _) = execute_after(1, |core, sim, msg| {
        let mut seq = 10;
        let mut send = |core: &mut AgentCore, sim: &mut Simulation, c: Command| {
            seq += 1;
            core.step(sim, vec![msg(&format!("c{seq}"), seq, c)]);
        };
        send(
            core,
            sim,
            Command::SetMode {
                mode: Mode::Teleoperation,
            },
        );
        let dt = sim.config().control_dt();
        let teleop = |master: [f64; 3], gripper: Option<GripperCommand>, deadman: bool| {
            Command::Teleop(TeleopSample {
                master,
                gripper,
                deadman,
                ..TeleopSample::released()
            })
        };
        let mut t = 0.0;
        let mut master = [0.0_f64; 3];
        // Keyboard: 'w' then 'd' with the dead-man held, 20 samples a second like the page.
        while t < 2.0 {
            let axis = if t < 1.2 { 0 } else { 1 };
            master[axis] += 0.08 * 0.05;
            send(core, sim, teleop(master, None, true));
            for _ in 1..(0.05 / dt).round() as usize {
                core.step(sim, Vec::new());
            }
            t += 0.05;
        }
        send(core, sim, teleop(master, None, false));
        for _ in 0..(3.0 / dt) as usize {
            core.step(sim, Vec::new());
        }
        // Gamepad: sticks set the master position; A closes the gripper.
        for _ in 0..40 {
            send(
                core,
                sim,
                teleop([0.06, 0.05, 0.026], Some(GripperCommand::Close), true),
            );
            for _ in 1..(0.05 / dt).round() as usize {
                core.step(sim, Vec::new());
            }
        }
        send(
            core,
            sim,
            teleop([0.06, 0.05, 0.026], Some(GripperCommand::Close), false),
        );
        send(
            core,
            sim,
            Command::SetMode {
                mode: Mode::StationKeeping,
            },
        );
        for _ in 0..(12.0 / dt) as usize {
            core.step(sim, Vec::new());
        }
        println!(
            "after teleoperation: joints {:?}, tool {:?} in the arm base",
            sim.joints(),
            sim.ee_pose_base()
        );
    });
    println!(
        "after teleoperation: {outcome:?} {:.2} mm {:.3} deg after {took:.2} s",
        err.position_m * 1e3,
        err.orientation_rad.to_degrees()
    );
    assert_eq!(outcome, Outcome::Succeeded);
    assert!(err.position_m < 0.005, "{err:?}");
}

/// The vehicle's side of trust: everything it publishes authenticates with its key, and after a
/// restart with its kept high-water mark (`gate_state`) a command captured before is refused.
#[test]
fn status_and_replies_are_signed_and_a_command_captured_before_a_restart_is_refused_after_it() {
    use shared::wire::protocol::DownlinkVerifier;
    let key = AuthKey::derive(TEST_SECRET, VEHICLE).unwrap();
    let hold = |seq: u64, id: &str| {
        Message::new(
            keys::cmd(VEHICLE, "set_mode"),
            SignedCommand::sign(
                &key,
                VEHICLE,
                id,
                seq,
                Command::SetMode { mode: Mode::Hold },
            )
            .to_bytes(),
        )
    };
    let captured = hold(1_000, "c-1");
    let mut sim = Simulation::new(SimConfig::default(), Scene::default(), 1).unwrap();
    let mut config = CoreConfig::new(VEHICLE, key.clone());
    config.downlink_first_seq = 5_000;
    let mut core = AgentCore::new(config.clone());
    let out = core.step(&mut sim, vec![captured.clone()]);
    let mut ground = DownlinkVerifier::new(key.clone());
    let kinds: Vec<&str> = out.messages.iter().map(|m| m.key.as_str()).collect();
    assert!(kinds.contains(&"rov/rov-1/reply") && kinds.contains(&"rov/rov-1/status"));
    for m in &out.messages {
        assert_eq!(ground.check(m), Ok(()), "{} authenticates", m.key);
    }
    assert_eq!(core.gate().counters().accepted, 1);

    // The agent keeps the high-water mark on disk; a restarted vehicle starts above it.
    let dir = std::env::temp_dir().join(format!("skill-grip-gate-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let state = dir.join("rov-1.key.gate");
    rov_agent::gate_state::save(&state, core.gate().highest_seq().unwrap()).unwrap();
    config.gate_floor = rov_agent::gate_state::load(&state).unwrap();
    config.downlink_first_seq = 9_000;
    let mut restarted = AgentCore::new(config);
    let out = restarted.step(&mut sim, vec![captured, hold(1_001, "c-2")]);
    let counters = restarted.gate().counters();
    assert_eq!((counters.rejected_replay, counters.accepted), (1, 1));
    for m in &out.messages {
        assert_eq!(ground.check(m), Ok(()), "numbered above the earlier run");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The ground sends an execute right behind its skill's upload. When the upload is lost, the
/// execute that names it waits on the vehicle (acknowledged, nothing moves) and starts the moment
/// the retransmitted upload lands; one whose upload never comes fails at its deadline, in words.
#[test]
fn an_execute_that_arrives_before_its_upload_waits_for_it_and_starts_when_it_lands() {
    let demos = DemonstrationSet::bundled().unwrap();
    let (skill, _) = learn(&demos, &LearnParams::default()).unwrap();
    let upload = SkillUpload::of(&skill).unwrap();
    let sha256 = upload.sha256.clone();
    let key = AuthKey::derive(TEST_SECRET, VEHICLE).unwrap();
    let scene = Scene::default();
    let target = scene.valve();
    let mut sim = Simulation::new(SimConfig::default(), scene, 1).unwrap();
    let mut core = AgentCore::new(CoreConfig::new(VEHICLE, key.clone()));
    let msg = |id: &str, seq: u64, c: Command| {
        Message::new(
            keys::cmd(VEHICLE, c.kind()),
            SignedCommand::sign(&key, VEHICLE, id, seq, c).to_bytes(),
        )
    };
    let replies = |out: &rov_agent::core::StepOutput| -> Vec<(String, ReplyBody)> {
        out.messages
            .iter()
            .filter_map(|m| serde_json::from_slice::<Reply>(&m.payload).ok())
            .map(|r| (r.command_id, r.body))
            .collect()
    };
    let execute = |deadline_s: f64| Command::Execute {
        skill_id: "grip".into(),
        sha256: sha256.clone(),
        target,
        tolerance: Tolerance::default(),
        deadline_s,
        upload: Some("u".into()),
        avoid_panels: false,
    };
    for _ in 0..50 {
        core.step(&mut sim, Vec::new());
    }
    // The upload was lost; its execute arrives alone.
    let out = core.step(&mut sim, vec![msg("x", 10, execute(60.0))]);
    assert_eq!(
        replies(&out),
        [("x".to_string(), ReplyBody::Ack { duplicate: false })],
        "acknowledged, neither refused nor started"
    );
    for _ in 0..25 {
        assert!(replies(&core.step(&mut sim, Vec::new())).is_empty());
    }
    assert_eq!(core.mode(), Mode::StationKeeping);
    // The ground's retransmission of the upload lands: the execute starts in the same tick (a
    // command answered at once gets no separate acknowledgement).
    let out = core.step(&mut sim, upload.messages(&key, VEHICLE, "grip", "u", 11));
    let got = replies(&out);
    assert!(
        matches!(&got[..], [(u, ReplyBody::Result { outcome: Outcome::Succeeded, .. }), (x, ReplyBody::Progress { .. })]
            if u == "u" && x == "x"),
        "{got:?}"
    );
    assert_eq!(core.mode(), Mode::Skill);
    core.step(
        &mut sim,
        vec![msg("a", 12, Command::Abort { command_id: None })],
    );

    // An execute whose upload never comes: failed at its deadline (0.5 s), with the reason.
    let mut other = execute(0.5);
    if let Command::Execute { sha256, upload, .. } = &mut other {
        *sha256 = "0".repeat(64);
        *upload = Some("u2".into());
    }
    core.step(&mut sim, vec![msg("y", 13, other)]);
    let t0 = sim.time();
    let reason = loop {
        let out = core.step(&mut sim, Vec::new());
        if let Some((
            _,
            ReplyBody::Result {
                outcome, reason, ..
            },
        )) = replies(&out).into_iter().find(|(id, _)| id == "y")
        {
            assert_eq!(outcome, Outcome::Failed);
            break reason.unwrap_or_default();
        }
        assert!(sim.time() - t0 < 2.0, "no result for the waiting execute");
    };
    assert!(
        sim.time() - t0 >= 0.5,
        "failed early, after {} s",
        sim.time() - t0
    );
    assert_eq!(
        reason,
        "its skill's upload (command u2) did not arrive within the deadline (0.5 s)"
    );
}
