//! What [`learn`](super::learn) can be told: [`LearnParams`], its presets, the [`Method`] and the
//! [`GmmState`] of the typical trajectory's GMMs.

use super::LearnError;
use crate::learning::dmp::{Gains, WeightFit};
use crate::learning::gmm::{EmOptions, Init};
use serde::{Deserialize, Serialize};

/// Learning method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// GMM-GMR typical trajectory, then extended DMP + quaternion DMP (the paper's method).
    Udmp,
    /// Forcing-term GMM-GMR of the paper's reference [12].
    Dmp,
}

impl Method {
    pub fn as_str(&self) -> &'static str {
        match self {
            Method::Udmp => "udmp",
            Method::Dmp => "dmp",
        }
    }
}

impl std::str::FromStr for Method {
    type Err = LearnError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "udmp" => Ok(Method::Udmp),
            "dmp" => Ok(Method::Dmp),
            other => Err(LearnError::Params(format!(
                "unknown method {other:?} (expected udmp or dmp)"
            ))),
        }
    }
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The state of every aligned sample that the typical trajectory's GMMs are fitted over. The paper
/// (section 3) fits `P(t, a)` with `a_{n,m}` "the position, orientation, velocity and acceleration"
/// of the aligned demonstrations; `Pose` keeps only the pose. GMR always conditions on `t`, and the
/// typical trajectory is the pose part of its conditional mean.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GmmState {
    /// `[t, x, y, z]` and `[t, r]` (D = 4 each).
    Pose,
    /// `[t, p, p']` and `[t, r, r']` (D = 7 each).
    PoseVelocity,
    /// `[t, p, p', p'']` and `[t, r, r', r'']` (D = 10 each).
    PoseVelocityAcceleration,
}

/// UDMP's k-means start counts time this many times as much as each pose axis (standardised;
/// [`EmOptions::kmeans_time_weight`]). With 1, the starting clusters follow single demonstrations
/// and EM stays near that layout, so the GMR leans towards whichever demonstrations its components
/// follow at each instant; weighted, they start as slices of time across the demonstrations,
/// which is also where scikit-learn's k-means start (in seconds and metres) puts them. Measured
/// over seeds 1-4 with 2-100 demonstrations (docs/learning.md, "Set size"): 3 brings UDMP within
/// the Python peer's GMR + 0.5 mm on all 72 set-axes (1 missed 3, 2 gave one 5 mm vs-typical
/// spike, 4 missed 1, 5 none) and closer to the plain mean at every set size.
pub const TYPICAL_KMEANS_TIME_WEIGHT: f64 = 3.0;

