//! An MCAP recording of one run, for Foxglove: poses as `foxglove.PoseInFrame` (JSON schema, JSON
//! messages), plus the gripper, the operator's hand, the link's byte counters, events in words, and
//! the run's record as metadata.

use super::operator::HandSample;
use super::report::RunRecord;
use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use serde_json::json;
use shared::pose::Pose;
use std::collections::BTreeMap;
use std::io::{Seek, Write};

/// The state of a run at one instant, as the harness samples it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TraceFrame {
    /// Simulated time (s).
    pub t: f64,
    /// Vehicle body pose, world frame.
    pub vehicle: Pose,
    /// End effector, world frame.
    pub ee: Pose,
    /// End effector, manipulator base frame.
    pub ee_base: Pose,
    /// The handle's grasp pose, world frame.
    pub target: Pose,
    pub gripper_opening: f64,
    pub grasped: bool,
    /// The operator's master device (teleoperation only).
    pub hand: Option<HandSample>,
    /// Bytes offered to the link so far, each direction.
    pub uplink_bytes: u64,
    pub downlink_bytes: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TraceEvent {
    pub t: f64,
    pub text: String,
}

/// Everything recorded of one run.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Trace {
    pub frames: Vec<TraceFrame>,
    pub events: Vec<TraceEvent>,
}

