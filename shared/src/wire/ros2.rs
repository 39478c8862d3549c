//! The ROS 2 messages this system speaks through rmw_zenoh (docs/ecosystem.md): their types as
//! rmw_zenoh names them in key expressions and liveliness tokens, their RIHS01 type hashes (ROS 2
//! Jazzy), the CDR encoding of each (little-endian, with its 4-byte encapsulation header, as
//! rmw_zenoh publishes them), the QoS strings of liveliness tokens, and the attachment every
//! rmw_zenoh sample carries. The key expressions themselves are `keys::ros2`'s.
//!
//! The CDR itself is the `cdr` crate's (serde). Decoding is only done for what a ROS 2 vehicle
//! sends us (`geometry_msgs/msg/PoseStamped`); its one variable-length field is checked against the
//! input before `cdr` sees it, because `cdr` allocates a declared length before it reads it.

use crate::pose::Pose;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// The ROS 2 domain every key and token of ours is under (contracts: domain 0).
pub const DOMAIN: u32 = 0;

/// A ROS 2 message type as rmw_zenoh spells it and as ROS 2 Jazzy hashes it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RosType {
    /// `package/msg/Name`, as `ros2 topic list -t` shows it.
    pub name: &'static str,
    /// The DDS name rmw_zenoh puts in key expressions: `package::msg::dds_::Name_`.
    pub dds_name: &'static str,
    /// REP 2011's type hash of the type's description, as Jazzy's generated code carries it.
    pub hash: &'static str,
}

pub const POSE_STAMPED: RosType = RosType {
    name: "geometry_msgs/msg/PoseStamped",
    dds_name: "geometry_msgs::msg::dds_::PoseStamped_",
    hash: "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8",
};

pub const COMPRESSED_IMAGE: RosType = RosType {
    name: "sensor_msgs/msg/CompressedImage",
    dds_name: "sensor_msgs::msg::dds_::CompressedImage_",
    hash: "RIHS01_15640771531571185e2efc8a100baf923961a4d15d5569652e6cb6691e8e371a",
};

pub const JOINT_STATE: RosType = RosType {
    name: "sensor_msgs/msg/JointState",
    dds_name: "sensor_msgs::msg::dds_::JointState_",
    hash: "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e",
};

/// The frame of every pose we publish and expect (contracts): the world frame, north-east-down.
pub const WORLD_FRAME: &str = "world_ned";

/// A vehicle id as a ROS 2 name: `-` is not allowed in ROS names, `_` is (contracts).
pub fn ros_id(vehicle: &str) -> String {
    vehicle.replace('-', "_")
}

/// The QoS of every publisher of ours as its liveliness token encodes it (rmw_zenoh's
/// `qos_to_keyexpr`, a field equal to ROS 2's default profile left empty): the default profile,
/// reliable, volatile, keep last 10, which every subscriber's QoS accepts. Six fields separated by
/// `:`: reliability, durability, history`,`depth, deadline s`,`ns, lifespan s`,`ns, liveliness
/// kind`,`s`,`ns.
pub const QOS_DEFAULT: &str = "::,:,:,:,,";

/// `builtin_interfaces/msg/Time`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    /// A time in seconds since the Unix epoch (negative or non-finite: zero).
    pub fn from_secs(t: f64) -> Self {
        if !t.is_finite() || t < 0.0 {
            return Self { sec: 0, nanosec: 0 };
        }
        let sec = t.floor();
        let nanosec = ((t - sec) * 1e9).round().min(999_999_999.0) as u32;
        Self {
            sec: sec.min(f64::from(i32::MAX)) as i32,
            nanosec,
        }
    }

    pub fn as_secs(&self) -> f64 {
        f64::from(self.sec) + f64::from(self.nanosec) * 1e-9
    }
}

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

/// `geometry_msgs/msg/Point`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Point {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// `geometry_msgs/msg/Quaternion` (ROS order: x, y, z, w).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

/// `geometry_msgs/msg/Pose`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RosPose {
    pub position: Point,
    pub orientation: Quaternion,
}