/// Everything `learn` can be told. `Default` is what reproduces best (see docs/learning.md);
/// [`LearnParams::table2`] is the paper's Table 2.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct LearnParams {
    pub method: Method,
    /// BIC sweeps try K = 1..=kmax.
    pub kmax: usize,
    /// Basis functions per DMP (UDMP).
    pub basis: usize,
    /// Gaussian basis overlap `psi_i(c_{i+1})`.
    pub basis_overlap: f64,
    pub weight_fit: WeightFit,
    /// Position DMP gains (alpha of eq. 10, K and D of eq. 12), in the phase time of the skill:
    /// `tau` is the skill's duration.
    pub position: Gains,
    /// Quaternion DMP gains (eq. 18).
    pub orientation: Gains,
    /// What each aligned sample contributes to the typical trajectory's GMMs (see [`GmmState`]).
    pub gmm_state: GmmState,
    /// UDMP: take each demonstration's start and end offset from the mean start and end out of its
    /// positions before the GMM ([`Aligned::endpoint_aligned`]; the mean is unchanged). Default on.
    ///
    /// [`Aligned::endpoint_aligned`]: crate::learning::align::Aligned::endpoint_aligned
    pub align_endpoints: bool,
    /// Half-width (seconds) of the local quadratic that differentiates the aligned demonstrations
    /// for the velocity and acceleration dimensions of [`GmmState`] (unused for `Pose`).
    pub derivative_smoothing_s: f64,
    /// Points per demonstration the GMMs are fitted on (the demonstrations are resampled to this),
    /// at most; see `gmm_max_points`.
    pub gmm_points: usize,
    /// At most this many GMM points over all demonstrations: with `n` demonstrations each gives
    /// `min(gmm_points, ceil(gmm_max_points / n))` ([`LearnParams::points_per_demo`]). EM's cost is
    /// linear in the points, so this bounds the learning time as demonstrations are added, while
    /// every demonstration still contributes (at its own staggered instants, so the union covers
    /// the time axis as densely as before) and BIC counts the points as the `gmm_points` per
    /// demonstration they stand for ([`LearnParams::bic_scale`]). Default 600: 100 per
    /// demonstration up to 6 demonstrations, 12 each for 50, 6 for 100 (docs/learning.md, "Set
    /// size").
    pub gmm_max_points: usize,
    /// Rate of the typical trajectory, the references and the DMP fit (Hz).
    pub rate_hz: f64,
    /// Samples of the stored GMR band (for plots).
    pub band_points: usize,
    /// Half-width (seconds) of a local quadratic that smooths the demonstrations before the baseline
    /// differentiates them (default 0.1 s). 0 = plain central differences of the aligned
    /// demonstrations, literally as in the paper's reference [12]; with 0.5 mm sensor noise at 100 Hz
    /// that makes the target forcing terms mostly noise, so the default gives the baseline a fair
    /// chance.
    pub baseline_smoothing_s: f64,
    pub em: EmOptions,
    /// EM runs pooled into each of the typical trajectory's GMMs: the BIC sweep picks K, then
    /// `em_runs - 1` more runs at that K from other k-means++ seeds join its model, each with weight
    /// `1 / em_runs` ([`pooled_runs`]). GMR of one run follows where that run's components happen to
    /// split the demonstrations; the pooled model averages that out (docs/learning.md). Default 8;
    /// 1 = the sweep's model alone.
    ///
    /// [`pooled_runs`]: crate::learning::gmm::pooled_runs
    pub em_runs: usize,
    /// The same for the baseline's forcing-term GMMs. Default 1: the paper's reference [12] as
    /// published (and its skill carries its GMM, so pooling multiplies the skill's size).
    pub baseline_em_runs: usize,
    /// Worker threads for the BIC sweeps (results do not depend on it).
    pub threads: usize,
}

impl Default for LearnParams {
    fn default() -> Self {
        Self {
            method: Method::Udmp,
            kmax: 20,
            basis: 50,
            basis_overlap: 0.5,
            weight_fit: WeightFit::LeastSquares,
            position: Gains::critical(4.6, 400.0),
            orientation: Gains::critical(4.6, 400.0),
            gmm_state: GmmState::Pose,
            align_endpoints: true,
            derivative_smoothing_s: 0.1,
            gmm_points: 100,
            gmm_max_points: 600,
            rate_hz: 100.0,
            band_points: 100,
            baseline_smoothing_s: 0.1,
            // tol 1e-4 relative is about scikit-learn's default (1e-3 per sample) at these sizes.
            em: EmOptions {
                max_iter: 200,
                tol: 1e-4,
                reg_covar: 1e-6,
                init: Init::KMeans { seed: 7 },
                kmeans_iter: 20,
                kmeans_time_weight: TYPICAL_KMEANS_TIME_WEIGHT,
            },
            em_runs: 8,
            baseline_em_runs: 1,
            threads: 2,
        }
    }
}

impl LearnParams {
    /// The paper's Table 2: position alpha 0.05, K 0.25; orientation alpha 1, K 900; N = 50; weights
    /// by LWR (eq. 15); critically damped.
    pub fn table2(method: Method) -> Self {
        Self {
            method,
            basis: 50,
            weight_fit: WeightFit::Lwr,
            position: Gains::critical(0.05, 0.25),
            orientation: Gains::critical(1.0, 900.0),
            ..Self::default()
        }
    }

    /// GMM points each of `demonstrations` demonstrations contributes: `gmm_points`, or fewer so
    /// that all of them together stay within `gmm_max_points` (at least one each).
    pub fn points_per_demo(&self, demonstrations: usize) -> usize {
        let budget = self.gmm_max_points.div_ceil(demonstrations.max(1));
        self.gmm_points.min(budget).max(1)
    }

    /// How many samples each GMM point of a set of `demonstrations` stands for, for BIC: the
    /// `gmm_points` per demonstration over [`LearnParams::points_per_demo`] (1 when not bounded).
    pub fn bic_scale(&self, demonstrations: usize) -> f64 {
        self.gmm_points as f64 / self.points_per_demo(demonstrations) as f64
    }

