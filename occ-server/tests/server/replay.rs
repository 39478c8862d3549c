//! Telemetry recordings through the real server on port 0 with a real HTTP client: listed with
//! their span and size, read for replay by time window (paged) and by video frame, downloaded as
//! MCAP (checked by the mcap crate and by the independent Python `mcap` reader); a recording cut by
//! a crash before the start is completed by the repair and listed complete, one still being written
//! is read and sent up to its last whole chunk; ids that the list does not hold, and bad windows,
//! are refused in words.
#![allow(clippy::unwrap_used)]

use crate::common::{beside, headless_server_args, temp_dir};
use occ_server::mcap_io::{repair_cut, TelemetryWriter};
use occ_server::server::start;
use reqwest::StatusCode;
use serde_json::Value;
use shared::wire::protocol::Status;
use std::io::Cursor;
use std::path::Path;
use std::time::Duration;

const TOKEN: &str = "replay-test-token";

/// A recording of `vehicle`: `n` statuses `dt_ms` apart from Unix time `start_s`, vehicle time
/// `t` = i dt and north position i cm, a video frame every tenth status, a chunk every 20.
fn recording(vehicle: &str, start_s: u64, n: u64, dt_ms: u64) -> Vec<u8> {
    let mut w = TelemetryWriter::new(Cursor::new(Vec::new()), vehicle).unwrap();
    for i in 0..n {
        let status: Status = serde_json::from_value(serde_json::json!({
            "v": 1, "vehicle": vehicle, "t": (i * dt_ms) as f64 / 1000.0, "mode": "hold",
            "pose": {"position": [0.01 * i as f64, 2, 95], "orientation": [1, 0, 0, 0]},
            "ee": {"position": [1, 2, 96], "orientation": [1, 0, 0, 0]}}))
        .unwrap();
        let raw = serde_json::to_vec(&status).unwrap();
        let ns = start_s * 1_000_000_000 + i * dt_ms * 1_000_000;
        w.status(ns, &raw, &status.pose, &status.ee).unwrap();
        if i % 10 == 0 {
            w.video(ns, "png", &[(i / 10) as u8; 3000]).unwrap();
        }
        if i % 20 == 19 {
            w.flush().unwrap();
        }
    }
    w.finish().unwrap().into_inner()
}

fn put(data: &Path, vehicle: &str, name: &str, bytes: &[u8]) {
    let dir = data.join("recordings").join(vehicle);
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join(name), bytes).unwrap();
}

