//! MCAP files of the system: demonstrations and vehicle telemetry.
//!
//! Every message is JSON with a `jsonschema` schema, so a file opens in Foxglove and in any MCAP
//! reader. Foxglove's well-known schemas are used where they fit (poses, transforms, images); the
//! demonstration's exact samples go on their own channel so the system reads back exactly what it
//! wrote (the Foxglove pose channel carries the same poses for viewing).

use mcap::records::{MessageHeader, Metadata};
use mcap::{McapError, MessageStream, WriteOptions, Writer};
use serde::{Deserialize, Serialize};
use shared::learning::demo::Trajectory;
use shared::pose::Pose;
use std::collections::{BTreeMap, HashMap};
use std::io::{Cursor, Seek, Write};
use thiserror::Error;

pub const SCHEMA_POSE_IN_FRAME: &str = include_str!("schemas/foxglove.PoseInFrame.json");
pub const SCHEMA_FRAME_TRANSFORM: &str = include_str!("schemas/foxglove.FrameTransform.json");
pub const SCHEMA_COMPRESSED_IMAGE: &str = include_str!("schemas/foxglove.CompressedImage.json");
pub const SCHEMA_DEMO_SAMPLE: &str = include_str!("schemas/udmp.DemonstrationSample.json");
pub const SCHEMA_VEHICLE_STATUS: &str = include_str!("schemas/udmp.VehicleStatus.json");

/// Topic of a demonstration's exact samples.
pub const TOPIC_DEMO_SAMPLES: &str = "/demonstration";
/// Topic of the same samples as Foxglove poses.
pub const TOPIC_DEMO_POSE: &str = "/demonstration/ee_pose";
/// Name of the metadata record that describes a demonstration.
pub const METADATA_DEMO: &str = "udmp.demonstration";
/// Frame the demonstrations are expressed in.
pub const FRAME_MANIPULATOR_BASE: &str = "manipulator_base";

#[derive(Debug, Error)]
pub enum McapIoError {
    #[error("not a readable MCAP file: {0}")]
    Mcap(#[from] McapError),
    #[error("MCAP message on {topic} is not a demonstration sample: {reason}")]
    BadSample { topic: String, reason: String },
    #[error("MCAP file holds no demonstration (no {TOPIC_DEMO_SAMPLES} channel and no foxglove.PoseInFrame channel)")]
    NoDemonstration,
    #[error("could not encode JSON: {0}")]
    Json(#[from] serde_json::Error),
}

/// What the data folder knows about a demonstration besides its samples.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DemoMeta {
    pub id: String,
    pub name: String,
    /// "upload" | "recording" | "bundled"
    pub source: String,
    /// RFC 3339 UTC.
    pub created: String,
    /// Unix time of creation in nanoseconds; log times are this plus the sample's offset.
    pub created_unix_ns: u64,
}

#[derive(Serialize, Deserialize)]
struct DemoSample {
    t: f64,
    position: [f64; 3],
    orientation: [f64; 4],
}

// Foxglove's JSON messages, written straight from these types (keys in the order a JSON map would
// sort them): a hundred vehicles' telemetry is ~8,000 of them a second, and building a
// `serde_json::Value` tree for each cost an allocation per field.
#[derive(Serialize)]
struct Time {
    nsec: u64,
    sec: u64,
}

fn timestamp(ns: u64) -> Time {
    Time {
        nsec: ns % 1_000_000_000,
        sec: ns / 1_000_000_000,
    }
}

#[derive(Serialize)]
struct Vector3 {
    x: f64,
    y: f64,
    z: f64,
}

impl From<[f64; 3]> for Vector3 {
    fn from([x, y, z]: [f64; 3]) -> Self {
        Self { x, y, z }
    }
}

/// Foxglove's quaternions are x, y, z, w; ours are scalar first.
#[derive(Serialize)]
struct Quaternion {
    w: f64,
    x: f64,
    y: f64,
    z: f64,
}

impl From<[f64; 4]> for Quaternion {
    fn from([w, x, y, z]: [f64; 4]) -> Self {
        Self { w, x, y, z }
    }
}

#[derive(Serialize)]
struct FoxglovePose {
    orientation: Quaternion,
    position: Vector3,
}

/// `foxglove.PoseInFrame`.
#[derive(Serialize)]
pub(crate) struct PoseInFrame<'a> {
    frame_id: &'a str,
    pose: FoxglovePose,
    timestamp: Time,
}

