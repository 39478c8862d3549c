//! The live side through real parts: the real server on port 0 (link emulator, ground side, HTTP,
//! WebSocket) and the real vehicle (`rov_agent::agent::run_agent`, the code of the `rov-agent`
//! binary, at real time on its own session of the server's vehicle network), flown by a console
//! over the WebSocket. A third node on the vehicle network only watches: it keeps every status the
//! vehicle published and every command the vehicle was sent, so the test can compare what the
//! server did with what really crossed. Covers: vehicles list, WebSocket status push, recording
//! from live status (exactly the statuses the vehicle published) learned into a skill, the control
//! lease and mode (the vehicle reports the mode it was put in), the teleop rate limit and the
//! dead-man (the vehicle holds with its arm still), execute validation and the upload the vehicle
//! acknowledges, telemetry MCAP read back by an independent reader.
#![allow(clippy::unwrap_used)]

use crate::common;

use common::{next_of_type, temp_dir, ws, Agent, Http, Ws};
use futures::SinkExt;
use occ_server::config::ServeArgs;
use occ_server::server::{start, RunningServer};
use reqwest::StatusCode;
use rov_agent::agent::AgentConfig;
use serde_json::{json, Value};
use shared::wire::keys;
use shared::wire::protocol::{Command, Mode, SignedCommand, Status, TeleopSample};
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

/// A node on the vehicle network that only listens: every status the vehicle published (in the
/// order they came) and every command sent to it, with the moment it passed.
struct Observer {
    _session: zenoh::Session,
    statuses: Arc<Mutex<Vec<Status>>>,
    commands: Arc<Mutex<Vec<(Instant, SignedCommand)>>>,
    _subs: [zenoh::pubsub::Subscriber<()>; 2],
}

impl Observer {
    async fn start(endpoint: &str) -> Self {
        let session = common::peer(endpoint).await;
        let statuses: Arc<Mutex<Vec<Status>>> = Arc::default();
        let commands: Arc<Mutex<Vec<(Instant, SignedCommand)>>> = Arc::default();
        let s2 = statuses.clone();
        let status_sub = session
            .declare_subscriber(keys::status(VEHICLE))
            .callback(move |sample| {
                if let Ok(s) = serde_json::from_slice::<Status>(&sample.payload().to_bytes()) {
                    s2.lock().unwrap().push(s);
                }
            })
            .await
            .unwrap();
        let c2 = commands.clone();
        let command_sub = session
            .declare_subscriber(keys::cmd_all(VEHICLE))
            .callback(move |sample| {
                if let Ok(c) = serde_json::from_slice::<SignedCommand>(&sample.payload().to_bytes())
                {
                    c2.lock().unwrap().push((Instant::now(), c));
                }
            })
            .await
            .unwrap();
        Self {
            _session: session,
            statuses,
            commands,
            _subs: [status_sub, command_sub],
        }
    }

    fn status_count(&self) -> usize {
        self.statuses.lock().unwrap().len()
    }

    fn statuses(&self) -> Vec<Status> {
        self.statuses.lock().unwrap().clone()
    }

    fn last_status(&self) -> Option<Status> {
        self.statuses.lock().unwrap().last().cloned()
    }

    fn commands(&self) -> Vec<(Instant, SignedCommand)> {
        self.commands.lock().unwrap().clone()
    }

    fn teleops(&self) -> usize {
        self.commands()
            .iter()
            .filter(|(_, c)| matches!(c.command, Command::Teleop(_)))
            .count()
    }
}