const POSE_IN_FRAME_SCHEMA: &str = r#"{"title":"foxglove.PoseInFrame","type":"object","properties":{
"timestamp":{"type":"object","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}}},
"frame_id":{"type":"string"},
"pose":{"type":"object","properties":{
 "position":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"}}},
 "orientation":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"},"w":{"type":"number"}}}}}}}"#;

const GRIPPER_SCHEMA: &str = r#"{"title":"udmp.Gripper","type":"object","properties":{"t":{"type":"number"},"opening":{"type":"number"},"grasped":{"type":"boolean"}}}"#;
const HAND_SCHEMA: &str = r#"{"title":"udmp.HandSample","type":"object","properties":{"t":{"type":"number"},"position":{"type":"array","items":{"type":"number"}},"orientation":{"type":"array","items":{"type":"number"}},"engaged":{"type":"boolean"},"gripper":{"type":"string"}}}"#;
const LINK_SCHEMA: &str = r#"{"title":"udmp.LinkBytes","type":"object","properties":{"t":{"type":"number"},"uplink_bytes":{"type":"integer"},"downlink_bytes":{"type":"integer"}}}"#;
const EVENT_SCHEMA: &str = r#"{"title":"udmp.Event","type":"object","properties":{"t":{"type":"number"},"text":{"type":"string"}}}"#;

fn nanos(t: f64) -> u64 {
    (t.max(0.0) * 1e9).round() as u64
}

/// A pose at `t` s as Foxglove's PoseInFrame JSON (the telemetry recorder's message).
fn pose_in_frame(t: f64, frame_id: &str, pose: &Pose) -> Result<serde_json::Value> {
    Ok(serde_json::to_value(crate::mcap_io::pose_in_frame(
        nanos(t),
        frame_id,
        pose,
    ))?)
}

/// Writes `trace` and the run's record as one MCAP file.
pub fn write_mcap<W: Write + Seek>(out: W, record: &RunRecord, trace: &Trace) -> Result<()> {
    let mut w = mcap::WriteOptions::new()
        .profile("")
        .library("udmp-rov occ-server experiment")
        .create(out)
        .context("starting the MCAP file")?;
    let none = BTreeMap::new();
    let pose_schema = w.add_schema(
        "foxglove.PoseInFrame",
        "jsonschema",
        POSE_IN_FRAME_SCHEMA.as_bytes(),
    )?;
    let gripper_schema = w.add_schema("udmp.Gripper", "jsonschema", GRIPPER_SCHEMA.as_bytes())?;
    let hand_schema = w.add_schema("udmp.HandSample", "jsonschema", HAND_SCHEMA.as_bytes())?;
    let link_schema = w.add_schema("udmp.LinkBytes", "jsonschema", LINK_SCHEMA.as_bytes())?;
    let event_schema = w.add_schema("udmp.Event", "jsonschema", EVENT_SCHEMA.as_bytes())?;
    let vehicle = w.add_channel(pose_schema, "/vehicle/pose", "json", &none)?;
    let ee = w.add_channel(pose_schema, "/arm/ee", "json", &none)?;
    let ee_base = w.add_channel(pose_schema, "/arm/ee_base", "json", &none)?;
    let target = w.add_channel(pose_schema, "/valve/grasp_pose", "json", &none)?;
    let gripper = w.add_channel(gripper_schema, "/arm/gripper", "json", &none)?;
    let hand = w.add_channel(hand_schema, "/operator/hand", "json", &none)?;
    let link = w.add_channel(link_schema, "/link/bytes", "json", &none)?;
    let events = w.add_channel(event_schema, "/events", "json", &none)?;
    let mut seq = 0u32;
    let mut put =
        |w: &mut mcap::Writer<W>, channel: u16, t: f64, value: serde_json::Value| -> Result<()> {
            seq += 1;
            let header = mcap::records::MessageHeader {
                channel_id: channel,
                sequence: seq,
                log_time: nanos(t),
                publish_time: nanos(t),
            };
            w.write_to_known_channel(&header, &serde_json::to_vec(&value)?)?;
            Ok(())
        };
    // Events interleave with frames in time order, as MCAP readers prefer.
    let mut ev = trace.events.iter().peekable();
    for f in &trace.frames {
        while let Some(e) = ev.next_if(|e| e.t <= f.t) {
            put(&mut w, events, e.t, json!({"t": e.t, "text": e.text}))?;
        }
        put(
            &mut w,
            vehicle,
            f.t,
            pose_in_frame(f.t, "world", &f.vehicle)?,
        )?;
        put(&mut w, ee, f.t, pose_in_frame(f.t, "world", &f.ee)?)?;
        put(
            &mut w,
            ee_base,
            f.t,
            pose_in_frame(f.t, "arm_base", &f.ee_base)?,
        )?;
        put(&mut w, target, f.t, pose_in_frame(f.t, "world", &f.target)?)?;
        put(
            &mut w,
            gripper,
            f.t,
            json!({"t": f.t, "opening": f.gripper_opening, "grasped": f.grasped}),
        )?;
        if let Some(h) = &f.hand {
            put(&mut w, hand, f.t, serde_json::to_value(h)?)?;
        }
        put(
            &mut w,
            link,
            f.t,
            json!({"t": f.t, "uplink_bytes": f.uplink_bytes, "downlink_bytes": f.downlink_bytes}),
        )?;
    }
    for e in ev {
        put(&mut w, events, e.t, json!({"t": e.t, "text": e.text}))?;
    }
    let mut metadata = BTreeMap::new();
    metadata.insert("record".to_string(), serde_json::to_string(record)?);
    w.write_metadata(&mcap::records::Metadata {
        name: "latency_experiment_run".into(),
        metadata,
    })?;
    w.finish().context("finishing the MCAP file")?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::super::report::{Condition, Mode, Upload};
    use super::*;

    #[test]
    fn mcap_reads_back_with_foxglove_poses_and_the_record() {
        let frames = (0..10)
            .map(|i| {
                let t = i as f64 * 0.1;
                TraceFrame {
                    t,
                    vehicle: Pose::new([0.0, 0.0, 95.0], [1.0, 0.0, 0.0, 0.0]),
                    ee: Pose::new([1.0 + t, 0.0, 95.5], [0.0, 1.0, 0.0, 0.0]),
                    ee_base: Pose::IDENTITY,
                    target: Pose::IDENTITY,
                    gripper_opening: 1.0,
                    grasped: false,
                    hand: None,
                    uplink_bytes: i,
                    downlink_bytes: 10 * i,
                }
            })
            .collect();
        let trace = Trace {
            frames,
            events: vec![TraceEvent {
                t: 0.25,
                text: "command acknowledged".into(),
            }],
        };
        let record = RunRecord {
            condition: Condition {
                mode: Mode::Skill,
                delay_s: 1.0,
                bandwidth_bps: 1e4,
                loss: 0.02,
                current: "strong".into(),
                upload: Some(Upload::BeforeTask),
            },
            seed: 3,
            success: true,
            completion_time_s: Some(0.9),
            final_position_error_m: 0.003,
            final_orientation_error_deg: 0.5,
            motion_end_position_error_m: Some(0.004),
            motion_end_orientation_error_deg: Some(0.6),
            operator_inputs: 1,
            operator_moves: 0,
            uplink_bytes: 9,
            downlink_bytes: 90,
            uplink_messages: 1,
            downlink_messages: 9,
            panel_contacts: 0,
            sim_time_s: 1.0,
            failure: None,
        };
        let mut buf = std::io::Cursor::new(Vec::new());
        write_mcap(&mut buf, &record, &trace).unwrap();
        let bytes = buf.into_inner();
        let mut topics = BTreeMap::<String, usize>::new();
        let mut last_time = 0;
        let mut ee_x = Vec::new();
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            let m = m.unwrap();
            assert!(m.log_time >= last_time, "time ordered");
            last_time = m.log_time;
            *topics.entry(m.channel.topic.clone()).or_default() += 1;
            if m.channel.topic == "/arm/ee" {
                let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
                assert_eq!(v["pose"]["orientation"]["x"], 1.0); // w x y z -> x y z w
                assert_eq!(v["frame_id"], "world");
                ee_x.push(v["pose"]["position"]["x"].as_f64().unwrap());
                assert_eq!(
                    m.channel.schema.as_ref().unwrap().name,
                    "foxglove.PoseInFrame"
                );
            }
        }
        assert_eq!(topics["/vehicle/pose"], 10);
        assert_eq!(topics["/events"], 1);
        assert!(!topics.contains_key("/operator/hand"));
        assert!((ee_x[9] - 1.9).abs() < 1e-12);
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        assert_eq!(summary.metadata_indexes.len(), 1);
    }
}
