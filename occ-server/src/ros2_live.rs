//! ROS 2 on the ground network, through rmw_zenoh's conventions (docs/ecosystem.md): every vehicle's
//! pose, joint states and camera as ROS 2 topics, after the link's delay exactly as the console
//! sees them, so `ros2 topic list` / `ros2 topic echo` through rmw_zenoh connected to the ground
//! network (`--ground-listen`) see them. Publish only: nothing a ROS 2 node sends here reaches a
//! vehicle.
//!
//! Per vehicle, with `<ros_id>` its id with `-` written `_` (contracts):
//! - `/<ros_id>/pose` geometry_msgs/msg/PoseStamped (frame `world_ned`; the body pose);
//! - `/<ros_id>/joint_states` sensor_msgs/msg/JointState (`joint1`..`joint6`, rad);
//! - `/<ros_id>/camera/image/compressed` sensor_msgs/msg/CompressedImage (the vehicle's PNG).
//!
//! A ROS 2 vehicle that joined on the vehicle network (`/<name>/pose`) has its pose republished
//! here under its own name. Stamps are the OCC's wall clock when the message reached it (the
//! vehicles' clocks are simulation time).
//!
//! As rmw_zenoh does, the OCC is one ROS 2 node (`/occ_server`) with a liveliness token, each
//! topic a publisher with its own token (`@ros2_lv/0/<zid>/0/<n>/MP/...`, type hash and QoS), and
//! every sample carries the attachment rmw_zenoh reads: sequence number, source timestamp (ns)
//! and the publisher's GID, serialised with zenoh-ext. A vehicle's publishers and tokens go away
//! when it does. [`outgoing`] decides what to publish (pure); [`Ros2Live`] publishes it.

use crate::ground::{next_event, Ground, GroundEvent};
use crate::zenoh_net::{open_peer, ZenohError};
use sha2::{Digest, Sha256};
use shared::wire::keys::ros2 as ros2_keys;
use shared::wire::ros2::{
    encode, ros_id, CompressedImage, Header, JointState, PoseStamped, RosPose, RosType, Time,
    COMPRESSED_IMAGE, JOINT_STATE, POSE_STAMPED, WORLD_FRAME,
};
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use tokio::sync::broadcast;
use tokio::task::JoinHandle;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::Publisher;
use zenoh::qos::CongestionControl;
use zenoh::Session;

/// The node the OCC is on the ROS 2 graph.
pub const NODE: &str = "occ_server";
/// Its node id inside our session (rmw_zenoh numbers nodes and entities per context).
const NODE_ID: u32 = 0;

/// One message for one topic, encoded.
#[derive(Debug, Clone, PartialEq)]
pub struct Outgoing {
    /// The vehicle it is about (its publishers go when it does).
    pub vehicle: String,
    /// The ROS 2 topic name, `/<ros_id>/...`.
    pub topic: String,
    pub ty: RosType,
    /// CDR, with its encapsulation header.
    pub payload: Vec<u8>,
}

/// What a ground event becomes on ROS 2, stamped `stamp`: the messages of the topics `wanted`
/// (by name) admits; the others are not encoded at all.
pub fn outgoing(event: &GroundEvent, stamp: Time, wanted: impl Fn(&str) -> bool) -> Vec<Outgoing> {
    let header = || Header {
        stamp,
        frame_id: WORLD_FRAME.to_string(),
    };
    let mut out = Vec::new();
    let mut push = |vehicle: &str, suffix: &str, ty: RosType, encoded: &dyn Fn() -> _| {
        let topic = format!("/{}/{suffix}", ros_id(vehicle));
        if !wanted(&topic) {
            return;
        }
        match encoded() {
            Ok(payload) => out.push(Outgoing {
                vehicle: vehicle.to_string(),
                topic,
                ty,
                payload,
            }),
            Err(e) => tracing::warn!(vehicle, suffix, "ROS 2 message not encoded: {e}"),
        }
    };
    match event {
        GroundEvent::Status {
            vehicle, status, ..
        } => {
            let pose = || {
                encode(&PoseStamped {
                    header: header(),
                    pose: RosPose::from(&status.pose),
                })
            };
            push(vehicle, "pose", POSE_STAMPED, &pose);
            let joints = || {
                encode(&JointState {
                    header: Header {
                        stamp,
                        frame_id: String::new(),
                    },
                    name: (1..=status.joints.len())
                        .map(|i| format!("joint{i}"))
                        .collect(),
                    position: status.joints.clone(),
                    velocity: Vec::new(),
                    effort: Vec::new(),
                })
            };
            push(vehicle, "joint_states", JOINT_STATE, &joints);
        }
        GroundEvent::Ros2Pose { vehicle, pose, .. } => {
            let pose = || {
                encode(&PoseStamped {
                    header: header(),
                    pose: RosPose::from(pose),
                })
            };
            push(vehicle, "pose", POSE_STAMPED, &pose);
        }
        GroundEvent::Video {
            vehicle,
            format,
            data,
            ..
        } => {
            let image = || {
                encode(&CompressedImage {
                    header: Header {
                        stamp,
                        frame_id: format!("{}/camera", ros_id(vehicle)),
                    },
                    format: format.clone(),
                    data: data.as_ref().clone(),
                })
            };
            push(vehicle, "camera/image/compressed", COMPRESSED_IMAGE, &image);
        }
        _ => {}
    }
    out
}

