//! The learn report ([`LearnReport`]), and how its reproduction errors are measured: a skill
//! reproduces each reference from the reference's own start (position and velocity) to its own goal
//! over its duration, compared sample by sample.

use super::{LearnParams, Method, RolloutSpec, Skill};
use crate::learning::demo::{DemonstrationSet, Trajectory};
#[cfg(doc)]
use crate::learning::outliers::outliers;
use crate::learning::outliers::Outlier;
use crate::math::{
    local_quadratic, median, norm3, qdot, qnormalize, rotation_error, rpy, sub3, wrap_angle, Quat,
    Vec3,
};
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
    /// What makes the set unfit to average, in words ([`set_warnings`]): fewer than two
    /// demonstrations, or demonstrations that end at clearly different goals. Empty when none;
    /// the skill is still learned (from the average), so read these before using it.
    #[serde(default)]
    pub warnings: Vec<String>,
    /// The demonstrations that depart from the others ([`outliers`]), over the set as given
    /// (left-out ones included, so the operator sees why they were left out).
    #[serde(default)]
    pub outliers: Vec<Outlier>,
    /// The demonstrations left out of learning (0-based indices into the set as given).
    #[serde(default)]
    pub excluded: Vec<usize>,
}

/// A demonstration whose final position is further than this from the median of the others'
/// final positions ends at a different goal. 2 cm: about the size of the valve handle the task
/// grips, and 20 times the spread of the goals of the generated sets (their sway fades to zero at
/// the grasp, leaving the 0.5 mm sensor noise), while the starts scatter by 4-8 cm; endpoint
/// alignment would blend such an offset into every demonstration and the skill would go to
/// neither goal.
pub const GOAL_POSITION_SPREAD_M: f64 = 0.02;

/// The same for the final orientation: 0.2 rad (11 degrees) from the normalised mean of the
/// others' final orientations (100 times the generated sets' 2 mrad noise).
pub const GOAL_ORIENTATION_SPREAD_RAD: f64 = 0.2;

/// The report's warnings for a set: fewer than two demonstrations, and every demonstration whose
/// final pose is further than [`GOAL_POSITION_SPREAD_M`] or [`GOAL_ORIENTATION_SPREAD_RAD`] from
/// the other demonstrations' (median of their final positions; normalised mean of their final
/// quaternions, sign-consistent), each naming the demonstration (index from 0) and the distance.
pub fn set_warnings(set: &DemonstrationSet) -> Vec<String> {
    let names: Vec<usize> = (0..set.demonstrations.len()).collect();
    named_set_warnings(set, &names)
}

/// [`set_warnings`] naming demonstration `i` of `set` as `names[i]` (its index in the set as given,
/// when some were left out).
pub(super) fn named_set_warnings(set: &DemonstrationSet, names: &[usize]) -> Vec<String> {
    let n = set.demonstrations.len();
    let mut out = Vec::new();
    if n < 2 {
        out.push(format!(
            "only {n} demonstration: the skill reproduces it as it is (there is no typical motion \
             to learn from fewer than two, and no spread to average out)"
        ));
        return out;
    }
    let ends: Vec<(Vec3, Quat)> = set
        .demonstrations
        .iter()
        .filter_map(|d| Some((*d.position.last()?, qnormalize(d.orientation.last()?)?)))
        .collect();
    if ends.len() != n {
        return out;
    }
    for (i, (p, q)) in ends.iter().enumerate() {
        let name = names.get(i).copied().unwrap_or(i);
        let others = || ends.iter().enumerate().filter(move |(j, _)| *j != i);
        let middle = [0, 1, 2].map(|a| {
            let mut v: Vec<f64> = others().map(|(_, (o, _))| o[a]).collect();
            median(&mut v)
        });
        let d = norm3(&sub3(p, &middle));
        if d > GOAL_POSITION_SPREAD_M {
            out.push(format!(
                "demonstration {name} ends {:.0} mm from where the other {} demonstrations end \
                 (median of their final positions; more than {:.0} mm apart is a different goal): the skill's goal \
                 is their average",
                d * 1e3,
                n - 1,
                GOAL_POSITION_SPREAD_M * 1e3
            ));
        }
        let mut sum = [0.0; 4];
        for (_, (_, o)) in others() {
            let sign = if qdot(o, q) < 0.0 { -1.0 } else { 1.0 };
            for a in 0..4 {
                sum[a] += sign * o[a];
            }
        }
        if let Some(mean) = qnormalize(&sum) {
            let angle = norm3(&rotation_error(&mean, q));
            if angle > GOAL_ORIENTATION_SPREAD_RAD {
                out.push(format!(
                    "demonstration {name} ends turned {:.2} rad ({:.0} degrees) from the other {} \
                     demonstrations' final orientation (more than {GOAL_ORIENTATION_SPREAD_RAD} rad is a \
                     different grasp): the skill's goal orientation is their average",
                    angle,
                    angle.to_degrees(),
                    n - 1
                ));
            }
        }
    }
    out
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

    #[test]
    fn sets_that_cannot_be_averaged_say_so() {
        use crate::learning::sample::{valve_grip_demos, SampleSpec};
        let spec = SampleSpec {
            rate_hz: 20.0,
            ..SampleSpec::default()
        };
        // The generated sets all end at one valve: no warning (their goals spread by ~1 mm).
        let set = valve_grip_demos(&spec);
        assert_eq!(set_warnings(&set), Vec::<String>::new());
        assert!(learned(Method::Udmp).1.warnings.is_empty());
        // One demonstration.
        let one = DemonstrationSet {
            demonstrations: set.demonstrations[..1].to_vec(),
        };
        let w = set_warnings(&one);
        assert_eq!(w.len(), 1);
        assert!(w[0].starts_with("only 1 demonstration"), "{w:?}");
        // Demonstration 4 ends 5 cm further along y (shifted over its last half), and 2 ends
        // turned 0.3 rad about z.
        let mut other = set.clone();
        let d = &mut other.demonstrations[4];
        let len = d.len();
        for (k, p) in d.position.iter_mut().enumerate() {
            p[1] += 0.05 * (2.0 * k as f64 / (len - 1) as f64 - 1.0).max(0.0);
        }
        let d = &mut other.demonstrations[2];
        let len = d.len();
        for (k, q) in d.orientation.iter_mut().enumerate() {
            let a = 0.3 * k as f64 / (len - 1) as f64;
            *q = crate::math::qmul(&crate::math::from_rpy(0.0, 0.0, a), q);
        }
        let w = set_warnings(&other);
        assert_eq!(w.len(), 2, "{w:#?}");
        assert!(
            w.iter().any(|m| m.starts_with("demonstration 4 ends 4")
                && m.contains(" mm from where the other 5 demonstrations end")),
            "{w:#?}"
        );
        assert!(
            w.iter()
                .any(|m| m.starts_with("demonstration 2 ends turned 0.30 rad")),
            "{w:#?}"
        );
        // And the report carries them.
        let (_, r) = crate::learning::skill::learn(&other, &LearnParams::default()).unwrap();
        assert_eq!(r.warnings, w);
        let v: serde_json::Value = serde_json::to_value(&r).unwrap();
        assert_eq!(v["warnings"].as_array().map(Vec::len), Some(2));
    }
}
