//! The live side through real parts: the real server on port 0 (link emulator, ground side, HTTP,
//! WebSocket), and a vehicle that is a plain zenoh session speaking the contract (holds
//! `rov/<id>/alive`, publishes contract-shaped status, listens to its commands), as any third-party
//! vehicle may. Covers: vehicles list, WebSocket status push, recording from live status reads back
//! as the same samples and learns into a skill, the control lease, mode, teleop rate limit and
//! dead-man, execute validation, telemetry MCAP read back by an independent reader.
#![allow(clippy::unwrap_used)]

use crate::common;

use common::{next_of_type, temp_dir, ws, Http};
use futures::SinkExt;
use occ_server::config::ServeArgs;
use occ_server::server::{start, RunningServer};
use reqwest::StatusCode;
use serde_json::json;
use shared::pose::Pose;
use shared::wire::protocol::{
    AuthKey, Command, DownlinkSigner, Message as WireMessage, Mode, SignedCommand, Status,
    TeleopSample,
};
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::Message;

const TOKEN: &str = "live-operator-token";
const VEHICLE: &str = "rov-t";

async fn server(data: &Path, record: bool) -> RunningServer {
    let args = ServeArgs {
        http: Some("127.0.0.1:0".into()),
        data: Some(data.to_path_buf()),
        token: Some(TOKEN.into()),
        no_agent: true,
        no_record: !record,
        vehicle_listen: Some("tcp/127.0.0.1:0".into()),
        ground_listen: Some("tcp/127.0.0.1:0".into()),
        link_profile: Some("direct".into()),
        ..Default::default()
    };
    start(args.resolve().unwrap()).await.unwrap()
}

/// The end-effector pose (base frame) of sample k of the fake vehicle: small motions around the
/// arm's ready pose (so it stays reachable), z rising 1 cm per second so a sample names its k.
fn ee_base(k: u64) -> Pose {
    let arm = shared::models::kinematics::ArmModel::work_class();
    let p0 = Pose::from_isometry(&arm.forward(&arm.ready));
    let s = k as f64 * 0.02;
    let z0 = p0.position[2];
    Pose::new(
        [
            p0.position[0] + 0.02 * (s / 4.0).min(1.0),
            p0.position[1] + 0.01 * s.sin(),
            z0 + 0.01 * s,
        ],
        p0.orientation,
    )
}

fn z0() -> f64 {
    ee_base(0).position[2]
}

fn status(k: u64) -> Status {
    let base_world = Pose::new([10.0, 2.0, 95.0], [1.0, 0.0, 0.0, 0.0]);
    let eb = ee_base(k);
    let ee = Pose::from_isometry(&(base_world.to_isometry() * eb.to_isometry()));
    Status {
        v: 1,
        vehicle: VEHICLE.into(),
        t: k as f64 * 0.02,
        mode: Mode::Teleoperation,
        pose: Pose::new([9.0, 2.0, 94.5], [1.0, 0.0, 0.0, 0.0]),
        ee,
        ee_base: eb,
        velocity: [0.0; 6],
        depth_m: 94.5,
        rpy: [0.0; 3],
        joints: vec![0.0; 6],
        gripper: Default::default(),
        thrust_n: vec![],
        current: [0.0; 3],
        alerts: vec![],
        seq: k,
        ..serde_json::from_value(json!({"v": 1, "vehicle": VEHICLE, "t": 0.0, "mode": "hold",
            "pose": Pose::IDENTITY, "ee": Pose::IDENTITY}))
        .unwrap()
    }
}

/// A contract-shaped vehicle on the vehicle network. Publishes status k = 0, 1, 2, ... at 50 Hz
/// (vehicle time 0.02 s per sample) and keeps every command it receives.
struct FakeVehicle {
    _session: zenoh::Session,
    next: Arc<Mutex<u64>>,
    received: Arc<Mutex<Vec<(Instant, SignedCommand)>>>,
    task: tokio::task::JoinHandle<()>,
    _token: zenoh::liveliness::LivelinessToken,
    _sub: zenoh::pubsub::Subscriber<()>,
}