/// Messages of an MCAP file as the Python `mcap` package reads them (`UDMP_PYTHON`, else python3).
fn python_mcap_messages(file: &Path) -> usize {
    let python = std::env::var_os("UDMP_PYTHON").unwrap_or_else(|| "python3".into());
    let out = std::process::Command::new(&python)
        .arg("-c")
        .arg(
            "import sys\nfrom mcap.reader import make_reader\n\
             with open(sys.argv[1], 'rb') as f:\n    \
             print(sum(1 for _ in make_reader(f).iter_messages()))",
        )
        .arg(file)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "the Python mcap reader ({}) failed: {}. Run ./test.sh (the README's test command): it \
         installs tests/requirements.txt and sets UDMP_PYTHON",
        python.to_string_lossy(),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).trim().parse().unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn recordings_are_listed_replayed_by_window_and_frame_and_downloaded_as_mcap() {
    let _guard = beside();
    let data = temp_dir("replay");
    // Before the start: a complete recording of rov-7 (4000 statuses, 20 ms apart), and one of
    // rov-8 cut by a crash in the middle (the start completes it).
    let complete = recording("rov-7", 1_000, 4000, 20);
    put(
        &data,
        "rov-7",
        "rov-7-2026-01-01T00-16-40-000Z.mcap",
        &complete,
    );
    let full8 = recording("rov-8", 2_000, 400, 50);
    let cut8 = &full8[..full8.len() / 2];
    let (_, kept8) = repair_cut(cut8).unwrap();
    put(
        &data,
        "rov-8",
        "rov-8-2026-01-01T00-33-20-000Z.mcap.part",
        cut8,
    );
    let s = start(headless_server_args(&data, TOKEN).resolve().unwrap())
        .await
        .unwrap();
    // After it: a recording of rov-9 still being written (a part the server did not repair).
    let full9 = recording("rov-9", 3_000, 400, 50);
    let cut9 = &full9[..full9.len() * 2 / 3];
    let (_, kept9) = repair_cut(cut9).unwrap();
    put(
        &data,
        "rov-9",
        "rov-9-2026-01-01T00-50-00-000Z.mcap.part",
        cut9,
    );

    let base = format!("http://{}/api/v1", s.addr);
    let http = reqwest::Client::builder()
        .timeout(Duration::from_secs(20))
        .build()
        .unwrap();
    // Reads are open to watchers, as every GET: no token is sent.
    let get = |path: String| {
        let http = http.clone();
        let url = format!("{base}{path}");
        async move {
            let r = http.get(url).send().await.unwrap();
            let code = r.status();
            (code, r.json::<Value>().await.unwrap_or(Value::Null))
        }
    };
    let test = async {
        let (code, list) = get("/recordings".into()).await;
        assert_eq!(code, StatusCode::OK, "{list}");
        let ids: Vec<&str> = list
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r["id"].as_str().unwrap())
            .collect();
        // Newest first.
        assert_eq!(
            ids,
            [
                "rov-9-2026-01-01T00-50-00-000Z",
                "rov-8-2026-01-01T00-33-20-000Z",
                "rov-7-2026-01-01T00-16-40-000Z"
            ],
            "{list}"
        );
        let [r9, r8, r7] = [&list[0], &list[1], &list[2]];
        assert_eq!(
            (r7["vehicle"].as_str(), r7["complete"].as_bool()),
            (Some("rov-7"), Some(true))
        );
        assert_eq!(r7["messages"], 4000 * 4 + 400);
        assert_eq!(r7["bytes"], complete.len() as u64);
        assert_eq!(r7["start"], "1970-01-01T00:16:40.000Z");
        assert!(
            (r7["duration_s"].as_f64().unwrap() - 79.98).abs() < 1e-9,
            "{r7}"
        );
        // The crash's part was completed at start, as the repair does: complete, what it kept.
        assert_eq!(r8["complete"], true, "{r8}");
        assert_eq!(r8["messages"], kept8 as u64, "{r8}");
        assert!(!data
            .join("recordings/rov-8/rov-8-2026-01-01T00-33-20-000Z.mcap.part")
            .exists());
        // Being written: not complete, its whole chunks counted.
        assert_eq!(r9["complete"], false, "{r9}");
        assert_eq!(r9["messages"], kept9 as u64, "{r9}");
        let (code, one) = get(format!("/recordings/{}", ids[2])).await;
        assert_eq!((code, &one), (StatusCode::OK, r7));

        // A window, in time order, with its statuses as recorded and its video frames' times.
        let (code, w) = get(format!("/recordings/{}/statuses?from=10&to=12", ids[2])).await;
        assert_eq!(code, StatusCode::OK, "{w}");
        let st = w["statuses"].as_array().unwrap();
        assert_eq!(st.len(), 100);
        assert!(
            (st[0]["t"].as_f64().unwrap() - 10.0).abs() < 1e-9,
            "{}",
            st[0]
        );
        assert!((st[0]["status"]["t"].as_f64().unwrap() - 10.0).abs() < 1e-9);
        assert_eq!(st[0]["status"]["vehicle"], "rov-7");
        assert!(st
            .windows(2)
            .all(|p| p[0]["t"].as_f64() < p[1]["t"].as_f64()));
        assert_eq!(w["video"].as_array().unwrap().len(), 10);
        assert_eq!(w["next"], Value::Null);
        // A window of more than 3000 statuses comes in pages: the next one starts where it says.
        let (_, p1) = get(format!("/recordings/{}/statuses?from=0&to=100", ids[2])).await;
        assert_eq!(p1["statuses"].as_array().unwrap().len(), 3000);
        let next = p1["next"].as_f64().expect("a next page");
        assert!((next - 60.0).abs() < 1e-9, "{next}");
        let (_, p2) = get(format!(
            "/recordings/{}/statuses?from={next}&to=100",
            ids[2]
        ))
        .await;
        assert_eq!(p2["statuses"].as_array().unwrap().len(), 1000);
        assert_eq!(p2["next"], Value::Null);

        // The video frame shown at a time: the last one recorded at or before it.
        let (code, f) = get(format!("/recordings/{}/video?at=1.19", ids[2])).await;
        assert_eq!(code, StatusCode::OK, "{f}");
        assert!((f["t"].as_f64().unwrap() - 1.0).abs() < 1e-9, "{}", f["t"]);
        assert_eq!(f["format"], "png");
        use base64::Engine;
        let png = base64::engine::general_purpose::STANDARD
            .decode(f["data"].as_str().unwrap())
            .unwrap();
        assert_eq!(png, vec![5u8; 3000]);

        // The one being written reads up to its last whole chunk.
        let (_, w9) = get(format!("/recordings/{}/statuses?from=0&to=100", ids[0])).await;
        let n9 = w9["statuses"].as_array().unwrap().len();
        assert_eq!(n9 * 4 + n9.div_ceil(10), kept9, "{}", w9["to"]);

        // Refusals, in words.
        for (path, code, words) in [
            ("/recordings/rov-7".to_string(), 404, "unknown recording"),
            (
                "/recordings/..%2Frov-7%2Frov-7-2026-01-01T00-16-40-000Z/statuses".into(),
                404,
                "unknown recording",
            ),
            ("/recordings/nope/mcap".into(), 404, "unknown recording"),
            (
                format!("/recordings/{}/statuses?from=5&to=4", ids[2]),
                422,
                "must be after",
            ),
            (
                format!("/recordings/{}/statuses?from=0&to=500", ids[2]),
                422,
                "longer than",
            ),
            (
                format!("/recordings/{}/statuses?from=-1", ids[2]),
                422,
                "from must be",
            ),
            (
                format!("/recordings/{}/statuses?from=soon", ids[2]),
                400,
                "not a number",
            ),
            (
                format!("/recordings/{}/video", ids[2]),
                400,
                "missing query parameter at",
            ),
            (
                format!("/recordings/{}/video?at=5000", ids[2]),
                404,
                "no video frame",
            ),
        ] {
            let (got, e) = get(path.clone()).await;
            assert_eq!(got.as_u16(), code, "{path}: {e}");
            assert!(e["error"].as_str().unwrap().contains(words), "{path}: {e}");
        }

        // Downloads: the complete file as it is; the one being written made a complete file of
        // its whole chunks, which the mcap crate and Python's mcap both read to the end.
        let bytes = |path: String| {
            let http = http.clone();
            let url = format!("{base}{path}");
            async move {
                let r = http.get(url).send().await.unwrap();
                assert_eq!(r.status(), StatusCode::OK);
                assert_eq!(r.headers()["content-type"], "application/x-mcap");
                r.bytes().await.unwrap().to_vec()
            }
        };
        assert_eq!(
            bytes(format!("/recordings/{}/mcap", ids[2])).await,
            complete
        );
        let sent9 = bytes(format!("/recordings/{}/mcap", ids[0])).await;
        assert_eq!(mcap::MessageStream::new(&sent9).unwrap().count(), kept9);
        assert!(mcap::MessageStream::new(&sent9).unwrap().all(|m| m.is_ok()));
        let file9 = data.join("downloaded-rov-9.mcap");
        std::fs::write(&file9, &sent9).unwrap();
        assert_eq!(python_mcap_messages(&file9), kept9);
        let file7 = data.join("downloaded-rov-7.mcap");
        std::fs::write(&file7, &complete).unwrap();
        assert_eq!(python_mcap_messages(&file7), 4000 * 4 + 400);
    };
    tokio::time::timeout(Duration::from_secs(120), test)
        .await
        .expect("the test timed out");
    s.shutdown().await.unwrap();
    std::fs::remove_dir_all(&data).unwrap();
}
