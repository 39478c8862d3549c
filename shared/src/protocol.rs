//! Wire messages. Every message carries the protocol version `v`; a message of an unknown version is
//! rejected with a clear error, never a panic. JSON on the wire.

use crate::pose::Pose;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// The protocol version this build speaks.
pub const PROTOCOL_VERSION: u32 = 1;

#[derive(Debug, Error)]
pub enum ProtocolError {
    #[error("malformed message: {0}")]
    Malformed(String),
    #[error("unsupported protocol version {found} (this build speaks {PROTOCOL_VERSION})")]
    UnsupportedVersion { found: u64 },
    #[error("message has no protocol version field `v`")]
    MissingVersion,
}

/// What the vehicle is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// Dynamic positioning holds the commanded pose; the arm holds its joints.
    StationKeeping,
    /// The operator flies vehicle and arm through the heteromorphic mapping (eq. 1-2).
    Teleoperation,
    /// A learned skill runs on board.
    Skill,
    /// Failsafe: hold station where the vehicle is, arm frozen, until the operator acts.
    Hold,
}

/// Gripper state as reported in status.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct GripperStatus {
    /// 0 = closed, 1 = fully open.
    pub opening: f64,
    /// True when the jaws are closed on the valve handle (grasp check).
    pub grasped: bool,
}

/// Vehicle status, published on `rov/<id>/status` (contracts: at least v, vehicle, t, mode, pose, ee).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Status {
    pub v: u32,
    pub vehicle: String,
    /// Simulation (vehicle) time in seconds.
    pub t: f64,
    pub mode: Mode,
    /// Vehicle body pose in the world frame (NED).
    pub pose: Pose,
    /// End-effector pose in the world frame.
    pub ee: Pose,
    /// End-effector pose in the manipulator base frame (the frame demonstrations are recorded in).
    #[serde(default)]
    pub ee_base: Pose,
    /// Body-frame velocity [u, v, w, p, q, r] (m/s, rad/s).
    #[serde(default)]
    pub velocity: [f64; 6],
    /// Depth of the vehicle origin, metres.
    #[serde(default)]
    pub depth_m: f64,
    /// Roll, pitch, yaw (rad), ZYX convention.
    #[serde(default)]
    pub rpy: [f64; 3],
    /// Manipulator joint angles (rad).
    #[serde(default)]
    pub joints: Vec<f64>,
    #[serde(default)]
    pub gripper: GripperStatus,
    /// Thrust of each thruster (N).
    #[serde(default)]
    pub thrust_n: Vec<f64>,
    /// Ocean current at the vehicle, world frame (m/s).
    #[serde(default)]
    pub current: [f64; 3],
    /// Active alerts in words (e.g. "link lost: holding station").
    #[serde(default)]
    pub alerts: Vec<String>,
    /// Status sequence number, increasing by one per message.
    #[serde(default)]
    pub seq: u64,
}

/// Reads the `v` field of a JSON message and rejects versions this build does not speak.
pub fn check_version(value: &serde_json::Value) -> Result<(), ProtocolError> {
    match value.get("v") {
        None => Err(ProtocolError::MissingVersion),
        Some(v) => match v.as_u64() {
            Some(found) if found == u64::from(PROTOCOL_VERSION) => Ok(()),
            Some(found) => Err(ProtocolError::UnsupportedVersion { found }),
            None => Err(ProtocolError::Malformed(format!("`v` is not a version number: {v}"))),
        },
    }
}

/// Decodes a versioned JSON message: the version is checked before the shape.
pub fn decode<T: serde::de::DeserializeOwned>(bytes: &[u8]) -> Result<T, ProtocolError> {
    let value: serde_json::Value =
        serde_json::from_slice(bytes).map_err(|e| ProtocolError::Malformed(e.to_string()))?;
    check_version(&value)?;
    serde_json::from_value(value).map_err(|e| ProtocolError::Malformed(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_version_is_a_clear_error() {
        let err = decode::<Status>(br#"{"v": 7, "vehicle": "x"}"#).unwrap_err();
        assert!(err.to_string().contains("unsupported protocol version 7"), "{err}");
        assert!(matches!(decode::<Status>(br#"{"vehicle": "x"}"#), Err(ProtocolError::MissingVersion)));
        assert!(matches!(decode::<Status>(b"not json"), Err(ProtocolError::Malformed(_))));
    }

    #[test]
    fn minimal_contract_status_decodes() {
        let text = r#"{"v": 1, "vehicle": "rov-9", "t": 1.5, "mode": "station_keeping",
            "pose": {"position": [0, 0, 95], "orientation": [1, 0, 0, 0]},
            "ee": {"position": [1, 0, 96], "orientation": [1, 0, 0, 0]}}"#;
        let s: Status = decode(text.as_bytes()).unwrap();
        assert_eq!(s.vehicle, "rov-9");
        assert_eq!(s.mode, Mode::StationKeeping);
    }
}
