//! A console watches what it shows: the real server (in this process, HTTP and WebSocket on free
//! loopback ports) with two real agents (`rov_agent::agent::run_agent`, real time, video on) and
//! two real WebSocket clients: one that watches everything (the default) and one that watches
//! rov-1 only. The second is sent rov-1's status and video at full rate, rov-2's status about once
//! a second (so its vehicle list stays complete) and none of rov-2's video.
#![allow(clippy::unwrap_used)]

use crate::common;

use common::{headless_server_args, next_matching, temp_dir, ws, Ws};
use futures::{SinkExt, StreamExt};
use occ_server::server::start;
use rov_agent::agent::{open_session, run_agent, AgentConfig};
use serde_json::{json, Value};
use shared::wire::protocol::AuthKey;
use std::collections::BTreeMap;
use std::time::{Duration, Instant};
use tokio::sync::watch;
use tokio_tungstenite::tungstenite::Message;

const TOKEN: &str = "watch-test-token";
const SECRET_HEX: &str = "776174636820746573742073656372657420666f7220746865206f63632e2e2e";

/// What a client received over a window: messages and bytes per (type, vehicle), and per vehicle
/// the first and last vehicle time (`t`) among its statuses.
#[derive(Debug, Default)]
struct Received {
    messages: BTreeMap<(String, String), usize>,
    bytes: usize,
    status_t: BTreeMap<String, (f64, f64)>,
}

impl Received {
    /// Vehicle seconds between the first and last status of `vehicle` received.
    fn status_span_s(&self, vehicle: &str) -> f64 {
        self.status_t.get(vehicle).map_or(0.0, |(a, b)| b - a)
    }
}

async fn count(w: &mut Ws, window: Duration) -> Received {
    let end = Instant::now() + window;
    let mut got = Received::default();
    while let Some(left) = end.checked_duration_since(Instant::now()) {
        let Ok(Some(Ok(Message::Text(t)))) = tokio::time::timeout(left, w.next()).await else {
            continue;
        };
        got.bytes += t.len();
        let v: Value = serde_json::from_str(t.as_str()).unwrap();
        let vehicle = v["vehicle"].as_str().unwrap_or("").to_string();
        if let Some(vt) = v["status"]["t"].as_f64() {
            let span = got.status_t.entry(vehicle.clone()).or_insert((vt, vt));
            *span = (span.0.min(vt), span.1.max(vt));
        }
        *got.messages
            .entry((v["type"].as_str().unwrap_or("").to_string(), vehicle))
            .or_insert(0) += 1;
    }
    got
}

fn of(seen: &BTreeMap<(String, String), usize>, ty: &str, vehicle: &str) -> usize {
    seen.get(&(ty.to_string(), vehicle.to_string()))
        .copied()
        .unwrap_or(0)
}