impl From<&Pose> for RosPose {
    fn from(p: &Pose) -> Self {
        let [x, y, z] = p.position;
        let [w, qx, qy, qz] = p.orientation;
        Self {
            position: Point { x, y, z },
            orientation: Quaternion {
                x: qx,
                y: qy,
                z: qz,
                w,
            },
        }
    }
}

impl From<&RosPose> for Pose {
    fn from(p: &RosPose) -> Self {
        let o = &p.orientation;
        Pose::new(
            [p.position.x, p.position.y, p.position.z],
            [o.w, o.x, o.y, o.z],
        )
    }
}

/// `geometry_msgs/msg/PoseStamped`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseStamped {
    pub header: Header,
    pub pose: RosPose,
}

/// `sensor_msgs/msg/CompressedImage`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CompressedImage {
    pub header: Header,
    /// `png` or `jpeg`.
    pub format: String,
    pub data: Vec<u8>,
}

/// `sensor_msgs/msg/JointState`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JointState {
    pub header: Header,
    pub name: Vec<String>,
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
    pub effort: Vec<f64>,
}

/// Why a ROS 2 payload was refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum Ros2Error {
    #[error("CDR: {0}")]
    Cdr(String),
    #[error("not little- or big-endian plain CDR (encapsulation {0:02x?})")]
    Encapsulation([u8; 2]),
    #[error("{len}-byte payload is too short for a {what}")]
    Short { what: &'static str, len: usize },
    #[error("its frame_id claims {claimed} bytes where {left} are left")]
    FrameIdLength { claimed: u32, left: usize },
    #[error("not a finite pose with a unit quaternion")]
    BadPose,
    #[error("frame {0:?} is not {WORLD_FRAME}")]
    Frame(String),
}

/// Serialises a message as rmw_zenoh publishes it: CDR little-endian with its encapsulation.
pub fn encode<T: Serialize>(message: &T) -> Result<Vec<u8>, Ros2Error> {
    cdr::serialize::<_, _, cdr::CdrLe>(message, cdr::Infinite)
        .map_err(|e| Ros2Error::Cdr(e.to_string()))
}