/// `p` in `frame` at `ns` (Unix ns), as Foxglove's PoseInFrame.
pub(crate) fn pose_in_frame<'a>(ns: u64, frame: &'a str, p: &Pose) -> PoseInFrame<'a> {
    PoseInFrame {
        frame_id: frame,
        pose: FoxglovePose {
            orientation: p.orientation.into(),
            position: p.position.into(),
        },
        timestamp: timestamp(ns),
    }
}

/// `foxglove.FrameTransform`.
#[derive(Serialize)]
struct FrameTransform<'a> {
    child_frame_id: &'a str,
    parent_frame_id: &'a str,
    rotation: Quaternion,
    timestamp: Time,
    translation: Vector3,
}

/// `foxglove.CompressedImage` (`data` in base64, as Foxglove's JSON encoding has it).
#[derive(Serialize)]
struct CompressedImage<'a> {
    data: &'a str,
    format: &'a str,
    frame_id: &'a str,
    timestamp: Time,
}

/// Writes one demonstration as a complete MCAP file in memory (the caller writes it atomically).
pub fn demonstration_to_mcap(meta: &DemoMeta, traj: &Trajectory) -> Result<Vec<u8>, McapIoError> {
    let mut w = WriteOptions::new()
        .profile("")
        .create(Cursor::new(Vec::new()))?;
    let sample_schema = w.add_schema(
        "udmp.DemonstrationSample",
        "jsonschema",
        SCHEMA_DEMO_SAMPLE.as_bytes(),
    )?;
    let pose_schema = w.add_schema(
        "foxglove.PoseInFrame",
        "jsonschema",
        SCHEMA_POSE_IN_FRAME.as_bytes(),
    )?;
    let none = BTreeMap::new();
    let samples = w.add_channel(sample_schema, TOPIC_DEMO_SAMPLES, "json", &none)?;
    let poses = w.add_channel(pose_schema, TOPIC_DEMO_POSE, "json", &none)?;
    let t0 = traj.t.first().copied().unwrap_or(0.0);
    for (i, ((t, position), orientation)) in traj
        .t
        .iter()
        .zip(&traj.position)
        .zip(&traj.orientation)
        .enumerate()
    {
        let offset_ns = ((t - t0) * 1e9).round().max(0.0) as u64;
        let ns = meta.created_unix_ns.saturating_add(offset_ns);
        let header = |channel_id| MessageHeader {
            channel_id,
            sequence: i as u32,
            log_time: ns,
            publish_time: ns,
        };
        let sample = DemoSample {
            t: *t,
            position: *position,
            orientation: *orientation,
        };
        w.write_to_known_channel(&header(samples), &serde_json::to_vec(&sample)?)?;
        let pose = Pose::new(*position, *orientation);
        w.write_to_known_channel(
            &header(poses),
            &serde_json::to_vec(&pose_in_frame(ns, FRAME_MANIPULATOR_BASE, &pose))?,
        )?;
    }
    let mut metadata = BTreeMap::new();
    metadata.insert("id".to_string(), meta.id.clone());
    metadata.insert("name".to_string(), meta.name.clone());
    metadata.insert("source".to_string(), meta.source.clone());
    metadata.insert("created".to_string(), meta.created.clone());
    metadata.insert(
        "created_unix_ns".to_string(),
        meta.created_unix_ns.to_string(),
    );
    w.write_metadata(&Metadata {
        name: METADATA_DEMO.to_string(),
        metadata,
    })?;
    w.finish()?;
    Ok(w.into_inner().into_inner())
}

