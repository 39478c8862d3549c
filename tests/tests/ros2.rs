//! ROS 2 through rmw_zenoh, as a ROS 2 user meets it: `occ-server` run as a process with its
//! bundled vehicle, and tests/ros2_client.py (Eclipse zenoh's Python API and `rosbags`' ROS 2
//! Jazzy type store, not our code) on the ground network reading rov-1's pose, joint states and
//! camera (keys, CDR, attachment, RIHS01 type hashes, liveliness tokens), and on the vehicle
//! network publishing a ROS 2 vehicle's PoseStamped, which the OCC lists watch only and shows in
//! Foxglove and on the ground network. A ROS 2 pose under one of our names is refused and counted.

use serde_json::Value;
use std::process::Command;
use std::time::Duration;
use system_tests::{
    free_port, json, occ_server_on, test_flags, wait, wait_listed_alive, Killed, Started,
};

const TOKEN: &str = "ros2-test-token";

fn python() -> String {
    std::env::var("UDMP_PYTHON").unwrap_or_else(|_| "python3".into())
}

fn client() -> std::path::PathBuf {
    system_tests::workspace_root().join("tests/ros2_client.py")
}

/// `ros2_client.py watch`, bounded by coreutils' `timeout` beyond its own limit.
fn watch(ground: u16, ros_id: &str, pose_only: bool) -> Value {
    let mut c = Command::new("timeout");
    c.arg("90")
        .arg(python())
        .arg(client())
        .arg("watch")
        .arg(format!("tcp/127.0.0.1:{ground}"))
        .arg(ros_id)
        .args(["--seconds", "40"]);
    if pose_only {
        c.arg("--pose-only");
    }
    let out = c.output().expect("run tests/ros2_client.py");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "the ROS 2 client failed ({}): {stdout}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_str(stdout.trim()).expect("one JSON object")
}

/// A ROS 2 vehicle on the vehicle network, publishing its pose until dropped.
fn ros2_vehicle(vehicle: u16, name: &str, position: [f64; 3]) -> Killed {
    let child = Command::new(python())
        .arg(client())
        .arg("publish")
        .arg(format!("tcp/127.0.0.1:{vehicle}"))
        .arg(name)
        .args(position.map(|c| c.to_string()))
        .args(["--seconds", "120"])
        .spawn()
        .expect("start tests/ros2_client.py publish");
    Killed(child)
}

fn listed(port: u16, id: &str) -> Option<Value> {
    let (_, vehicles) = json(port, "GET", "/api/v1/vehicles", TOKEN, None);
    vehicles.as_array()?.iter().find(|v| v["id"] == id).cloned()
}