/// The vehicles that an event says are gone (their topics are withdrawn).
fn gone(event: &GroundEvent) -> Option<&str> {
    match event {
        GroundEvent::Vehicle {
            vehicle,
            alive: false,
        } => Some(vehicle),
        _ => None,
    }
}

/// The 16-byte GID rmw_zenoh gives an entity: derived from its liveliness token (rmw_zenoh hashes
/// the token with XXH3-128; any stable 16 bytes unique per entity serve, and SHA-256 is at hand).
pub fn gid(token: &str) -> [u8; 16] {
    let digest = Sha256::digest(token.as_bytes());
    let mut gid = [0u8; 16];
    gid.copy_from_slice(&digest[..16]);
    gid
}

/// rmw_zenoh's attachment: sequence number, source timestamp (ns since the Unix epoch), GID, in
/// zenoh-ext's serialisation (as rmw_zenoh's `AttachmentData::serialize_to_zbytes`).
pub fn attachment(sequence: i64, timestamp_ns: i64, gid: &[u8; 16]) -> zenoh::bytes::ZBytes {
    let mut s = zenoh_ext::ZSerializer::new();
    s.serialize(sequence);
    s.serialize(timestamp_ns);
    s.serialize(gid);
    s.finish()
}

/// One topic's publisher, its token and its sequence.
struct TopicPublisher {
    vehicle: String,
    publisher: Publisher<'static>,
    /// Some subscriber on the ground network takes this topic; nothing is sent while none does (at
    /// a hundred vehicles, encoding and publishing for nobody was 5 % of the server's CPU samples).
    matching: Arc<AtomicBool>,
    _token: LivelinessToken,
    gid: [u8; 16],
    sequence: i64,
}

/// Why the ROS 2 side could not start.
#[derive(Debug, thiserror::Error)]
pub enum Ros2LiveError {
    #[error("ROS 2 on the ground network: {0}")]
    Zenoh(#[from] ZenohError),
    #[error("ROS 2 on the ground network: cannot declare the node's liveliness token: {0}")]
    Token(String),
}

/// The running publisher.
pub struct Ros2Live {
    task: JoinHandle<()>,
}

impl Ros2Live {
    /// Joins the ground network at `ground_endpoint` (the link emulator's ground side), declares
    /// the node and publishes the ground's events as they come.
    pub async fn start(ground_endpoint: &str, ground: &Ground) -> Result<Self, Ros2LiveError> {
        let session = open_peer(&[], &[ground_endpoint]).await?;
        let zid = session.zid().to_string();
        let node = session
            .liveliness()
            .declare_token(ros2_keys::node_token(&zid, NODE_ID, NODE))
            .await
            .map_err(|e| Ros2LiveError::Token(e.to_string()))?;
        let events = ground.subscribe();
        let task = tokio::spawn(publish_loop(session, zid, node, events));
        Ok(Self { task })
    }

