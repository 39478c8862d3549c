//! A new skill's first use over the acoustic modem profile (1 s one way, 9.6 kbit/s, 1 % loss,
//! both directions), through the real all-in-one server on port 0: a skill learned from the
//! bundled demonstrations is executed at the valve, so the execute pays the upload. What the
//! uplink carried for it and the time until the vehicle ran it are held to what the link allows:
//! its upload (header and chunks) once and the execute once, at most 1.2 times the compact skill
//! and the execute, and the upload's serialisation plus two round trips; when the link lost a
//! command or a reply (1 % of its 256-byte packets), what it lost may be sent again, and only that.
#![allow(clippy::unwrap_used)]

use crate::common;

use common::{next_matching, temp_dir, ws, Http};
use occ_server::config::ServeArgs;
use occ_server::server::start;
use reqwest::StatusCode;
use serde_json::{json, Value};
use std::time::{Duration, Instant};

const TOKEN: &str = "acoustic-test-token";

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_first_execute_of_a_new_skill_over_the_acoustic_modem_pays_its_upload_once() {
    let _alone = common::alone();
    let data = temp_dir("acoustic");
    let args = ServeArgs {
        http: Some("127.0.0.1:0".into()),
        data: Some(data.clone()),
        token: Some(TOKEN.into()),
        vehicle_listen: Some("tcp/127.0.0.1:0".into()),
        ground_listen: Some("tcp/127.0.0.1:0".into()),
        link_profile: Some("acoustic".into()),
        no_record: true,
        ..Default::default()
    };
    let s = start(args.resolve().unwrap()).await.unwrap();
    let h = Http::new(&s, TOKEN);
    let run = tokio::time::timeout(Duration::from_secs(150), async {
        let (_, link) = h.get("/link").await;
        let uplink = link["uplink"].clone();
        assert_eq!(link["profile"], "acoustic", "{link}");
        let bandwidth = uplink["bandwidth_bps"].as_f64().unwrap();
        let rtt = (uplink["delay_ms"].as_f64().unwrap()
            + link["downlink"]["delay_ms"].as_f64().unwrap())
            / 1e3;
        let mut watcher = ws(&s, None).await;
        next_matching(&mut watcher, Duration::from_secs(30), |v| {
            v["type"] == "status" && v["vehicle"] == "rov-1"
        })
        .await
        .expect("no status of rov-1 over the acoustic link");

        let bundled = h.bundled_demonstrations().await;
        let (code, r) = h
            .post(
                "/skills",
                json!({"name": "valve grip", "demonstrations": bundled, "method": "udmp"}),
            )
            .await;
        assert_eq!(code, StatusCode::CREATED, "{r}");
        let skill = r["id"].as_str().unwrap().to_string();
        let (_, stored) = h.get(&format!("/skills/{skill}")).await;
        let compact = stored["upload_bytes"].as_u64().unwrap() as f64;

        let offered = |stats: &Value| stats["uplink"]["offered_bytes"].as_u64().unwrap();
        // Commands and replies the link lost: the uplink's losses, the downlink's in the
        // command class (its telemetry may be lost without costing the uplink anything).
        let lost = |stats: &Value| {
            let downlink_replies = stats["downlink"]["by_class"]
                .as_array()
                .into_iter()
                .flatten()
                .filter(|c| c[0] == "command")
                .map(|c| c[1]["dropped"]["loss"].as_u64().unwrap())
                .sum::<u64>();
            stats["uplink"]["drops"]["loss"].as_u64().unwrap() + downlink_replies
        };
        let at_start = h.get("/link/stats").await.1;
        let (before, lost_before) = (offered(&at_start), lost(&at_start));
        let target = h.get("/scene").await.1["valve"].clone();
        let sent_at = Instant::now();
        let (code, r) = h
            .post(
                "/vehicles/rov-1/execute",
                json!({"skill": skill, "target": target}),
            )
            .await;
        assert_eq!(code, StatusCode::ACCEPTED, "{r}");
        let cmd = r["command_id"].as_str().unwrap().to_string();
        let mut running_after = None;
        let last = loop {
            let (_, c) = h.get(&format!("/commands/{cmd}")).await;
            let state = c["state"].as_str().unwrap_or("").to_string();
            if running_after.is_none() && !["sent", "acknowledged"].contains(&state.as_str()) {
                running_after = Some(sent_at.elapsed().as_secs_f64());
            }
            if ["succeeded", "failed", "aborted"].contains(&state.as_str()) {
                break c;
            }
            assert!(
                sent_at.elapsed() < Duration::from_secs(90),
                "not finished after 90 s: {c}"
            );
            tokio::time::sleep(Duration::from_millis(20)).await;
        };
        let running_after = running_after.unwrap();
        let stats = h.get("/link/stats").await.1;
        let task_bytes = offered(&stats) - before;
        let lost_in_task = lost(&stats) - lost_before;
        println!(
            "acoustic first use: compact skill {compact} B, uplink {task_bytes} B for the task, \
             {lost_in_task} command(s) or replies lost, running after {running_after:.2} s, {} \
             after {:.2} s",
            last["state"],
            sent_at.elapsed().as_secs_f64()
        );
        assert_eq!(last["state"], "succeeded", "{last}");
        // The upload once and the execute once (about 480 B on the wire): 1.2 times the compact
        // skill and 600 B, and a chunk frame (1,500 B on the wire) for each loss.
        assert!(
            task_bytes as f64 <= 1.2 * compact + 600.0 + 1500.0 * lost_in_task as f64,
            "the uplink carried {task_bytes} B for a {compact} B skill and its execute"
        );
        if lost_in_task > 0 {
            // A loss costs a retransmission timeout; the time bound is for a run that lost none.
            return;
        }
        // What the task put on the uplink (the upload's header and chunks, and the execute right
        // behind them) must cross before the skill can start, then one round trip; the second
        // round trip is spare for the answer waiting behind a status on the 9.6 kbit/s downlink.
        // +10 %. (Counted with the compact skill's bytes alone, the bound is 0.9 s tighter:
        // docs/protocol.md says by how much the runs miss it.)
        let limit = 1.1 * (task_bytes as f64 * 8.0 / bandwidth + 2.0 * rtt);
        let compact_limit = 1.1 * (compact * 8.0 / bandwidth + 2.0 * rtt);
        println!("bound {limit:.2} s; with the compact skill's bytes alone {compact_limit:.2} s");
        assert!(
            running_after <= limit,
            "running after {running_after:.2} s, limit {limit:.2} s"
        );
    })
    .await;
    tokio::time::timeout(Duration::from_secs(20), s.shutdown())
        .await
        .expect("server stops")
        .unwrap();
    run.expect("the acoustic test ran out of time");
    std::fs::remove_dir_all(&data).unwrap();
}