async fn say(w: &mut Ws, msg: Value) -> Value {
    w.send(Message::Text(msg.to_string().into())).await.unwrap();
    next_matching(w, Duration::from_secs(5), |v| {
        v["type"] == "watching" || v["type"] == "error"
    })
    .await
    .expect("an answer to the watch")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_console_watching_one_vehicle_is_sent_its_video_and_only_a_status_a_second_of_the_others()
{
    let _alone = crate::common::alone();
    let data = temp_dir("ws-watch");
    let args = occ_server::config::ServeArgs {
        link_profile: Some("direct".into()),
        site_secret: Some(SECRET_HEX.into()),
        ..headless_server_args(&data, TOKEN)
    };
    let s = start(args.resolve().unwrap()).await.unwrap();
    let (stop, stop_rx) = watch::channel(false);
    let mut agents = Vec::new();
    for id in ["rov-1", "rov-2"] {
        let session = open_session("peer", &s.vehicle_endpoint).await.unwrap();
        let key = AuthKey::derive(&hex::decode(SECRET_HEX).unwrap(), id).unwrap();
        agents.push(tokio::spawn(run_agent(
            AgentConfig::new(id, key),
            session,
            stop_rx.clone(),
        )));
    }
    let body = async {
        let mut everything = ws(&s, None).await;
        let mut one = ws(&s, None).await;
        for id in ["rov-1", "rov-2"] {
            let frame = next_matching(&mut everything, Duration::from_secs(30), |v| {
                v["type"] == "video" && v["vehicle"] == id
            })
            .await;
            assert!(frame.is_some(), "no video of {id}");
        }
        // Watching is open to a watch-only connection: it only narrows what it is sent.
        let answer = say(&mut one, json!({"type": "watch", "vehicles": ["rov-1"]})).await;
        assert_eq!(answer["type"], "watching", "{answer}");
        assert_eq!(answer["vehicles"], json!(["rov-1"]), "{answer}");

        let window = Duration::from_secs(6);
        let load = common::MachineLoad::start();
        let (all, mine) = tokio::join!(count(&mut everything, window), count(&mut one, window));
        println!("watching everything: {all:?}");
        println!("watching rov-1: {mine:?}");
        // rov-1 at full rate: what the other client got, give or take the start of the window.
        // The bounds come from what the vehicles published, not from the wall clock: a loaded
        // machine publishes less, and the comparisons still hold.
        let of = |r: &Received, ty: &str, vehicle: &str| of(&r.messages, ty, vehicle);
        let (full, got) = (of(&all, "status", "rov-1"), of(&mine, "status", "rov-1"));
        assert!(full > 0, "rov-1 published nothing in 6 s");
        assert!(
            got + 5 >= full,
            "rov-1: {got} statuses watched, {full} sent"
        );
        let video = of(&all, "video", "rov-1");
        assert!(
            video > 0 && of(&mine, "video", "rov-1") + 2 >= video,
            "{mine:?}"
        );
        // rov-2: about a status a second, no video; the other client had all of it. At most one
        // per second of the window (plus its two edges); at least one per second of the vehicle
        // time rov-2 covered (less the two edges), since a late vehicle covers less.
        let theirs = of(&mine, "status", "rov-2");
        let span = all.status_span_s("rov-2");
        assert!(
            theirs <= window.as_secs() as usize + 1 && theirs as f64 >= span.floor() - 2.0,
            "{theirs} statuses of rov-2 in 6 s of wall clock, {span:.2} s of its time"
        );
        if span < 3.0 {
            // A real-time vehicle covers 6 s; this little leaves the rate above untested.
            load.judge(&format!(
                "rov-2 covered only {span:.2} s of its time in 6 s"
            ));
        }
        assert_eq!(of(&mine, "video", "rov-2"), 0, "{mine:?}");
        assert!(of(&all, "video", "rov-2") > 0, "{all:?}");
        assert!(of(&all, "status", "rov-2") > 2 * theirs, "{all:?}");

        // A bad watch is refused in words and changes nothing.
        let refused = say(&mut one, json!({"type": "watch", "vehicles": ["rov/2"]})).await;
        assert_eq!(refused["type"], "error", "{refused}");
        assert!(
            refused["message"].as_str().unwrap().contains("\"rov/2\""),
            "{refused}"
        );
        // null: everything again.
        let answer = say(&mut one, json!({"type": "watch", "vehicles": null})).await;
        assert_eq!(answer["vehicles"], Value::Null, "{answer}");
        let frame = next_matching(&mut one, Duration::from_secs(5), |v| {
            v["type"] == "video" && v["vehicle"] == "rov-2"
        })
        .await;
        assert!(
            frame.is_some(),
            "no video of rov-2 after watching everything"
        );
    };
    let outcome = tokio::time::timeout(Duration::from_secs(90), body).await;
    stop.send(true).unwrap();
    for a in agents {
        let _ = tokio::time::timeout(Duration::from_secs(10), a).await;
    }
    let _ = tokio::time::timeout(Duration::from_secs(20), s.shutdown()).await;
    let _ = std::fs::remove_dir_all(&data);
    outcome.expect("the test took over 90 s");
}