/// A demonstration read back from an MCAP file: its metadata when the system wrote it.
#[derive(Debug, Clone)]
pub struct ReadDemo {
    pub meta: Option<DemoMeta>,
    pub trajectory: Trajectory,
}

fn parse_meta(map: &BTreeMap<String, String>) -> Option<DemoMeta> {
    Some(DemoMeta {
        id: map.get("id")?.clone(),
        name: map.get("name")?.clone(),
        source: map.get("source")?.clone(),
        created: map.get("created")?.clone(),
        created_unix_ns: map.get("created_unix_ns")?.parse().ok()?,
    })
}

/// Reads the demonstrations in an MCAP file: every channel of `udmp.DemonstrationSample` messages is
/// one demonstration (exact samples); a file without such a channel may instead carry
/// `foxglove.PoseInFrame` channels, each read as one demonstration timed by the message timestamps.
/// The result is not validated here: the caller validates as for JSON uploads.
pub fn demonstrations_from_mcap(bytes: &[u8]) -> Result<Vec<ReadDemo>, McapIoError> {
    let mut exact: BTreeMap<String, Trajectory> = BTreeMap::new();
    let mut poses: BTreeMap<String, Trajectory> = BTreeMap::new();
    for message in MessageStream::new(bytes)? {
        let message = message?;
        let topic = message.channel.topic.clone();
        let schema = message
            .channel
            .schema
            .as_ref()
            .map(|s| s.name.as_str())
            .unwrap_or("");
        let bad = |reason: String| McapIoError::BadSample {
            topic: topic.clone(),
            reason,
        };
        match schema {
            "udmp.DemonstrationSample" => {
                let s: DemoSample =
                    serde_json::from_slice(&message.data).map_err(|e| bad(e.to_string()))?;
                let tr = exact.entry(topic.clone()).or_insert_with(empty_trajectory);
                tr.t.push(s.t);
                tr.position.push(s.position);
                tr.orientation.push(s.orientation);
            }
            "foxglove.PoseInFrame" => {
                let v: serde_json::Value =
                    serde_json::from_slice(&message.data).map_err(|e| bad(e.to_string()))?;
                let num = |path: &[&str]| -> Result<f64, McapIoError> {
                    let mut cur = &v;
                    for key in path {
                        cur = cur
                            .get(key)
                            .ok_or_else(|| bad(format!("missing {}", path.join("."))))?;
                    }
                    cur.as_f64()
                        .ok_or_else(|| bad(format!("{} is not a number", path.join("."))))
                };
                let t = num(&["timestamp", "sec"])? + num(&["timestamp", "nsec"])? * 1e-9;
                let p = [
                    num(&["pose", "position", "x"])?,
                    num(&["pose", "position", "y"])?,
                    num(&["pose", "position", "z"])?,
                ];
                let q = [
                    num(&["pose", "orientation", "w"])?,
                    num(&["pose", "orientation", "x"])?,
                    num(&["pose", "orientation", "y"])?,
                    num(&["pose", "orientation", "z"])?,
                ];
                let tr = poses.entry(topic.clone()).or_insert_with(empty_trajectory);
                tr.t.push(t);
                tr.position.push(p);
                tr.orientation.push(q);
            }
            _ => {}
        }
    }
    let meta = read_demo_metadata(bytes);
    let chosen = if !exact.is_empty() {
        exact.into_values().collect::<Vec<_>>()
    } else {
        // Timestamps are absolute; a demonstration's time axis starts at zero.
        poses
            .into_values()
            .map(|mut tr| {
                let t0 = tr.t.first().copied().unwrap_or(0.0);
                tr.t.iter_mut().for_each(|t| *t -= t0);
                tr
            })
            .collect()
    };
    if chosen.is_empty() {
        return Err(McapIoError::NoDemonstration);
    }
    let single = chosen.len() == 1;
    Ok(chosen
        .into_iter()
        .map(|trajectory| ReadDemo {
            meta: if single { meta.clone() } else { None },
            trajectory,
        })
        .collect())
}

