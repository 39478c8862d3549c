//! The vehicle's physical state and the command it was running, on disk, so that a restart of the
//! vehicle's computer (this process) does not move the vehicle: the restarted agent continues the
//! simulated world where the vehicle was (holding station there, the arm where it was, the jaws as
//! they were) and reports the command it was running as failed, with the reason. A real vehicle
//! needs no file for its physics; it does need one to know what it was doing.
//!
//! One JSON document, replaced with temp, fsync, rename, fsync of the folder by a writer thread (the
//! control tick never waits for the disk): after a crash the file holds the old state or the new
//! one, never a torn one. Written every [`SAVE_PERIOD_S`] of vehicle time and whenever the running
//! command changes.

use crate::durable;
use crate::sim::PhysicalState;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::{mpsc, Arc, Mutex};
use thiserror::Error;

/// The version of the file's format.
pub const VERSION: u32 = 1;
/// How often the state is saved while nothing else changes (vehicle seconds).
pub const SAVE_PERIOD_S: f64 = 0.5;

/// What the file holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SavedVehicle {
    pub v: u32,
    /// Vehicle time of the save (s).
    pub t: f64,
    pub physical: PhysicalState,
    /// The command the vehicle was running (a skill), if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub running: Option<String>,
}

#[derive(Debug, Error)]
pub enum VehicleStateError {
    #[error("cannot read {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error(
        "{path} is not a saved vehicle state ({reason}); move it away to start the vehicle at the \
         scene's start pose"
    )]
    Corrupt { path: PathBuf, reason: String },
    #[error("cannot write {path}: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// The saved state, or `None` when there is none yet (the vehicle's first start).
pub fn load(path: &Path) -> Result<Option<SavedVehicle>, VehicleStateError> {
    let bytes = match std::fs::read(path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(source) => {
            return Err(VehicleStateError::Read {
                path: path.to_path_buf(),
                source,
            })
        }
    };
    let corrupt = |reason: String| VehicleStateError::Corrupt {
        path: path.to_path_buf(),
        reason,
    };
    let saved: SavedVehicle = serde_json::from_slice(&bytes).map_err(|e| corrupt(e.to_string()))?;
    if saved.v != VERSION {
        return Err(corrupt(format!(
            "format version {}, this agent reads {VERSION}",
            saved.v
        )));
    }
    Ok(Some(saved))
}

/// Replaces the saved state durably.
pub fn save(path: &Path, state: &SavedVehicle) -> Result<(), VehicleStateError> {
    let bytes = serde_json::to_vec(state).map_err(|e| VehicleStateError::Write {
        path: path.to_path_buf(),
        source: std::io::Error::other(e),
    })?;
    durable::replace(path, &bytes).map_err(|source| VehicleStateError::Write {
        path: path.to_path_buf(),
        source,
    })
}

/// Saves on its own thread; only the newest state handed over matters (each write replaces the
/// file). A failed write is kept and reported ([`StateWriter::failure`]); the vehicle goes on (a
/// restart would then resume from the last state that was written).
pub struct StateWriter {
    states: Option<mpsc::Sender<SavedVehicle>>,
    failure: Arc<Mutex<Option<String>>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl StateWriter {
    pub fn start(path: &Path) -> Result<Self, VehicleStateError> {
        let (states, rx) = mpsc::channel::<SavedVehicle>();
        let failure = Arc::new(Mutex::new(None));
        let (file, f) = (path.to_path_buf(), failure.clone());
        let thread = std::thread::Builder::new()
            .name("vehicle-state".into())
            .spawn(move || {
                while let Ok(first) = rx.recv() {
                    let newest = rx.try_iter().last().unwrap_or(first);
                    let result = save(&file, &newest);
                    if let Ok(mut slot) = f.lock() {
                        *slot = result.err().map(|e| e.to_string());
                    }
                }
            })
            .map_err(|source| VehicleStateError::Write {
                path: path.to_path_buf(),
                source,
            })?;
        Ok(Self {
            states: Some(states),
            failure,
            thread: Some(thread),
        })
    }

    /// Hands over the state to save; never waits for the disk.
    pub fn write(&self, state: SavedVehicle) {
        if let Some(tx) = &self.states {
            // The thread ends only when this writer is dropped.
            let _ = tx.send(state);
        }
    }

    /// Why the last write failed, while it does.
    pub fn failure(&self) -> Option<String> {
        self.failure.lock().ok().and_then(|f| f.clone())
    }
}

impl Drop for StateWriter {
    /// Waits for the last state handed over to be written.
    fn drop(&mut self) {
        self.states.take();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::pose::Pose;

    fn state(x: f64, running: Option<&str>) -> SavedVehicle {
        SavedVehicle {
            v: VERSION,
            t: 12.5,
            physical: PhysicalState {
                pose: Pose::new([x, -0.2, 95.0], [1.0, 0.0, 0.0, 0.0]),
                joints: [0.1, -0.4, 0.9, 0.0, 0.3, -0.1],
                gripper_opening: 0.25,
                gripper_closing: true,
            },
            running: running.map(str::to_string),
        }
    }

    #[test]
    fn the_state_survives_and_a_damaged_file_is_named() {
        let dir = durable::empty_test_dir("vehicle-state");
        let path = dir.join("rov-1.vehicle.json");
        assert!(load(&path).unwrap().is_none());
        {
            let writer = StateWriter::start(&path).unwrap();
            writer.write(state(1.0, None));
            writer.write(state(2.0, Some("cmd-7")));
        }
        assert_eq!(load(&path).unwrap(), Some(state(2.0, Some("cmd-7"))));
        assert!(!dir.join("rov-1.vehicle.json.tmp").exists());
        std::fs::write(&path, b"{\"v\": 1, \"t\": 3").unwrap();
        let err = load(&path).unwrap_err().to_string();
        assert!(
            err.contains("rov-1.vehicle.json") && err.contains("move it away"),
            "{err}"
        );
        let mut other = state(1.0, None);
        other.v = 2;
        std::fs::write(&path, serde_json::to_vec(&other).unwrap()).unwrap();
        let err = load(&path).unwrap_err().to_string();
        assert!(err.contains("format version 2"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_failed_write_is_reported() {
        let dir = durable::empty_test_dir("vehicle-state-missing");
        let writer = StateWriter::start(&dir.join("no-such-folder/rov-1.vehicle.json")).unwrap();
        writer.write(state(1.0, None));
        let t0 = std::time::Instant::now();
        while writer.failure().is_none() && t0.elapsed().as_secs() < 10 {
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        assert!(writer
            .failure()
            .is_some_and(|e| e.contains("no-such-folder")));
    }
}
