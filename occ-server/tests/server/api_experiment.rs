//! `POST /api/v1/experiments/latency` and `GET /api/v1/experiments/latency/last` through the real
//! server on port 0 with a real HTTP client: 404 before any run, 401 without the token, 422 for a bad
//! preset or seed count, 202 and a progress indication while it runs, 409 for a second start, and
//! the contract's summary (one row per cell) once done, written into DATA/experiments/latency/, with
//! the rows of the runs done so far while it runs and its figures and runs.csv served by name.

use crate::common;

use common::{headless_server_args, temp_dir};
use occ_server::server::start;
use reqwest::StatusCode;
use serde_json::{json, Value};
use std::time::{Duration, Instant};

const TOKEN: &str = "test-operator-token";

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_api_runs_the_latency_experiment_in_the_background_one_at_a_time() {
    let _beside = crate::common::beside();
    let data = temp_dir("exp-api");
    let server = start(
        headless_server_args(&data, TOKEN)
            .resolve()
            .expect("config"),
    )
    .await
    .expect("server starts");
    let http = reqwest::Client::builder()
        .timeout(Duration::from_secs(20))
        .build()
        .expect("client");
    let base = format!("http://{}/api/v1", server.addr);
    let last = || async {
        let r = http
            .get(format!("{base}/experiments/latency/last"))
            .send()
            .await
            .expect("GET last");
        let status = r.status();
        (status, r.json::<Value>().await.unwrap_or(Value::Null))
    };
    let post = |body: Option<Value>, auth: bool| {
        let mut req = http.post(format!("{base}/experiments/latency"));
        if auth {
            req = req.bearer_auth(TOKEN);
        }
        if let Some(b) = body {
            req = req.json(&b);
        }
        async move {
            let r = req.send().await.expect("POST");
            let status = r.status();
            (status, r.json::<Value>().await.unwrap_or(Value::Null))
        }
    };

    assert_eq!(last().await.0, StatusCode::NOT_FOUND);
    assert_eq!(post(None, false).await.0, StatusCode::UNAUTHORIZED);
    let (s, v) = post(Some(json!({"preset": "medium"})), true).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{v}");
    assert!(
        v["error"].as_str().is_some_and(|e| e.contains("medium")),
        "{v}"
    );
    let (s, v) = post(Some(json!({"preset": "quick", "seeds": 0})), true).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{v}");
    assert_eq!(
        post(Some(json!({"preset": "quick", "sedes": 1})), true)
            .await
            .0,
        StatusCode::UNPROCESSABLE_ENTITY
    );

    // The quick preset with one seed per cell: 6 runs.
    let (s, v) = post(Some(json!({"preset": "quick", "seeds": 1})), true).await;
    assert_eq!(s, StatusCode::ACCEPTED, "{v}");
    assert_eq!(v["running"]["runs"], 6, "{v}");
    assert_eq!(v["running"]["preset"], "quick");
    let (s, v) = post(None, true).await;
    assert_eq!(s, StatusCode::CONFLICT, "{v}");
    assert!(
        v["error"]
            .as_str()
            .is_some_and(|e| e.contains("already running")),
        "{v}"
    );
    let (s, v) = last().await;
    assert_eq!(s, StatusCode::OK, "{v}");
    assert_eq!(
        v["running"]["runs"], 6,
        "running is shown while it runs: {v}"
    );
    assert_eq!(v["rows"], json!([]));

    let end = Instant::now() + Duration::from_secs(150);
    let mut v = Value::Null;
    let mut partial_seen = 0;
    while Instant::now() < end {
        v = last().await.1;
        if v["running"].is_null() {
            break;
        }
        // While it runs, the rows of the runs done so far: one per cell with a run done.
        let done = v["running"]["done"].as_u64().expect("done");
        let partial = v["running"]["rows"].as_array().expect("partial rows").len();
        assert_eq!(partial as u64, done, "one run per cell: {v}");
        partial_seen = partial_seen.max(partial);
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
    eprintln!("partial rows seen while running: up to {partial_seen} of 6");
    assert!(v["running"].is_null(), "still running after 150 s: {v}");
    assert!(v["last_failure"].is_null(), "{v}");
    let rows = v["rows"].as_array().expect("rows");
    assert_eq!(rows.len(), 6, "{v}");
    for row in rows {
        assert_eq!(row["runs"], 1);
        assert!(
            ["skill", "teleop", "teleop-predictive"].contains(&row["mode"].as_str().unwrap_or("")),
            "{row}"
        );
        assert!(
            row["success_rate"]
                .as_f64()
                .is_some_and(|p| (0.0..=1.0).contains(&p)),
            "{row}"
        );
    }
    // Written where the endpoint reads it, with the rest of the outputs.
    let dir = data.join("experiments").join("latency");
    for name in [
        "summary.json",
        "runs.csv",
        "runs.json",
        "time_vs_delay.svg",
        "success_vs_delay.svg",
    ] {
        assert!(dir.join(name).is_file(), "{name} missing");
    }
    // Its figures and runs are served as written; other names are refused by name.
    for (name, kind, start) in [
        ("time_vs_delay.svg", "image/svg+xml", "<svg"),
        ("success_vs_delay.svg", "image/svg+xml", "<svg"),
        ("runs.csv", "text/csv", "mode,"),
    ] {
        let r = http
            .get(format!("{base}/experiments/latency/last/{name}"))
            .send()
            .await
            .expect("GET file");
        assert_eq!(r.status(), StatusCode::OK, "{name}");
        let ct = r.headers()[reqwest::header::CONTENT_TYPE]
            .to_str()
            .unwrap_or("")
            .to_string();
        assert!(ct.starts_with(kind), "{name}: {ct}");
        let text = r.text().await.expect("body");
        assert_eq!(
            text,
            std::fs::read_to_string(dir.join(name)).expect("file"),
            "{name} as written"
        );
        assert!(
            text.trim_start().contains(start),
            "{name}: {}",
            &text[..80.min(text.len())]
        );
    }
    for name in ["summary.json", "..%2F..%2Fgate.key", "runs.json"] {
        let r = http
            .get(format!("{base}/experiments/latency/last/{name}"))
            .send()
            .await
            .expect("GET file");
        assert_eq!(r.status(), StatusCode::NOT_FOUND, "{name}");
        let v: Value = r.json().await.unwrap_or(Value::Null);
        assert!(
            v["error"]
                .as_str()
                .is_some_and(|e| e.contains("time_vs_delay.svg")),
            "{name}: {v}"
        );
    }
    // The route is in the OpenAPI document.
    let doc: Value = http
        .get(format!("{base}/openapi.json"))
        .send()
        .await
        .expect("openapi")
        .json()
        .await
        .expect("json");
    assert!(
        doc["paths"]["/api/v1/experiments/latency"]["post"].is_object(),
        "{}",
        doc["paths"]
    );
    server.shutdown().await.expect("shutdown");
    let _ = std::fs::remove_dir_all(&data);
}