async fn wait_until<F: FnMut() -> bool>(what: &str, limit: Duration, mut f: F) {
    let t0 = Instant::now();
    while !f() {
        assert!(t0.elapsed() < limit, "timed out waiting for {what}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// Flies the arm from the console: a teleop message every `period`, the master handle moving along
/// a smooth path (`gain` shapes it, so two demonstrations differ), until the vehicle has published
/// `statuses` more statuses. Returns how many messages were sent and when the last one went.
async fn fly(
    pilot: &mut Ws,
    lease: &Value,
    observer: &Observer,
    statuses: usize,
    period: Duration,
    gain: f64,
) -> (usize, Instant) {
    let from = observer.status_count();
    let t0 = Instant::now();
    let mut sent = 0;
    let mut last = t0;
    while observer.status_count() < from + statuses {
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "the vehicle stopped publishing"
        );
        let s = (t0.elapsed().as_secs_f64() / 5.0).min(1.0);
        // Back and up, away from the panel in front (a hand pressed on it would be pushed about).
        let master = [-0.06 * gain * s, 0.02 * (3.0 * s).sin(), -0.03 * s];
        let m = json!({"type": "teleop", "vehicle": VEHICLE, "master": master,
                       "master_orientation": [1, 0, 0, 0], "target": "arm", "deadman": true,
                       "gripper": null, "lease": lease});
        pilot
            .send(Message::Text(m.to_string().into()))
            .await
            .unwrap();
        last = Instant::now();
        sent += 1;
        tokio::time::sleep(period).await;
    }
    (sent, last)
}

/// The recorded demonstration is exactly a run of consecutive statuses the vehicle published: the
/// same end-effector poses in the arm's base frame, the same vehicle times less the first.
fn assert_recorded_as_published(tr: &shared::learning::demo::Trajectory, published: &[Status]) {
    let first = published
        .iter()
        .position(|s| s.ee_base.position == tr.position[0])
        .expect("the recording's first sample is a status the vehicle published");
    let run = &published[first..];
    assert!(
        run.len() >= tr.len(),
        "the recording outlasts what was published"
    );
    let t0 = run[0].t;
    for (i, s) in run.iter().take(tr.len()).enumerate() {
        assert!(
            (tr.t[i] - (s.t - t0)).abs() < 1e-9,
            "t[{i}] = {} vs {}",
            tr.t[i],
            s.t - t0
        );
        assert_eq!(tr.position[i], s.ee_base.position, "sample {i} position");
        assert_eq!(
            tr.orientation[i], s.ee_base.orientation,
            "sample {i} orientation"
        );
    }
    let moved = (0..3)
        .map(|a| (tr.position[tr.len() - 1][a] - tr.position[0][a]).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(
        moved > 0.02,
        "the arm moved only {moved:.4} m while recording"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn live_vehicle_websocket_recording_learning_lease_and_teleop() {
    let _alone = crate::common::alone();
    let test = tokio::time::timeout(Duration::from_secs(150), async {
        let data = temp_dir("live");
        // Provisioned the way an operator does (`occ-server vehicles add`), before the server starts.
        let key = occ_server::credentials::Credentials::new(&data)
            .ensure(VEHICLE)
            .unwrap();
        let s = server(&data, true).await;
        let h = Http::new(&s, TOKEN);
        let observer = Observer::start(&s.vehicle_endpoint).await;
        let agent = Agent::start_at(&s.vehicle_endpoint, AgentConfig::new(VEHICLE, key)).await;

        // The WebSocket pushes the vehicle's status as it arrives; a watcher needs no token.
        let mut watcher = ws(&s, None).await;
        let hello = next_of_type(&mut watcher, "hello", Duration::from_secs(5)).await;
        assert_eq!(hello["watch_only"], true);
        let st = next_of_type(&mut watcher, "status", Duration::from_secs(10)).await;
        assert_eq!(st["vehicle"], VEHICLE);
        assert_eq!(st["status"]["ee"]["position"].as_array().unwrap().len(), 3);
        let link = next_of_type(&mut watcher, "link", Duration::from_secs(5)).await;
        assert_eq!(link["config"]["profile"], "direct");

        assert!(
            crate::common::listed_alive(&s, VEHICLE).await,
            "no liveliness of {VEHICLE}"
        );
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

        // Control lease; the mode the lease holder sets is the mode the vehicle reports.
        let control = format!("/vehicles/{VEHICLE}/control");
        let (code, a) = h.post(&control, json!({"operator": "alice"})).await;
        assert_eq!(code, StatusCode::OK, "{a}");
        let (code, e) = h.post(&control, json!({"operator": "bob"})).await;
        assert_eq!(code, StatusCode::CONFLICT);
        assert!(
            e["error"].as_str().unwrap().contains("controlled by alice"),
            "{e}"
        );
        let (code, b) = h
            .post(&control, json!({"operator": "bob", "takeover": true}))
            .await;
        assert_eq!(code, StatusCode::OK);
        assert_eq!(h.get("/vehicles").await.1[0]["controller"], "bob");
        let mode = format!("/vehicles/{VEHICLE}/mode");
        let (code, e) = h
            .send(
                reqwest::Method::PUT,
                &mode,
                Some(json!({"mode": "hold", "lease": a["lease"]})),
            )
            .await;
        assert_eq!(code, StatusCode::CONFLICT, "{e}");
        let (code, _) = h
            .send(
                reqwest::Method::PUT,
                &mode,
                Some(json!({"mode": "hold", "lease": b["lease"]})),
            )
            .await;
        assert_eq!(code, StatusCode::ACCEPTED);
        wait_until("the vehicle reports hold", Duration::from_secs(5), || {
            observer.last_status().is_some_and(|s| s.mode == Mode::Hold)
        })
        .await;
        let (code, _) = h
            .send(reqwest::Method::PUT, &mode, Some(json!({"mode": "skill"})))
            .await;
        assert_eq!(code, StatusCode::UNPROCESSABLE_ENTITY);

        // Teleop is refused on a watch-only socket.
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

        // Two demonstrations flown from the console and recorded from live status. The second is
        // flown with a message every 5 ms, eight times what the ground forwards (25 Hz).
        let mut demo_ids = Vec::new();
        let mut last_flight = (0, Instant::now(), Instant::now(), 0);
        for (name, gain, period) in [("first", 1.0, 40), ("second", 0.8, 5)] {
            let start = format!("/vehicles/{VEHICLE}/recording/start");
            let (code, r) = h.post(&start, json!({"name": name})).await;
            assert_eq!(code, StatusCode::CREATED, "{r}");
            let (code, r) = h.post(&start, json!({})).await;
            assert_eq!(code, StatusCode::CONFLICT, "{r}");
            let teleops_before = observer.teleops();
            let began = Instant::now();
            let (sent, last_sent) = fly(
                &mut pilot,
                &b["lease"],
                &observer,
                120,
                Duration::from_millis(period),
                gain,
            )
            .await;
            last_flight = (sent, began, last_sent, teleops_before);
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
            assert_recorded_as_published(&tr, &observer.statuses());
            demo_ids.push(id);
            // Input stops: the dead-man (0.5 s after the last input reached the ground) puts the
            // vehicle on hold before the next flight.
            wait_until("dead-man hold", Duration::from_secs(5), || {
                observer.last_status().is_some_and(|s| s.mode == Mode::Hold)
            })
            .await;
        }

        // The dead-man as the vehicle saw it, after the second flight. The exact timing and the
        // 25 Hz limit are the ground core's, tested on its simulated clock
        // (ground/tests: teleop_is_rate_limited_and_the_deadman_holds_the_vehicle_when_input_stops);
        // here only bounds that a loaded machine cannot break: load delays, it never hurries.
        let (sent, began, last_sent, teleops_before) = last_flight;
        let commands = observer.commands();
        let hold_at = commands
            .iter()
            .find(|(at, c)| {
                *at > last_sent && matches!(c.command, Command::SetMode { mode: Mode::Hold })
            })
            .map(|(at, _)| *at)
            .expect("the vehicle was told to hold");
        let released = commands
            .iter()
            .find(|(at, c)| {
                *at > last_sent
                    && matches!(
                        c.command,
                        Command::Teleop(TeleopSample { deadman: false, .. })
                    )
            })
            .map(|(at, _)| *at)
            .expect("a teleop sample with the dead-man released");
        for (what, at) in [("released", released), ("hold", hold_at)] {
            let after = at.duration_since(last_sent);
            assert!(
                after >= Duration::from_millis(499),
                "{what} {after:?} after the last input was sent"
            );
        }
        // At most one sample per 40 ms of input went on (the 25 Hz limit), plus the release.
        let forwarded = observer.teleops() - teleops_before;
        let most = (last_sent.duration_since(began).as_secs_f64() / 0.04).floor() as usize + 2;
        assert!(
            forwarded >= 2 && forwarded <= most && forwarded < sent,
            "{sent} teleop messages, {forwarded} forwarded (25 Hz limit: at most {most})"
        );
        // On hold the arm stays where it was: the hand moves less than 1 mm in the base frame
        // over the next 20 statuses.
        let from = observer.status_count();
        wait_until("20 statuses on hold", Duration::from_secs(10), || {
            observer.status_count() >= from + 20
        })
        .await;
        let held = &observer.statuses()[from..];
        assert!(held.iter().all(|s| s.mode == Mode::Hold), "left hold");
        let drift = held
            .iter()
            .map(|s| {
                (0..3)
                    .map(|a| (s.ee_base.position[a] - held[0].ee_base.position[a]).powi(2))
                    .sum::<f64>()
                    .sqrt()
            })
            .fold(0.0, f64::max);
        println!("hand drift on hold over 20 statuses: {:.2} mm", drift * 1e3);
        assert!(drift < 0.001, "the arm moved {drift} m on hold");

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
        for (exclude, reason) in [
            (
                json!([99]),
                "cannot leave out demonstrations: demonstration 99 does not exist",
            ),
            (json!([0, 0]), "a demonstration is left out twice"),
            (json!([-1]), "invalid request body"),
        ] {
            let (code, e) = h.post("/skills", json!({"name": "bad", "demonstrations": demo_ids, "method": "udmp", "exclude": exclude})).await;
            assert_eq!(code, StatusCode::UNPROCESSABLE_ENTITY, "{e}");
            assert!(e["error"].as_str().unwrap().contains(reason), "{e}");
        }
        assert_eq!(h.get("/skills").await.1, json!([]));
        let (code, r) = h.post("/skills", json!({"name": "recorded", "demonstrations": demo_ids, "method": "udmp", "params": {"kmax": 6}})).await;
        assert_eq!(code, StatusCode::CREATED, "{r}");
        assert_eq!(r["report"]["method"], "udmp");
        let skill = r["id"].as_str().unwrap().to_string();

        // Execute: bad input is refused before anything is sent; a good one is 202 and tracked.
        let here = observer.last_status().unwrap();
        let mut far = here.ee;
        far.position[0] += 20.0;
        let (code, e) = h
            .post(
                &format!("/vehicles/{VEHICLE}/execute"),
                json!({"skill": skill, "target": far}),
            )
            .await;
        assert_eq!(code, StatusCode::UNPROCESSABLE_ENTITY, "{e}");
        assert!(e["error"].as_str().unwrap().contains("reachable"), "{e}");
        // Where the hand is now: within reach by definition.
        let ok = json!({"skill": skill, "target": here.ee});
        let (code, e) = h.post("/vehicles/rov-nope/execute", ok.clone()).await;
        assert_eq!(code, StatusCode::NOT_FOUND, "{e}");
        let (code, e) = h
            .post(
                &format!("/vehicles/{VEHICLE}/execute"),
                json!({"skill": "skill-nope", "target": here.ee}),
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
        // The skill is uploaded before the execution (the vehicle lacks it), and the vehicle
        // acknowledges the execute: it verified the skill it received and started it.
        wait_until("skill upload", Duration::from_secs(5), || {
            observer.commands().iter().any(|(_, c)| matches!(&c.command, Command::UploadSkill { skill_id, .. } if *skill_id == skill))
        })
        .await;
        let acknowledged = Instant::now();
        let state = loop {
            let state = h.get(&format!("/commands/{cmd}")).await.1["state"].clone();
            if state != "sent" {
                break state;
            }
            assert!(
                acknowledged.elapsed() < Duration::from_secs(10),
                "the vehicle never acknowledged the execute"
            );
            tokio::time::sleep(Duration::from_millis(50)).await;
        };
        println!("execute at the hand's own pose: {state}");

        let summary = agent.stop().await;
        assert_eq!(summary.commands_dropped, 0, "{summary:?}");
        drop(pilot);
        drop(watcher);
        s.shutdown().await.unwrap();
        // Telemetry was recorded: a complete MCAP file per vehicle, readable, with the schemas,
        // holding at least the statuses the two demonstrations were recorded from.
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
        assert!(statuses >= 240, "{statuses} statuses recorded");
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
