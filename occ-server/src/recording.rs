//! Demonstrations recorded from live teleoperation: between start and stop, every status of the
//! vehicle contributes one sample of its end-effector pose in the manipulator base frame (`ee_base`),
//! timed by the vehicle's own clock `t` (so link jitter does not distort the time axis).

use shared::learning::demo::Trajectory;
use shared::wire::protocol::Status;
use std::collections::HashMap;
use std::sync::Mutex;
use thiserror::Error;

#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum RecordingError {
    #[error("{vehicle} is already recording ({id})")]
    AlreadyRecording { vehicle: String, id: String },
    #[error("{0} is not recording")]
    NotRecording(String),
}

/// At most this many samples per recording (10 minutes at 50 Hz), so a forgotten recording cannot
/// grow without bound.
pub const MAX_SAMPLES: usize = 30_000;

pub struct Recording {
    pub id: String,
    pub name: String,
    pub trajectory: Trajectory,
    pub truncated: bool,
}

#[derive(Default)]
pub struct Recordings {
    active: Mutex<HashMap<String, Recording>>,
}

impl Recordings {
    pub fn start(&self, vehicle: &str, name: String) -> Result<String, RecordingError> {
        let mut map = self.active.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(r) = map.get(vehicle) {
            return Err(RecordingError::AlreadyRecording {
                vehicle: vehicle.to_string(),
                id: r.id.clone(),
            });
        }
        let id = crate::store::new_id("rec");
        let trajectory = Trajectory {
            t: Vec::new(),
            position: Vec::new(),
            orientation: Vec::new(),
        };
        map.insert(
            vehicle.to_string(),
            Recording {
                id: id.clone(),
                name,
                trajectory,
                truncated: false,
            },
        );
        Ok(id)
    }

    /// Adds one status to the vehicle's recording, if it is recording. Samples whose time does not
    /// advance (a duplicate or reordered status) are skipped, so the result is strictly increasing.
    pub fn on_status(&self, status: &Status) {
        let mut map = self.active.lock().unwrap_or_else(|p| p.into_inner());
        let Some(r) = map.get_mut(&status.vehicle) else {
            return;
        };
        if !status.t.is_finite() || !status.ee_base.is_valid() {
            return;
        }
        if r.trajectory.t.last().is_some_and(|last| status.t <= *last) {
            return;
        }
        if r.trajectory.len() >= MAX_SAMPLES {
            r.truncated = true;
            return;
        }
        r.trajectory.t.push(status.t);
        r.trajectory.position.push(status.ee_base.position);
        r.trajectory.orientation.push(status.ee_base.orientation);
    }

    pub fn is_recording(&self, vehicle: &str) -> bool {
        self.active
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .contains_key(vehicle)
    }

    /// Ends the recording; its time axis is shifted to start at zero.
    pub fn stop(&self, vehicle: &str) -> Result<Recording, RecordingError> {
        let mut map = self.active.lock().unwrap_or_else(|p| p.into_inner());
        let mut r = map
            .remove(vehicle)
            .ok_or_else(|| RecordingError::NotRecording(vehicle.to_string()))?;
        if let Some(t0) = r.trajectory.t.first().copied() {
            r.trajectory.t.iter_mut().for_each(|t| *t -= t0);
        }
        Ok(r)
    }
}
