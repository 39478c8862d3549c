//! The all-in-one system through its API only: the real server (`occ_server::server::start`, as
//! `cargo run --release` starts it: link emulator with the default GEO profile, ground side, HTTP,
//! WebSocket, and its own simulated `rov-1` in-process on the `rov-agent` code path) on port 0 with
//! a temporary data folder. A real HTTP client learns a skill from the bundled example
//! demonstrations, executes it at the valve that `GET /scene` names, and the execution must report
//! `succeeded` both on `GET /commands/{id}` and as a pushed WebSocket `command` event, with the
//! vehicle seen running the skill and then holding the valve.
#![allow(clippy::unwrap_used)]

use crate::common;

use common::{next_matching, next_of_type, temp_dir, ws, Http};
use occ_server::config::ServeArgs;
use occ_server::server::start;
use reqwest::StatusCode;
use serde_json::json;
use std::time::{Duration, Instant};

const TOKEN: &str = "all-in-one-token";

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn all_in_one_learns_from_the_bundled_demonstrations_and_a_skill_execution_succeeds() {
    let _beside = crate::common::beside();
    let data = temp_dir("all-in-one");
    let args = ServeArgs {
        http: Some("127.0.0.1:0".into()),
        data: Some(data.clone()),
        token: Some(TOKEN.into()),
        vehicle_listen: Some("tcp/127.0.0.1:0".into()),
        ground_listen: Some("tcp/127.0.0.1:0".into()),
        ..Default::default()
    };
    let config = args.resolve().unwrap();
    assert!(config.agent, "all-in-one is the default");
    assert_eq!(config.link_profile, "geo", "the default link");
    let s = start(config).await.unwrap();
    let h = Http::new(&s, TOKEN);
    let t0 = Instant::now();
    let run = tokio::time::timeout(Duration::from_secs(75), async {
        let mut watcher = ws(&s, None).await;
        assert_eq!(
            next_of_type(&mut watcher, "hello", Duration::from_secs(5)).await["type"],
            "hello"
        );

        // The bundled vehicle comes up on the vehicle network and its status reaches the socket.
        let st = next_matching(&mut watcher, Duration::from_secs(15), |v| {
            v["type"] == "status" && v["vehicle"] == "rov-1"
        })
        .await
        .expect("no status of rov-1 on the WebSocket");
        assert_eq!(st["status"]["v"], 1);
        assert!(
            common::listed_alive(&s, "rov-1").await,
            "no liveliness of rov-1"
        );
        let (code, list) = h.get("/vehicles").await;
        assert_eq!(code, StatusCode::OK);
        assert!(
            list.as_array()
                .unwrap()
                .iter()
                .any(|v| v["id"] == "rov-1" && v["alive"] == true),
            "{list}"
        );

        // Learn from the bundled example set (present on first start).
        let bundled = h.bundled_demonstrations().await;
        let (code, r) = h
            .post(
                "/skills",
                json!({"name": "valve grip", "demonstrations": bundled, "method": "udmp"}),
            )
            .await;
        assert_eq!(code, StatusCode::CREATED, "{r}");
        let skill = r["id"].as_str().unwrap().to_string();
        println!(
            "learned {skill} at {:.1} s: k = {}/{}",
            t0.elapsed().as_secs_f64(),
            r["report"]["k_position"],
            r["report"]["k_orientation"]
        );

        // Execute at the valve of the scene, in the world frame, as the console does.
        let (code, scene) = h.get("/scene").await;
        assert_eq!(code, StatusCode::OK);
        let target = scene["valve"].clone();
        let (code, r) = h
            .post(
                "/vehicles/rov-1/execute",
                json!({"skill": skill, "target": target}),
            )
            .await;
        assert_eq!(code, StatusCode::ACCEPTED, "{r}");
        let cmd = r["command_id"].as_str().unwrap().to_string();

        // Follow the socket until the command's final event; note the vehicle's modes meanwhile.
        // Once it runs, the operator nudges its target 2 cm east and back (the vehicle's verdicts
        // cross the real link as those commands' results; the grip below must still hold).
        let mut saw_skill_mode = false;
        let mut states = Vec::new();
        let mut nudges: Vec<String> = Vec::new();
        let mut verdicts = std::collections::HashMap::new();
        let mut follow = |v: &serde_json::Value, until: &[&str]| {
            if v["type"] == "status" && v["vehicle"] == "rov-1" && v["status"]["mode"] == "skill" {
                saw_skill_mode = true;
            }
            if v["type"] != "command" {
                return false;
            }
            let id = v["command"]["command_id"]
                .as_str()
                .unwrap_or("")
                .to_string();
            let state = v["command"]["state"].as_str().unwrap_or("").to_string();
            if id != cmd {
                verdicts.insert(id, (state, v["command"]["reason"].clone()));
                return false;
            }
            if states.last() != Some(&state) {
                states.push(state.clone());
            }
            until.contains(&state.as_str())
        };
        let finals = ["succeeded", "failed", "aborted"];
        let running = next_matching(&mut watcher, Duration::from_secs(30), |v| {
            follow(v, &["running", "succeeded", "failed", "aborted"])
        })
        .await;
        assert_eq!(
            running.as_ref().map(|v| v["command"]["state"].clone()),
            Some(json!("running")),
            "states {states:?}"
        );
        for east in [0.02, -0.02] {
            let (code, r) = h
                .post(
                    "/vehicles/rov-1/nudge",
                    json!({"command_id": cmd, "offset": [0.0, east, 0.0]}),
                )
                .await;
            assert_eq!(code, StatusCode::ACCEPTED, "{r}");
            nudges.push(r["command_id"].as_str().unwrap().to_string());
        }
        let last = next_matching(&mut watcher, Duration::from_secs(55), |v| {
            follow(v, &finals)
        })
        .await;
        for n in &nudges {
            let (code, c) = h.get(&format!("/commands/{n}")).await;
            assert_eq!(code, StatusCode::OK);
            assert_eq!(c["kind"], "nudge", "{c}");
            assert_eq!(
                c["state"], "succeeded",
                "the vehicle refused a nudge: {c} (pushed: {verdicts:?})"
            );
        }
        let (code, c) = h.get(&format!("/commands/{cmd}")).await;
        assert_eq!(code, StatusCode::OK);
        println!(
            "command after {:.1} s: {c}\nstates pushed: {states:?}",
            t0.elapsed().as_secs_f64()
        );
        let last = last.unwrap_or_else(|| {
            panic!("no final command event within the deadline; states {states:?}, now {c}")
        });
        assert_eq!(last["command"]["state"], "succeeded", "{last}");
        assert_eq!(c["state"], "succeeded", "{c}");
        assert!(
            saw_skill_mode,
            "rov-1 never reported mode skill while executing"
        );
        assert!(
            states.iter().any(|s| s == "running" || s == "acknowledged"),
            "progress was pushed: {states:?}"
        );
        // Within the default tolerance (docs/api.md: 1 cm, 0.05 rad).
        let e = &c["final_error"];
        assert!(
            e["position_m"].as_f64().unwrap() <= 0.01
                && e["orientation_rad"].as_f64().unwrap() <= 0.05,
            "{e}"
        );
        // The vehicle holds the valve afterwards (status travels in another class than replies).
        let holding = next_matching(&mut watcher, Duration::from_secs(5), |v| {
            v["type"] == "status"
                && v["vehicle"] == "rov-1"
                && v["status"]["gripper"]["grasped"] == true
        })
        .await;
        assert!(
            holding.is_some(),
            "rov-1 does not report the valve grasped after success"
        );
    })
    .await;
    tokio::time::timeout(Duration::from_secs(20), s.shutdown())
        .await
        .expect("server stops")
        .unwrap();
    run.expect("the all-in-one test ran out of time");
    // The default telemetry recording of rov-1 is complete on disk.
    let recs: Vec<_> = std::fs::read_dir(data.join("recordings/rov-1"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert!(
        recs.iter()
            .any(|p| p.extension().is_some_and(|e| e == "mcap")),
        "{recs:?}"
    );
    println!("whole run {:.1} s", t0.elapsed().as_secs_f64());
    std::fs::remove_dir_all(&data).unwrap();
}
