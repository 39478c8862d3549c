//! The server's storage endpoints through the real server on port 0 with a real HTTP client:
//! uploads (JSON and MCAP), bad input of every class gets its 4xx and leaves the data untouched,
//! 401 without the token, restart keeps everything, the OpenAPI document matches the routes.
#![allow(clippy::unwrap_used)]

use crate::common;

use common::{headless_server_args, temp_dir};
use occ_server::server::{start, RunningServer};
use reqwest::StatusCode;
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::time::Duration;

const TOKEN: &str = "test-operator-token";

async fn server(data: &Path) -> RunningServer {
    start(headless_server_args(data, TOKEN).resolve().unwrap())
        .await
        .unwrap()
}

struct Client {
    http: reqwest::Client,
    base: String,
}

impl Client {
    fn new(s: &RunningServer) -> Self {
        // A new connection per request: the server closes a connection whose body it refused
        // unread (413, 401), and a pooled connection reused after that close fails with
        // IncompleteMessage instead of the answer (seen once on a loaded machine).
        let http = reqwest::Client::builder()
            .timeout(Duration::from_secs(20))
            .pool_max_idle_per_host(0)
            .build()
            .unwrap();
        Self {
            http,
            base: format!("http://{}/api/v1", s.addr),
        }
    }
    fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }
    async fn get(&self, path: &str) -> (StatusCode, Value) {
        let r = self.http.get(self.url(path)).send().await.unwrap();
        let status = r.status();
        (status, r.json().await.unwrap_or(Value::Null))
    }
    async fn send(
        &self,
        method: reqwest::Method,
        path: &str,
        body: Option<Value>,
        auth: bool,
    ) -> (StatusCode, Value) {
        let mut req = self.http.request(method, self.url(path));
        if auth {
            req = req.bearer_auth(TOKEN);
        }
        if let Some(b) = body {
            req = req.json(&b);
        }
        let r = req.send().await.unwrap();
        let status = r.status();
        (status, r.json().await.unwrap_or(Value::Null))
    }
    async fn post(&self, path: &str, body: Value) -> (StatusCode, Value) {
        self.send(reqwest::Method::POST, path, Some(body), true)
            .await
    }
    async fn raw(&self, path: &str, content_type: &str, body: Vec<u8>) -> (StatusCode, Value) {
        let r = self
            .http
            .post(self.url(path))
            .bearer_auth(TOKEN)
            .header("content-type", content_type)
            .body(body)
            .send()
            .await
            .unwrap();
        let status = r.status();
        (status, r.json().await.unwrap_or(Value::Null))
    }
}

fn demo(n: usize, shift: f64) -> Value {
    let t: Vec<f64> = (0..n).map(|i| i as f64 * 0.02).collect();
    let p: Vec<[f64; 3]> = (0..n)
        .map(|i| [0.5 + shift + i as f64 * 0.001, 0.01 * i as f64, 0.2])
        .collect();
    let q: Vec<[f64; 4]> = (0..n).map(|_| [1.0, 0.0, 0.0, 0.0]).collect();
    json!({"t": t, "position": p, "orientation": q})
}

/// Everything stored, as the API lists it, plus the files in the data folder.
async fn snapshot(c: &Client, data: &Path) -> (Value, Value, Vec<String>) {
    let demos = c.get("/demonstrations").await.1;
    let skills = c.get("/skills").await.1;
    let mut files: Vec<String> = walk(data)
        .into_iter()
        .map(|p| p.display().to_string())
        .collect();
    files.sort();
    (demos, skills, files)
}

fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            out.extend(walk(&p));
        } else {
            out.push(p);
        }
    }
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn health_and_openapi_describe_exactly_the_served_routes() {
    let _beside = crate::common::beside();
    let data = temp_dir("openapi");
    let s = server(&data).await;
    let c = Client::new(&s);
    let (st, v) = c.get("/health").await;
    assert_eq!(st, StatusCode::OK);
    assert_eq!(v["status"], "ok");
    let (st, doc) = c.get("/openapi.json").await;
    assert_eq!(st, StatusCode::OK);
    assert!(doc["openapi"].as_str().unwrap().starts_with("3."));
    let table: std::collections::BTreeSet<(String, String)> = occ_server::api::routes()
        .iter()
        .map(|r| {
            (
                r.method.as_str().to_ascii_lowercase(),
                format!("/api/v1{}", r.path),
            )
        })
        .collect();
    let mut documented = std::collections::BTreeSet::new();
    for (path, methods) in doc["paths"].as_object().unwrap() {
        for (m, op) in methods.as_object().unwrap() {
            documented.insert((m.clone(), path.clone()));
            // Every documented operation is served: a request reaches a handler (never the
            // router's 404 "no such endpoint" or 405).
            let concrete = path
                .replace("{id}", "no-such-id")
                .replace("{command_id}", "no-such-id");
            let method = reqwest::Method::from_bytes(m.to_ascii_uppercase().as_bytes()).unwrap();
            if path.ends_with("/ws") {
                continue;
            }
            let r = c
                .http
                .request(method, format!("http://{}{concrete}", s.addr))
                .send()
                .await
                .unwrap();
            let status = r.status();
            let body: Value = r.json().await.unwrap_or(Value::Null);
            assert_ne!(status, StatusCode::METHOD_NOT_ALLOWED, "{m} {path}");
            assert!(
                !(status == StatusCode::NOT_FOUND
                    && body["error"]
                        .as_str()
                        .unwrap_or("")
                        .starts_with("no such endpoint")),
                "{m} {path} is documented but not served"
            );
            if op.get("security").is_some() {
                assert_eq!(status, StatusCode::UNAUTHORIZED, "{m} {path} without token");
            }
        }
    }
    assert_eq!(table, documented);
    // And something not in the table is not served.
    let (st, v) = c.get("/no-such-thing").await;
    assert_eq!(st, StatusCode::NOT_FOUND);
    assert!(v["error"].as_str().unwrap().contains("no such endpoint"));
    s.shutdown().await.unwrap();
    std::fs::remove_dir_all(&data).unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn demonstrations_upload_list_get_export_delete_and_survive_restart() {
    let _beside = crate::common::beside();
    let data = temp_dir("demos");
    let s = server(&data).await;
    let c = Client::new(&s);
    let (st, v) = c
        .post(
            "/demonstrations",
            json!({"name": "grip", "demonstrations": [demo(50, 0.0), demo(70, 0.01)]}),
        )
        .await;
    assert_eq!(st, StatusCode::CREATED, "{v}");
    let ids: Vec<String> = serde_json::from_value(v["ids"].clone()).unwrap();
    assert_eq!(ids.len(), 2);
    let (_, list) = c.get("/demonstrations").await;
    let all = list.as_array().unwrap();
    // The bundled example set is there from the first start.
    assert_eq!(all.iter().filter(|r| r["source"] == "bundled").count(), 6);
    let rows: Vec<&Value> = all.iter().filter(|r| r["source"] == "upload").collect();
    assert_eq!(rows.len(), 2);
    assert_eq!(rows[0]["samples"], 50);
    assert_eq!(rows[1]["samples"], 70);
    assert_eq!(rows[0]["source"], "upload");
    assert!((rows[0]["duration_s"].as_f64().unwrap() - 0.98).abs() < 1e-9);
    let (st, one) = c.get(&format!("/demonstrations/{}", ids[1])).await;
    assert_eq!(st, StatusCode::OK);
    assert_eq!(one["trajectory"], demo(70, 0.01));

    // Export as MCAP and upload it again: the same samples come back under a new id.
    let mcap = c
        .http
        .get(c.url(&format!("/demonstrations/{}/export?format=mcap", ids[0])))
        .send()
        .await
        .unwrap();
    assert_eq!(mcap.status(), StatusCode::OK);
    let bytes = mcap.bytes().await.unwrap().to_vec();
    assert!(bytes.starts_with(b"\x89MCAP0\r\n"));
    let (st, v) = c.raw("/demonstrations", "application/x-mcap", bytes).await;
    assert_eq!(st, StatusCode::CREATED, "{v}");
    let again = v["ids"][0].as_str().unwrap().to_string();
    assert_eq!(
        c.get(&format!("/demonstrations/{again}")).await.1["trajectory"],
        demo(50, 0.0)
    );

    let (st, _) = c
        .send(
            reqwest::Method::DELETE,
            &format!("/demonstrations/{again}"),
            None,
            true,
        )
        .await;
    assert_eq!(st, StatusCode::NO_CONTENT);
    assert_eq!(
        c.get(&format!("/demonstrations/{again}")).await.0,
        StatusCode::NOT_FOUND
    );

    // Restart on the same folder: the same demonstrations, bit for bit.
    let before = c.get("/demonstrations").await.1;
    s.shutdown().await.unwrap();
    let s = server(&data).await;
    let c = Client::new(&s);
    assert_eq!(c.get("/demonstrations").await.1, before);
    assert_eq!(
        c.get(&format!("/demonstrations/{}", ids[1])).await.1["trajectory"],
        demo(70, 0.01)
    );
    s.shutdown().await.unwrap();
    std::fs::remove_dir_all(&data).unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_input_gets_a_named_4xx_and_changes_nothing() {
    let _beside = crate::common::beside();
    let data = temp_dir("bad");
    let s = server(&data).await;
    let c = Client::new(&s);
    let (st, _) = c
        .post(
            "/demonstrations",
            json!({"demonstrations": [demo(20, 0.0)]}),
        )
        .await;
    assert_eq!(st, StatusCode::CREATED);
    let before = snapshot(&c, &data).await;

    let mut mismatched = demo(20, 0.0);
    mismatched["t"].as_array_mut().unwrap().pop();
    let mut backwards = demo(20, 0.0);
    backwards["t"][5] = json!(0.0);
    let mut zero_q = demo(20, 0.0);
    zero_q["orientation"][3] = json!([0.0, 0.0, 0.0, 0.0]);
    let mut wrong_type = demo(20, 0.0);
    wrong_type["position"][2] = json!(["a", 0, 0]);
    let json_cases: Vec<(Value, StatusCode, &str)> = vec![
        (
            json!({"demonstrations": []}),
            StatusCode::UNPROCESSABLE_ENTITY,
            "no demonstrations",
        ),
        (
            json!({"demonstrations": [mismatched]}),
            StatusCode::UNPROCESSABLE_ENTITY,
            "lengths disagree",
        ),
        (
            json!({"demonstrations": [backwards]}),
            StatusCode::UNPROCESSABLE_ENTITY,
            "not strictly increasing",
        ),
        (
            json!({"demonstrations": [zero_q]}),
            StatusCode::UNPROCESSABLE_ENTITY,
            "zero quaternion",
        ),
        (
            json!({"demonstrations": [wrong_type]}),
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid request body",
        ),
        (
            json!({"demonstrations": [demo(1, 0.0)]}),
            StatusCode::UNPROCESSABLE_ENTITY,
            "fewer than two samples",
        ),
        (
            json!({"demos": []}),
            StatusCode::UNPROCESSABLE_ENTITY,
            "missing field `demonstrations`",
        ),
        (
            json!({"demonstrations": [demo(20, 0.0)], "name": ""}),
            StatusCode::UNPROCESSABLE_ENTITY,
            "name",
        ),
    ];
    for (body, want, words) in json_cases {
        let (st, v) = c.post("/demonstrations", body).await;
        assert_eq!(st, want, "{v}");
        assert!(
            v["error"].as_str().unwrap().contains(words),
            "{v} should contain {words}"
        );
    }
    let text = serde_json::to_string(&json!({"demonstrations": [demo(20, 0.0)]})).unwrap();
    let raw_cases: Vec<(String, &str, StatusCode, &str)> = vec![
        (
            text.replacen("0.5", "NaN", 1),
            "application/json",
            StatusCode::BAD_REQUEST,
            "malformed JSON",
        ),
        (
            text.replacen("0.5", "1e999", 1),
            "application/json",
            StatusCode::BAD_REQUEST,
            "malformed JSON",
        ),
        (
            text[..text.len() / 2].to_string(),
            "application/json",
            StatusCode::BAD_REQUEST,
            "malformed JSON",
        ),
        (
            text.clone(),
            "text/plain",
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            "application/json",
        ),
        (
            "not an mcap".into(),
            "application/x-mcap",
            StatusCode::BAD_REQUEST,
            "MCAP",
        ),
        // serde would read a struct from the array of its fields; no client means that.
        (
            format!("[{text}]"),
            "application/json",
            StatusCode::UNPROCESSABLE_ENTITY,
            "expected a JSON object",
        ),
        (
            "[1,".into(),
            "application/json",
            StatusCode::BAD_REQUEST,
            "malformed JSON",
        ),
    ];
    for (body, ct, want, words) in raw_cases {
        let (st, v) = c.raw("/demonstrations", ct, body.into_bytes()).await;
        assert_eq!(st, want, "{v}");
        assert!(
            v["error"].as_str().unwrap().contains(words),
            "{v} should contain {words}"
        );
    }
    // Oversized: over the 32 MiB limit of this endpoint, and over 1 MiB elsewhere.
    let (st, v) = c
        .raw("/demonstrations", "application/json", vec![b' '; 33 << 20])
        .await;
    assert_eq!(st, StatusCode::PAYLOAD_TOO_LARGE, "{v}");
    // Without the token, even a valid upload is refused.
    let (st, v) = c
        .send(
            reqwest::Method::POST,
            "/demonstrations",
            Some(json!({"demonstrations": [demo(20, 0.0)]})),
            false,
        )
        .await;
    assert_eq!(st, StatusCode::UNAUTHORIZED);
    assert_eq!(v["error"], "missing or invalid operator token");
    let r = c
        .http
        .post(c.url("/demonstrations"))
        .bearer_auth("wrong-token-here")
        .json(&json!({}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::UNAUTHORIZED);
    // Unknown ids.
    assert_eq!(
        c.get("/demonstrations/demo-nope").await.0,
        StatusCode::NOT_FOUND
    );
    assert_eq!(
        c.send(
            reqwest::Method::DELETE,
            "/demonstrations/demo-nope",
            None,
            true
        )
        .await
        .0,
        StatusCode::NOT_FOUND
    );
    assert_eq!(
        c.get("/demonstrations/demo-nope/export?format=mcap")
            .await
            .0,
        StatusCode::NOT_FOUND
    );

    // An optional body, when sent, is JSON and an object too.
    let r = c
        .http
        .post(c.url("/experiments/latency"))
        .bearer_auth(TOKEN)
        .header("content-type", "text/plain")
        .body(r#"{"preset":"quick"}"#)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::UNSUPPORTED_MEDIA_TYPE);
    let (st, v) = c
        .raw(
            "/experiments/latency",
            "application/json",
            b"[null]".to_vec(),
        )
        .await;
    assert_eq!(st, StatusCode::UNPROCESSABLE_ENTITY, "{v}");

    assert_eq!(snapshot(&c, &data).await, before);
    s.shutdown().await.unwrap();
    std::fs::remove_dir_all(&data).unwrap();
}

/// A link configuration sent back as GET showed it keeps its preset's name; edited, it loses it;
/// a field beside uplink, downlink and profile is refused by name.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn link_keeps_a_preset_name_only_while_unedited() {
    let _beside = crate::common::beside();
    let data = temp_dir("link-profile");
    let s = server(&data).await;
    let c = Client::new(&s);
    let put = |body: Value| c.send(reqwest::Method::PUT, "/link", Some(body), true);
    let (st, geo) = put(json!({"profile": "geo"})).await;
    assert_eq!(st, StatusCode::OK, "{geo}");
    assert_eq!(geo["profile"], "geo");
    let (st, same) = put(geo.clone()).await;
    assert_eq!(st, StatusCode::OK, "{same}");
    assert_eq!(same["profile"], "geo", "{same}");
    let mut edited = geo.clone();
    edited["uplink"]["delay_ms"] = json!(123.0);
    let (st, v) = put(edited).await;
    assert_eq!(st, StatusCode::OK, "{v}");
    assert_eq!(v["profile"], Value::Null, "{v}");
    assert_eq!(v["uplink"]["delay_ms"], 123.0);
    let mut misnamed = geo.clone();
    misnamed["profile"] = json!("no-such-preset");
    let (_, v) = put(misnamed).await;
    assert_eq!(v["profile"], Value::Null, "no preset has that name: {v}");
    let mut extra = geo.clone();
    extra["speed"] = json!(1);
    let (st, v) = put(extra).await;
    assert_eq!(st, StatusCode::UNPROCESSABLE_ENTITY, "{v}");
    assert!(v["error"].as_str().unwrap().contains("`speed`"), "{v}");
    s.shutdown().await.unwrap();
    std::fs::remove_dir_all(&data).unwrap();
}

/// The console's files carry strong ETags: a browser that holds a file asks with If-None-Match and
/// gets 304 without the body (three.js is 2 MB), a changed or unknown tag gets the file again.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn console_files_are_revalidated_by_etag_and_not_sent_again() {
    let _beside = crate::common::beside();
    let data = temp_dir("etag");
    let s = server(&data).await;
    let http = reqwest::Client::new();
    let url = |p: &str| format!("http://{}{p}", s.addr);
    let mut tags = std::collections::BTreeSet::new();
    for path in ["/", "/js/main.js", "/vendor/three/three.module.js"] {
        let first = http.get(url(path)).send().await.expect("GET");
        assert_eq!(first.status(), StatusCode::OK, "{path}");
        let etag = first.headers()[reqwest::header::ETAG]
            .to_str()
            .expect("ascii")
            .to_string();
        assert_eq!(first.headers()[reqwest::header::CACHE_CONTROL], "no-cache");
        let body = first.bytes().await.expect("body");
        assert!(!body.is_empty());
        tags.insert(etag.clone());
        for asked in [
            etag.clone(),
            format!("\"other\", W/{etag}"),
            "*".to_string(),
        ] {
            let again = http
                .get(url(path))
                .header(reqwest::header::IF_NONE_MATCH, &asked)
                .send()
                .await
                .expect("GET");
            assert_eq!(
                again.status(),
                StatusCode::NOT_MODIFIED,
                "{path} with {asked}"
            );
            assert_eq!(again.headers()[reqwest::header::ETAG], etag.as_str());
            assert!(
                again.bytes().await.expect("body").is_empty(),
                "{path}: a 304 has no body"
            );
        }
        let changed = http
            .get(url(path))
            .header(
                reqwest::header::IF_NONE_MATCH,
                "\"0123456789abcdef0123456789abcdef\"",
            )
            .send()
            .await
            .expect("GET");
        assert_eq!(changed.status(), StatusCode::OK, "{path}");
        assert_eq!(changed.bytes().await.expect("body"), body);
    }
    assert_eq!(tags.len(), 3, "each file its own tag: {tags:?}");
    s.shutdown().await.expect("shutdown");
    let _ = std::fs::remove_dir_all(&data);
}
