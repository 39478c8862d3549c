//! The gripper: jaw travel per tick and the geometric grasp check on the valve bar.

use nalgebra::Vector3;

use super::Simulation;
use shared::wire::protocol::GripperCommand;

/// Gripper jaw state: opening 0 (closed) ..= 1 (open).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Gripper {
    pub(super) opening: f64,
    pub(super) closing: bool,
    pub(super) grasped: bool,
}

/// Jaw stroke: full opening (m) and the time for a full stroke (s).
pub const JAW_MAX_OPENING_M: f64 = 0.12;
const JAW_STROKE_TIME_S: f64 = 2.0;
/// The bar must be this close to the tool centre point for the jaws to close on it (m).
pub const GRASP_CAPTURE_M: f64 = 0.03;

impl Simulation {
    pub(super) fn update_gripper(&mut self, cmd: Option<GripperCommand>, dt: f64) {
        match cmd {
            None => {}
            Some(GripperCommand::Open) => self.gripper.closing = false,
            Some(GripperCommand::Close) => self.gripper.closing = true,
        }
        let step = dt / JAW_STROKE_TIME_S;
        if self.gripper.closing {
            // The jaws stop on the bar when it is between them.
            let stop = if self.handle_between_jaws() {
                2.0 * self.scene.handle_radius_m / JAW_MAX_OPENING_M
            } else {
                0.0
            };
            self.gripper.opening = (self.gripper.opening - step).max(stop);
        } else {
            self.gripper.opening = (self.gripper.opening + step).min(1.0);
            self.gripper.grasped = false;
        }
    }

    pub(super) fn check_grasp(&mut self) {
        let on_bar = 2.0 * self.scene.handle_radius_m / JAW_MAX_OPENING_M;
        self.gripper.grasped = self.gripper.closing
            && self.handle_between_jaws()
            && (self.gripper.opening - on_bar).abs() < 1e-9;
    }

    /// True when the valve bar lies between the jaws: within the capture distance of the tool centre
    /// point, and across the jaws (the bar is not along the approach or the closing direction).
    pub fn handle_between_jaws(&self) -> bool {
        if !self.config.arm_enabled {
            return false;
        }
        let tool = self.ee_isometry_world();
        let valve = self.scene.valve.to_isometry();
        let bar_axis = valve.rotation * Vector3::z();
        let half = 0.5 * self.scene.handle_length_m;
        let c = valve.translation.vector;
        let p = tool.translation.vector;
        let s = (p - c).dot(&bar_axis).clamp(-half, half);
        let distance = (p - (c + bar_axis * s)).norm();
        let approach = tool.rotation * Vector3::x();
        let closing = tool.rotation * Vector3::y();
        distance <= GRASP_CAPTURE_M
            && approach.dot(&bar_axis).abs() < 0.5
            && closing.dot(&bar_axis).abs() < 0.5
    }
}
