//! The intervention scenario: where the panel and the valve handle are, where the vehicle starts, and
//! at what depth. World frame is NED (x north, y east, z down, metres, origin at the sea surface).

use crate::pose::Pose;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scene {
    /// The valve handle the gripper must close on (world frame).
    pub valve: Pose,
    /// The subsea panel the valve is mounted on (world frame; the panel's centre).
    pub panel: Pose,
    /// Where the vehicle holds station at start (world frame, body frame x forward, z down).
    pub vehicle_start: Pose,
    /// Nominal working depth in metres (the seed's experiment: 95 m).
    pub depth_m: f64,
}