fn empty_trajectory() -> Trajectory {
    Trajectory {
        t: Vec::new(),
        position: Vec::new(),
        orientation: Vec::new(),
    }
}

/// The demonstration metadata record of a file written by the system, if any.
fn read_demo_metadata(bytes: &[u8]) -> Option<DemoMeta> {
    let summary = mcap::Summary::read(bytes).ok()??;
    summary
        .metadata_indexes
        .iter()
        .filter(|index| index.name == METADATA_DEMO)
        .find_map(|index| mcap::read::metadata(bytes, index).ok())
        .and_then(|m| parse_meta(&m.metadata))
}

/// Streams one vehicle's telemetry into an MCAP file: the status as sent (`/<id>/status`), the
/// vehicle and end-effector poses and the vehicle's frame transform for Foxglove's 3D panel, and the
/// video frames as `foxglove.CompressedImage`.
pub struct TelemetryWriter<W: Write + Seek> {
    writer: Writer<W>,
    channels: HashMap<&'static str, u16>,
    sequence: u32,
    /// The vehicle's frames, `<vehicle>/base_link` and `<vehicle>/camera`.
    base_link: String,
    camera: String,
}

impl<W: Write + Seek> TelemetryWriter<W> {
    pub fn new(out: W, vehicle: &str) -> Result<Self, McapIoError> {
        // LZ4, not the crate's default zstd: at a hundred vehicles compression was the recorder's
        // largest cost (zstd level 3: 8-14 % of the server's CPU samples in two profiles; level 1:
        // about 7 %). Foxglove and the MCAP libraries read both.
        let mut writer = WriteOptions::new()
            .profile("")
            .compression(Some(mcap::Compression::Lz4))
            .create(out)?;
        let none = BTreeMap::new();
        let mut channels = HashMap::new();
        let status = writer.add_schema(
            "udmp.VehicleStatus",
            "jsonschema",
            SCHEMA_VEHICLE_STATUS.as_bytes(),
        )?;
        let pose = writer.add_schema(
            "foxglove.PoseInFrame",
            "jsonschema",
            SCHEMA_POSE_IN_FRAME.as_bytes(),
        )?;
        let tf = writer.add_schema(
            "foxglove.FrameTransform",
            "jsonschema",
            SCHEMA_FRAME_TRANSFORM.as_bytes(),
        )?;
        let image = writer.add_schema(
            "foxglove.CompressedImage",
            "jsonschema",
            SCHEMA_COMPRESSED_IMAGE.as_bytes(),
        )?;
        for (key, schema, suffix) in [
            ("status", status, "status"),
            ("pose", pose, "pose"),
            ("ee", pose, "ee_pose"),
            ("tf", tf, "tf"),
            ("video", image, "video"),
        ] {
            let id = writer.add_channel(schema, &format!("/{vehicle}/{suffix}"), "json", &none)?;
            channels.insert(key, id);
        }
        Ok(Self {
            writer,
            channels,
            sequence: 0,
            base_link: format!("{vehicle}/base_link"),
            camera: format!("{vehicle}/camera"),
        })
    }

    fn put(&mut self, key: &str, ns: u64, data: &[u8]) -> Result<(), McapIoError> {
        let channel_id = self.channels[key];
        self.sequence = self.sequence.wrapping_add(1);
        let header = MessageHeader {
            channel_id,
            sequence: self.sequence,
            log_time: ns,
            publish_time: ns,
        };
        self.writer.write_to_known_channel(&header, data)?;
        Ok(())
    }