    pub fn stop(self) {
        self.task.abort();
    }
}

async fn publish_loop(
    session: Session,
    zid: String,
    _node: LivelinessToken,
    mut events: broadcast::Receiver<GroundEvent>,
) {
    let mut topics: HashMap<String, TopicPublisher> = HashMap::new();
    let mut next_entity = NODE_ID + 1;
    loop {
        let Some(event) = next_event(&mut events, "ROS 2 publisher").await else {
            return;
        };
        if let Some(vehicle) = gone(&event) {
            topics.retain(|_, t| t.vehicle != vehicle);
            continue;
        }
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap_or_default();
        let stamp = Time::from_secs(now.as_secs_f64());
        let now_ns = i64::try_from(now.as_nanos()).unwrap_or(i64::MAX);
        // A topic declared and taken by nobody is not encoded; a new one is, to be declared.
        let wanted = |topic: &str| {
            topics
                .get(topic)
                .is_none_or(|t| t.matching.load(Ordering::Relaxed))
        };
        for msg in outgoing(&event, stamp, wanted) {
            if !topics.contains_key(&msg.topic) {
                match declare(&session, &zid, next_entity, &msg).await {
                    Ok(p) => {
                        next_entity += 1;
                        topics.insert(msg.topic.clone(), p);
                    }
                    Err(e) => {
                        tracing::warn!(topic = msg.topic, "ROS 2 publisher not declared: {e}");
                        continue;
                    }
                }
            }
            let Some(t) = topics.get_mut(&msg.topic) else {
                continue;
            };
            t.sequence += 1;
            let att = attachment(t.sequence, now_ns, &t.gid);
            if let Err(e) = t.publisher.put(msg.payload).attachment(att).await {
                tracing::debug!(topic = msg.topic, "ROS 2 sample not published: {e}");
            }
        }
    }
}

/// A publisher and its liveliness token for `msg`'s topic.
async fn declare(
    session: &Session,
    zid: &str,
    entity: u32,
    msg: &Outgoing,
) -> Result<TopicPublisher, zenoh::Error> {
    let token_key = ros2_keys::publisher_token(zid, NODE_ID, entity, NODE, &msg.topic, &msg.ty);
    let publisher = session
        .declare_publisher(ros2_keys::topic(&msg.topic, &msg.ty))
        // A slow ROS 2 subscriber never holds up the OCC: what it cannot take is dropped.
        .congestion_control(CongestionControl::Drop)
        .await?;
    let token = session.liveliness().declare_token(&token_key).await?;
    let matching = Arc::new(AtomicBool::new(
        publisher.matching_status().await?.matching(),
    ));
    let flag = matching.clone();
    publisher
        .matching_listener()
        .callback(move |status| flag.store(status.matching(), Ordering::Relaxed))
        .background()
        .await?;
    Ok(TopicPublisher {
        vehicle: msg.vehicle.clone(),
        publisher,
        matching,
        _token: token,
        gid: gid(&token_key),
        sequence: 0,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::pose::Pose;
    use shared::wire::protocol::Status;
    use std::sync::Arc;

    fn status_event(vehicle: &str) -> GroundEvent {
        let text = format!(
            r#"{{"v":1,"vehicle":"{vehicle}","t":1.0,"mode":"station_keeping",
                "pose":{{"position":[1,2,95],"orientation":[1,0,0,0]}},
                "ee":{{"position":[2,2,96],"orientation":[1,0,0,0]}},
                "joints":[0.1,0.2,0.3,0.4,0.5,0.6]}}"#
        );
        let status: Status = shared::wire::protocol::decode(text.as_bytes()).expect("a status");
        GroundEvent::Status {
            vehicle: vehicle.into(),
            status: Arc::new(status),
            raw: Arc::from(serde_json::value::RawValue::from_string(text).expect("JSON")),
            received_s: 1.0,
        }
    }

    #[test]
    fn a_status_becomes_pose_and_joint_states_under_the_ros_name() {
        let stamp = Time {
            sec: 10,
            nanosec: 5,
        };
        let out = outgoing(&status_event("rov-1"), stamp, |_| true);
        let topics: Vec<_> = out.iter().map(|o| (o.topic.as_str(), o.ty.name)).collect();
        // A topic nobody takes is left out (and not encoded).
        let only_pose = outgoing(&status_event("rov-1"), stamp, |t| t.ends_with("/pose"));
        assert_eq!(
            only_pose
                .iter()
                .map(|o| o.topic.as_str())
                .collect::<Vec<_>>(),
            ["/rov_1/pose"]
        );
        assert_eq!(
            topics,
            [
                ("/rov_1/pose", "geometry_msgs/msg/PoseStamped"),
                ("/rov_1/joint_states", "sensor_msgs/msg/JointState")
            ]
        );
        let pose = shared::wire::ros2::decode_pose_stamped(&out[0].payload).expect("decodes");
        assert_eq!(pose.header.stamp, stamp);
        assert_eq!(Pose::from(&pose.pose).position, [1.0, 2.0, 95.0]);
        let joints: JointState = cdr::deserialize(&out[1].payload).expect("decodes");
        assert_eq!(
            joints.name,
            ["joint1", "joint2", "joint3", "joint4", "joint5", "joint6"]
        );
        assert_eq!(joints.position, [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]);
        // Video: the frame as it came, its format said.
        let video = GroundEvent::Video {
            vehicle: "rov-1".into(),
            format: "png".into(),
            meta: None,
            data: Arc::new(vec![0x89, b'P', b'N', b'G']),
            received_s: 1.0,
        };
        let out = outgoing(&video, stamp, |_| true);
        assert_eq!(out[0].topic, "/rov_1/camera/image/compressed");
        let image: CompressedImage = cdr::deserialize(&out[0].payload).expect("decodes");
        assert_eq!((image.format.as_str(), image.data.len()), ("png", 4));
        // Alerts and commands are not ROS 2 topics.
        let alert = GroundEvent::Vehicle {
            vehicle: "rov-1".into(),
            alive: false,
        };
        assert!(outgoing(&alert, stamp, |_| true).is_empty());
        assert_eq!(gone(&alert), Some("rov-1"));
    }

    #[test]
    fn the_attachment_is_sequence_timestamp_and_gid_as_zenoh_ext_writes_them() {
        let gid = gid("@ros2_lv/0/ab/0/1/MP/%/%/occ_server/%rov_1%pose/t/h/::,:,:,:,,");
        let bytes = attachment(3, 1_700_000_000_000_000_000, &gid)
            .to_bytes()
            .into_owned();
        // Two little-endian i64, then the array with its length (16, one varint byte).
        assert_eq!(bytes.len(), 8 + 8 + 1 + 16);
        assert_eq!(&bytes[..8], &3i64.to_le_bytes());
        assert_eq!(&bytes[8..16], &1_700_000_000_000_000_000i64.to_le_bytes());
        assert_eq!(bytes[16], 16);
        assert_eq!(&bytes[17..], &gid);
        assert_ne!(gid, super::gid("another token"));
    }
}
