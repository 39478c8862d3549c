//! "One cell is also run live, over real zenoh at real time, and the two must agree, so the fast
//! harness is known to tell the truth."
//!
//! The cell: skill mode (UDMP), 1 s one-way delay, 1 Mbit/s downlink, no loss, moderate current.
//! Fast: `harness::run` on the simulated clock for seed 0. Live: the same vehicle (simulation
//! settings, scene with the valve moved by seed 0, seed 0) run by the real agent
//! (`rov_agent::agent::run_agent`) at real time on its own zenoh session, the real link emulator
//! between the vehicle and ground networks with the cell's link, and the real `Ground` on the
//! ground network, all over tcp on 127.0.0.1 with multicast scouting off. The ground does what the
//! harness's ground does: waits out the same station-keeping warm-up, uploads the skill (setup),
//! then sends the one execute command and times it until the result arrives.
//!
//! The live run must match the fast run of the same seed within fixed allowances. For time: one
//! control tick (20 ms) for the phase of the command's arrival within a tick, and one 20 ms poll
//! of the ground's command state. For the error: 0.5 mm, because the jaws move ~0.1 mm per tick
//! while closing, and the live command lands a few ticks off the simulated one, against a
//! different phase of the current. A miss while the machine was loaded (other processes took CPU,
//! or an agent tick ran a whole tick late) is inconclusive, which fails under CI=true: see
//! `common::MachineLoad`.
#![allow(clippy::unwrap_used)]

use crate::common;

use common::wait_for;
use occ_server::experiment::fixture;
use occ_server::experiment::harness::{self, RunSpec, TOLERANCE_DEG, TOLERANCE_M, WARMUP_S};
use occ_server::experiment::report::{Condition, Mode, Upload};
use occ_server::experiment::vehicle;
use occ_server::ground::{ExecuteRequest, Ground, GroundConfig, KeyStore};
use occ_server::link_emulator::{EmulatorConfig, LinkEmulator};
use occ_server::zenoh_net::open_peer;
use rov_agent::agent::{run_agent, AgentConfig};
use shared::wire::protocol::{AuthKey, CommandState, LinkHint, Tolerance};
use std::time::{Duration, Instant};
use tokio::sync::watch;

/// The site secret of this test's ground and vehicle.
const SECRET: &[u8] = b"live experiment test site secret";

const LIVE_SEED: u64 = 0;