impl FakeVehicle {
    /// Signs its status with `key`, as a provisioned vehicle does.
    async fn start(endpoint: &str, key: AuthKey) -> Self {
        let session = occ_server::zenoh_net::open_peer(&[], &[endpoint])
            .await
            .unwrap();
        let token = session
            .liveliness()
            .declare_token(shared::wire::keys::alive(VEHICLE))
            .await
            .unwrap();
        let received = Arc::new(Mutex::new(Vec::new()));
        let r2 = received.clone();
        let sub = session
            .declare_subscriber(shared::wire::keys::cmd_all(VEHICLE))
            .callback(move |sample| {
                if let Ok(c) = serde_json::from_slice::<SignedCommand>(&sample.payload().to_bytes())
                {
                    r2.lock().unwrap().push((Instant::now(), c));
                }
            })
            .await
            .unwrap();
        let publisher = session
            .declare_publisher(shared::wire::keys::status(VEHICLE))
            .await
            .unwrap();
        let next = Arc::new(Mutex::new(0u64));
        let n2 = next.clone();
        let mut signer = DownlinkSigner::new(key, 1);
        let task = tokio::spawn(async move {
            let mut tick = tokio::time::interval(Duration::from_millis(20));
            loop {
                tick.tick().await;
                let k = {
                    let mut n = n2.lock().unwrap();
                    *n += 1;
                    *n - 1
                };
                let m = signer.sign(WireMessage::new(
                    shared::wire::keys::status(VEHICLE),
                    serde_json::to_vec(&status(k)).unwrap(),
                ));
                let _ = publisher
                    .put(m.payload)
                    .attachment(m.attachment.unwrap_or_default())
                    .await;
            }
        });
        Self {
            _session: session,
            next,
            received,
            task,
            _token: token,
            _sub: sub,
        }
    }

    fn sent_so_far(&self) -> u64 {
        *self.next.lock().unwrap()
    }

    fn commands(&self) -> Vec<(Instant, SignedCommand)> {
        self.received.lock().unwrap().clone()
    }
}

