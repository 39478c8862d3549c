//! End to end through real zenoh sessions on 127.0.0.1: a Ground on the ground network, the link
//! emulator, and the REAL agent (`rov_agent::agent::run_agent`, the code path of the `rov-agent`
//! binary, on its own vehicle-network session) at real time. Every test bounds its own time and
//! stops every agent it started.
#![allow(clippy::unwrap_used)]

use crate::common;

use common::{learned_skill, peer, wait_for, Agent};
use occ_server::ground::{ExecuteRequest, Ground, GroundConfig, KeyStore};
use occ_server::link_emulator::LinkEmulator;
use rov_agent::agent::AgentConfig;
use shared::models::scene::Scene;
use shared::wire::keys;
use shared::wire::link::{Direction, DirectionConfig};
use shared::wire::protocol::{
    AuthKey, CommandState, Message, Mode, Reply, ReplyBody, TeleopSample, Tolerance,
};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::watch;
use zenoh::sample::Sample;

/// The site secret of this test's ground and vehicles.
const SECRET: &[u8] = b"agent end-to-end test secret....";

fn agent_config(id: &str) -> AgentConfig {
    AgentConfig::new(id, AuthKey::derive(SECRET, id).unwrap())
}

/// 300 ms each way = 600 ms RTT, 1% random loss, 2 Mbit/s.
fn satellite() -> DirectionConfig {
    DirectionConfig {
        delay_ms: 300.0,
        jitter_ms: 0.0,
        bandwidth_bps: 2e6,
        loss: 0.01,
        ..DirectionConfig::direct()
    }
}

async fn emulator(seed: u64) -> LinkEmulator {
    common::emulator(satellite(), satellite(), seed).await
}

async fn ground(emu: &LinkEmulator) -> Ground {
    let keys = KeyStore {
        site_secret: Some(SECRET.to_vec()),
        ..KeyStore::default()
    };
    Ground::start(
        peer(emu.ground_endpoint()).await,
        GroundConfig {
            keys,
            ..GroundConfig::default()
        },
        None,
    )
    .await
    .unwrap()
}

/// A sample as a listener kept it: payload and attachment.
type Captured = (Vec<u8>, Vec<u8>);

