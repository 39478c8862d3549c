//! Demonstrations and trajectories in the JSON shape of the contracts, with validation.
//!
//! A trajectory is `{"t": [...], "position": [[x, y, z], ...], "orientation": [[w, x, y, z], ...]}`,
//! in the manipulator base frame; a demonstration set is `{"demonstrations": [trajectory, ...]}`.

use serde::{Deserialize, Serialize};
use thiserror::Error;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trajectory {
    /// Seconds, strictly increasing.
    pub t: Vec<f64>,
    /// Metres.
    pub position: Vec<[f64; 3]>,
    /// Unit quaternions, scalar first.
    pub orientation: Vec<[f64; 4]>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DemonstrationSet {
    pub demonstrations: Vec<Trajectory>,
}

/// What is wrong with a demonstration or trajectory. Every message names the demonstration (by index,
/// from 0), the field and the sample, so a user can find the problem in the file.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum DemoError {
    #[error("malformed JSON: {0}")]
    Json(String),
    #[error("no demonstrations")]
    Empty,
    #[error("demonstration {demo}: fewer than two samples ({len})")]
    TooShort { demo: usize, len: usize },
    #[error("demonstration {demo}: lengths disagree (t {t}, position {position}, orientation {orientation})")]
    LengthMismatch {
        demo: usize,
        t: usize,
        position: usize,
        orientation: usize,
    },
    #[error("demonstration {demo}: {field}[{index}] is not finite")]
    NotFinite {
        demo: usize,
        field: &'static str,
        index: usize,
    },
    #[error("demonstration {demo}: orientation[{index}] is a zero quaternion")]
    ZeroQuaternion { demo: usize, index: usize },
    #[error("demonstration {demo}: t is not strictly increasing at sample {index}")]
    TimeNotIncreasing { demo: usize, index: usize },
}

impl Trajectory {
    pub fn len(&self) -> usize {
        self.t.len()
    }

    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// Duration from the first to the last sample, in seconds.
    pub fn duration(&self) -> f64 {
        match (self.t.first(), self.t.last()) {
            (Some(a), Some(b)) => b - a,
            _ => 0.0,
        }
    }

    /// Checks the contract's rules; `demo` is the index used in the error message.
    pub fn validate(&self, demo: usize) -> Result<(), DemoError> {
        let (t, position, orientation) =
            (self.t.len(), self.position.len(), self.orientation.len());
        if t != position || t != orientation {
            return Err(DemoError::LengthMismatch {
                demo,
                t,
                position,
                orientation,
            });
        }
        if t < 2 {
            return Err(DemoError::TooShort { demo, len: t });
        }
        for (index, v) in self.t.iter().enumerate() {
            if !v.is_finite() {
                return Err(DemoError::NotFinite {
                    demo,
                    field: "t",
                    index,
                });
            }
        }
        for (index, p) in self.position.iter().enumerate() {
            if p.iter().any(|v| !v.is_finite()) {
                return Err(DemoError::NotFinite {
                    demo,
                    field: "position",
                    index,
                });
            }
        }
        for (index, q) in self.orientation.iter().enumerate() {
            if q.iter().any(|v| !v.is_finite()) {
                return Err(DemoError::NotFinite {
                    demo,
                    field: "orientation",
                    index,
                });
            }
            let norm2: f64 = q.iter().map(|v| v * v).sum();
            if norm2 < 1e-12 {
                return Err(DemoError::ZeroQuaternion { demo, index });
            }
        }
        for index in 1..t {
            if self.t[index] <= self.t[index - 1] {
                return Err(DemoError::TimeNotIncreasing { demo, index });
            }
        }
        Ok(())
    }
}

/// The bundled example: six noisy valve-grip demonstrations (`examples/valve-grip-demos.json`), what
/// the server installs on first start and what tests and probes learn from.
pub const BUNDLED_JSON: &str = include_str!("../../../examples/valve-grip-demos.json");

impl DemonstrationSet {
    /// [`BUNDLED_JSON`], parsed and validated.
    pub fn bundled() -> Result<Self, DemoError> {
        Self::from_json(BUNDLED_JSON)
    }

    /// Parses and validates a demonstration set from JSON text.
    pub fn from_json(text: &str) -> Result<Self, DemoError> {
        let set: DemonstrationSet =
            serde_json::from_str(text).map_err(|e| DemoError::Json(e.to_string()))?;
        set.validate()?;
        Ok(set)
    }

    pub fn validate(&self) -> Result<(), DemoError> {
        if self.demonstrations.is_empty() {
            return Err(DemoError::Empty);
        }
        self.demonstrations
            .iter()
            .enumerate()
            .try_for_each(|(i, d)| d.validate(i))
    }
}
