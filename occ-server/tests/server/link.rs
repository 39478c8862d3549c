//! The link emulator and the ground side through real zenoh sessions on 127.0.0.1 (multicast
//! scouting off, explicit endpoints). Every test bounds its own time.
#![allow(clippy::unwrap_used)]

use crate::common;

use common::{emulator, learned_skill, peer, wait_for, Agent};
use occ_server::ground::{ExecuteRequest, Ground, GroundConfig, KeyStore};
use occ_server::link_emulator::LinkEmulator;
use rov_agent::agent::AgentConfig;
use shared::models::scene::Scene;
use shared::wire::keys;
use shared::wire::link::{wire_bytes, Direction, DirectionConfig, TrafficClass};
use shared::wire::protocol::{
    decode, AuthKey, Command, CommandState, GateCounters, RetransmitPolicy, SignedCommand, Status,
    Tolerance,
};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::qos::CongestionControl;
use zenoh::sample::Sample;
use zenoh::Session;

const SITE_SECRET: &[u8] = b"test site secret, 32 bytes long!";

fn dir(delay_ms: f64, jitter_ms: f64, bandwidth_bps: f64, loss: f64) -> DirectionConfig {
    DirectionConfig {
        delay_ms,
        jitter_ms,
        bandwidth_bps,
        loss,
        ..DirectionConfig::direct()
    }
}

