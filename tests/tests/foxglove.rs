//! Foxglove live, as a user gets it: `occ-server --foxglove 127.0.0.1:0` run as a process with its
//! bundled vehicle, and an independent client (tests/foxglove_client.py: Python `websockets` and
//! Google's `protobuf`, not the Foxglove SDK) that connects with Foxglove's subprotocol, reads
//! serverInfo and the advertised channels with their schema names, subscribes, and decodes one
//! message of each channel with the schema the server advertised. A skill learned from the bundled
//! demonstrations and executed on rov-1 through the HTTP API is drawn on `/scene`: its
//! demonstrations, GMR band and generalised path, in the world. A second server asked for the same
//! port refuses to start, naming it.

use serde_json::Value;
use std::process::Command;
use std::time::{Duration, Instant};
use system_tests::{
    free_port, json, learn_and_execute_at_the_valve, occ_server, test_flags, wait, workspace_root,
    Started,
};

const TOKEN: &str = "foxglove-test-token";
/// How long the client may take to see a message on every channel.
const CLIENT_SECONDS: &str = "40";

/// The active skill's entities on `/scene`, and the path rov-1 flew.
const SKILL_ENTITIES: [&str; 4] = [
    "rov-1/skill/demonstrations",
    "rov-1/skill/band",
    "rov-1/skill/path",
    "rov-1/path",
];

/// The server with its bundled vehicle on HTTP port `http`, Foxglove's live server at `foxglove`.
fn server_with_foxglove(data: &std::path::Path, http: u16, foxglove: &str) -> Command {
    let mut c = occ_server(http);
    test_flags(&mut c, data, TOKEN, foxglove);
    c
}

fn position(pose: &Value) -> [f64; 3] {
    point(&pose["position"])
}

/// A decoded Point3 or Vector3 (protobuf's JSON leaves out a coordinate that is 0).
fn point(p: &Value) -> [f64; 3] {
    ["x", "y", "z"].map(|k| p[k].as_f64().unwrap_or(0.0))
}

/// The points of each line of a decoded scene entity.
fn lines(entity: &Value) -> Vec<Vec<[f64; 3]>> {
    entity["lines"]
        .as_array()
        .map(|ls| {
            ls.iter()
                .map(|l| {
                    l["points"]
                        .as_array()
                        .map_or_else(Vec::new, |ps| ps.iter().map(point).collect())
                })
                .collect()
        })
        .unwrap_or_default()
}

fn metadata<'a>(entity: &'a Value, key: &str) -> Option<&'a str> {
    entity["metadata"]
        .as_array()?
        .iter()
        .find(|kv| kv["key"] == key)?["value"]
        .as_str()
}

