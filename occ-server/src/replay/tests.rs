use super::*;
use crate::mcap_io::TelemetryWriter;
use shared::wire::protocol::Status;
use std::io::Cursor;

/// A recording of `n` statuses 50 ms apart from t = 1 s (Unix), vehicle time `t` = 0.05 i and
/// north position i cm, a video frame every tenth status, a chunk a second.
pub(crate) fn recording(n: u64) -> Vec<u8> {
    let mut w = TelemetryWriter::new(Cursor::new(Vec::new()), "rov-1").expect("writer");
    for i in 0..n {
        let status: Status = serde_json::from_value(serde_json::json!({
            "v": 1, "vehicle": "rov-1", "t": 0.05 * i as f64, "mode": "hold",
            "pose": {"position": [0.01 * i as f64, 2, 95], "orientation": [1, 0, 0, 0]},
            "ee": {"position": [1, 2, 96], "orientation": [1, 0, 0, 0]}}))
        .expect("status");
        let raw = serde_json::to_vec(&status).expect("json");
        let ns = 1_000_000_000 + i * 50_000_000;
        w.status(ns, &raw, &status.pose, &status.ee)
            .expect("status");
        if i % 10 == 0 {
            w.video(ns, "png", &[i as u8; 5000]).expect("video");
        }
        if i % 20 == 19 {
            w.flush().expect("chunk");
        }
    }
    w.finish().expect("finish").into_inner()
}

struct Folder(PathBuf);

impl Folder {
    fn new() -> Self {
        let d = std::env::temp_dir().join(format!(
            "occ-replay-{}-{:x}",
            std::process::id(),
            rand::random::<u64>()
        ));
        std::fs::create_dir_all(d.join("rov-1")).expect("folder");
        Self(d)
    }
    fn put(&self, name: &str, bytes: &[u8]) {
        std::fs::write(self.0.join("rov-1").join(name), bytes).expect("write");
    }
}

impl Drop for Folder {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

#[test]
fn recordings_are_listed_and_read_by_window_and_by_frame() {
    let dir = Folder::new();
    let bytes = recording(200);
    dir.put("rov-1-2026-01-01T00-00-00-000Z.mcap", &bytes);
    // Not recordings: another file, and a folder that is no vehicle id.
    dir.put("notes.txt", b"x");
    std::fs::create_dir_all(dir.0.join("..bad")).expect("folder");
    let catalog = Catalog::new(&dir.0);
    let list = catalog.list();
    assert_eq!(list.len(), 1, "{list:?}");
    let r = &list[0];
    assert_eq!(
        (r.id.as_str(), r.vehicle.as_str(), r.complete),
        ("rov-1-2026-01-01T00-00-00-000Z", "rov-1", true)
    );
    assert_eq!(r.messages, 200 * 4 + 20);
    assert!(
        (r.duration_s() - 199.0 * 0.05).abs() < 1e-9,
        "{}",
        r.duration_s()
    );
    assert_eq!(r.bytes, bytes.len() as u64);

    let w = catalog.statuses(&r.id, 2.0, 3.0).expect("window");
    assert_eq!(w.statuses.len(), 20);
    assert!((w.statuses[0].t_s - 2.0).abs() < 1e-9);
    assert!((w.statuses[0].status["t"].as_f64().expect("t") - 2.0).abs() < 1e-9);
    assert!(w.statuses.windows(2).all(|p| p[0].t_s < p[1].t_s));
    assert_eq!(w.video_s.len(), 2);
    assert_eq!(w.next_s, None);

    let f = catalog.frame_at(&r.id, 2.45).expect("frame");
    assert!(
        (f.t_s - 2.0).abs() < 1e-9,
        "the frame of 2.0 s, not {}",
        f.t_s
    );
    assert_eq!(f.format, "png");
    use base64::Engine;
    let png = base64::engine::general_purpose::STANDARD
        .decode(&f.data)
        .expect("base64");
    assert_eq!(png, vec![40u8; 5000]);

    for (from, to, words) in [
        (3.0, 2.0, "must be after"),
        (0.0, 500.0, "longer than"),
        (-1.0, 2.0, "from must be"),
        (f64::NAN, 2.0, "from must be"),
    ] {
        let e = catalog.statuses(&r.id, from, to).expect_err("refused");
        assert!(
            matches!(e, ReplayError::BadRequest(_)) && e.to_string().contains(words),
            "{e}"
        );
    }
    for id in ["rov-1", "../rov-1/rov-1-2026-01-01T00-00-00-000Z", "notes"] {
        assert!(matches!(
            catalog.statuses(id, 0.0, 1.0),
            Err(ReplayError::UnknownRecording(_))
        ));
    }
    assert!(matches!(
        catalog.frame_at(&r.id, 0.5 + FRAME_LOOKBACK_S * 3.0),
        Err(ReplayError::NoFrame { .. })
    ));
}

#[test]
fn a_recording_being_written_is_read_up_to_its_last_whole_chunk_and_sent_complete() {
    let dir = Folder::new();
    let bytes = recording(200);
    let cut = &bytes[..bytes.len() / 2];
    dir.put("rov-1-2026-01-02T00-00-00-000Z.mcap.part", cut);
    let catalog = Catalog::new(&dir.0);
    let r = catalog.list().pop().expect("listed");
    assert!(!r.complete);
    let (_, kept) = crate::mcap_io::repair_cut(cut).expect("repair");
    let statuses = catalog
        .statuses(&r.id, 0.0, 100.0)
        .expect("window")
        .statuses
        .len();
    assert_eq!(
        statuses * 4 + statuses.div_ceil(10),
        kept,
        "what the repair keeps"
    );
    let d = catalog.download(&r.id).expect("download");
    let mut sent = std::fs::read(&d.path).expect("read")[..d.len as usize].to_vec();
    sent.extend_from_slice(&d.closing);
    assert_eq!(mcap::MessageStream::new(&sent).expect("mcap").count(), kept);
    // The file is written on: the list follows it.
    dir.put(
        "rov-1-2026-01-02T00-00-00-000Z.mcap.part",
        &bytes[..bytes.len() * 9 / 10],
    );
    let later = catalog.list().pop().expect("listed");
    assert!(later.messages > r.messages && later.duration_s() > r.duration_s());
    // Completed (renamed): the same id, now complete, the part forgotten.
    std::fs::remove_file(dir.0.join("rov-1/rov-1-2026-01-02T00-00-00-000Z.mcap.part")).expect("rm");
    dir.put("rov-1-2026-01-02T00-00-00-000Z.mcap", &bytes);
    let done = catalog.info(&r.id).expect("the same id");
    assert!(done.complete && done.messages == 820);
    let d = catalog.download(&r.id).expect("download");
    assert_eq!((d.len, d.closing.len()), (bytes.len() as u64, 0));
}
