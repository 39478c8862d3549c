//! Skills: learning (UDMP and the `dmp` baseline), the report, the versioned JSON format, offline
//! rollouts and the on-board executor.
//!
//! What lives where (every public item is re-exported here, as `shared::learning::skill::X`):
//! - this file: [`Skill`], the learned skill, and its accessors;
//! - `params`: [`LearnParams`] and its presets, [`Method`], [`GmmState`];
//! - `error`: [`LearnError`];
//! - `learn`: [`learn`], [`learn_excluding`] (UDMP and the baseline of the paper's reference [12]);
//! - `typical`: the GMR typical trajectory of the demonstrations and its band ([`state_points`]);
//! - `encode`: the GMM encoding both methods use (BIC sweep, pooled EM runs);
//! - `report`: [`LearnReport`] and how its reproduction errors are measured;
//! - `compact`: the compact binary wire form ([`Skill::to_compact`], [`Skill::from_compact`]);
//! - `format`: the versioned `udmp-skill` JSON format ([`SKILL_FORMAT`], [`Skill::to_json`],
//!   [`Skill::from_json`]) and the stored parts;
//! - `rollout`: offline rollouts ([`Skill::rollout`], [`RolloutSpec`]);
//! - `executor`: the allocation-free per-tick [`SkillExecutor`].

mod compact;
mod encode;
mod error;
mod executor;
mod format;
mod learn;
mod params;
mod report;
mod rollout;
#[cfg(test)]
mod test_support;
mod typical;

pub use error::LearnError;
pub use executor::{ExecutorStep, SkillExecutor};
pub use format::{ForcingSpec, GmmSpec, GmrBand, PartSpec, SKILL_FORMAT, SKILL_VERSION};
pub use learn::{learn, learn_excluding};
pub use params::{GmmState, LearnParams, Method, TYPICAL_KMEANS_TIME_WEIGHT};
pub use report::{
    set_warnings, Axes, ErrorStats, LearnReport, Timings, GOAL_ORIENTATION_SPREAD_RAD,
    GOAL_POSITION_SPREAD_M,
};
pub use rollout::RolloutSpec;
pub use typical::{staggered_phase, staggered_state_points, state_points};

use crate::pose::Pose;
use serde::{Deserialize, Serialize};

/// A learned skill: everything the vehicle needs to execute it, and nothing else except the optional
/// GMR band for plots. Serialises to versioned JSON ([`Skill::to_json`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Skill {
    format: String,
    version: u32,
    method: Method,
    /// Nominal duration (the time constant tau of both DMPs), seconds.
    duration: f64,
    start: Pose,
    goal: Pose,
    /// The reference's velocity at the start: linear m/s then angular rad/s (base frame).
    start_velocity: [f64; 6],
    position: PartSpec,
    orientation: PartSpec,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    band: Option<GmrBand>,
}

impl Skill {
    pub fn method(&self) -> Method {
        self.method
    }

    pub fn start(&self) -> Pose {
        self.start
    }

    pub fn goal(&self) -> Pose {
        self.goal
    }

    pub fn duration(&self) -> f64 {
        self.duration
    }

    pub fn start_velocity(&self) -> [f64; 6] {
        self.start_velocity
    }

    pub fn band(&self) -> Option<&GmrBand> {
        self.band.as_ref()
    }

    /// The same skill without the GMR band: what has to cross the link to the vehicle.
    pub fn without_band(&self) -> Skill {
        Skill {
            band: None,
            ..self.clone()
        }
    }
}