async fn wait_until<F: FnMut() -> bool>(what: &str, limit: Duration, mut f: F) {
    let t0 = Instant::now();
    while !f() {
        assert!(t0.elapsed() < limit, "timed out waiting for {what}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn live_vehicle_websocket_recording_learning_lease_and_teleop() {
    let _alone = crate::common::alone();
    let test = tokio::time::timeout(Duration::from_secs(120), async {
        let data = temp_dir("live");
        // Provisioned the way an operator does (`occ-server vehicles add`), before the server starts.
        let key = occ_server::credentials::Credentials::new(&data)
            .ensure(VEHICLE)
            .unwrap();
        let s = server(&data, true).await;
        let h = Http::new(&s, TOKEN);
        let vehicle = FakeVehicle::start(&s.vehicle_endpoint, key.clone()).await;

        // The WebSocket pushes the vehicle's status as it arrives; a watcher needs no token.
        let mut watcher = ws(&s, None).await;
        let hello = next_of_type(&mut watcher, "hello", Duration::from_secs(5)).await;
        assert_eq!(hello["watch_only"], true);
        let st = next_of_type(&mut watcher, "status", Duration::from_secs(10)).await;
        assert_eq!(st["vehicle"], VEHICLE);
        assert_eq!(st["status"]["ee"]["position"].as_array().unwrap().len(), 3);
        let link = next_of_type(&mut watcher, "link", Duration::from_secs(5)).await;
        assert_eq!(link["config"]["profile"], "direct");

        let (code, list) = h.get("/vehicles").await;
        assert_eq!(code, StatusCode::OK);
        let v = list
            .as_array()
            .unwrap()
            .iter()
            .find(|v| v["id"] == VEHICLE)
            .expect("vehicle listed")
            .clone();
        assert_eq!(v["alive"], true);
        assert_eq!(v["status"]["vehicle"], VEHICLE);

        // Recording from live status: the demonstration is exactly the samples the vehicle sent.
        let mut demo_ids = Vec::new();
        for name in ["first", "second"] {
            let (code, r) = h
                .post(
                    &format!("/vehicles/{VEHICLE}/recording/start"),
                    json!({"name": name}),
                )
                .await;
            assert_eq!(code, StatusCode::CREATED, "{r}");
            let (code, r) = h
                .post(&format!("/vehicles/{VEHICLE}/recording/start"), json!({}))
                .await;
            assert_eq!(code, StatusCode::CONFLICT, "{r}");
            let from = vehicle.sent_so_far();
            wait_until("120 more samples", Duration::from_secs(20), || {
                vehicle.sent_so_far() > from + 120
            })
            .await;
            let (code, r) = h
                .post(&format!("/vehicles/{VEHICLE}/recording/stop"), json!({}))
                .await;
            assert_eq!(code, StatusCode::CREATED, "{r}");
            let id = r["ids"][0].as_str().unwrap().to_string();
            let (_, d) = h.get(&format!("/demonstrations/{id}")).await;
            assert_eq!(d["source"], "recording");
            let tr: shared::learning::demo::Trajectory =
                serde_json::from_value(d["trajectory"].clone()).unwrap();
            assert!(tr.len() >= 100, "{} samples", tr.len());
            // Sample i is status k0 + i: consecutive (nothing lost on a direct link), same poses.
            let k0 = (tr.position[0][2] - z0()) / 0.01 / 0.02;
            let k0 = k0.round() as u64;
            for (i, (t, p)) in tr.t.iter().zip(&tr.position).enumerate() {
                let want = ee_base(k0 + i as u64);
                assert!((t - i as f64 * 0.02).abs() < 1e-9, "t[{i}] = {t}");
                for (a, (got, want)) in p.iter().zip(&want.position).enumerate() {
                    assert!(
                        (got - want).abs() < 1e-12,
                        "sample {i} axis {a}: {got} vs {want}"
                    );
                }
            }
            demo_ids.push(id);
        }
        // Bad learning parameters are refused with the reason, and nothing is stored.
        for (params, reason) in [
            (
                json!({"kmax": 6, "em_run": 4}),
                "unknown parameter \"em_run\"",
            ),
            (json!({"em_runs": 17}), "em_runs and baseline_em_runs <= 16"),
            (
                json!({"em_runs": 0}),
                "em_runs and baseline_em_runs must be in 1..=64",
            ),
        ] {
            let (code, e) = h.post("/skills", json!({"name": "bad", "demonstrations": demo_ids, "method": "udmp", "params": params})).await;
            assert_eq!(code, StatusCode::UNPROCESSABLE_ENTITY, "{e}");
            assert!(e["error"].as_str().unwrap().contains(reason), "{e}");
        }
        assert_eq!(h.get("/skills").await.1, json!([]));
        let (code, r) = h.post("/skills", json!({"name": "recorded", "demonstrations": demo_ids, "method": "udmp", "params": {"kmax": 6}})).await;
        assert_eq!(code, StatusCode::CREATED, "{r}");
        assert_eq!(r["report"]["method"], "udmp");
        let skill = r["id"].as_str().unwrap().to_string();

        // Control lease.
        let (code, a) = h
            .post(
                &format!("/vehicles/{VEHICLE}/control"),
                json!({"operator": "alice"}),
            )
            .await;
        assert_eq!(code, StatusCode::OK, "{a}");
        let (code, e) = h
            .post(
                &format!("/vehicles/{VEHICLE}/control"),
                json!({"operator": "bob"}),
            )
            .await;
        assert_eq!(code, StatusCode::CONFLICT);
        assert!(
            e["error"].as_str().unwrap().contains("controlled by alice"),
            "{e}"
        );
        let (code, b) = h
            .post(
                &format!("/vehicles/{VEHICLE}/control"),
                json!({"operator": "bob", "takeover": true}),
            )
            .await;
        assert_eq!(code, StatusCode::OK);
        assert_eq!(h.get("/vehicles").await.1[0]["controller"], "bob");
        let (code, e) = h
            .send(
                reqwest::Method::PUT,
                &format!("/vehicles/{VEHICLE}/mode"),
                Some(json!({"mode": "hold", "lease": a["lease"]})),
            )
            .await;
        assert_eq!(code, StatusCode::CONFLICT, "{e}");
        let (code, _) = h
            .send(
                reqwest::Method::PUT,
                &format!("/vehicles/{VEHICLE}/mode"),
                Some(json!({"mode": "hold", "lease": b["lease"]})),
            )
            .await;
        assert_eq!(code, StatusCode::ACCEPTED);
        let (code, _) = h
            .send(
                reqwest::Method::PUT,
                &format!("/vehicles/{VEHICLE}/mode"),
                Some(json!({"mode": "skill"})),
            )
            .await;
        assert_eq!(code, StatusCode::UNPROCESSABLE_ENTITY);

        // Teleop: refused on a watch-only socket; rate-limited to 25 Hz; dead-man -> hold.
        watcher
            .send(Message::Text(json!({"type": "teleop", "vehicle": VEHICLE, "master": [0.0, 0.0, 0.0], "deadman": true}).to_string().into()))
            .await
            .unwrap();
        let err = next_of_type(&mut watcher, "error", Duration::from_secs(5)).await;
        assert!(
            err["message"].as_str().unwrap().contains("watch-only"),
            "{err}"
        );
        let mut pilot = ws(&s, Some(TOKEN)).await;
        assert_eq!(
            next_of_type(&mut pilot, "hello", Duration::from_secs(5)).await["watch_only"],
            false
        );
        let teleops = |v: &FakeVehicle| {
            v.commands()
                .into_iter()
                .filter(|(_, c)| matches!(c.command, Command::Teleop(_)))
                .count()
        };
        let before = teleops(&vehicle);
        let t0 = Instant::now();
        let mut last_sent = t0;
        let mut sent = 0;
        while t0.elapsed() < Duration::from_secs(1) {
            let m = json!({"type": "teleop", "vehicle": VEHICLE, "master": [0.01, 0.0, 0.0], "master_orientation": [1, 0, 0, 0],
                           "target": "arm", "deadman": true, "gripper": null, "lease": b["lease"]});
            pilot
                .send(Message::Text(m.to_string().into()))
                .await
                .unwrap();
            last_sent = Instant::now();
            sent += 1;
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
        let stopped_at = Instant::now();
        // Stop sending: after the dead-man timeout the vehicle is told to hold. The exact timing
        // and the 25 Hz limit are the ground core's, tested on its simulated clock
        // (ground/tests: teleop_is_rate_limited_and_the_deadman_holds_the_vehicle_when_input_stops);
        // here only bounds that a loaded machine cannot break: load delays, it never hurries.
        wait_until("dead-man hold", Duration::from_secs(3), || {
            vehicle.commands().iter().any(|(at, c)| {
                *at > stopped_at && matches!(c.command, Command::SetMode { mode: Mode::Hold })
            })
        })
        .await;
        let released = vehicle
            .commands()
            .iter()
            .find(|(at, c)| {
                *at > stopped_at
                    && matches!(
                        c.command,
                        Command::Teleop(TeleopSample { deadman: false, .. })
                    )
            })
            .map(|(at, _)| at.duration_since(stopped_at))
            .expect("a teleop sample with the dead-man released");
        // The dead-man timeout is 0.5 s after the last input reached the ground, which was after
        // it was sent.
        let released = released + stopped_at.duration_since(last_sent);
        assert!(
            released >= Duration::from_millis(499),
            "released {released:?} after the last input was sent"
        );
        // At most one sample per 40 ms of input went on (the 25 Hz limit), plus the release.
        let forwarded = teleops(&vehicle) - before;
        let most = (stopped_at.duration_since(t0).as_secs_f64() / 0.04).floor() as usize + 2;
        assert!(
            forwarded >= 2 && forwarded <= most && forwarded < sent,
            "{sent} teleop messages in 1 s, {forwarded} forwarded (25 Hz limit: at most {most})"
        );

        // Execute: bad input is refused before anything is sent; a good one is 202 and tracked.
        let far = json!({"skill": skill, "target": {"position": [30.0, 2.0, 95.0], "orientation": [1, 0, 0, 0]}});
        let (code, e) = h.post(&format!("/vehicles/{VEHICLE}/execute"), far).await;
        assert_eq!(code, StatusCode::UNPROCESSABLE_ENTITY, "{e}");
        assert!(e["error"].as_str().unwrap().contains("reachable"), "{e}");
        let target = status(0).ee;
        let ok = json!({"skill": skill, "target": target});
        let (code, e) = h.post("/vehicles/rov-nope/execute", ok.clone()).await;
        assert_eq!(code, StatusCode::NOT_FOUND, "{e}");
        let (code, e) = h
            .post(
                &format!("/vehicles/{VEHICLE}/execute"),
                json!({"skill": "skill-nope", "target": target}),
            )
            .await;
        assert_eq!(code, StatusCode::UNPROCESSABLE_ENTITY, "{e}");
        let (code, r) = h.post(&format!("/vehicles/{VEHICLE}/execute"), ok).await;
        assert_eq!(code, StatusCode::ACCEPTED, "{r}");
        let cmd = r["command_id"].as_str().unwrap().to_string();
        let (code, c) = h.get(&format!("/commands/{cmd}")).await;
        assert_eq!(code, StatusCode::OK);
        assert_eq!(c["state"], "sent");
        assert_eq!(c["vehicle"], VEHICLE);
        let pushed = next_of_type(&mut watcher, "command", Duration::from_secs(5)).await;
        assert!(pushed["command"]["command_id"].is_string());
        // The skill is uploaded before the execution (the vehicle lacks it).
        wait_until("skill upload", Duration::from_secs(5), || {
            vehicle.commands().iter().any(|(_, c)| matches!(&c.command, Command::UploadSkill { skill_id, .. } if *skill_id == skill))
        })
        .await;

        vehicle.task.abort();
        drop(pilot);
        drop(watcher);
        s.shutdown().await.unwrap();
        // Telemetry was recorded: a complete MCAP file per vehicle, readable, with the schemas.
        let dir = data.join("recordings").join(VEHICLE);
        let files: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        assert_eq!(files.len(), 1, "{files:?}");
        assert_eq!(files[0].extension().unwrap(), "mcap");
        let bytes = std::fs::read(&files[0]).unwrap();
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        let schemas: std::collections::BTreeSet<String> =
            summary.schemas.values().map(|s| s.name.clone()).collect();
        for want in [
            "foxglove.PoseInFrame",
            "foxglove.FrameTransform",
            "foxglove.CompressedImage",
            "udmp.VehicleStatus",
        ] {
            assert!(schemas.contains(want), "{schemas:?}");
        }
        let statuses = mcap::MessageStream::new(&bytes)
            .unwrap()
            .filter(|m| m.as_ref().unwrap().channel.topic == format!("/{VEHICLE}/status"))
            .count();
        assert!(statuses > 200, "{statuses} statuses recorded");
        mcap_python_check(&files[0], &data);
        std::fs::remove_dir_all(&data).unwrap();
    });
    test.await.expect("test timed out");
}

/// An independent reader: the Python `mcap` package opens a file the server wrote, with schemas.
/// The interpreter is `UDMP_PYTHON` (./test.sh, the README's test command, points it at its virtual
/// environment), else `python3`. Without the package the check fails: it never passes by skipping.
fn mcap_python_check(telemetry: &Path, data: &Path) {
    use std::io::Write as _;
    let python = std::env::var_os("UDMP_PYTHON").unwrap_or_else(|| "python3".into());
    let shown = python.to_string_lossy().into_owned();
    let have = std::process::Command::new(&python)
        .args(["-c", "import mcap"])
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    assert!(
        have,
        "the independent MCAP reader check cannot run: {shown} has no `mcap` package. Run ./test.sh (the README's test \
         command): it installs tests/requirements.txt into a virtual environment and sets UDMP_PYTHON"
    );
    let demo = std::fs::read_dir(data.join("demonstrations"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .next()
        .unwrap();
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/read_mcap.py");
    let out = std::process::Command::new(&python)
        .arg(script)
        .arg(telemetry)
        .arg(&demo)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "python mcap reader failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    // Written past the test harness's capture, so that the run's output names the check it executed.
    let _ = writeln!(
        std::io::stderr(),
        "independent MCAP reader check passed ({shown} {script})"
    );
}
