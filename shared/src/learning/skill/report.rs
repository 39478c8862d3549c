//! The learn report ([`LearnReport`]), and how its reproduction errors are measured: a skill
//! reproduces each reference from the reference's own start (position and velocity) to its own goal
//! over its duration, compared sample by sample.

use super::{LearnParams, Method, RolloutSpec, Skill};
use crate::learning::demo::Trajectory;
use crate::math::{local_quadratic, rotation_error, rpy, wrap_angle, Vec3};
use crate::pose::Pose;
use serde::{Deserialize, Serialize};

/// Per-axis figures: metres for x, y, z; radians for roll, pitch, yaw.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Axes {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub roll: f64,
    pub pitch: f64,
    pub yaw: f64,
}

impl Axes {
    fn from_array(a: [f64; 6]) -> Self {
        Self {
            x: a[0],
            y: a[1],
            z: a[2],
            roll: a[3],
            pitch: a[4],
            yaw: a[5],
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct ErrorStats {
    pub rmse: Axes,
    pub max_error: Axes,
}

/// Wall-clock figures. `shared` reads no clock: the caller measures and fills them in.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Timings {
    pub total: f64,
}

/// The contracts' learn report, plus context.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LearnReport {
    pub method: Method,
    /// BIC-chosen K of the method's GMMs (UDMP: over [t, pose]; dmp: over (s, f(s))).
    pub k_position: usize,
    pub k_orientation: usize,
    pub bic_position: Vec<(usize, f64)>,
    pub bic_orientation: Vec<(usize, f64)>,
    /// K of the typical-trajectory GMMs (equal to `k_*` for UDMP; the shared reference for dmp).
    pub k_typical_position: usize,
    pub k_typical_orientation: usize,
    pub reproduction_vs_typical: ErrorStats,
    pub reproduction_vs_mean: ErrorStats,
    pub timings_ms: Timings,
    pub demonstrations: usize,
    pub samples: Vec<usize>,
    /// Mean demonstration duration = the skill's duration, seconds.
    pub duration_s: f64,
    /// Size of the skill's JSON, with and without the stored GMR band.
    pub skill_bytes: usize,
    pub skill_bytes_without_band: usize,
    pub params: LearnParams,
}

/// Half-width of the window that estimates the mean reference's start velocity: the mean of a few
/// noisy demonstrations is too rough for a two-sample difference.
pub(super) const START_VELOCITY_WINDOW_S: f64 = 0.1;

/// Start velocity of a sampled reference: local quadratic over the first `2 half + 1` samples
/// (orientation in the tangent space at the first sample, where the rotation-vector rate is omega).
pub(super) fn reference_start_velocity(r: &Trajectory, dt: f64, half: usize) -> [f64; 6] {
    let w = (2 * half + 1).min(r.len());
    let (_, dp, _) = local_quadratic(&r.position[..w], dt, half);
    let q0 = r.orientation[0];
    let rv: Vec<Vec3> = r.orientation[..w]
        .iter()
        .map(|q| rotation_error(q, &q0))
        .collect();
    let (_, dq, _) = local_quadratic(&rv, dt, half);
    [dp[0][0], dp[0][1], dp[0][2], dq[0][0], dq[0][1], dq[0][2]]
}

/// Errors of `traj` against `reference`, sample by sample over the reference.
fn compare(traj: &Trajectory, reference: &Trajectory) -> ErrorStats {
    let n = reference.len().min(traj.len());
    let mut sq = [0.0; 6];
    let mut mx = [0.0f64; 6];
    for i in 0..n {
        let a = rpy(&traj.orientation[i]);
        let b = rpy(&reference.orientation[i]);
        let e = [
            traj.position[i][0] - reference.position[i][0],
            traj.position[i][1] - reference.position[i][1],
            traj.position[i][2] - reference.position[i][2],
            wrap_angle(a[0] - b[0]),
            wrap_angle(a[1] - b[1]),
            wrap_angle(a[2] - b[2]),
        ];
        for k in 0..6 {
            sq[k] += e[k] * e[k];
            mx[k] = mx[k].max(e[k].abs());
        }
    }
    let rmse = sq.map(|s| (s / n.max(1) as f64).sqrt());
    ErrorStats {
        rmse: Axes::from_array(rmse),
        max_error: Axes::from_array(mx),
    }
}

pub(super) fn pose_at(tr: &Trajectory, i: usize) -> Pose {
    Pose {
        position: tr.position[i],
        orientation: tr.orientation[i],
    }
}

/// Reproduces `reference` with `skill`: from its start (position and velocity) to its goal over its
/// duration, sampled on its time base.
pub(super) fn reproduce(skill: &Skill, reference: &Trajectory, velocity: [f64; 6]) -> ErrorStats {
    let n = reference.len();
    let dt = reference.duration() / (n - 1) as f64;
    let spec = RolloutSpec {
        start: Some(pose_at(reference, 0)),
        goal: Some(pose_at(reference, n - 1)),
        start_velocity: Some(velocity),
        duration: Some(reference.duration()),
        dt,
    };
    compare(&skill.rollout(&spec), reference)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learning::skill::test_support::learned;

    #[test]
    fn the_report_serialises_with_the_contracts_keys() {
        let (_, r) = learned(Method::Udmp);
        let v: serde_json::Value = serde_json::to_value(r).unwrap();
        for key in [
            "method",
            "k_position",
            "k_orientation",
            "bic_position",
            "bic_orientation",
            "reproduction_vs_typical",
            "reproduction_vs_mean",
            "timings_ms",
        ] {
            assert!(v.get(key).is_some(), "{key}");
        }
        assert!(v["bic_position"][0][0].as_u64() == Some(1) && v["bic_position"][0][1].is_f64());
        assert!(v["reproduction_vs_mean"]["max_error"]["yaw"].is_f64());
        assert!(v["timings_ms"]["total"].is_f64());
    }
}
