//! The intervention scenario: where the panel and the valve handle are, where the vehicle starts, and
//! at what depth. World frame is NED (x north, y east, z down, metres, origin at the sea surface).
//!
//! The default scenario is the seed's valve-gripping task at 95 m: the vehicle holds station facing
//! north in front of a vertical subsea panel; the valve handle is a vertical T-bar standing 0.1 m
//! off the panel face, within reach of the 1.6 m arm (about 1.1 m in front of the manipulator base).
//! The valve pose is the grasp pose: its x axis is the approach direction of the gripper (into the
//! panel) and the bar lies along its z axis, so the jaws (closing along tool y) close across it.

use crate::pose::Pose;
use serde::{Deserialize, Serialize};
use thiserror::Error;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scene {
    /// The valve handle the gripper must close on (world frame): the grasp pose.
    pub valve: Pose,
    /// The subsea panel the valve is mounted on (world frame; the panel's centre).
    pub panel: Pose,
    /// Where the vehicle holds station at start (world frame, body frame x forward, z down).
    pub vehicle_start: Pose,
    /// Nominal working depth in metres (the seed's experiment: 95 m).
    pub depth_m: f64,
    /// Panel extent along its own x (thickness), y (width) and z (height), metres.
    #[serde(default = "default_panel_size")]
    pub panel_size_m: [f64; 3],
    /// Radius and length of the handle bar (m).
    #[serde(default = "default_handle")]
    pub handle_radius_m: f64,
    #[serde(default = "default_handle_length")]
    pub handle_length_m: f64,
    /// Depth of the flat seabed (m).
    #[serde(default = "default_seabed")]
    pub seabed_depth_m: f64,
}

fn default_panel_size() -> [f64; 3] {
    [0.1, 2.0, 1.6]
}
fn default_handle() -> f64 {
    0.025
}
fn default_handle_length() -> f64 {
    0.2
}
fn default_seabed() -> f64 {
    97.0
}

#[derive(Debug, Error, PartialEq)]
pub enum SceneError {
    #[error("scene: {0} is not a valid pose (non-finite value or zero quaternion)")]
    InvalidPose(&'static str),
    #[error("scene: {0} must be a positive finite number")]
    NotPositive(&'static str),
    #[error("scene: the seabed ({seabed} m) must be deeper than the vehicle start ({start} m)")]
    SeabedAboveVehicle { seabed: f64, start: f64 },
}

/// Depth of the seed's experiment (m).
pub const DEFAULT_DEPTH_M: f64 = 95.0;

impl Scene {
    /// The default scenario at `depth` metres (the vehicle's start depth); everything else keeps its
    /// place relative to the vehicle.
    pub fn at_depth(depth: f64) -> Self {
        let d = depth - DEFAULT_DEPTH_M;
        Self {
            valve: Pose::new([2.30, 0.0, 95.65 + d], [1.0, 0.0, 0.0, 0.0]),
            panel: Pose::new([2.45, 0.0, 95.6 + d], [1.0, 0.0, 0.0, 0.0]),
            vehicle_start: Pose::new([0.0, 0.0, depth], [1.0, 0.0, 0.0, 0.0]),
            depth_m: depth,
            panel_size_m: default_panel_size(),
            handle_radius_m: default_handle(),
            handle_length_m: default_handle_length(),
            seabed_depth_m: default_seabed() + d,
        }
    }

    /// The same scenario with the valve moved (a new target for a skill).
    pub fn with_valve(mut self, valve: Pose) -> Self {
        self.valve = valve;
        self
    }

    pub fn validate(&self) -> Result<(), SceneError> {
        for (name, p) in [
            ("valve", &self.valve),
            ("panel", &self.panel),
            ("vehicle_start", &self.vehicle_start),
        ] {
            if !p.is_valid() {
                return Err(SceneError::InvalidPose(name));
            }
        }
        for (name, v) in [
            ("depth_m", self.depth_m),
            ("panel_size_m[0]", self.panel_size_m[0]),
            ("panel_size_m[1]", self.panel_size_m[1]),
            ("panel_size_m[2]", self.panel_size_m[2]),
            ("handle_radius_m", self.handle_radius_m),
            ("handle_length_m", self.handle_length_m),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(SceneError::NotPositive(name));
            }
        }
        if !(self.seabed_depth_m.is_finite()
            && self.seabed_depth_m > self.vehicle_start.position[2])
        {
            return Err(SceneError::SeabedAboveVehicle {
                seabed: self.seabed_depth_m,
                start: self.vehicle_start.position[2],
            });
        }
        Ok(())
    }
}

impl Default for Scene {
    fn default() -> Self {
        Self::at_depth(DEFAULT_DEPTH_M)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_scene_is_valid_and_moves_with_depth() {
        let s = Scene::default();
        s.validate().unwrap();
        let deep = Scene::at_depth(300.0);
        deep.validate().unwrap();
        assert!((deep.valve.position[2] - s.valve.position[2] - 205.0).abs() < 1e-9);
        let moved = s
            .clone()
            .with_valve(Pose::new([f64::NAN, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]));
        assert_eq!(moved.validate(), Err(SceneError::InvalidPose("valve")));
        // Scenes written before the geometry fields existed still load.
        let text = r#"{"valve": {"position": [1, 0, 95], "orientation": [1, 0, 0, 0]},
            "panel": {"position": [2, 0, 95], "orientation": [1, 0, 0, 0]},
            "vehicle_start": {"position": [0, 0, 95], "orientation": [1, 0, 0, 0]}, "depth_m": 95}"#;
        let old: Scene = serde_json::from_str(text).unwrap();
        assert_eq!(old.panel_size_m, [0.1, 2.0, 1.6]);
    }
}