    /// Records one status; `raw` is the JSON exactly as received, `pose` and `ee` the vehicle's and
    /// the end effector's poses read from it, `ns` the receive time (Unix ns).
    pub fn status(
        &mut self,
        ns: u64,
        raw: &[u8],
        pose: &Pose,
        ee: &Pose,
    ) -> Result<(), McapIoError> {
        self.put("status", ns, raw)?;
        self.put(
            "pose",
            ns,
            &serde_json::to_vec(&pose_in_frame(ns, "world", pose))?,
        )?;
        self.put(
            "ee",
            ns,
            &serde_json::to_vec(&pose_in_frame(ns, "world", ee))?,
        )?;
        let tf = FrameTransform {
            child_frame_id: &self.base_link,
            parent_frame_id: "world",
            rotation: pose.orientation.into(),
            timestamp: timestamp(ns),
            translation: pose.position.into(),
        };
        self.put("tf", ns, &serde_json::to_vec(&tf)?)
    }

    /// Records one encoded video frame (`format` e.g. "png").
    pub fn video(&mut self, ns: u64, format: &str, data: &[u8]) -> Result<(), McapIoError> {
        use base64::Engine;
        let data = base64::engine::general_purpose::STANDARD.encode(data);
        let msg = CompressedImage {
            data: &data,
            format,
            frame_id: &self.camera,
            timestamp: timestamp(ns),
        };
        self.put("video", ns, &serde_json::to_vec(&msg)?)
    }

    /// Ends the current chunk and hands it to the file: what a crash can take is what came after.
    pub fn flush(&mut self) -> Result<(), McapIoError> {
        self.writer.flush()?;
        Ok(())
    }

    /// Writes the summary and footer; the file is complete after this.
    pub fn finish(mut self) -> Result<W, McapIoError> {
        self.writer.finish()?;
        Ok(self.writer.into_inner())
    }
}

