//! The status message of the vehicle.

use shared::wire::protocol::{Status, PROTOCOL_VERSION};

use super::{IkStatus, Simulation};

impl Simulation {
    /// Status as published on `rov/<id>/status`. `seq` is left 0: the publisher numbers messages.
    pub fn status(&self, vehicle_id: &str) -> Status {
        let mut alerts = Vec::new();
        if let Some(d) = &self.diverged {
            alerts.push(d.to_string());
        }
        if let IkStatus::NotConverged { position_error, .. } = self.ik_status {
            alerts.push(format!(
                "arm target out of reach (closest by {position_error:.3} m)"
            ));
        }
        if let Some(lost) = &self.gripper.lost {
            alerts.push(lost.clone());
        }
        if !self.panel_contacts().is_empty() {
            alerts.push("in contact with the panel".to_string());
        }
        let pose = self.vehicle_pose();
        let c = self.current();
        let v = self.body_velocity();
        Status {
            v: PROTOCOL_VERSION,
            vehicle: vehicle_id.to_string(),
            t: self.time(),
            mode: self.mode,
            pose,
            ee: self.ee_pose_world(),
            ee_base: self.ee_pose_base(),
            velocity: [v[0], v[1], v[2], v[3], v[4], v[5]],
            depth_m: pose.position[2],
            rpy: self.rpy(),
            joints: self.joints().to_vec(),
            gripper: self.gripper(),
            thrust_n: self.thrusts().to_vec(),
            current: [c.x, c.y, c.z],
            hold_position: self.hold_position(),
            alerts,
            seq: 0,
            commands: Vec::new(),
            command_gate: Default::default(),
            boot: 0,
            obeys: None,
        }
    }
}