/// Reads a `PoseStamped` a ROS 2 vehicle published: plain CDR of either byte order, its frame
/// `world_ned`, a finite position and a unit quaternion (within 1e-3).
pub fn decode_pose_stamped(payload: &[u8]) -> Result<PoseStamped, Ros2Error> {
    // Encapsulation (4) + stamp (8) + frame_id length (4) + at least its NUL, then 7 doubles.
    const FRAME_LEN_AT: usize = 4 + 8;
    let short = || Ros2Error::Short {
        what: POSE_STAMPED.name,
        len: payload.len(),
    };
    let head = payload.get(..FRAME_LEN_AT + 4).ok_or_else(short)?;
    let little = match [head[0], head[1]] {
        [0, 0] => false,
        [0, 1] => true,
        other => return Err(Ros2Error::Encapsulation(other)),
    };
    let len_bytes = [head[12], head[13], head[14], head[15]];
    let claimed = if little {
        u32::from_le_bytes(len_bytes)
    } else {
        u32::from_be_bytes(len_bytes)
    };
    let left = payload.len() - (FRAME_LEN_AT + 4);
    if claimed as usize > left {
        return Err(Ros2Error::FrameIdLength { claimed, left });
    }
    let msg: PoseStamped = cdr::deserialize(payload).map_err(|e| Ros2Error::Cdr(e.to_string()))?;
    if msg.header.frame_id != WORLD_FRAME {
        return Err(Ros2Error::Frame(msg.header.frame_id));
    }
    let pose = Pose::from(&msg.pose);
    let finite = pose
        .position
        .iter()
        .chain(&pose.orientation)
        .all(|c| c.is_finite());
    let norm = pose.orientation.iter().map(|c| c * c).sum::<f64>().sqrt();
    if !finite || (norm - 1.0).abs() > 1e-3 {
        return Err(Ros2Error::BadPose);
    }
    Ok(msg)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose_stamped(frame: &str) -> PoseStamped {
        PoseStamped {
            header: Header {
                stamp: Time {
                    sec: 7,
                    nanosec: 500,
                },
                frame_id: frame.into(),
            },
            pose: RosPose::from(&Pose::new([1.0, -2.0, 95.5], [0.0, 0.0, 0.0, 1.0])),
        }
    }

    #[test]
    fn a_pose_stamped_has_the_cdr_layout_of_the_standard() {
        let bytes = encode(&pose_stamped("world_ned")).unwrap();
        // Encapsulation CDR_LE, options 0.
        assert_eq!(&bytes[..4], &[0, 1, 0, 0]);
        // stamp: sec, nanosec.
        assert_eq!(&bytes[4..8], &7i32.to_le_bytes());
        assert_eq!(&bytes[8..12], &500u32.to_le_bytes());
        // frame_id: length with its NUL, the bytes, the NUL.
        assert_eq!(&bytes[12..16], &10u32.to_le_bytes());
        assert_eq!(&bytes[16..26], b"world_ned\0");
        // Padding to 8 (relative to the data after the encapsulation: 22 -> 24), then 7 doubles.
        assert_eq!(&bytes[26..28], &[0, 0]);
        assert_eq!(&bytes[28..36], &1.0f64.to_le_bytes());
        assert_eq!(bytes.len(), 28 + 7 * 8);
        // The quaternion is x, y, z, w: w last.
        assert_eq!(&bytes[bytes.len() - 8..], &0.0f64.to_le_bytes());
        assert_eq!(
            &bytes[bytes.len() - 16..bytes.len() - 8],
            &1.0f64.to_le_bytes()
        );
    }

    #[test]
    fn a_pose_stamped_reads_back_and_bad_ones_say_why() {
        let msg = pose_stamped("world_ned");
        let bytes = encode(&msg).unwrap();
        assert_eq!(decode_pose_stamped(&bytes).unwrap(), msg);
        let p = Pose::from(&msg.pose);
        assert_eq!(p.orientation, [0.0, 0.0, 0.0, 1.0]);
        assert_eq!(p.position, [1.0, -2.0, 95.5]);

        assert!(matches!(
            decode_pose_stamped(&bytes[..10]),
            Err(Ros2Error::Short { .. })
        ));
        let mut huge = bytes.clone();
        huge[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(matches!(
            decode_pose_stamped(&huge),
            Err(Ros2Error::FrameIdLength { .. })
        ));
        let mut xcdr2 = bytes.clone();
        xcdr2[1] = 7;
        assert_eq!(
            decode_pose_stamped(&xcdr2),
            Err(Ros2Error::Encapsulation([0, 7]))
        );
        assert!(matches!(
            decode_pose_stamped(&bytes[..bytes.len() - 4]),
            Err(Ros2Error::Cdr(_))
        ));
        let map = encode(&pose_stamped("map")).unwrap();
        assert_eq!(
            decode_pose_stamped(&map),
            Err(Ros2Error::Frame("map".into()))
        );
        let mut bad = msg;
        bad.pose.orientation.w = 2.0;
        assert_eq!(
            decode_pose_stamped(&encode(&bad).unwrap()),
            Err(Ros2Error::BadPose)
        );
    }

    #[test]
    fn ids_times_and_qos_follow_ros_and_rmw_zenoh() {
        assert_eq!(ros_id("rov-1"), "rov_1");
        let t = Time::from_secs(12.25);
        assert_eq!((t.sec, t.nanosec), (12, 250_000_000));
        assert!((t.as_secs() - 12.25).abs() < 1e-9);
        assert_eq!(Time::from_secs(f64::NAN), Time { sec: 0, nanosec: 0 });
        // Six fields separated by ':', history and deadline/lifespan pairs by ',', liveliness three.
        let parts: Vec<_> = QOS_DEFAULT.split(':').collect();
        assert_eq!(parts.len(), 6);
        assert!(parts[2..5].iter().all(|p| p.split(',').count() == 2));
        assert_eq!(parts[5].split(',').count(), 3);
        for t in [POSE_STAMPED, COMPRESSED_IMAGE, JOINT_STATE] {
            let (pkg, name) = t.name.split_once("/msg/").unwrap();
            assert_eq!(t.dds_name, format!("{pkg}::msg::dds_::{name}_"));
            assert_eq!(t.hash.len(), "RIHS01_".len() + 64);
        }
    }
}