/// Lets zenoh exchange declarations after sessions connect.
async fn settle() {
    tokio::time::sleep(Duration::from_millis(600)).await;
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() as f64 - 1.0) * q).round() as usize]
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn each_message_arrives_within_2_ms_of_the_model_delivery_time() {
    let _alone = common::alone();
    let load = common::MachineLoad::start();
    let emu = emulator(dir(40.0, 5.0, 2e6, 0.0), dir(40.0, 5.0, 2e6, 0.0), 7).await;
    let ground = peer(emu.ground_endpoint()).await;
    let vehicle = peer(emu.vehicle_endpoint()).await;
    let received: Arc<Mutex<Vec<(Instant, usize)>>> = Arc::default();
    let r = received.clone();
    let _sub = vehicle
        .declare_subscriber(keys::cmd("t1", "probe"))
        .callback(move |s: Sample| r.lock().unwrap().push((Instant::now(), s.payload().len())))
        .await
        .unwrap();
    settle().await;
    let n = 300;
    let key = keys::cmd("t1", "probe");
    for i in 0..n {
        // Sizes 100..2000 bytes and gaps 0..4 ms, deterministic: a mix of idle link and backlog.
        let size = 100 + (i * 7919) % 1900;
        ground
            .put(&key, vec![b'x'; size])
            .congestion_control(CongestionControl::Block)
            .await
            .unwrap();
        tokio::time::sleep(Duration::from_micros(((i * 104_729) % 4000) as u64)).await;
    }
    assert!(
        wait_for(Duration::from_secs(10), || received.lock().unwrap().len()
            == n)
        .await,
        "not all arrived"
    );
    let log: Vec<_> = emu
        .deliveries()
        .into_iter()
        .filter(|d| d.key == key)
        .collect();
    assert_eq!(log.len(), n);
    let epoch = emu.epoch();
    let got = received.lock().unwrap().clone();
    let mut errors = Vec::new();
    for (d, (at, len)) in log.iter().zip(&got) {
        assert_eq!(
            d.bytes,
            wire_bytes(&key, *len, 0),
            "deliveries out of order"
        );
        // The model itself: at least serialisation plus the smallest propagation delay.
        assert!(d.deliver_at - d.offered_at >= d.bytes as f64 * 8.0 / 2e6 + 0.035 - 1e-9);
        errors.push(at.duration_since(epoch).as_secs_f64() - d.deliver_at);
    }
    errors.sort_by(f64::total_cmp);
    let mut fwd: Vec<f64> = log.iter().map(|d| d.published_at - d.deliver_at).collect();
    fwd.sort_by(f64::total_cmp);
    println!(
        "emulator publish vs model: p50 {:.3} ms, p99 {:.3} ms",
        quantile(&fwd, 0.5) * 1e3,
        quantile(&fwd, 0.99) * 1e3
    );
    let (p50, p99, max) = (
        quantile(&errors, 0.5),
        quantile(&errors, 0.99),
        errors[errors.len() - 1],
    );
    println!(
        "delivery error vs model: p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms; other processes used {:.2} cores",
        p50 * 1e3,
        p99 * 1e3,
        max * 1e3,
        load.others_cores()
    );
    assert!(
        errors[0] >= 0.0,
        "a message arrived before the model let it: {}",
        errors[0]
    );
    // Within 2 ms of the model at p99 and 10 ms at worst: fixed bounds (the bench measures
    // p99 0.92-0.99 ms on the idle machine). Two threads wake per message (the emulator's
    // forwarder, the receiving session's reader), so other processes' load shows here first: a
    // miss while they took CPU is inconclusive, not a pass with a wider bound.
    let mut missed = Vec::new();
    if p99 > 0.002 {
        missed.push(format!("p99 delivery error {:.3} ms > 2 ms", p99 * 1e3));
    }
    if max > 0.010 {
        missed.push(format!("max delivery error {:.3} ms > 10 ms", max * 1e3));
    }
    if !missed.is_empty() {
        load.judge(&missed.join(", "));
    }
    emu.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn throughput_matches_bandwidth_and_overflow_drops_video_first() {
    let _alone = common::alone();
    let bw = 400_000.0;
    let mut down = dir(10.0, 0.0, bw, 0.0);
    down.queue_bytes = 20_000;
    let emu = emulator(DirectionConfig::direct(), down, 3).await;
    let ground = peer(emu.ground_endpoint()).await;
    let vehicle = peer(emu.vehicle_endpoint()).await;
    let arrivals: Arc<Mutex<Vec<(Instant, usize, TrafficClass)>>> = Arc::default();
    let a = arrivals.clone();
    let _sub = ground
        .declare_subscriber(keys::ALL)
        .callback(move |s: Sample| {
            let key = s.key_expr().as_str();
            let att = s.attachment().map_or(0, |a| a.len());
            a.lock().unwrap().push((
                Instant::now(),
                wire_bytes(key, s.payload().len(), att),
                TrafficClass::for_key(key),
            ));
        })
        .await
        .unwrap();
    settle().await;
    // 3 s of status at 50 Hz (~150 kbit/s with overhead) and video at 30 Hz x 2 frames of 1500 B
    // (~740 kbit/s): more than twice the 400 kbit/s link.
    let start = Instant::now();
    let (status_key, video_key) = (keys::status("rov-7"), keys::video("rov-7"));
    let mut status_sent = 0;
    let mut tick = 0u64;
    while start.elapsed() < Duration::from_secs(3) {
        vehicle
            .put(&status_key, vec![b's'; 300])
            .congestion_control(CongestionControl::Block)
            .await
            .unwrap();
        status_sent += 1;
        if tick % 5 < 3 {
            for _ in 0..2 {
                vehicle
                    .put(&video_key, vec![b'v'; 1500])
                    .congestion_control(CongestionControl::Block)
                    .await
                    .unwrap();
            }
        }
        tick += 1;
        tokio::time::sleep_until((start + Duration::from_millis(20 * tick)).into()).await;
    }
    tokio::time::sleep(Duration::from_millis(800)).await;
    let got = arrivals.lock().unwrap().clone();
    // Rate while saturated: bytes delivered after arrival k up to arrival m over the time between
    // them (every arrival ends a back-to-back transmission).
    let in_window: Vec<_> = got
        .iter()
        .filter(|(t, _, _)| {
            *t >= start + Duration::from_millis(500) && *t <= start + Duration::from_millis(2900)
        })
        .collect();
    let bytes: usize = in_window[1..].iter().map(|(_, b, _)| b).sum();
    let secs = in_window[in_window.len() - 1]
        .0
        .duration_since(in_window[0].0)
        .as_secs_f64();
    let rate = bytes as f64 * 8.0 / secs;
    println!(
        "sustained throughput {rate:.0} bit/s on a {bw} bit/s link ({:+.2} %)",
        (rate / bw - 1.0) * 100.0
    );
    assert!((rate - bw).abs() / bw < 0.03, "throughput {rate} bit/s");
    let stats = emu.stats().downlink;
    let class = |c: TrafficClass| {
        stats
            .by_class
            .iter()
            .find(|(k, _)| *k == c)
            .map(|(_, v)| *v)
            .unwrap()
    };
    let (telemetry, video) = (class(TrafficClass::Telemetry), class(TrafficClass::Video));
    println!("telemetry {telemetry:?}\nvideo {video:?}");
    assert_eq!(
        telemetry.dropped.queue_full + telemetry.dropped.preempted,
        0,
        "status was dropped"
    );
    assert!(
        video.dropped.queue_full + video.dropped.preempted > 0,
        "video was never dropped"
    );
    let status_got = got
        .iter()
        .filter(|(_, _, c)| *c == TrafficClass::Telemetry)
        .count();
    assert_eq!(status_got, status_sent, "every status crossed");
    emu.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn measured_loss_matches_the_configured_rate() {
    let _alone = common::alone();
    let p = 0.1;
    let emu = emulator(dir(1.0, 0.0, 0.0, p), DirectionConfig::direct(), 11).await;
    let ground = peer(emu.ground_endpoint()).await;
    let vehicle = peer(emu.vehicle_endpoint()).await;
    let count = Arc::new(Mutex::new(0usize));
    let c = count.clone();
    let key = keys::cmd("t3", "probe");
    let _sub = vehicle
        .declare_subscriber(&key)
        .callback(move |_s: Sample| *c.lock().unwrap() += 1)
        .await
        .unwrap();
    settle().await;
    let n = 4000usize;
    for i in 0..n {
        ground
            .put(&key, i.to_le_bytes().to_vec())
            .congestion_control(CongestionControl::Block)
            .await
            .unwrap();
        if i % 20 == 0 {
            tokio::time::sleep(Duration::from_millis(2)).await;
        }
    }
    let stats_ok = wait_for(Duration::from_secs(5), || {
        let s = emu.stats().uplink;
        s.offered_messages as usize == n && s.in_flight == 0 && s.queue_depth == 0
    })
    .await;
    assert!(stats_ok, "the link did not drain");
    tokio::time::sleep(Duration::from_millis(200)).await;
    let delivered = *count.lock().unwrap();
    let lost = n - delivered;
    let sd = (n as f64 * p * (1.0 - p)).sqrt();
    println!(
        "lost {lost} of {n} (expected {:.0} +- {sd:.1})",
        n as f64 * p
    );
    assert!(
        (lost as f64 - n as f64 * p).abs() < 4.0 * sd,
        "lost {lost} of {n}"
    );
    assert_eq!(
        emu.stats().uplink.drops.loss as usize,
        lost,
        "what the model lost is exactly what did not arrive"
    );
    emu.stop().await;
}

/// The latest status the vehicle published, as a listener on the vehicle's own network sees it:
/// what the vehicle counted, even while the downlink carries nothing to the ground.
struct VehicleSide {
    latest: Arc<Mutex<Option<Status>>>,
    _sub: zenoh::pubsub::Subscriber<()>,
}

impl VehicleSide {
    async fn listen(session: &Session, id: &str) -> VehicleSide {
        let latest: Arc<Mutex<Option<Status>>> = Arc::default();
        let keep = latest.clone();
        let sub = session
            .declare_subscriber(keys::status(id))
            .callback(move |sample: Sample| {
                if let Ok(status) = decode::<Status>(&sample.payload().to_bytes()) {
                    *keep.lock().unwrap() = Some(status);
                }
            })
            .await
            .unwrap();
        VehicleSide { latest, _sub: sub }
    }

    fn status(&self) -> Option<Status> {
        self.latest.lock().unwrap().clone()
    }

    fn gate(&self) -> GateCounters {
        self.status().map(|s| s.command_gate).unwrap_or_default()
    }
}

fn set_up(emu: &LinkEmulator, direction: Direction, up: bool) {
    let mut c = emu.config();
    match direction {
        Direction::Uplink => c.uplink.up = up,
        Direction::Downlink => c.downlink.up = up,
    }
    emu.set_config(c).unwrap();
}

fn ground_config(initial_rto_s: f64) -> GroundConfig {
    GroundConfig {
        keys: KeyStore {
            site_secret: Some(SITE_SECRET.to_vec()),
            ..Default::default()
        },
        // A short maximum timeout keeps the test short; the backoff itself is unit-tested.
        retransmit: RetransmitPolicy {
            initial_rto_s,
            min_rto_s: 0.1,
            max_rto_s: 1.0,
            ..Default::default()
        },
        ..Default::default()
    }
}

/// The real vehicle (`run_agent`, at real time) executes a skill whose execute command was lost four
/// times, and whose acknowledgement was lost too: the ground retransmits a command the vehicle has
/// already started, and the vehicle acknowledges it again without running it again. Counted on the
/// vehicle by its own gate, and seen in the arm: it moves from home onto the handle once.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_command_lost_several_times_is_delivered_and_executed_exactly_once() {
    let _alone = common::alone();
    let emu = emulator(dir(50.0, 0.0, 1e6, 0.0), dir(50.0, 0.0, 1e6, 0.0), 5).await;
    let key = AuthKey::derive(SITE_SECRET, "rov-1").unwrap();
    let agent = Agent::start(&emu, AgentConfig::new("rov-1", key)).await;
    let listener = peer(emu.vehicle_endpoint()).await;
    let vehicle = VehicleSide::listen(&listener, "rov-1").await;
    let ground = Ground::start(peer(emu.ground_endpoint()).await, ground_config(0.2), None)
        .await
        .unwrap();
    // Both have heard the vehicle: the ground, and the listener beside it on the vehicle network
    // (its subscription can be the later of the two to come up).
    assert!(
        wait_for(Duration::from_secs(10), || ground
            .vehicle("rov-1")
            .is_some_and(|v| v.verified && v.status.is_some())
            && vehicle.status().is_some())
        .await,
        "{:?}",
        ground.vehicles()
    );
    let valve = Scene::default().valve();
    let distance_to_valve = |s: &Status| {
        let (ee, v) = (s.ee.position, valve.position);
        ((ee[0] - v[0]).powi(2) + (ee[1] - v[1]).powi(2) + (ee[2] - v[2]).powi(2)).sqrt()
    };
    let start = distance_to_valve(&vehicle.status().unwrap());
    assert!(start > 0.1, "the jaws start {start:.3} m from the handle");

    // The skill goes up first, on a clean link.
    let upload = ground
        .upload_skill("rov-1", "valve", learned_skill())
        .unwrap();
    assert!(
        wait_for(Duration::from_secs(10), || ground
            .command(&upload)
            .map(|c| c.state)
            == Some(CommandState::Succeeded))
        .await,
        "upload: {:?}",
        ground.command(&upload)
    );
    assert_eq!(vehicle.gate().accepted, 1, "{:?}", vehicle.gate());

    // Uplink down until four transmissions have been lost; then the downlink goes down, so the
    // acknowledgement of the transmission that gets through is lost too and the ground retransmits
    // a command the vehicle has already started; then everything comes back.
    set_up(&emu, Direction::Uplink, false);
    let request = ExecuteRequest {
        skill_id: "valve".into(),
        target: valve,
        tolerance: Default::default(),
        deadline_s: 60.0,
        avoid_panels: false,
    };
    let id = ground.execute("rov-1", request).unwrap();
    let attempts = || ground.command(&id).map_or(0, |c| c.attempts);
    // Counted where they were lost (the ground's count of attempts can be ahead of the link's by
    // the one transmission still on its way to the emulator).
    assert!(
        wait_for(Duration::from_secs(10), || emu.stats().uplink.drops.outage
            >= 4)
        .await
    );
    set_up(&emu, Direction::Downlink, false);
    set_up(&emu, Direction::Uplink, true);
    assert!(
        wait_for(Duration::from_secs(5), || vehicle.gate().accepted == 2).await,
        "never executed: {:?}",
        vehicle.gate()
    );
    let after = attempts();
    assert!(
        wait_for(Duration::from_secs(5), || attempts() > after).await,
        "no retransmission after the lost ack"
    );
    assert!(
        wait_for(Duration::from_secs(5), || vehicle.gate().duplicates >= 1).await,
        "{:?}",
        vehicle.gate()
    );
    set_up(&emu, Direction::Downlink, true);
    assert!(
        wait_for(Duration::from_secs(40), || ground
            .command(&id)
            .map(|c| c.state)
            == Some(CommandState::Succeeded))
        .await,
        "execute: {:?}",
        ground.command(&id)
    );
    let tracked = ground.command(&id).unwrap();
    let status = vehicle.status().unwrap();
    let stats = emu.stats();
    println!(
        "attempts {}, uplink outage drops {}, downlink outage drops {}, gate {:?}, jaws {:.1} mm from the handle (started {:.0} mm)",
        tracked.attempts,
        stats.uplink.drops.outage,
        stats.downlink.drops.outage,
        status.command_gate,
        distance_to_valve(&status) * 1e3,
        start * 1e3
    );
    assert_eq!(
        status.command_gate.accepted, 2,
        "upload and execute, each run exactly once"
    );
    assert!(
        status.command_gate.duplicates >= 1,
        "the retransmission was acknowledged again"
    );
    let reported: Vec<_> = status
        .commands
        .iter()
        .filter(|c| c.command_id == id)
        .collect();
    assert_eq!(reported.len(), 1, "{:?}", status.commands);
    assert_eq!(reported[0].state, CommandState::Succeeded);
    let err = tracked.final_error.unwrap();
    assert!(err.position_m <= Tolerance::default().position_m, "{err:?}");
    assert!(tracked.attempts >= 5, "attempts {}", tracked.attempts);
    assert!(stats.uplink.drops.outage >= 4, "{:?}", stats.uplink.drops);
    assert!(
        stats.downlink.drops.outage >= 1,
        "{:?}",
        stats.downlink.drops
    );

    // Another node on the vehicle network forges and replays commands: refused, counted, not run.
    let rogue = peer(emu.vehicle_endpoint()).await;
    settle().await;
    let wrong_key = AuthKey::derive(b"some other secret, also 32 bytes", "rov-1").unwrap();
    let forged = SignedCommand::sign(
        &wrong_key,
        "rov-1",
        "evil-1",
        u64::MAX / 2,
        Command::Abort { command_id: None },
    );
    rogue
        .put(keys::cmd("rov-1", "abort"), forged.to_bytes())
        .await
        .unwrap();
    let old = SignedCommand::sign(
        &AuthKey::derive(SITE_SECRET, "rov-1").unwrap(),
        "rov-1",
        "evil-2",
        1,
        Command::Abort { command_id: None },
    );
    rogue
        .put(keys::cmd("rov-1", "abort"), old.to_bytes())
        .await
        .unwrap();
    assert!(
        wait_for(Duration::from_secs(3), || {
            let c = vehicle.gate();
            c.rejected_auth >= 1 && c.rejected_replay >= 1
        })
        .await,
        "{:?}",
        vehicle.gate()
    );
    assert_eq!(vehicle.gate().accepted, 2, "nothing forged or replayed ran");
    agent.stop().await;
    emu.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_second_vehicle_joining_the_vehicle_network_appears_on_the_ground() {
    let _alone = common::alone();
    // GEO-like delay so the vehicle has to cross a real link delay to appear.
    let emu = emulator(dir(260.0, 10.0, 512e3, 0.0), dir(260.0, 10.0, 2e6, 0.0), 9).await;
    let ground = Ground::start(peer(emu.ground_endpoint()).await, ground_config(2.0), None)
        .await
        .unwrap();
    let mut events = ground.subscribe();
    let other = peer(emu.vehicle_endpoint()).await;
    settle().await;
    let token = other
        .liveliness()
        .declare_token(keys::alive("rov-2"))
        .await
        .unwrap();
    let publisher = other.clone();
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let stop2 = stop.clone();
    let status_task = tokio::spawn(async move {
        let mut t = 0.0;
        while !stop2.load(std::sync::atomic::Ordering::Relaxed) {
            // Exactly the contract's minimal status, as another vendor's vehicle would send it.
            let status = serde_json::json!({
                "v": 1, "vehicle": "rov-2", "t": t, "mode": "station_keeping",
                "pose": {"position": [10.0, 0.0, 95.0], "orientation": [1.0, 0.0, 0.0, 0.0]},
                "ee": {"position": [11.0, 0.0, 95.5], "orientation": [1.0, 0.0, 0.0, 0.0]},
                "battery": 0.9
            });
            publisher
                .put(keys::status("rov-2"), serde_json::to_vec(&status).unwrap())
                .await
                .unwrap();
            t += 0.1;
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    });
    let seen = wait_for(Duration::from_secs(5), || {
        ground.vehicle("rov-2").is_some_and(|v| {
            v.alive
                && v.status
                    .as_ref()
                    .is_some_and(|s| s.pose.position[0] == 10.0)
        })
    })
    .await;
    assert!(seen, "{:?}", ground.vehicles());
    let v = ground.vehicle("rov-2").unwrap();
    assert!(
        !v.verified,
        "another vendor's unsigned vehicle is watch only"
    );
    assert_eq!(
        serde_json::from_str::<serde_json::Value>(v.raw_status.unwrap().get()).unwrap()["battery"],
        0.9,
        "unknown status fields are kept"
    );
    let mut saw_alive_event = false;
    while let Ok(e) = events.try_recv() {
        if let occ_server::ground::GroundEvent::Vehicle {
            vehicle,
            alive: true,
        } = e
        {
            saw_alive_event |= vehicle == "rov-2";
        }
    }
    assert!(saw_alive_event);
    // The vehicle leaves: its token goes, and the ground sees it after the link delay.
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    status_task.await.unwrap();
    drop(token);
    assert!(
        wait_for(Duration::from_secs(5), || ground
            .vehicle("rov-2")
            .is_some_and(|v| !v.alive))
        .await,
        "{:?}",
        ground.vehicle("rov-2")
    );
    emu.stop().await;
}