/// A recording cut short by a crash (no summary, no footer, maybe half a chunk), rewritten as a
/// complete MCAP file of every message up to the last complete chunk. Returns the new file and how
/// many messages it holds.
pub fn repair_cut(bytes: &[u8]) -> Result<(Vec<u8>, usize), McapIoError> {
    if !bytes.starts_with(mcap::MAGIC) {
        return Err(McapError::BadMagic.into());
    }
    let stream =
        MessageStream::new_with_options(bytes, mcap::read::Options::IgnoreEndMagic.into())?;
    let mut w = WriteOptions::new()
        .profile("")
        .create(Cursor::new(Vec::new()))?;
    let mut kept = 0;
    // The first error is where the crash cut the file: what came before it is whole.
    for message in stream.map_while(Result::ok) {
        w.write(&message)?;
        kept += 1;
    }
    w.finish()?;
    Ok((w.into_inner().into_inner(), kept))
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::wire::protocol::Status;

    fn traj() -> Trajectory {
        Trajectory {
            t: vec![0.0, 0.01, 0.02, 0.1 + 0.2],
            position: vec![
                [0.5, 0.0, 0.1],
                [0.51, 0.001, 0.1],
                [0.52, 0.002, 0.099],
                [1.0 / 3.0, 2.0, -1e-9],
            ],
            orientation: vec![[1.0, 0.0, 0.0, 0.0]; 4],
        }
    }

    fn meta() -> DemoMeta {
        DemoMeta {
            id: "d-1".into(),
            name: "grip".into(),
            source: "upload".into(),
            created: "2026-01-01T00:00:00Z".into(),
            created_unix_ns: 1_767_225_600_000_000_000,
        }
    }

    #[test]
    fn demonstration_round_trips_through_mcap() {
        let bytes = demonstration_to_mcap(&meta(), &traj()).unwrap();
        let back = demonstrations_from_mcap(&bytes).unwrap();
        assert_eq!(back.len(), 1);
        assert_eq!(back[0].meta.as_ref(), Some(&meta()));
        let tr = &back[0].trajectory;
        assert_eq!(tr.len(), 4);
        for i in 0..4 {
            assert!((tr.t[i] - traj().t[i]).abs() < 1e-15);
            for k in 0..3 {
                assert!(
                    (tr.position[i][k] - traj().position[i][k]).abs()
                        <= 1e-15 * traj().position[i][k].abs().max(1.0)
                );
            }
        }
    }

    #[test]
    fn pose_in_frame_only_files_are_read_with_relative_time() {
        let mut w = WriteOptions::new().create(Cursor::new(Vec::new())).unwrap();
        let s = w
            .add_schema(
                "foxglove.PoseInFrame",
                "jsonschema",
                SCHEMA_POSE_IN_FRAME.as_bytes(),
            )
            .unwrap();
        let c = w.add_channel(s, "/ee", "json", &BTreeMap::new()).unwrap();
        for i in 0..3u64 {
            let ns = 5_000_000_000 + i * 20_000_000;
            let msg = pose_in_frame(
                ns,
                "base",
                &Pose::new([i as f64, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]),
            );
            let h = MessageHeader {
                channel_id: c,
                sequence: i as u32,
                log_time: ns,
                publish_time: ns,
            };
            w.write_to_known_channel(&h, &serde_json::to_vec(&msg).unwrap())
                .unwrap();
        }
        w.finish().unwrap();
        let bytes = w.into_inner().into_inner();
        let back = demonstrations_from_mcap(&bytes).unwrap();
        assert_eq!(back[0].trajectory.t.len(), 3);
        assert!((back[0].trajectory.t[2] - 0.04).abs() < 1e-9);
        assert_eq!(back[0].trajectory.position[2], [2.0, 0.0, 0.0]);
    }

    #[test]
    fn a_recording_cut_by_a_crash_is_completed_with_every_whole_chunk_before_the_cut() {
        let status: Status = serde_json::from_str(
            r#"{"v": 1, "vehicle": "rov-1", "t": 0.0, "mode": "hold",
                "pose": {"position": [1, 2, 95], "orientation": [1, 0, 0, 0]},
                "ee": {"position": [1, 2, 96], "orientation": [1, 0, 0, 0]}}"#,
        )
        .expect("status");
        let raw = serde_json::to_vec(&status).expect("json");
        let mut w = TelemetryWriter::new(Cursor::new(Vec::new()), "rov-1").expect("writer");
        // Video frames of 40 kB: several chunks.
        let frame = vec![7u8; 40_000];
        for i in 0..200u64 {
            w.status(i * 50_000_000, &raw, &status.pose, &status.ee)
                .expect("status");
            if i % 10 == 0 {
                w.video(i * 50_000_000, "png", &frame).expect("video");
            }
        }
        let whole = w.finish().expect("finish").into_inner();
        let all: Vec<_> = MessageStream::new(&whole)
            .expect("stream")
            .map(|m| m.expect("message"))
            .collect();
        // The crash: the file ends in the middle of its data.
        let cut = &whole[..whole.len() * 3 / 5];
        assert!(
            MessageStream::new(cut).is_err()
                || MessageStream::new(cut).expect("s").any(|m| m.is_err())
        );
        let (repaired, kept) = repair_cut(cut).expect("repaired");
        assert!(kept > 0 && kept < all.len(), "kept {kept} of {}", all.len());
        // A complete file now (summary, footer, end magic), holding the first `kept` messages.
        let back: Vec<_> = MessageStream::new(&repaired)
            .expect("complete")
            .map(|m| m.expect("message"))
            .collect();
        assert_eq!(back.len(), kept);
        for (a, b) in back.iter().zip(&all) {
            assert_eq!(
                (a.channel.topic.as_str(), a.log_time, &a.data),
                (b.channel.topic.as_str(), b.log_time, &b.data)
            );
        }
        assert!(mcap::Summary::read(&repaired).expect("summary").is_some());
        // Nothing readable at all is an error, not an empty file.
        assert!(repair_cut(&whole[..4]).is_err());
    }

    #[test]
    fn garbage_is_a_clear_error() {
        let err = demonstrations_from_mcap(b"definitely not an mcap file").unwrap_err();
        assert!(err.to_string().contains("not a readable MCAP"), "{err}");
    }
}
