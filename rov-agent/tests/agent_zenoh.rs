//! The real agent binary on a real zenoh network (127.0.0.1 only): it holds its liveliness token and
//! publishes status that `shared::wire::protocol::decode` accepts, and video frames marked as PNG.
#![allow(clippy::unwrap_used)] // a failed setup step should abort the test or bench

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use shared::wire::keys;
use shared::wire::protocol::{decode, Status};

/// Kills the agent whatever happens in the test.
struct Guard(Child);
impl Drop for Guard {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// The test's own peer, listening on a free loopback port; the agent connects to it, as to the
/// server's vehicle network.
async fn listening_peer() -> (String, zenoh::Session) {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let text = shared::wire::netcfg::peer_config_json5(&[&endpoint], &[]);
    let session = zenoh::open(zenoh::Config::from_json5(&text).unwrap())
        .await
        .unwrap();
    (endpoint, session)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn agent_binary_publishes_decodable_status_and_holds_its_token() {
    let (endpoint, session) = listening_peer().await;
    let status_sub = session
        .declare_subscriber(keys::status("rov-t"))
        .await
        .unwrap();
    let video_sub = session
        .declare_subscriber(keys::video("rov-t"))
        .await
        .unwrap();

    let child = Command::new(env!("CARGO_BIN_EXE_rov-agent"))
        .args([
            "--id",
            "rov-t",
            "--connect",
            &endpoint,
            "--rate",
            "1",
            "--video",
            "64x48",
            "--video-hz",
            "2",
            // The OCC's site secret (hex); a vehicle without credentials does not start.
            "--site-secret",
            "6167656e74207a656e6f682074657374207369746520736563726574",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let _guard = Guard(child);

    let deadline = Instant::now() + Duration::from_secs(30);
    let mut statuses: Vec<Status> = Vec::new();
    while statuses.len() < 10 {
        let left = deadline.saturating_duration_since(Instant::now());
        assert!(
            !left.is_zero(),
            "no status within 30 s (got {})",
            statuses.len()
        );
        if let Ok(Ok(sample)) = tokio::time::timeout(left, status_sub.recv_async()).await {
            let status: Status = decode(&sample.payload().to_bytes()).expect("status decodes");
            statuses.push(status);
        }
    }
    let first = &statuses[0];
    assert_eq!(first.vehicle, "rov-t");
    assert!(
        (first.pose.position[2] - 95.0).abs() < 0.1,
        "depth {}",
        first.pose.position[2]
    );
    assert!(statuses
        .windows(2)
        .all(|w| w[1].t > w[0].t && w[1].seq == w[0].seq + 1));
    // 20 Hz of vehicle time at real time: ten messages span about half a second.
    let span = statuses[9].t - statuses[0].t;
    assert!(
        (span - 0.45).abs() < 0.05,
        "status period {span} s for 9 intervals"
    );

    let replies = session.liveliness().get(keys::ALL_ALIVE).await.unwrap();
    let mut alive = Vec::new();
    while let Ok(Ok(reply)) =
        tokio::time::timeout(Duration::from_secs(5), replies.recv_async()).await
    {
        if let Ok(sample) = reply.result() {
            alive.push(sample.key_expr().to_string());
        }
    }
    assert!(alive.contains(&keys::alive("rov-t")), "tokens: {alive:?}");

    let video = tokio::time::timeout(Duration::from_secs(10), video_sub.recv_async())
        .await
        .unwrap()
        .unwrap();
    assert_eq!(video.encoding(), &zenoh::bytes::Encoding::IMAGE_PNG);
    assert_eq!(&video.payload().to_bytes()[..8], b"\x89PNG\r\n\x1a\n");
    session.close().await.unwrap();
}

/// The agent binary with its key file; `--no-video` keeps it light.
fn start_agent(endpoint: &str, key_file: &std::path::Path) -> Guard {
    Guard(
        Command::new(env!("CARGO_BIN_EXE_rov-agent"))
            .args([
                "--id",
                "rov-g",
                "--connect",
                endpoint,
                "--no-video",
                "--key-file",
            ])
            .arg(key_file)
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap(),
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_command_captured_before_the_agent_is_killed_is_refused_after_its_restart() {
    use shared::wire::protocol::{AuthKey, Command as Cmd, Mode, Reply, ReplyBody, SignedCommand};
    let dir = std::env::temp_dir().join(format!("agent-gate-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let key_file = dir.join("rov-g.key");
    let gate_file = dir.join("rov-g.key.gate");
    let _ = std::fs::remove_file(&gate_file);
    let key_hex = "5ca1ab1e".repeat(8);
    std::fs::write(&key_file, format!("{key_hex}\n")).unwrap();
    let key = AuthKey::from_hex(&key_hex).unwrap();

    let (endpoint, session) = listening_peer().await;
    let replies = session
        .declare_subscriber(keys::reply("rov-g"))
        .await
        .unwrap();
    let status = session
        .declare_subscriber(keys::status("rov-g"))
        .await
        .unwrap();
    let captured = SignedCommand::sign(
        &key,
        "rov-g",
        "c-1",
        1_000,
        Cmd::SetMode { mode: Mode::Hold },
    )
    .to_bytes();

    // First run: the command is acknowledged, and by then its number is on disk.
    let agent = start_agent(&endpoint, &key_file);
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut acked = false;
    while !acked {
        assert!(Instant::now() < deadline, "no acknowledgement within 30 s");
        session
            .put(keys::cmd("rov-g", "set_mode"), captured.clone())
            .await
            .unwrap();
        while let Ok(Ok(Some(sample))) =
            tokio::time::timeout(Duration::from_millis(300), replies.recv_async())
                .await
                .map(|r| r.map(Some))
        {
            let reply: Reply = decode(&sample.payload().to_bytes()).unwrap();
            // A set_mode is answered with its result at once (no separate acknowledgement).
            if reply.command_id == "c-1" && matches!(reply.body, ReplyBody::Result { .. }) {
                acked = true;
                break;
            }
        }
    }
    let on_disk = std::fs::read_to_string(&gate_file).unwrap();
    assert_eq!(
        on_disk, "1000\n",
        "the acknowledged command's number is on disk"
    );
    drop(agent); // SIGKILL: a crash, nothing flushed on the way out
                 // What the first run sent is still queued at the subscribers: drop it.
    tokio::time::sleep(Duration::from_millis(300)).await;
    while let Ok(Some(_)) = status.try_recv() {}
    while let Ok(Some(_)) = replies.try_recv() {}

    // Second run: the same captured command is refused as a replay.
    let _agent = start_agent(&endpoint, &key_file);
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        assert!(
            Instant::now() < deadline,
            "the restarted agent never counted the replay"
        );
        session
            .put(keys::cmd("rov-g", "set_mode"), captured.clone())
            .await
            .unwrap();
        let Ok(Ok(sample)) =
            tokio::time::timeout(Duration::from_secs(1), status.recv_async()).await
        else {
            continue;
        };
        let s: Status = decode(&sample.payload().to_bytes()).unwrap();
        assert_eq!(s.command_gate.accepted, 0, "the replay was accepted: {s:?}");
        if s.command_gate.rejected_replay > 0 {
            break;
        }
    }
    while let Ok(Some(sample)) = replies.try_recv() {
        let reply: Reply = decode(&sample.payload().to_bytes()).unwrap();
        assert_ne!(
            reply.command_id, "c-1",
            "the restarted agent answered the replay: {reply:?}"
        );
    }
    session.close().await.unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `--vehicle-state` in a folder that does not exist: the vehicle goes on, and its status says in
/// words that its state is not saved, naming the file; once the folder exists the alert goes.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_vehicle_state_that_cannot_be_saved_is_an_alert_in_status_until_it_can() {
    let dir = std::env::temp_dir().join(format!("agent-state-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let state_file = dir.join("later/rov-s.vehicle");
    let (endpoint, session) = listening_peer().await;
    let status_sub = session
        .declare_subscriber(keys::status("rov-s"))
        .await
        .unwrap();
    let _agent = Guard(
        Command::new(env!("CARGO_BIN_EXE_rov-agent"))
            .args(["--id", "rov-s", "--connect", &endpoint, "--no-video"])
            .args([
                "--site-secret",
                "76656869636c6520737461746520746573742073697465207365637265742e2e",
            ])
            .arg("--vehicle-state")
            .arg(&state_file)
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap(),
    );
    // The first status within `limit` whose state alert is there (`want`) or not: its alert.
    let alert_within = |limit: Duration, want: bool| {
        let sub = &status_sub;
        async move {
            let deadline = Instant::now() + limit;
            while let Some(left) = deadline.checked_duration_since(Instant::now()) {
                let Ok(Ok(sample)) = tokio::time::timeout(left, sub.recv_async()).await else {
                    break;
                };
                let status: Status = decode(&sample.payload().to_bytes()).unwrap();
                let alert = status
                    .alerts
                    .iter()
                    .find(|a| a.contains("the vehicle's state is not saved"))
                    .cloned();
                if alert.is_some() == want {
                    return Some(alert);
                }
            }
            None
        }
    };
    let alert = alert_within(Duration::from_secs(30), true)
        .await
        .expect("no alert within 30 s")
        .unwrap_or_default();
    assert!(alert.contains("rov-s.vehicle"), "{alert}");
    // The folder appears: the next save succeeds and the alert goes.
    std::fs::create_dir_all(state_file.parent().unwrap()).unwrap();
    assert!(
        alert_within(Duration::from_secs(10), false).await.is_some(),
        "the alert stayed after the folder appeared"
    );
    assert!(state_file.exists(), "{} not written", state_file.display());
    session.close().await.unwrap();
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_site_file_and_a_depth_together_are_refused_naming_both() {
    let dir = std::env::temp_dir().join(format!("rov-agent-site-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let site = dir.join("site.json");
    std::fs::write(
        &site,
        serde_json::to_string(&shared::models::scene::Scene::default()).unwrap(),
    )
    .unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_rov-agent"))
        .args([
            "--id",
            "rov-s",
            "--connect",
            "tcp/127.0.0.1:1",
            "--no-video",
        ])
        .args([
            "--site-secret",
            "00112233445566778899aabbccddeeff",
            "--depth",
            "90",
        ])
        .arg("--scene")
        .arg(&site)
        .output()
        .unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    assert!(!out.status.success());
    let said = String::from_utf8_lossy(&out.stderr);
    assert!(said.contains("--scene and --depth both given"), "{said}");
}