    pub(super) fn check(&self) -> Result<(), LearnError> {
        let bad = |m: &str| Err(LearnError::Params(m.to_string()));
        if self.kmax == 0 || self.kmax > 100 {
            return bad("kmax must be in 1..=100");
        }
        if !(1..=64).contains(&self.em_runs) || !(1..=64).contains(&self.baseline_em_runs) {
            return bad("em_runs and baseline_em_runs must be in 1..=64");
        }
        if self.basis == 0 || self.basis > 1000 {
            return bad("basis must be in 1..=1000");
        }
        for (name, g) in [
            ("position", &self.position),
            ("orientation", &self.orientation),
        ] {
            if !(g.alpha.is_finite()
                && g.alpha > 0.0
                && g.k.is_finite()
                && g.k > 0.0
                && g.d.is_finite()
                && g.d >= 0.0)
            {
                return Err(LearnError::Params(format!(
                    "{name} gains must be positive and finite"
                )));
            }
        }
        if !(self.basis_overlap > 0.0 && self.basis_overlap < 1.0) {
            return bad("basis_overlap must be in (0, 1)");
        }
        if self.gmm_points < 2
            || !(self.rate_hz.is_finite() && self.rate_hz > 0.0)
            || self.band_points < 2
        {
            return bad("gmm_points and band_points must be at least 2, rate_hz positive");
        }
        if self.gmm_max_points < 2 {
            return bad("gmm_max_points must be at least 2");
        }
        if !(self.baseline_smoothing_s.is_finite() && self.baseline_smoothing_s >= 0.0) {
            return bad("baseline_smoothing_s must be finite and non-negative");
        }
        if !(self.derivative_smoothing_s.is_finite() && self.derivative_smoothing_s >= 0.0) {
            return bad("derivative_smoothing_s must be finite and non-negative");
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learning::demo::{DemoError, DemonstrationSet};
    use crate::learning::skill::learn;
    use crate::learning::skill::test_support::demos;

    #[test]
    fn table2_preset_and_bad_parameters() {
        let p = LearnParams::table2(Method::Udmp);
        assert_eq!(p.position.alpha, 0.05);
        assert_eq!(p.position.k, 0.25);
        assert_eq!(p.orientation.k, 900.0);
        assert_eq!(p.weight_fit, WeightFit::Lwr);
        let bad = LearnParams {
            kmax: 0,
            ..LearnParams::default()
        };
        assert!(matches!(learn(demos(), &bad), Err(LearnError::Params(_))));
        let bad = LearnParams {
            derivative_smoothing_s: -0.1,
            ..LearnParams::default()
        };
        assert!(matches!(learn(demos(), &bad), Err(LearnError::Params(_))));
        let bad = LearnParams {
            em_runs: 0,
            ..LearnParams::default()
        };
        assert_eq!(
            learn(demos(), &bad).unwrap_err(),
            LearnError::Params("em_runs and baseline_em_runs must be in 1..=64".into())
        );
        assert_eq!(
            serde_json::to_string(&GmmState::PoseVelocityAcceleration).unwrap(),
            "\"pose_velocity_acceleration\""
        );
        let empty = DemonstrationSet {
            demonstrations: vec![],
        };
        assert_eq!(
            learn(&empty, &LearnParams::default()).unwrap_err(),
            LearnError::Demo(DemoError::Empty)
        );
    }

    #[test]
    fn the_gmm_points_are_bounded_over_all_demonstrations() {
        let p = LearnParams::default();
        assert_eq!(p.points_per_demo(2), 100);
        assert_eq!(p.points_per_demo(6), 100);
        assert_eq!(p.points_per_demo(7), 86);
        assert_eq!(p.points_per_demo(50), 12);
        assert_eq!(p.points_per_demo(100), 6);
        assert_eq!(p.points_per_demo(1000), 1);
        assert_eq!(p.bic_scale(6), 1.0);
        assert_eq!(p.bic_scale(50), 100.0 / 12.0);
        let bad = LearnParams {
            gmm_max_points: 1,
            ..LearnParams::default()
        };
        assert!(matches!(learn(demos(), &bad), Err(LearnError::Params(_))));
    }

    #[test]
    fn method_names_match_the_contract() {
        assert_eq!(serde_json::to_string(&Method::Udmp).unwrap(), "\"udmp\"");
        assert_eq!(serde_json::to_string(&Method::Dmp).unwrap(), "\"dmp\"");
        assert_eq!("dmp".parse::<Method>().unwrap(), Method::Dmp);
        assert!("foo".parse::<Method>().is_err());
    }
}