#[test]
fn foxglove_sees_every_channel_live_and_a_taken_port_is_refused_by_name() {
    let data = std::env::temp_dir().join(format!("occ-foxglove-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&data);
    let http = free_port();
    let server = Started::spawn(
        server_with_foxglove(&data, http, "127.0.0.1:0"),
        "[occ-server]",
    );
    let out = &server.out;
    // The server says where Foxglove connects.
    let started = Instant::now();
    let port: u16 = loop {
        let line = out
            .recv_timeout(Duration::from_secs(60))
            .expect("occ-server printed its Foxglove address within 60 s");
        if let Some(url) = line.strip_prefix("Foxglove live (watch only): ws://127.0.0.1:") {
            break url.trim().parse().expect("a port");
        }
    };
    eprintln!("Foxglove live on port {port} after {:?}", started.elapsed());

    // A skill learned from the bundled demonstrations and executed at the valve, through the
    // API, once the ground has rov-1's status (it plans from it).
    wait("rov-1's status", Duration::from_secs(60), || {
        let (_, v) = json(http, "GET", "/api/v1/vehicles", TOKEN, None);
        v.as_array()?
            .iter()
            .any(|v| v["id"] == "rov-1" && v["alive"] == true && v["status"].is_object())
            .then_some(())
    });
    let executed = Instant::now();
    let command = learn_and_execute_at_the_valve(http, TOKEN);
    eprintln!("learned and executed in {:?}", executed.elapsed());
    let (_, demos) = json(http, "GET", "/api/v1/demonstrations", TOKEN, None);
    let bundled = demos
        .as_array()
        .expect("demonstrations")
        .iter()
        .filter(|d| d["source"] == "bundled")
        .count();
    let (_, scene) = json(http, "GET", "/api/v1/scene", TOKEN, None);
    let valve: [f64; 3] = std::array::from_fn(|i| {
        scene["valve"]["position"][i]
            .as_f64()
            .expect("valve position")
    });

    let topics = [
        "/rov-1/pose",
        "/rov-1/ee",
        "/rov-1/camera",
        "/rov-1/status",
        "/tf",
        "/scene",
        "/link",
    ];
    let python = std::env::var("UDMP_PYTHON").unwrap_or_else(|_| "python3".into());
    let client = Command::new(&python)
        .arg(workspace_root().join("tests/foxglove_client.py"))
        .arg("--scene-entities")
        .arg(SKILL_ENTITIES.join(","))
        .arg(port.to_string())
        .arg(CLIENT_SECONDS)
        .args(topics)
        .output()
        .expect("run the Python Foxglove client");
    assert!(
        client.status.success(),
        "the client failed: {}\n{}",
        String::from_utf8_lossy(&client.stderr),
        String::from_utf8_lossy(&client.stdout)
    );
    let seen: Value = serde_json::from_slice(&client.stdout).expect("the client's JSON");
    assert_eq!(seen["subprotocol"], "foxglove.sdk.v1", "{seen}");
    // Watch only: the server offers no client publishing, services or parameters.
    let capabilities = seen["serverInfo"]["capabilities"]
        .as_array()
        .expect("capabilities");
    assert!(
        !capabilities
            .iter()
            .any(|c| c == "clientPublish" || c == "services" || c == "parameters"),
        "{capabilities:?}"
    );
    for (topic, schema, encoding) in [
        ("/rov-1/pose", "foxglove.PoseInFrame", "protobuf"),
        ("/rov-1/ee", "foxglove.PoseInFrame", "protobuf"),
        ("/rov-1/camera", "foxglove.CompressedImage", "protobuf"),
        ("/rov-1/status", "udmp.Status", "json"),
        ("/tf", "foxglove.FrameTransforms", "protobuf"),
        ("/scene", "foxglove.SceneUpdate", "protobuf"),
        ("/link", "udmp.LinkStats", "json"),
    ] {
        assert_eq!(seen["channels"][topic]["schemaName"], schema, "{topic}");
        assert_eq!(seen["channels"][topic]["encoding"], encoding, "{topic}");
    }
    let m = |topic: &str| &seen["messages"][topic]["message"];

    // The vehicle's pose in the world frame (NED): at its working depth, where its status says.
    let pose = m("/rov-1/pose");
    assert_eq!(pose["frame_id"], "world");
    let p = position(&pose["pose"]);
    assert!((p[2] - 95.0).abs() < 1.0, "depth {p:?}");
    let status = m("/rov-1/status");
    assert_eq!(status["vehicle"], "rov-1");
    assert_eq!(status["v"], 1);
    // The end effector is the arm's length ahead of the vehicle, not on it.
    let ee = position(&m("/rov-1/ee")["pose"]);
    let reach = ((ee[0] - p[0]).powi(2) + (ee[1] - p[1]).powi(2) + (ee[2] - p[2]).powi(2)).sqrt();
    assert!(
        (0.5..3.0).contains(&reach),
        "end effector {reach:.2} m from the vehicle"
    );

    // A PNG as the vehicle's camera sent it.
    let camera = m("/rov-1/camera");
    assert_eq!(camera["format"], "png");
    assert_eq!(camera["data"]["head"], "89504e470d0a1a0a", "{camera}");
    assert!(camera["data"]["bytes"].as_u64().unwrap_or(0) > 100);

    // The transform tree: map -> world -> rov-1 -> arm base -> links -> end effector.
    let frames: Vec<(String, String)> = m("/tf")["transforms"]
        .as_array()
        .expect("transforms")
        .iter()
        .map(|t| {
            (
                t["parent_frame_id"].as_str().unwrap_or("").to_string(),
                t["child_frame_id"].as_str().unwrap_or("").to_string(),
            )
        })
        .collect();
    let mut chain = vec!["map".to_string()];
    while let Some((_, child)) = frames.iter().find(|(p, _)| Some(p) == chain.last()) {
        chain.push(child.clone());
    }
    assert_eq!(
        chain,
        [
            "map",
            "world",
            "rov-1",
            "rov-1/arm_base",
            "rov-1/link1",
            "rov-1/link2",
            "rov-1/link3",
            "rov-1/link4",
            "rov-1/link5",
            "rov-1/link6",
            "rov-1/ee"
        ],
        "{frames:?}"
    );

    // The scene: entities with primitives (the site, or the vehicle's hull and path).
    let entities = m("/scene")["entities"].as_array().expect("entities");
    assert!(!entities.is_empty());

    // The execute's skill, drawn in the world frame (the client subscribed after the execute:
    // the drawing is sent again for it), beside the path the end effector flew.
    let drawn = |id: &str| &seen["scene_entities"][id];
    for id in SKILL_ENTITIES {
        assert_eq!(drawn(id)["frame_id"], "world", "{id}");
    }
    for id in &SKILL_ENTITIES[..3] {
        assert_eq!(
            metadata(drawn(id), "command"),
            Some(command.as_str()),
            "{id}"
        );
    }
    let demo_lines = lines(drawn("rov-1/skill/demonstrations"));
    assert_eq!(demo_lines.len(), bundled, "one line per demonstration");
    assert!(demo_lines.iter().all(|l| l.len() > 10), "{demo_lines:?}");
    let band = drawn("rov-1/skill/band");
    assert!(
        lines(band).first().is_some_and(|mean| mean.len() > 10),
        "{band}"
    );
    let ellipsoids = band["spheres"].as_array().map_or(0, Vec::len);
    assert!(ellipsoids > 10, "{ellipsoids} ellipsoids");
    let path = lines(drawn("rov-1/skill/path"));
    let end = path
        .first()
        .and_then(|p| p.last())
        .copied()
        .expect("a path");
    let off = (0..3)
        .map(|i| (end[i] - valve[i]).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(
        off < 0.05,
        "the generalised path ends {off:.3} m from the valve {valve:?}"
    );
    // The demonstrations are in the world near the valve too, not at the origin of the base frame.
    let demo_end = demo_lines[0].last().copied().expect("a point");
    let demo_off = (0..3)
        .map(|i| (demo_end[i] - valve[i]).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(
        demo_off < 1.0,
        "a demonstration ends {demo_off:.2} m from the valve"
    );
    eprintln!(
        "skill drawn: {} demonstrations ({} points), band of {} points and {ellipsoids} \
         ellipsoids, path of {} points ending {:.1} mm from the valve; a demonstration ends \
         {demo_off:.3} m from it",
        demo_lines.len(),
        demo_lines.iter().map(Vec::len).sum::<usize>(),
        lines(band)[0].len(),
        path[0].len(),
        1e3 * off
    );
    let link = m("/link");
    assert_eq!(link["config"]["profile"], "geo", "{link}");
    assert!(link["stats"]["downlink"].is_object(), "{link}");
    eprintln!(
        "Foxglove client: {} channels, {} decoded, tf chain of {} frames, camera {} B",
        seen["channels"].as_object().map_or(0, |c| c.len()),
        seen["messages"].as_object().map_or(0, |c| c.len()),
        chain.len(),
        camera["data"]["bytes"]
    );

    // The layout of docs/ecosystem.md names only channels the server advertises.
    let layout: Value = serde_json::from_str(
        &std::fs::read_to_string(workspace_root().join("docs/foxglove-layout.json"))
            .expect("docs/foxglove-layout.json"),
    )
    .expect("the layout is JSON");
    let mut named = Vec::new();
    for panel in layout["configById"]
        .as_object()
        .expect("configById")
        .values()
    {
        let text = panel.to_string();
        for topic in seen["channels"].as_object().expect("channels").keys() {
            if text.contains(&format!("\"{topic}")) {
                named.push(topic.clone());
            }
        }
        for path in [&panel["topicPath"], &panel["imageMode"]["imageTopic"]] {
            if let Some(p) = path.as_str() {
                let topic = p.split('.').next().unwrap_or(p);
                assert!(
                    seen["channels"][topic].is_object(),
                    "the layout names {topic}"
                );
            }
        }
    }
    assert!(named.len() >= 5, "the layout shows {named:?}");

    // Asked for a port already in use, a second server refuses to start and names it.
    let other = std::env::temp_dir().join(format!("occ-foxglove-2-{}", std::process::id()));
    let refused = server_with_foxglove(&other, free_port(), &format!("127.0.0.1:{port}"))
        .output()
        .expect("run a second occ-server");
    let said = String::from_utf8_lossy(&refused.stderr);
    assert!(!refused.status.success(), "it started: {said}");
    assert!(
        said.contains(&format!("127.0.0.1:{port}")) && said.contains("Foxglove"),
        "{said}"
    );
    let _ = std::fs::remove_dir_all(&data);
    let _ = std::fs::remove_dir_all(&other);
}