#[test]
fn ros2_sees_every_vehicle_and_a_ros2_vehicle_is_listed_watch_only() {
    let data = std::env::temp_dir().join(format!("occ-ros2-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&data);
    let (port, vehicle_port, ground_port) = (free_port(), free_port(), free_port());
    let mut server = occ_server_on(port, vehicle_port, ground_port);
    test_flags(&mut server, &data, TOKEN, "127.0.0.1:0");
    let server = Started::spawn(server, "[occ-server]");
    let foxglove: u16 = wait("the Foxglove line", Duration::from_secs(60), || {
        let line = server.out.recv_timeout(Duration::from_secs(1)).ok()?;
        line.strip_prefix("Foxglove live (watch only): ws://127.0.0.1:")?
            .trim()
            .parse()
            .ok()
    });
    let said = wait("the ROS 2 line", Duration::from_secs(10), || {
        server
            .out
            .recv_timeout(Duration::from_secs(1))
            .ok()
            .filter(|l| l.starts_with("ROS 2"))
    });
    assert_eq!(
        said,
        format!("ROS 2 (rmw_zenoh, domain 0, publish only): tcp/127.0.0.1:{ground_port}")
    );
    wait_listed_alive(port, "rov-1", Duration::from_secs(60));

    // Outward: rov-1 as ROS 2 topics, read by someone else's zenoh and CDR.
    let seen = watch(ground_port, "rov_1", false);
    let topics = &seen["topics"];
    let pose = &topics["/rov_1/pose"];
    assert_eq!(pose["frame_id"], "world_ned");
    // The bundled vehicle holds station at 95 m depth (NED: z down).
    let z = pose["position"][2].as_f64().expect("z");
    assert!((z - 95.0).abs() < 0.5, "{pose}");
    let joints = &topics["/rov_1/joint_states"];
    assert_eq!(joints["name"].as_array().map(Vec::len), Some(6), "{joints}");
    let camera = &topics["/rov_1/camera/image/compressed"];
    assert_eq!(camera["format"], "png");
    assert_eq!(camera["magic"], "89504e47", "PNG's signature");
    assert!(seen["nodes"]
        .as_array()
        .expect("nodes")
        .iter()
        .any(|n| n["name"] == "occ_server"));

    // Inward: a ROS 2 vehicle on the vehicle network is listed, watch only, after the link.
    let auv = ros2_vehicle(vehicle_port, "auv_7", [3.0, 4.0, 90.0]);
    let v = wait("auv_7 listed", Duration::from_secs(30), || {
        // Its token may cross before its first pose: listed alive, then with its pose.
        listed(port, "auv_7").filter(|v| v["alive"] == true && v["status"]["pose"].is_object())
    });
    assert_eq!(v["kind"], "ros2");
    assert_eq!(v["verified"], false);
    assert_eq!(
        v["status"]["pose"]["position"],
        serde_json::json!([3.0, 4.0, 90.0])
    );
    assert_eq!(listed(port, "rov-1").expect("rov-1")["kind"], "native");
    for (method, path, body) in [
        ("PUT", "/api/v1/vehicles/auv_7/mode", r#"{"mode":"hold"}"#),
        (
            "POST",
            "/api/v1/vehicles/auv_7/control",
            r#"{"operator":"alice"}"#,
        ),
        ("POST", "/api/v1/vehicles/auv_7/abort", "{}"),
    ] {
        let (status, answer) = json(port, method, path, TOKEN, Some(body));
        assert_eq!(status, 409, "{method} {path}: {answer}");
        assert!(
            answer["error"]
                .as_str()
                .is_some_and(|e| e.contains("ROS 2 vehicle")),
            "{answer}"
        );
    }
    // ... drawn in Foxglove (read by the independent client of tests/foxglove_client.py) ...
    let out = Command::new("timeout")
        .arg("60")
        .arg(python())
        .arg(system_tests::workspace_root().join("tests/foxglove_client.py"))
        .arg(foxglove.to_string())
        .arg("30")
        .args(["/auv_7/pose", "/auv_7/status"])
        .output()
        .expect("run tests/foxglove_client.py");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "Foxglove client: {stdout}");
    let seen: Value = serde_json::from_str(stdout.trim()).expect("JSON");
    let p = &seen["messages"]["/auv_7/pose"]["message"]["pose"]["position"];
    assert_eq!([&p["x"], &p["y"], &p["z"]], [3.0, 4.0, 90.0], "{seen}");
    assert_eq!(seen["messages"]["/auv_7/status"]["message"]["kind"], "ros2");
    // ... and its pose is on the ground network as a ROS 2 topic again.
    let seen = watch(ground_port, "auv_7", true);
    assert_eq!(
        seen["topics"]["/auv_7/pose"]["position"],
        serde_json::json!([3.0, 4.0, 90.0])
    );

    // A ROS 2 pose under one of our names is refused and counted; rov-1 stays ours.
    let _impostor = ros2_vehicle(vehicle_port, "rov-1", [50.0, 50.0, 50.0]);
    let rov1 = wait("the impostor refused", Duration::from_secs(30), || {
        listed(port, "rov-1").filter(|v| v["ros2_refused"]["name_taken"].as_u64() > Some(0))
    });
    assert_eq!(rov1["kind"], "native");
    assert!(rov1["status"]["pose"]["position"][0]
        .as_f64()
        .is_some_and(|x| x.abs() < 1.0));

    // Its poses stop: not alive within the status timeout (3 s) plus the link.
    drop(auv);
    wait("auv_7 not alive", Duration::from_secs(20), || {
        listed(port, "auv_7").filter(|v| v["alive"] == false)
    });
    drop(server);
    let _ = std::fs::remove_dir_all(&data);
}