/// A contract-shaped status 500 m from the panel.
fn status_far() -> Vec<u8> {
    br#"{"v": 1, "vehicle": "rov-1", "t": 1.0, "mode": "skill",
        "pose": {"position": [500, 0, 95], "orientation": [1, 0, 0, 0]},
        "ee": {"position": [501, 0, 96], "orientation": [1, 0, 0, 0]}}"#
        .to_vec()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_skill_crosses_a_600_ms_lossy_link_and_the_vehicle_grips_the_valve() {
    let _alone = common::alone();
    let emu = emulator(11).await;
    let ground = ground(&emu).await;
    // A listener on the vehicle network counts the vehicle's first acknowledgements per command.
    let watcher = peer(emu.vehicle_endpoint()).await;
    let replies: Arc<Mutex<Vec<Reply>>> = Arc::default();
    let r = replies.clone();
    // It also keeps the first genuine signed reply, to play it again later.
    let captured: Arc<Mutex<Vec<Captured>>> = Arc::default();
    let c = captured.clone();
    let _sub = watcher
        .declare_subscriber(keys::reply("rov-1"))
        .callback(move |s: Sample| {
            let payload = s.payload().to_bytes().into_owned();
            if let Ok(reply) = serde_json::from_slice::<Reply>(&payload) {
                if let Some(a) = s.attachment() {
                    let mut c = c.lock().unwrap();
                    if c.is_empty() && reply.command_id != "forged-abort" {
                        c.push((payload.clone(), a.to_bytes().into_owned()));
                    }
                }
                r.lock().unwrap().push(reply);
            }
        })
        .await
        .unwrap();
    let agent = Agent::start(&emu, agent_config("rov-1")).await;
    assert!(
        wait_for(Duration::from_secs(10), || ground
            .vehicle("rov-1")
            .is_some_and(|v| v.status.is_some()))
        .await,
        "no status"
    );

    let skill = learned_skill();
    ground.register_skill("valve-grip", skill);
    let valve = Scene::default().valve();
    let tolerance = Tolerance::default();
    let id = ground
        .execute(
            "rov-1",
            ExecuteRequest {
                skill_id: "valve-grip".into(),
                target: valve,
                tolerance,
                deadline_s: 60.0,
                avoid_panels: false,
            },
        )
        .unwrap();
    // A foreign node on the vehicle network, from one second after the execute until it is over:
    // rov-1's `succeeded` with error 0 (unsigned, and signed with another key), rov-1's status 500 m
    // away, a genuine reply of rov-1 played again, and an abort with a wrong tag.
    let forging = Arc::new(std::sync::atomic::AtomicBool::new(true));
    // Forged statuses and replies published, each of which the ground must refuse.
    let forged = Arc::new(std::sync::atomic::AtomicU64::new(0));
    let forger = {
        let forged = forged.clone();
        let session = watcher.clone();
        let id = id.clone();
        let forging = forging.clone();
        let captured = captured.clone();
        tokio::spawn(async move {
            tokio::time::sleep(Duration::from_secs(1)).await;
            let stranger = AuthKey::derive(b"not this site's secret at all!!!", "rov-1").unwrap();
            let mut signer = shared::wire::protocol::DownlinkSigner::new(stranger.clone(), 1);
            let result = Reply::new(
                "rov-1",
                &id,
                1.0,
                ReplyBody::Result {
                    outcome: shared::wire::protocol::Outcome::Succeeded,
                    final_error: Some(shared::wire::protocol::FinalError {
                        position_m: 0.0,
                        orientation_rad: 0.0,
                    }),
                    reason: None,
                },
            )
            .to_bytes();
            let mut far: serde_json::Value = serde_json::from_slice(&status_far()).unwrap();
            far["vehicle"] = "rov-1".into();
            let far = serde_json::to_vec(&far).unwrap();
            let abort = shared::wire::protocol::SignedCommand::sign(
                &stranger,
                "rov-1",
                "forged-abort",
                u64::MAX / 2,
                shared::wire::protocol::Command::Abort { command_id: None },
            )
            .to_bytes();
            while forging.load(std::sync::atomic::Ordering::Relaxed) {
                session
                    .put(keys::reply("rov-1"), result.clone())
                    .await
                    .unwrap();
                let signed = signer.sign(Message::new(keys::reply("rov-1"), result.clone()));
                session
                    .put(signed.key, signed.payload)
                    .attachment(signed.attachment.unwrap())
                    .await
                    .unwrap();
                let signed = signer.sign(Message::new(keys::status("rov-1"), far.clone()));
                session
                    .put(signed.key, signed.payload)
                    .attachment(signed.attachment.unwrap())
                    .await
                    .unwrap();
                session
                    .put(keys::cmd("rov-1", "abort"), abort.clone())
                    .await
                    .unwrap();
                // An unsigned reply, a reply and a status signed with the stranger's key.
                let mut judged = 3;
                let replay = captured.lock().unwrap().first().cloned();
                if let Some((payload, attachment)) = replay {
                    session
                        .put(keys::reply("rov-1"), payload)
                        .attachment(attachment)
                        .await
                        .unwrap();
                    judged += 1;
                }
                forged.fetch_add(judged, std::sync::atomic::Ordering::Relaxed);
                tokio::time::sleep(Duration::from_millis(200)).await;
            }
        })
    };
    let mut far_shown = false;
    let mut early = None;
    let begun = std::time::Instant::now();
    let done = wait_for(Duration::from_secs(60), || {
        let v = ground.vehicle("rov-1");
        far_shown |= v
            .as_ref()
            .and_then(|v| v.status.as_ref())
            .is_some_and(|s| s.pose.position[0].abs() > 100.0);
        let c = ground.command(&id);
        if begun.elapsed() < Duration::from_secs(4) && early.is_none() {
            early = c.as_ref().filter(|c| c.state.is_terminal()).cloned();
        }
        c.is_some_and(|c| c.state.is_terminal())
    })
    .await;
    forging.store(false, std::sync::atomic::Ordering::Relaxed);
    forger.await.unwrap();
    let cmd = ground.command(&id).unwrap();
    println!("execute: {cmd:?}");
    assert!(early.is_none(), "a forged result was believed: {early:?}");
    assert!(!far_shown, "the forged status 500 m away was shown");
    assert!(
        cmd.final_error.is_some_and(|e| e.position_m > 0.0),
        "the recorded result is the vehicle's own: {cmd:?}"
    );
    // Status and replies travel in different priority classes: the status showing the grasp may
    // arrive a little after the result.
    let holding = wait_for(Duration::from_secs(3), || {
        ground
            .vehicle("rov-1")
            .and_then(|v| v.status)
            .is_some_and(|s| s.gripper.grasped && s.mode == Mode::StationKeeping)
    })
    .await;
    let summary = agent.stop().await;
    // What is still on the link (300 ms one way) lands, and the ground judges what landed,
    // before its counts are read: wait until every delivered status and reply is counted (on a
    // loaded machine the ground can be a second behind), at most 10 s.
    let delivered = || {
        emu.deliveries()
            .iter()
            .filter(|d| {
                d.direction == Direction::Downlink
                    && (d.key == keys::status("rov-1") || d.key == keys::reply("rov-1"))
            })
            .count() as u64
    };
    tokio::time::sleep(Duration::from_secs(1)).await;
    let settle_until = std::time::Instant::now() + Duration::from_secs(10);
    let (auth, judged) = loop {
        let auth = ground.vehicle("rov-1").unwrap().auth;
        let judged = delivered();
        let counted = auth.accepted + auth.unsigned + auth.bad_tag + auth.replayed;
        if counted >= judged || std::time::Instant::now() > settle_until {
            break (auth, judged);
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    let forged = forged.load(std::sync::atomic::Ordering::Relaxed);
    println!(
        "downlink authentication at rov-1: {auth:?}; {judged} statuses and replies delivered, \
         {forged} forged, the vehicle sent {} statuses and {} replies",
        summary.status_sent, summary.replies_sent
    );
    let refused = auth.unsigned + auth.bad_tag + auth.replayed;
    assert!(
        auth.unsigned > 0 && auth.bad_tag > 0 && auth.replayed > 0,
        "each kind of forgery was tried and refused: {auth:?}"
    );
    // Every status and reply that crossed was judged once; no more were refused than were
    // forged, and no more believed than the vehicle sent: so every genuine one that crossed was
    // believed, and no forged one.
    assert_eq!(auth.accepted + refused, judged, "{auth:?}");
    assert!(refused <= forged, "{refused} refused, {forged} forged");
    assert!(
        auth.accepted <= summary.status_sent + summary.replies_sent,
        "{auth:?}"
    );
    assert!(done, "the command did not finish: {cmd:?}");
    assert_eq!(cmd.state, CommandState::Succeeded, "{cmd:?}");
    let err = cmd.final_error.unwrap();
    assert!(
        err.position_m <= tolerance.position_m && err.orientation_rad <= tolerance.orientation_rad,
        "{err:?}"
    );
    // Started once: a retransmission is answered with the last reply, never a new start.
    let starts = replies
        .lock()
        .unwrap()
        .iter()
        .filter(|r| {
            r.command_id == id
                && matches!(r.body, ReplyBody::Progress { progress, .. } if progress == 0.0)
        })
        .count();
    assert!(starts >= 1, "the execute never started");
    let status = ground.vehicle("rov-1").unwrap().status.unwrap();
    assert!(
        holding,
        "the vehicle should keep holding the valve, station keeping: {:?} {:?}",
        status.mode, status.gripper
    );
    assert_eq!(
        status.command_gate.accepted, 2,
        "upload and execute accepted, each once: {:?}",
        status.command_gate
    );
    assert!(
        status.command_gate.rejected_auth > 0,
        "the forged abort was refused by the vehicle's gate: {:?}",
        status.command_gate
    );
    assert!(
        summary.commands_received >= 2
            && summary.replies_sent >= 3
            && summary.status_sent > 0
            && summary.video_sent > 0
    );
    emu.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_link_outage_during_teleoperation_brings_the_vehicle_to_hold_and_it_keeps_station() {
    let _alone = common::alone();
    let emu = emulator(12).await;
    let ground = ground(&emu).await;
    let mut config = agent_config("rov-1");
    config.camera = None;
    config.teleop_timeout_s = 1.0;
    let agent = Agent::start(&emu, config).await;
    assert!(
        wait_for(Duration::from_secs(10), || ground
            .vehicle("rov-1")
            .is_some_and(|v| v.status.is_some()))
        .await,
        "no status"
    );
    let mode = || {
        ground
            .vehicle("rov-1")
            .and_then(|v| v.status)
            .map(|s| s.mode)
    };
    // The operator holds the master still with the deadman engaged, at 10 Hz.
    let input = TeleopSample {
        deadman: true,
        ..TeleopSample::released()
    };
    let g = ground.clone();
    let console = ground.new_client();
    let (stop_tx, mut stop_rx) = watch::channel(false);
    let operator = tokio::spawn(async move {
        while !*stop_rx.borrow() {
            let _ = g.teleop(console, "rov-1", input);
            tokio::select! {
                _ = tokio::time::sleep(Duration::from_millis(100)) => {}
                _ = stop_rx.changed() => {}
            }
        }
    });
    assert!(
        wait_for(Duration::from_secs(8), || mode()
            == Some(Mode::Teleoperation))
        .await,
        "never in teleoperation: {:?}",
        mode()
    );
    emu.schedule_outage(Direction::Uplink, 0.0, 8.0).unwrap();
    // Timeout 1 s + the downlink's 0.3 s + status period.
    assert!(
        wait_for(Duration::from_secs(4), || mode() == Some(Mode::Hold)).await,
        "no hold after the outage: {:?}",
        mode()
    );
    let held = ground.vehicle("rov-1").unwrap().status.unwrap();
    assert!(
        held.alerts
            .iter()
            .any(|a| a.contains("teleoperation input lost")),
        "{:?}",
        held.alerts
    );
    // Keeping station: every status over the next 3 s stays in hold near where the hold began.
    let p0 = held.pose.position;
    let mut drift: f64 = 0.0;
    let mut later = held.clone();
    for _ in 0..30 {
        tokio::time::sleep(Duration::from_millis(100)).await;
        later = ground.vehicle("rov-1").unwrap().status.unwrap();
        assert_eq!(
            later.mode,
            Mode::Hold,
            "still in hold while the link is down"
        );
        let p1 = later.pose.position;
        drift = drift.max(
            ((p1[0] - p0[0]).powi(2) + (p1[1] - p0[1]).powi(2) + (p1[2] - p0[2]).powi(2)).sqrt(),
        );
    }
    println!(
        "largest distance from the hold point over {:.1} s of hold: {:.4} m",
        later.t - held.t,
        drift
    );
    assert!(
        later.t - held.t > 2.0,
        "status kept flowing on the downlink"
    );
    // docs/vehicle.md: DP keeps within 5 cm under the default current once settled; the vehicle has
    // only just started here, so twice that.
    assert!(
        drift < 0.10,
        "the vehicle should keep station in hold, moved {drift} m"
    );
    stop_tx.send(true).unwrap();
    operator.await.unwrap();
    agent.stop().await;
    emu.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_second_vehicle_joining_the_vehicle_network_appears_on_the_ground_side() {
    let _alone = common::alone();
    let emu = emulator(13).await;
    let ground = ground(&emu).await;
    let mut config = agent_config("rov-1");
    config.camera = None;
    let first = Agent::start(&emu, config.clone()).await;
    assert!(
        wait_for(Duration::from_secs(10), || ground
            .vehicle("rov-1")
            .is_some_and(|v| v.alive && v.status.is_some()))
        .await
    );
    assert!(ground.vehicle("rov-2").is_none());
    config.id = "rov-2".into();
    config.key = AuthKey::derive(SECRET, "rov-2").unwrap();
    config.seed = 2;
    let second = Agent::start(&emu, config).await;
    assert!(
        wait_for(Duration::from_secs(10), || ground
            .vehicle("rov-2")
            .is_some_and(|v| v.alive && v.status.is_some()))
        .await,
        "rov-2 never appeared: {:?}",
        ground
            .vehicles()
            .iter()
            .map(|v| (&v.id, v.alive))
            .collect::<Vec<_>>()
    );
    let joined = ground.vehicle("rov-2").unwrap();
    assert!(joined.verified, "its status authenticates with its own key");
    assert_eq!(joined.status.unwrap().vehicle, "rov-2");
    second.stop().await;
    assert!(
        wait_for(Duration::from_secs(5), || ground
            .vehicle("rov-2")
            .is_some_and(|v| !v.alive))
        .await,
        "rov-2 left"
    );
    assert!(ground.vehicle("rov-1").unwrap().alive);
    first.stop().await;
    emu.stop().await;
}