fn condition() -> Condition {
    Condition {
        mode: Mode::Skill,
        delay_s: 1.0,
        bandwidth_bps: 1e6,
        loss: 0.0,
        current: "moderate".into(),
        upload: Some(Upload::BeforeTask),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_live_skill_cell_agrees_with_the_fast_harness_run_of_the_same_seed() {
    let _alone = crate::common::alone();
    let load = common::MachineLoad::start();
    let started = Instant::now();
    let c = condition();
    let fixture = fixture::build(&[Mode::Skill]).expect("fixture");

    // ---- fast: the live run's seed on the simulated clock.
    let spec = RunSpec {
        condition: c.clone(),
        seed: LIVE_SEED,
        record: false,
    };
    let (fast, _) = harness::run(&fixture, &spec).expect("fast run");
    println!(
        "fast seed {}: success {} time {:?} s error {:.2} mm / {:.3} deg",
        fast.seed,
        fast.success,
        fast.completion_time_s,
        fast.final_position_error_m * 1e3,
        fast.final_orientation_error_deg
    );
    assert!(fast.success, "fast seed {}: {:?}", fast.seed, fast.failure);
    let fast_time = fast.completion_time_s.expect("a successful run has a time");
    let fast_error = fast.final_position_error_m;
    println!(
        "the fast run took {:.1} s of wall clock",
        started.elapsed().as_secs_f64()
    );

    // ---- live: the real agent, emulator and ground over zenoh on 127.0.0.1, at real time.
    let emu = LinkEmulator::start(EmulatorConfig {
        vehicle_listen: "tcp/127.0.0.1:0".into(),
        ground_listen: "tcp/127.0.0.1:0".into(),
        link: harness::link_config(&c),
        seed: LIVE_SEED,
        record_deliveries: false,
    })
    .await
    .expect("emulator starts");
    let skill = fixture
        .skills
        .get(&Mode::Skill)
        .expect("UDMP skill")
        .clone();
    let keys = KeyStore {
        site_secret: Some(SECRET.to_vec()),
        ..KeyStore::default()
    };
    let ground_session = open_peer(&["tcp/127.0.0.1:0"], &[emu.ground_endpoint()])
        .await
        .expect("ground session");
    let ground = Ground::start(
        ground_session,
        GroundConfig {
            keys,
            link: LinkHint::of(&harness::link_config(&c)),
            ..GroundConfig::default()
        },
        None,
    )
    .await
    .expect("ground starts");

    let mut config = AgentConfig::new(
        vehicle::VEHICLE,
        AuthKey::derive(SECRET, vehicle::VEHICLE).expect("key"),
    );
    config.sim = harness::sim_config(&fixture, &c).expect("sim config");
    config.scene = harness::run_scene(&fixture, LIVE_SEED);
    config.seed = LIVE_SEED;
    config.status_hz = 20.0; // what harness::telemetry_rates gives at 1 Mbit/s
    let agent_session = open_peer(&["tcp/127.0.0.1:0"], &[emu.vehicle_endpoint()])
        .await
        .expect("agent session");
    let (stop, stop_rx) = watch::channel(false);
    let agent = tokio::spawn(run_agent(config, agent_session, stop_rx));

    // The same warm-up as the harness: the ground acts once the vehicle's clock passes WARMUP_S.
    // The status it sees is one way old, so it waits for a status stamped WARMUP_S - delay.
    let vehicle_time = || {
        ground
            .vehicle(vehicle::VEHICLE)
            .and_then(|v| v.status)
            .map_or(0.0, |s| s.t)
    };
    let warm = wait_for(Duration::from_secs_f64(WARMUP_S + 15.0), || {
        vehicle_time() >= WARMUP_S - c.delay_s
    })
    .await;
    assert!(
        warm,
        "the vehicle's status never reached {WARMUP_S} s (last {:.2} s)",
        vehicle_time()
    );

    // Setup (not timed, as in the harness): the upload; then the task: one execute command.
    let upload = ground
        .upload_skill(vehicle::VEHICLE, &skill.id, skill.upload.clone())
        .expect("upload sent");
    let uploaded = wait_for(Duration::from_secs(15), || {
        ground
            .command(&upload)
            .is_some_and(|u| u.state.is_terminal())
    })
    .await;
    assert!(
        uploaded && ground.command(&upload).unwrap().state == CommandState::Succeeded,
        "{:?}",
        ground.command(&upload)
    );
    let tolerance = Tolerance {
        position_m: TOLERANCE_M,
        orientation_rad: TOLERANCE_DEG.to_radians(),
    };
    let target = config_valve(&fixture);
    let id = ground
        .execute(
            vehicle::VEHICLE,
            ExecuteRequest {
                skill_id: skill.id.clone(),
                target,
                tolerance,
                deadline_s: harness::max_task_s(c.delay_s),
                avoid_panels: false,
            },
        )
        .expect("execute sent");
    let done = wait_for(Duration::from_secs(60), || {
        ground.command(&id).is_some_and(|x| x.state.is_terminal())
    })
    .await;
    let cmd = ground.command(&id).unwrap();
    stop.send(true).unwrap();
    let summary = tokio::time::timeout(Duration::from_secs(10), agent)
        .await
        .expect("agent stops")
        .unwrap()
        .unwrap();
    emu.stop().await;
    println!("live: {cmd:?}");
    println!("agent: {summary:?}");
    assert!(done, "the live execution did not finish: {cmd:?}");
    assert_eq!(cmd.state, CommandState::Succeeded, "{cmd:?}");
    let live_time = cmd.updated_at_s - cmd.sent_at_s;
    let live_error = cmd.final_error.expect("final error").position_m;

    let time_allowance = 0.02 + 0.02;
    let error_allowance = 0.0005;
    println!(
        "completion: live {live_time:.3} s, fast {fast_time:.3} s (allowance {time_allowance:.3} s); \
         error: live {:.2} mm, fast {:.2} mm (allowance {:.1} mm); agent ticks late {} (worst {:.1} ms); \
         other processes used {:.2} cores; whole test {:.1} s",
        live_error * 1e3,
        fast_error * 1e3,
        error_allowance * 1e3,
        summary.late_ticks,
        summary.max_lateness_s * 1e3,
        load.others_cores(),
        started.elapsed().as_secs_f64()
    );
    let mut missed = Vec::new();
    if (live_time - fast_time).abs() > time_allowance {
        missed.push(format!(
            "live completion {live_time:.3} s vs fast {fast_time:.3} s, more than {time_allowance:.3} s apart"
        ));
    }
    if (live_error - fast_error).abs() > error_allowance {
        missed.push(format!(
            "live final error {:.2} mm vs fast {:.2} mm, more than 0.5 mm apart",
            live_error * 1e3,
            fast_error * 1e3
        ));
    }
    if !missed.is_empty() {
        let missed = missed.join("; ");
        if summary.max_lateness_s >= 0.02 {
            // The agent's own clock says it fell a whole tick behind real time: the machine, not
            // the harness.
            load.judge_late(&missed, summary.late_ticks, summary.max_lateness_s);
        } else {
            load.judge(&missed);
        }
    }
}

/// The execute target of the live run: the moved valve's world pose, as the harness sends it.
fn config_valve(fixture: &harness::Fixture) -> shared::pose::Pose {
    harness::run_scene(fixture, LIVE_SEED).valve()
}
