//! The commands of one control tick: vehicle, arm, gripper, and the master device sample.

use serde::{Deserialize, Serialize};
use shared::models::kinematics::Joints;
use shared::models::teleop::MasterSample;
use shared::pose::Pose;
use shared::wire::protocol::{GripperCommand, Mode};

/// What the vehicle does this tick.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VehicleCommand {
    /// Station keeping at a world pose.
    Hold(Pose),
    /// Station keeping where the vehicle is when this command starts (latched).
    HoldHere,
    /// Body-frame velocity (m/s) and yaw rate (rad/s); roll and pitch are held level.
    Velocity { linear: [f64; 3], yaw_rate: f64 },
    /// Open loop: this body wrench [X, Y, Z, K, M, N] (N, N m) through the thrust allocation.
    Wrench([f64; 6]),
    /// No thrust at all (the thrusters still spin down with their lag).
    ThrustersOff,
}

/// What the arm does this tick.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ArmCommand {
    /// Keep the current joint targets.
    Hold,
    /// Joint angle targets (rad), clamped to the limits.
    Joints(Joints),
    /// Tool pose target in the manipulator base frame (IK at the control rate).
    EndEffector(Pose),
    /// Tool pose target in the world frame, re-expressed in the moving base frame every tick.
    EndEffectorWorld(Pose),
}

/// The commands of one control tick. A skill executor or an operator link sets it every tick.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ControlInput {
    pub vehicle: VehicleCommand,
    pub arm: ArmCommand,
    /// Open or close the jaws; `None` keeps them going the way they were last sent.
    pub gripper: Option<GripperCommand>,
    /// Master device sample: when present and engaged, the teleop mapping (seed eq. 1-2) overrides
    /// the arm command (arm target) or the vehicle command (vehicle target).
    pub master: Option<MasterSample>,
    /// Reported in status.
    pub mode: Mode,
}

impl ControlInput {
    /// Hold the vehicle where it is, the arm where it is, the gripper as it is.
    pub fn station_keeping() -> Self {
        Self {
            vehicle: VehicleCommand::HoldHere,
            arm: ArmCommand::Hold,
            gripper: None,
            master: None,
            mode: Mode::StationKeeping,
        }
    }

    pub fn hold_at(pose: Pose) -> Self {
        Self {
            vehicle: VehicleCommand::Hold(pose),
            ..Self::station_keeping()
        }
    }
}

impl Default for ControlInput {
    fn default() -> Self {
        Self::station_keeping()
    }
}
