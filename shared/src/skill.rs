//! Skills: learning (UDMP and the `dmp` baseline), the report, the versioned JSON format, offline
//! rollouts and the on-board executor.
//!
//! UDMP (the paper's method): align the demonstrations in time, fit one GMM over `[t, position]` and
//! one over `[t, orientation]` (BIC picks K), take the GMR typical trajectory, and learn it with the
//! extended position DMP and the quaternion DMP.
//!
//! Orientation encoding for the GMM: every quaternion `q` becomes the rotation vector
//! `r = 2 log(q * conj(g_ref))` in the tangent space at `g_ref`, the normalised mean of the
//! demonstrations' final orientations (they all end gripping the same valve, so `r` stays small and
//! far from the cut at 180 degrees). GMR's mean `r(t)` maps back with `q = exp(r / 2) * g_ref`, which
//! is a unit quaternion by construction; the band's orientation variance is the GMR variance of `r`
//! (rad^2 per axis).
//!
//! Baseline `dmp` (the paper's reference [12]): the target forcing term of every (time-aligned,
//! lightly smoothed) demonstration is computed with its own start and goal; all `(s, f(s))` pairs
//! are stacked, one GMM per part (position, orientation) is fitted over them (BIC again), and the
//! GMR `E[f | s]` is the forcing term. The transformation systems are the same as UDMP's.
//!
//! Both methods are reported against the same two references (the contracts' learn report): the GMR
//! typical trajectory and the plain mean of the aligned demonstrations, each reproduced from the
//! reference's own start (position and velocity) to its own goal over its duration.

use crate::align::{align, Aligned};
use crate::demo::{DemoError, DemonstrationSet, Trajectory};
use crate::dmp::{position_targets, Basis, Forcing, Gains, PositionDmp, PositionRun, WeightFit};
use crate::gmm::{bic_sweep, pooled_runs, BicSweep, EmOptions, Gmm, GmmError, Init};
use crate::gmr::Gmr;
use crate::math::{
    local_quadratic, norm3, qdot, qnormalize, rotate_by, rotation_error, rpy, wrap_angle, Quat, Vec3,
};
use crate::pose::Pose;
use crate::qdmp::{orientation_targets, OrientationDmp, OrientationRun};
use nalgebra::{SMatrix, SVector};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Name written into every skill file.
pub const SKILL_FORMAT: &str = "udmp-skill";
/// Version of the skill file format this build reads and writes.
pub const SKILL_VERSION: u32 = 1;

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
            other => Err(LearnError::Params(format!("unknown method {other:?} (expected udmp or dmp)"))),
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
    pub align_endpoints: bool,
    /// Half-width (seconds) of the local quadratic that differentiates the aligned demonstrations
    /// for the velocity and acceleration dimensions of [`GmmState`] (unused for `Pose`).
    pub derivative_smoothing_s: f64,
    /// Points per demonstration the GMMs are fitted on (the demonstrations are resampled to this).
    pub gmm_points: usize,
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
            rate_hz: 100.0,
            band_points: 100,
            baseline_smoothing_s: 0.1,
            // tol 1e-4 relative is about scikit-learn's default (1e-3 per sample) at these sizes.
            em: EmOptions { max_iter: 200, tol: 1e-4, reg_covar: 1e-6, init: Init::KMeans { seed: 7 }, kmeans_iter: 20 },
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

    fn check(&self) -> Result<(), LearnError> {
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
        for (name, g) in [("position", &self.position), ("orientation", &self.orientation)] {
            if !(g.alpha.is_finite() && g.alpha > 0.0 && g.k.is_finite() && g.k > 0.0 && g.d.is_finite() && g.d >= 0.0) {
                return Err(LearnError::Params(format!("{name} gains must be positive and finite")));
            }
        }
        if !(self.basis_overlap > 0.0 && self.basis_overlap < 1.0) {
            return bad("basis_overlap must be in (0, 1)");
        }
        if self.gmm_points < 2 || !(self.rate_hz.is_finite() && self.rate_hz > 0.0) || self.band_points < 2 {
            return bad("gmm_points and band_points must be at least 2, rate_hz positive");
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

#[derive(Debug, Clone, PartialEq, Error)]
pub enum LearnError {
    #[error("{0}")]
    Demo(#[from] DemoError),
    #[error("GMM fit failed: {0}")]
    Gmm(#[from] GmmError),
    #[error("bad parameters: {0}")]
    Params(String),
    #[error("malformed skill JSON: {0}")]
    Json(String),
    #[error("not a skill file: format {found:?} (expected {SKILL_FORMAT:?})")]
    Format { found: String },
    #[error("unsupported skill format version {found} (this build reads {SKILL_VERSION})")]
    Version { found: u32 },
    #[error("invalid skill: {0}")]
    Invalid(String),
}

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
        Self { x: a[0], y: a[1], z: a[2], roll: a[3], pitch: a[4], yaw: a[5] }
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

/// GMR typical trajectory of the demonstrations with its per-axis variance (the paper's Figures 6-7).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GmrBand {
    pub t: Vec<f64>,
    pub position_mean: Vec<[f64; 3]>,
    pub position_var: Vec<[f64; 3]>,
    /// Unit quaternions, scalar first.
    pub orientation_mean: Vec<[f64; 4]>,
    /// Variance of the rotation vector in the tangent space at the mean goal, rad^2 per axis.
    pub orientation_var: Vec<[f64; 3]>,
}

/// A GMM over 4 dimensions in plain arrays (the JSON shape of the baseline's forcing term).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GmmSpec {
    pub weights: Vec<f64>,
    pub means: Vec<[f64; 4]>,
    /// Row-major 4x4.
    pub covariances: Vec<[[f64; 4]; 4]>,
}

impl GmmSpec {
    fn from_gmm(g: &Gmm<4>) -> Self {
        Self {
            weights: g.weights.clone(),
            means: g.means.iter().map(|m| [m[0], m[1], m[2], m[3]]).collect(),
            covariances: g
                .covariances
                .iter()
                .map(|c| [0, 1, 2, 3].map(|i| [c[(i, 0)], c[(i, 1)], c[(i, 2)], c[(i, 3)]]))
                .collect(),
        }
    }

    fn to_gmm(&self) -> Gmm<4> {
        Gmm {
            weights: self.weights.clone(),
            means: self.means.iter().map(|m| SVector::<f64, 4>::from(*m)).collect(),
            covariances: self.covariances.iter().map(|c| SMatrix::<f64, 4, 4>::from_fn(|i, j| c[i][j])).collect(),
        }
    }
}

/// The forcing term as stored.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ForcingSpec {
    /// Basis functions (eq. 11): `n` Gaussians over the phase, overlap, how the weights were fitted.
    Basis { n: usize, overlap: f64, fit: WeightFit, weights: Vec<[f64; 3]> },
    /// GMR `E[f | s]` of a GMM over (s, f) (baseline).
    Gmr { gmm: GmmSpec },
}

/// One transformation system as stored.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PartSpec {
    pub gains: Gains,
    pub forcing: ForcingSpec,
}

impl PartSpec {
    fn forcing(&self) -> Forcing {
        match &self.forcing {
            ForcingSpec::Basis { n, overlap, weights, .. } => {
                Forcing::Basis { basis: Basis::new(*n, self.gains.alpha, *overlap), weights: weights.clone() }
            }
            ForcingSpec::Gmr { gmm } => {
                Forcing::Gmr { gmr: Gmr::new(&gmm.to_gmm()), gate: self.gains.phase(1.0, 1.0) }
            }
        }
    }

    fn validate(&self, name: &str) -> Result<(), LearnError> {
        let bad = |m: String| Err(LearnError::Invalid(format!("{name}: {m}")));
        let g = &self.gains;
        if !(g.alpha.is_finite() && g.alpha > 0.0 && g.k.is_finite() && g.k > 0.0 && g.d.is_finite() && g.d >= 0.0) {
            return bad("gains must be positive and finite".into());
        }
        match &self.forcing {
            ForcingSpec::Basis { n, overlap, weights, .. } => {
                if *n == 0 || weights.len() != *n {
                    return bad(format!("{} weights for {n} basis functions", weights.len()));
                }
                if !(*overlap > 0.0 && *overlap < 1.0) {
                    return bad("basis overlap must be in (0, 1)".into());
                }
                if weights.iter().flatten().any(|v| !v.is_finite()) {
                    return bad("weights must be finite".into());
                }
            }
            ForcingSpec::Gmr { gmm } => {
                let k = gmm.weights.len();
                if k == 0 || gmm.means.len() != k || gmm.covariances.len() != k {
                    return bad("GMM weights, means and covariances disagree in number".into());
                }
                let finite = gmm.weights.iter().chain(gmm.means.iter().flatten()).chain(gmm.covariances.iter().flatten().flatten());
                if finite.clone().any(|v| !v.is_finite()) {
                    return bad("GMM values must be finite".into());
                }
                if gmm.weights.iter().any(|w| *w < 0.0) || gmm.covariances.iter().any(|c| c[0][0] <= 0.0) {
                    return bad("GMM weights must be non-negative and phase variances positive".into());
                }
            }
        }
        Ok(())
    }
}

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

/// What a rollout should do. `Default`: the skill's own start (with its start velocity) and goal, its
/// own duration, 100 Hz.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RolloutSpec {
    /// Start pose; when given, the motion starts at rest unless `start_velocity` says otherwise.
    pub start: Option<Pose>,
    pub goal: Option<Pose>,
    /// Initial velocity, linear m/s then angular rad/s.
    pub start_velocity: Option<[f64; 6]>,
    /// Duration (temporal scaling: tau); the skill's own when `None`.
    pub duration: Option<f64>,
    pub dt: f64,
}

impl Default for RolloutSpec {
    fn default() -> Self {
        Self { start: None, goal: None, start_velocity: None, duration: None, dt: 0.01 }
    }
}

/// When a motion counts as settled at its goal.
const SETTLE_POSITION_M: f64 = 1e-4;
const SETTLE_SPEED_M_S: f64 = 1e-3;
const SETTLE_ANGLE_RAD: f64 = 1e-3;
const SETTLE_RATE_RAD_S: f64 = 1e-2;
/// A rollout that has not settled after this many durations stops anyway (for slow gain presets).
const MAX_DURATIONS: f64 = 20.0;

/// One tick of the executor.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ExecutorStep {
    /// Commanded end-effector pose in the manipulator base frame.
    pub pose: Pose,
    /// Linear m/s then angular rad/s, base frame.
    pub velocity: [f64; 6],
    /// Canonical phase s of the position DMP (1 at the start, -> 0).
    pub phase: f64,
    /// Past the nominal duration and settled at the current goal.
    pub done: bool,
}

/// The on-board, fixed-step executor of a skill: one [`SkillExecutor::step`] per control tick, with a
/// goal that may change every tick. Creating it allocates; stepping does not.
#[derive(Debug, Clone)]
pub struct SkillExecutor {
    pos: PositionRun,
    ori: OrientationRun,
    /// Whether both DMPs have the same basis functions and phase (the default UDMP skill): one
    /// evaluation of the activations then serves both forcing terms.
    shared_basis: bool,
    dt: f64,
    duration: f64,
    steps: u64,
    goal: Pose,
}

impl SkillExecutor {
    /// Advances one tick towards `goal` (base frame). An invalid goal (NaN, zero quaternion) is
    /// ignored and the previous goal kept, so one bad sample cannot derail the arm.
    pub fn step(&mut self, goal: &Pose) -> ExecutorStep {
        self.step_moving(goal, &[0.0; 3])
    }

    /// [`SkillExecutor::step`] towards a goal whose position moves at `goal_velocity` (m/s, base
    /// frame): a world target seen from a drifting base. The velocity is fed forward into the
    /// position DMP, which then follows a steadily moving goal without lag (plain
    /// [`SkillExecutor::step`] lags it by `(D / K) tau` times its speed: about 8 mm for a 10 s skill
    /// on a base drifting at 8 mm/s). "Done" then means settled relative to the moving goal. A
    /// non-finite velocity counts as zero.
    pub fn step_moving(&mut self, goal: &Pose, goal_velocity: &[f64; 3]) -> ExecutorStep {
        if goal.is_valid() {
            self.goal = *goal;
        }
        let gv = if goal_velocity.iter().all(|v| v.is_finite()) { *goal_velocity } else { [0.0; 3] };
        let gq = qnormalize(&self.goal.orientation).unwrap_or([1.0, 0.0, 0.0, 0.0]);
        match (self.shared_basis, self.pos.forcing(), self.ori.forcing()) {
            (true, Forcing::Basis { basis, weights: wp }, Forcing::Basis { weights: wo, .. }) => {
                let ph = self.pos.phases(self.dt);
                let (fpm, fom) = basis.forcing_pair(ph.sm, wp, wo);
                let (fp1, fo1) = basis.forcing_pair(ph.s1, wp, wo);
                self.pos.step_forced(&self.goal.position, &gv, self.dt, &ph, fpm, fp1);
                self.ori.step_forced(&gq, self.dt, &ph, fom, fo1);
            }
            _ => {
                self.pos.step_moving(&self.goal.position, &gv, self.dt);
                self.ori.step(&gq, self.dt);
            }
        }
        self.steps += 1;
        let x = self.pos.position();
        let v = self.pos.velocity();
        let q = self.ori.orientation();
        let w = self.ori.angular_velocity();
        let t = self.steps as f64 * self.dt;
        let done = t >= self.duration - 0.5 * self.dt
            && norm3(&crate::math::sub3(&self.goal.position, &x)) < SETTLE_POSITION_M
            && norm3(&crate::math::sub3(&v, &gv)) < SETTLE_SPEED_M_S
            && norm3(&rotation_error(&gq, &q)) < SETTLE_ANGLE_RAD
            && norm3(&w) < SETTLE_RATE_RAD_S;
        ExecutorStep {
            pose: Pose { position: x, orientation: q },
            velocity: [v[0], v[1], v[2], w[0], w[1], w[2]],
            phase: self.pos.phase(),
            done,
        }
    }

    /// Nominal duration of the motion (seconds).
    pub fn duration(&self) -> f64 {
        self.duration
    }

    /// Time since the start (ticks * dt).
    pub fn time(&self) -> f64 {
        self.steps as f64 * self.dt
    }

    pub fn dt(&self) -> f64 {
        self.dt
    }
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
        Skill { band: None, ..self.clone() }
    }

    /// Compact JSON with the format name and version.
    pub fn to_json(&self) -> String {
        // A Skill holds only finite numbers and strings, which always serialise.
        serde_json::to_string(self).unwrap_or_default()
    }

    /// Size of [`Skill::to_json`] in bytes.
    pub fn size_bytes(&self) -> usize {
        self.to_json().len()
    }

    /// Parses and validates a skill file. Numbers round-trip exactly, so a reloaded skill rolls out
    /// bit-identically.
    pub fn from_json(text: &str) -> Result<Skill, LearnError> {
        #[derive(Deserialize)]
        struct Header {
            format: Option<String>,
            version: Option<u32>,
        }
        let header: Header = serde_json::from_str(text).map_err(|e| LearnError::Json(e.to_string()))?;
        let format = header.format.unwrap_or_default();
        if format != SKILL_FORMAT {
            return Err(LearnError::Format { found: format });
        }
        match header.version {
            Some(SKILL_VERSION) => {}
            Some(found) => return Err(LearnError::Version { found }),
            None => return Err(LearnError::Invalid("missing version".into())),
        }
        let skill: Skill = serde_json::from_str(text).map_err(|e| LearnError::Json(e.to_string()))?;
        skill.validate()?;
        Ok(skill)
    }

    fn validate(&self) -> Result<(), LearnError> {
        if !(self.duration.is_finite() && self.duration > 0.0) {
            return Err(LearnError::Invalid("duration must be positive".into()));
        }
        if !self.start.is_valid() || !self.goal.is_valid() {
            return Err(LearnError::Invalid("start and goal must be finite poses with non-zero quaternions".into()));
        }
        if self.start_velocity.iter().any(|v| !v.is_finite()) {
            return Err(LearnError::Invalid("start velocity must be finite".into()));
        }
        self.position.validate("position")?;
        self.orientation.validate("orientation")
    }

    fn dmps(&self) -> (PositionDmp, OrientationDmp) {
        (
            PositionDmp { gains: self.position.gains, forcing: self.position.forcing() },
            OrientationDmp { gains: self.orientation.gains, forcing: self.orientation.forcing() },
        )
    }

    fn start_executor(&self, start: Pose, velocity: [f64; 6], goal: Pose, dt: f64, duration: f64) -> SkillExecutor {
        let (p, o) = self.dmps();
        let q0 = qnormalize(&start.orientation).unwrap_or([1.0, 0.0, 0.0, 0.0]);
        let shared_basis = p.gains.alpha == o.gains.alpha
            && matches!((&p.forcing, &o.forcing), (Forcing::Basis { basis: a, .. }, Forcing::Basis { basis: b, .. }) if a == b);
        SkillExecutor {
            pos: p.start(start.position, [velocity[0], velocity[1], velocity[2]], duration),
            ori: o.start(q0, [velocity[3], velocity[4], velocity[5]], duration),
            shared_basis,
            dt,
            duration,
            steps: 0,
            goal,
        }
    }

    /// The on-board executor: starts at rest at `start`, heads for `goal` (which each
    /// [`SkillExecutor::step`] may replace), over the skill's duration, one step every `dt` seconds.
    /// A non-positive or non-finite `dt` is replaced by 0.02 s (50 Hz); an invalid start or goal by
    /// the skill's own (use [`Skill::try_executor`] to get an error instead).
    pub fn executor(&self, start: Pose, goal: Pose, dt: f64) -> SkillExecutor {
        let dt = if dt.is_finite() && dt > 0.0 { dt } else { 0.02 };
        let start = if start.is_valid() { start } else { self.start };
        let goal = if goal.is_valid() { goal } else { self.goal };
        self.start_executor(start, [0.0; 6], goal, dt, self.duration)
    }

    /// [`Skill::executor`] that rejects bad arguments.
    pub fn try_executor(&self, start: Pose, goal: Pose, dt: f64) -> Result<SkillExecutor, LearnError> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(LearnError::Params(format!("dt must be positive, got {dt}")));
        }
        if !start.is_valid() || !goal.is_valid() {
            return Err(LearnError::Params("start and goal must be finite poses with non-zero quaternions".into()));
        }
        Ok(self.start_executor(start, [0.0; 6], goal, dt, self.duration))
    }

    /// An offline rollout: runs the duration, then on until settled at the goal (position within
    /// 0.1 mm, speed under 1 mm/s, orientation within 1 mrad), at most 20 durations.
    pub fn rollout(&self, spec: &RolloutSpec) -> Trajectory {
        let dt = if spec.dt.is_finite() && spec.dt > 0.0 { spec.dt } else { 0.01 };
        let duration = spec.duration.filter(|d| d.is_finite() && *d > 0.0).unwrap_or(self.duration);
        let (start, default_velocity) = match spec.start.filter(Pose::is_valid) {
            Some(s) => (s, [0.0; 6]),
            None => {
                // Temporal scaling slows the start velocity with the rest of the motion.
                let k = self.duration / duration;
                (self.start, self.start_velocity.map(|v| v * k))
            }
        };
        let velocity = spec.start_velocity.filter(|v| v.iter().all(|x| x.is_finite())).unwrap_or(default_velocity);
        let goal = spec.goal.filter(Pose::is_valid).unwrap_or(self.goal);
        let mut ex = self.start_executor(start, velocity, goal, dt, duration);
        let max_steps = ((MAX_DURATIONS * duration) / dt).ceil() as usize;
        let mut t = vec![0.0];
        let mut position = vec![start.position];
        let mut orientation = vec![qnormalize(&start.orientation).unwrap_or([1.0, 0.0, 0.0, 0.0])];
        for i in 1..=max_steps {
            let st = ex.step(&goal);
            t.push(i as f64 * dt);
            position.push(st.pose.position);
            orientation.push(st.pose.orientation);
            if st.done {
                break;
            }
        }
        Trajectory { t, position, orientation }
    }
}

// ---------------------------------------------------------------------------------------------
// Learning

struct Typical {
    k_p: usize,
    k_o: usize,
    curve_p: Vec<(usize, f64)>,
    curve_o: Vec<(usize, f64)>,
    g_ref: Quat,
    traj: Trajectory,
    band: GmrBand,
}

/// GMM rows `[t, v, v', v'']` of every demonstration's series `v` (as many derivative orders as
/// `D = 1 + 3 (orders + 1)` holds) at the sample indices `picks` of the time base `t` (step `dt`).
/// The values are the series' own samples; the derivatives come from a local quadratic over
/// `2 half + 1` samples (a Savitzky-Golay differentiator; `half` 1 = central differences).
pub fn state_points<const D: usize>(t: &[f64], series: &[Vec<Vec3>], picks: &[usize], dt: f64, half: usize) -> Vec<SVector<f64, D>> {
    let orders = (D - 1) / 3 - 1;
    let mut out = Vec::with_capacity(picks.len() * series.len());
    for v in series {
        let (_, d1, d2) = if orders > 0 { local_quadratic(v, dt, half) } else { (Vec::new(), Vec::new(), Vec::new()) };
        for &i in picks {
            let mut row = SVector::<f64, D>::zeros();
            row[0] = t[i];
            for a in 0..3 {
                row[1 + a] = v[i][a];
                if orders >= 1 {
                    row[4 + a] = d1[i][a];
                }
                if orders >= 2 {
                    row[7 + a] = d2[i][a];
                }
            }
            out.push(row);
        }
    }
    out
}

/// Normalised mean of the demonstrations' final orientations (sign-consistent after alignment).
fn mean_goal_orientation(al: &Aligned) -> Quat {
    let mut s = [0.0; 4];
    for d in &al.demos {
        if let Some(q) = d.orientation.last() {
            for a in 0..4 {
                s[a] += q[a];
            }
        }
    }
    qnormalize(&s).unwrap_or([1.0, 0.0, 0.0, 0.0])
}

/// A part's BIC sweep and the model its GMR uses: `runs` EM runs at the sweep's K, pooled
/// ([`pooled_runs`]; with one run, the sweep's own model).
struct Encoded<const D: usize> {
    sweep: BicSweep<D>,
    model: Gmm<D>,
}

fn encode<const D: usize>(data: &[SVector<f64, D>], params: &LearnParams, runs: usize) -> Result<Encoded<D>, LearnError> {
    let sweep = bic_sweep(data, params.kmax, &params.em, 1)?;
    let model = pooled_runs(data, sweep.best_k, &params.em, &sweep.best.gmm, runs)?;
    Ok(Encoded { sweep, model })
}

/// Encodes the position and the orientation data, on two threads when `params.threads` allows.
fn encode_both<const D: usize>(
    a: &[SVector<f64, D>],
    b: &[SVector<f64, D>],
    params: &LearnParams,
    runs: usize,
) -> Result<(Encoded<D>, Encoded<D>), LearnError> {
    if params.threads >= 2 {
        let (ra, rb) = std::thread::scope(|scope| {
            let hb = scope.spawn(|| encode(b, params, runs));
            let ra = encode(a, params, runs);
            let rb = hb.join().unwrap_or(Err(LearnError::Gmm(GmmError::NoData)));
            (ra, rb)
        });
        Ok((ra?, rb?))
    } else {
        Ok((encode(a, params, runs)?, encode(b, params, runs)?))
    }
}

/// The GMR typical trajectory (on `fine.t`) and its band, from GMMs over the state `params.gmm_state`.
///
/// `Pose` fits the `gmm_points` samples per demonstration of `coarse`. The derivative states fit the
/// same number of samples, evenly picked from `fine` (at `rate_hz`), with derivatives from a local
/// quadratic over +-`derivative_smoothing_s` there (enough samples to smooth the sensor noise); with
/// `derivative_smoothing_s` = 0 they take plain central differences on `coarse` instead (no
/// smoothing beyond the resampling's own).
fn typical(coarse: &Aligned, fine: &Aligned, params: &LearnParams) -> Result<Typical, LearnError> {
    let all = |al: &Aligned| (0..al.t.len()).collect::<Vec<usize>>();
    let (src, picks, half) = if params.gmm_state == GmmState::Pose || params.derivative_smoothing_s == 0.0 {
        (coarse, all(coarse), 1)
    } else {
        let half = ((params.derivative_smoothing_s * params.rate_hz).round() as usize).max(1);
        (fine, pick(fine.t.len(), params.gmm_points).collect(), half)
    };
    let g_ref = mean_goal_orientation(coarse);
    // Only the samples the GMMs see are endpoint-aligned; `fine` otherwise gives just the time base.
    let aligned;
    let src = if params.align_endpoints {
        aligned = src.endpoint_aligned();
        &aligned
    } else {
        src
    };
    let sampled = Sampled { al: src, picks: &picks, half, g_ref };
    match params.gmm_state {
        GmmState::Pose => typical_over::<4>(&sampled, &fine.t, params),
        GmmState::PoseVelocity => typical_over::<7>(&sampled, &fine.t, params),
        GmmState::PoseVelocityAcceleration => typical_over::<10>(&sampled, &fine.t, params),
    }
}

/// Where the typical trajectory's GMM samples come from: these sample indices of these aligned
/// demonstrations, differentiated over `2 half + 1` samples, orientations in the tangent space at
/// `g_ref`.
struct Sampled<'a> {
    al: &'a Aligned,
    picks: &'a [usize],
    half: usize,
    g_ref: Quat,
}

fn typical_over<const D: usize>(src: &Sampled, fine_t: &[f64], params: &LearnParams) -> Result<Typical, LearnError> {
    let (al, g_ref) = (src.al, src.g_ref);
    let positions: Vec<Vec<Vec3>> = al.demos.iter().map(|d| d.position.clone()).collect();
    let rotations: Vec<Vec<Vec3>> =
        al.demos.iter().map(|d| d.orientation.iter().map(|q| rotation_error(q, &g_ref)).collect()).collect();
    let pts_p = state_points::<D>(&al.t, &positions, src.picks, al.dt(), src.half);
    let pts_o = state_points::<D>(&al.t, &rotations, src.picks, al.dt(), src.half);
    let (enc_p, enc_o) = encode_both(&pts_p, &pts_o, params, params.em_runs)?;
    let gp = Gmr::new(&enc_p.model);
    let go = Gmr::new(&enc_o.model);
    let mut position = Vec::with_capacity(fine_t.len());
    let mut orientation = Vec::with_capacity(fine_t.len());
    for t in fine_t {
        let m = gp.mean(*t);
        position.push([m[1], m[2], m[3]]);
        let r = go.mean(*t);
        orientation.push(rotate_by(&[r[1], r[2], r[3]], &g_ref));
    }
    let duration = fine_t.last().copied().unwrap_or(0.0);
    let nb = params.band_points;
    let mut band = GmrBand {
        t: Vec::with_capacity(nb),
        position_mean: Vec::with_capacity(nb),
        position_var: Vec::with_capacity(nb),
        orientation_mean: Vec::with_capacity(nb),
        orientation_var: Vec::with_capacity(nb),
    };
    for j in 0..nb {
        let t = duration * j as f64 / (nb - 1) as f64;
        let (m, c) = gp.predict(t);
        let (r, rc) = go.predict(t);
        band.t.push(t);
        band.position_mean.push([m[1], m[2], m[3]]);
        band.position_var.push([c[(1, 1)], c[(2, 2)], c[(3, 3)]]);
        band.orientation_mean.push(rotate_by(&[r[1], r[2], r[3]], &g_ref));
        band.orientation_var.push([rc[(1, 1)], rc[(2, 2)], rc[(3, 3)]]);
    }
    Ok(Typical {
        k_p: enc_p.sweep.best_k,
        k_o: enc_o.sweep.best_k,
        curve_p: enc_p.sweep.curve,
        curve_o: enc_o.sweep.curve,
        g_ref,
        traj: Trajectory { t: fine_t.to_vec(), position, orientation },
        band,
    })
}

/// Evenly picks `m` of `n` indices (first and last included).
fn pick(n: usize, m: usize) -> impl Iterator<Item = usize> {
    let m = m.clamp(2, n.max(2));
    (0..m).map(move |j| if n <= 1 { 0 } else { (j * (n - 1) + (m - 1) / 2) / (m - 1) }.min(n.saturating_sub(1)))
}

/// Smooths orientations with a local quadratic in the tangent space at the last sample.
fn smooth_orientation(q: &[Quat], dt: f64, half: usize) -> Vec<Quat> {
    let Some(g) = q.last().copied() else { return Vec::new() };
    let r: Vec<Vec3> = q.iter().map(|qi| rotation_error(qi, &g)).collect();
    let (val, _, _) = local_quadratic(&r, dt, half);
    val.iter().map(|ri| rotate_by(ri, &g)).collect()
}

/// The baseline's forcing-term GMMs: stacked (s, f_d(s)) of every demonstration.
fn baseline_sweeps(fine: &Aligned, params: &LearnParams) -> Result<(Encoded<4>, Encoded<4>), LearnError> {
    let dt = fine.dt();
    let tau = fine.duration;
    let half = ((params.baseline_smoothing_s * params.rate_hz).round() as usize).max(1);
    let n = fine.t.len();
    let mut pts_p = Vec::new();
    let mut pts_o = Vec::new();
    for d in &fine.demos {
        let (tp, _) = position_targets(&d.position, dt, tau, &params.position, half);
        let qs = smooth_orientation(&d.orientation, dt, half);
        let (to, _) = orientation_targets(&qs, dt, tau, &params.orientation);
        for i in pick(n, params.gmm_points) {
            pts_p.push(SVector::<f64, 4>::new(tp.s[i], tp.f[i][0], tp.f[i][1], tp.f[i][2]));
            pts_o.push(SVector::<f64, 4>::new(to.s[i], to.f[i][0], to.f[i][1], to.f[i][2]));
        }
    }
    encode_both(&pts_p, &pts_o, params, params.baseline_em_runs)
}

/// Half-width of the window that estimates the mean reference's start velocity: the mean of a few
/// noisy demonstrations is too rough for a two-sample difference.
const START_VELOCITY_WINDOW_S: f64 = 0.1;

/// Start velocity of a sampled reference: local quadratic over the first `2 half + 1` samples
/// (orientation in the tangent space at the first sample, where the rotation-vector rate is omega).
fn reference_start_velocity(r: &Trajectory, dt: f64, half: usize) -> [f64; 6] {
    let w = (2 * half + 1).min(r.len());
    let (_, dp, _) = local_quadratic(&r.position[..w], dt, half);
    let q0 = r.orientation[0];
    let rv: Vec<Vec3> = r.orientation[..w].iter().map(|q| rotation_error(q, &q0)).collect();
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
    ErrorStats { rmse: Axes::from_array(rmse), max_error: Axes::from_array(mx) }
}

fn pose_at(tr: &Trajectory, i: usize) -> Pose {
    Pose { position: tr.position[i], orientation: tr.orientation[i] }
}

/// Reproduces `reference` with `skill`: from its start (position and velocity) to its goal over its
/// duration, sampled on its time base.
fn reproduce(skill: &Skill, reference: &Trajectory, velocity: [f64; 6]) -> ErrorStats {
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

/// Learns a skill from demonstrations. Pure: the caller times it and fills `timings_ms`.
pub fn learn(demos: &DemonstrationSet, params: &LearnParams) -> Result<(Skill, LearnReport), LearnError> {
    params.check()?;
    demos.validate()?;
    let mean_duration =
        demos.demonstrations.iter().map(Trajectory::duration).sum::<f64>() / demos.demonstrations.len() as f64;
    let n_fine = ((mean_duration * params.rate_hz).round() as usize + 1).max(3);
    let fine = align(demos, n_fine)?;
    let coarse = align(demos, params.gmm_points)?;
    let dt = fine.dt();
    let typ = typical(&coarse, &fine, params)?;
    let tau = fine.duration;
    let reference = &typ.traj;
    let n = reference.len();

    // Start velocity of the typical trajectory (it is smooth: central/one-sided differences).
    let (tp, v0) = position_targets(&reference.position, dt, tau, &params.position, 1);
    let (to, w0) = orientation_targets(&reference.orientation, dt, tau, &params.orientation);

    let (position, orientation, k_p, k_o, bic_p, bic_o) = match params.method {
        Method::Udmp => {
            let bp = Basis::new(params.basis, params.position.alpha, params.basis_overlap);
            let bo = Basis::new(params.basis, params.orientation.alpha, params.basis_overlap);
            let wp = bp.fit(&tp.s, &tp.f, params.weight_fit);
            let wo = bo.fit(&to.s, &to.f, params.weight_fit);
            (
                PartSpec {
                    gains: params.position,
                    forcing: ForcingSpec::Basis { n: params.basis, overlap: params.basis_overlap, fit: params.weight_fit, weights: wp },
                },
                PartSpec {
                    gains: params.orientation,
                    forcing: ForcingSpec::Basis { n: params.basis, overlap: params.basis_overlap, fit: params.weight_fit, weights: wo },
                },
                typ.k_p,
                typ.k_o,
                typ.curve_p.clone(),
                typ.curve_o.clone(),
            )
        }
        Method::Dmp => {
            let (sp, so) = baseline_sweeps(&fine, params)?;
            (
                PartSpec { gains: params.position, forcing: ForcingSpec::Gmr { gmm: GmmSpec::from_gmm(&sp.model) } },
                PartSpec { gains: params.orientation, forcing: ForcingSpec::Gmr { gmm: GmmSpec::from_gmm(&so.model) } },
                sp.sweep.best_k,
                so.sweep.best_k,
                sp.sweep.curve,
                so.sweep.curve,
            )
        }
    };
    let skill = Skill {
        format: SKILL_FORMAT.to_string(),
        version: SKILL_VERSION,
        method: params.method,
        duration: tau,
        start: pose_at(reference, 0),
        goal: pose_at(reference, n - 1),
        start_velocity: [v0[0], v0[1], v0[2], w0[0], w0[1], w0[2]],
        position,
        orientation,
        band: Some(typ.band),
    };
    let vs_typical = reproduce(&skill, reference, skill.start_velocity);
    let mean = fine.mean();
    let half = ((START_VELOCITY_WINDOW_S * params.rate_hz).round() as usize).max(1);
    let vs_mean = reproduce(&skill, &mean, reference_start_velocity(&mean, dt, half));
    debug_assert!(qdot(&typ.g_ref, &typ.g_ref) > 0.5);
    let report = LearnReport {
        method: params.method,
        k_position: k_p,
        k_orientation: k_o,
        bic_position: bic_p,
        bic_orientation: bic_o,
        k_typical_position: typ.k_p,
        k_typical_orientation: typ.k_o,
        reproduction_vs_typical: vs_typical,
        reproduction_vs_mean: vs_mean,
        timings_ms: Timings::default(),
        demonstrations: demos.demonstrations.len(),
        samples: demos.demonstrations.iter().map(Trajectory::len).collect(),
        duration_s: tau,
        skill_bytes: skill.size_bytes(),
        skill_bytes_without_band: skill.without_band().size_bytes(),
        params: params.clone(),
    };
    Ok((skill, report))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::{from_rpy, qmul};
    use crate::sample::{valve_grip_demos, SampleSpec};
    use std::sync::OnceLock;

    fn demos() -> &'static DemonstrationSet {
        static SET: OnceLock<DemonstrationSet> = OnceLock::new();
        SET.get_or_init(|| valve_grip_demos(&SampleSpec { rate_hz: 50.0, seed: 11, ..SampleSpec::default() }))
    }

    fn learned(method: Method) -> &'static (Skill, LearnReport) {
        static UDMP: OnceLock<(Skill, LearnReport)> = OnceLock::new();
        static DMP: OnceLock<(Skill, LearnReport)> = OnceLock::new();
        let cell = if method == Method::Udmp { &UDMP } else { &DMP };
        cell.get_or_init(|| learn(demos(), &LearnParams { method, ..LearnParams::default() }).unwrap())
    }

    fn dist(a: &Vec3, b: &Vec3) -> f64 {
        norm3(&crate::math::sub3(a, b))
    }

    #[test]
    fn udmp_reproduces_the_typical_trajectory_within_the_papers_table_3() {
        let (_, r) = learned(Method::Udmp);
        let e = r.reproduction_vs_typical.rmse;
        // Paper, Table 3 UDMP: x 1.6 mm, y 0.7, z 0.7; roll 3.0, pitch 5.7, yaw 7.2 mrad; and < 0.5 mm.
        assert!(e.x < 0.5e-3 && e.y < 0.5e-3 && e.z < 0.5e-3, "{e:?}");
        assert!(e.roll < 3.0e-3 && e.pitch < 5.7e-3 && e.yaw < 7.2e-3, "{e:?}");
        assert_eq!(r.bic_position.len(), 20);
        assert_eq!(r.bic_orientation.len(), 20);
        assert!(r.k_position >= 2 && r.k_orientation >= 2);
        assert_eq!(r.bic_position[r.k_position - 1].1, r.bic_position.iter().map(|b| b.1).fold(f64::INFINITY, f64::min));
    }

    /// Issue 2's goal "UDMP's reproduction_vs_mean RMSE is below the baseline's on every position
    /// axis", on the example file's set (seed 1 at 50 Hz) and three more. It failed with the GMR of
    /// one EM run (its components split the demonstrations differently along the trajectory:
    /// medians 2.12 / 1.50 / 1.64 mm off the mean over 21 sets, on all three axes below the
    /// baseline on 5); with 8 pooled runs (the default `em_runs`) it holds on 20 of 21 sets
    /// (docs/learning.md, "Pooled EM runs"; `fidelity_probe runs`).
    #[test]
    fn udmp_is_closer_to_the_mean_than_the_baseline_on_every_position_axis() {
        let mut failures = Vec::new();
        for seed in [1u64, 2, 3, 11] {
            let set = valve_grip_demos(&SampleSpec { rate_hz: 50.0, seed, ..SampleSpec::default() });
            let (_, u) = learn(&set, &LearnParams::default()).unwrap();
            let (_, b) = learn(&set, &LearnParams { method: Method::Dmp, ..LearnParams::default() }).unwrap();
            let (u, b) = (u.reproduction_vs_mean.rmse, b.reproduction_vs_mean.rmse);
            for (axis, ue, be) in [("x", u.x, b.x), ("y", u.y, b.y), ("z", u.z, b.z)] {
                if ue >= be {
                    failures.push(format!("seed {seed} {axis}: udmp {:.2} mm >= dmp {:.2} mm", ue * 1e3, be * 1e3));
                }
            }
        }
        assert!(failures.is_empty(), "{failures:?}");
    }

    #[test]
    fn state_points_hold_the_series_and_its_exact_derivatives() {
        // A quadratic in t: the local quadratic differentiates it exactly, at the ends too.
        let dt = 0.05;
        let t: Vec<f64> = (0..41).map(|i| i as f64 * dt).collect();
        let x = |t: f64| [0.5 + 0.2 * t - 0.03 * t * t, -0.1 * t, 0.3 + 0.01 * t * t];
        let v = |t: f64| [0.2 - 0.06 * t, -0.1, 0.02 * t];
        let a = [-0.06, 0.0, 0.02];
        let series = vec![t.iter().map(|ti| x(*ti)).collect::<Vec<Vec3>>(); 2];
        let picks = [0usize, 7, 20, 40];
        let p4 = state_points::<4>(&t, &series, &picks, dt, 3);
        let p10 = state_points::<10>(&t, &series, &picks, dt, 3);
        assert_eq!(p4.len(), 8);
        assert_eq!(p10.len(), 8);
        for (j, (r4, r10)) in p4.iter().zip(&p10).enumerate() {
            let ti = t[picks[j % 4]];
            assert_eq!(r4[0], ti);
            assert_eq!(r10[0], ti);
            for k in 0..3 {
                assert_eq!(r4[1 + k], x(ti)[k]);
                assert_eq!(r10[1 + k], x(ti)[k]);
                assert!((r10[4 + k] - v(ti)[k]).abs() < 1e-12, "velocity {k} at {ti}");
                assert!((r10[7 + k] - a[k]).abs() < 1e-10, "acceleration {k} at {ti}");
            }
        }
        let p7 = state_points::<7>(&t, &series, &picks, dt, 1);
        assert!((p7[2][4] - v(t[20])[0]).abs() < 1e-12);
    }

    #[test]
    fn a_velocity_state_gives_its_own_typical_reference_and_reproduces_it() {
        let p = LearnParams { gmm_state: GmmState::PoseVelocity, ..LearnParams::default() };
        let (skill, r) = learn(demos(), &p).unwrap();
        // The report's typical reference is the GMR of this [t, p, v] model: the skill starts at its
        // t = 0 mean, which is also the first sample of the band this model drew.
        let band = skill.band().unwrap();
        assert_eq!(band.position_mean[0], skill.start().position);
        assert_eq!(r.k_typical_position, r.k_position);
        assert_eq!(r.bic_position.len(), 20);
        let e = r.reproduction_vs_typical.rmse;
        assert!(e.x < 0.5e-3 && e.y < 0.5e-3 && e.z < 0.5e-3, "{e:?}");
        assert!(e.roll < 3.0e-3 && e.pitch < 5.7e-3 && e.yaw < 7.2e-3, "{e:?}");
        // It is a different model from the pose-only one (more parameters per component).
        let (_, pose) = learned(Method::Udmp);
        assert_ne!(r.bic_position, pose.bic_position);
    }

    #[test]
    fn baseline_learns_its_forcing_term_gmm_and_reaches_the_goal() {
        let (skill, r) = learned(Method::Dmp);
        assert_eq!(r.method, Method::Dmp);
        assert!(matches!(skill.position.forcing, ForcingSpec::Gmr { .. }));
        assert_eq!(r.bic_position.len(), 20);
        let tr = skill.rollout(&RolloutSpec::default());
        let last = tr.position[tr.len() - 1];
        assert!(dist(&last, &skill.goal().position) < 1e-4);
    }

    #[test]
    fn the_executor_shares_the_basis_and_still_steps_exactly_as_the_two_dmps_alone() {
        // A UDMP skill's position and orientation DMPs have the same basis and phase, so the
        // executor evaluates the activations once for both; the result must be bit for bit what
        // the two DMPs give when each is stepped on its own.
        let (skill, _) = learned(Method::Udmp);
        let (start, goal, dt) = (skill.start(), skill.goal(), 0.02);
        let mut ex = skill.executor(start, goal, dt);
        assert!(ex.shared_basis);
        let (p, o) = skill.dmps();
        let mut pos = p.start(start.position, [0.0; 3], skill.duration());
        let mut ori = o.start(start.orientation, [0.0; 3], skill.duration());
        // The executor steps towards the normalised goal quaternion.
        let gq = qnormalize(&goal.orientation).unwrap();
        for _ in 0..(skill.duration() / dt) as usize + 50 {
            let st = ex.step(&goal);
            pos.step(&goal.position, dt);
            ori.step(&gq, dt);
            assert_eq!(st.pose.position, pos.position());
            assert_eq!(st.pose.orientation, ori.orientation());
            assert_eq!(st.phase, pos.phase());
        }
        // The baseline's GMR forcing terms take the separate path.
        assert!(!learned(Method::Dmp).0.executor(start, goal, dt).shared_basis);
    }

    #[test]
    fn a_saved_skill_reloads_to_the_same_rollout() {
        for method in [Method::Udmp, Method::Dmp] {
            let (skill, _) = learned(method);
            let text = skill.to_json();
            assert!(text.contains("\"format\":\"udmp-skill\"") && text.contains("\"version\":1"));
            let back = Skill::from_json(&text).unwrap();
            assert_eq!(&back, skill);
            let spec = RolloutSpec { goal: Some(Pose::new([1.1, 0.1, 0.3], skill.goal().orientation)), ..RolloutSpec::default() };
            // Bit-identical, not merely close.
            assert_eq!(back.rollout(&spec), skill.rollout(&spec));
            let compact = Skill::from_json(&skill.without_band().to_json()).unwrap();
            assert!(compact.band().is_none());
            assert_eq!(compact.rollout(&spec), skill.rollout(&spec));
        }
    }

    #[test]
    fn bad_skill_files_are_rejected_with_a_reason() {
        let (skill, _) = learned(Method::Udmp);
        let text = skill.to_json();
        assert!(matches!(Skill::from_json("{"), Err(LearnError::Json(_))));
        let other = text.replace("\"udmp-skill\"", "\"something-else\"");
        assert!(matches!(Skill::from_json(&other), Err(LearnError::Format { .. })));
        let v2 = text.replace("\"version\":1", "\"version\":2");
        assert_eq!(Skill::from_json(&v2), Err(LearnError::Version { found: 2 }));
        let mut broken = skill.clone();
        if let ForcingSpec::Basis { weights, .. } = &mut broken.position.forcing {
            weights.pop();
        }
        assert!(matches!(Skill::from_json(&broken.to_json()), Err(LearnError::Invalid(_))));
    }

    #[test]
    fn rollouts_end_settled_at_new_goals_from_new_starts() {
        let (skill, _) = learned(Method::Udmp);
        let goal = Pose::new([1.25, -0.08, 0.38], qmul(&from_rpy(0.05, -0.1, 0.2), &skill.goal().orientation));
        let start = Pose::new([0.55, 0.05, 0.5], from_rpy(0.1, 0.3, -0.1));
        let tr = skill.rollout(&RolloutSpec { start: Some(start), goal: Some(goal), ..RolloutSpec::default() });
        assert_eq!(tr.position[0], start.position);
        let n = tr.len();
        assert!(tr.duration() >= skill.duration() - 0.011);
        assert!(dist(&tr.position[n - 1], &goal.position) < 1e-4);
        assert!(norm3(&rotation_error(&goal.orientation, &tr.orientation[n - 1])) < 1e-3);
        // The path stays in a sane region around start and goal (no blow-up, no mirroring).
        assert!(tr.position.iter().all(|p| p[0] > 0.2 && p[0] < 1.6));
    }

    #[test]
    fn temporal_scaling_keeps_the_reproduction_error_bounded() {
        let (skill, _) = learned(Method::Udmp);
        let base = skill.rollout(&RolloutSpec::default());
        let slow = skill.rollout(&RolloutSpec { duration: Some(2.0 * skill.duration()), ..RolloutSpec::default() });
        let n = (skill.duration() / 0.01).round() as usize;
        let mut worst_p: f64 = 0.0;
        let mut worst_q: f64 = 0.0;
        for i in 0..n {
            worst_p = worst_p.max(dist(&base.position[i], &slow.position[2 * i]));
            worst_q = worst_q.max(norm3(&rotation_error(&base.orientation[i], &slow.orientation[2 * i])));
        }
        assert!(worst_p < 1e-3, "position {worst_p}");
        assert!(worst_q < 2e-3, "orientation {worst_q}");
    }

    #[test]
    fn executor_tracks_a_goal_that_moves_every_tick() {
        let (skill, _) = learned(Method::Udmp);
        let dt = 0.02;
        let g0 = skill.goal();
        let mut ex = skill.executor(skill.start(), g0, dt);
        assert_eq!(ex.duration(), skill.duration());
        // The base drifts: the goal, re-expressed in the base frame, slides 5 cm and sways 1 cm.
        let goal_at = |t: f64| {
            let drift = (t / 8.0).min(1.0) * 0.05;
            let sway = 0.01 * (t * 1.3).sin() * (-(t / 5.0)).exp();
            let q = qmul(&from_rpy(0.0, 0.0, 0.03 * (t / 8.0).min(1.0)), &g0.orientation);
            Pose::new([g0.position[0] + drift, g0.position[1] - drift / 2.0 + sway, g0.position[2]], q)
        };
        let mut last = None;
        for i in 1..=((4.0 * skill.duration()) / dt) as usize {
            let g = goal_at(i as f64 * dt);
            let st = ex.step(&g);
            assert!(st.pose.position.iter().all(|v| v.is_finite()));
            assert!(st.phase > 0.0 && st.phase <= 1.0);
            last = Some((st, g));
        }
        let (st, g) = last.unwrap();
        assert!(dist(&st.pose.position, &g.position) < 1e-4, "{:?} vs {:?}", st.pose.position, g.position);
        assert!(norm3(&rotation_error(&g.orientation, &st.pose.orientation)) < 2e-3);
        // And a goal that jumps once, then holds: done, at the goal.
        let mut ex = skill.executor(skill.start(), g0, dt);
        let g2 = Pose::new([g0.position[0] - 0.1, g0.position[1] + 0.05, g0.position[2] + 0.03], g0.orientation);
        let mut done_at = None;
        for i in 1..=((4.0 * skill.duration()) / dt) as usize {
            let g = if (i as f64) * dt < 0.3 * skill.duration() { g0 } else { g2 };
            let st = ex.step(&g);
            if st.done && done_at.is_none() {
                done_at = Some(st);
            }
        }
        let st = done_at.expect("settles");
        assert!(dist(&st.pose.position, &g2.position) < 1e-4);
        assert!(ex.time() >= skill.duration());
    }

    #[test]
    fn a_goal_ramp_is_lagged_by_d_over_k_tau_its_speed_unless_its_velocity_is_fed_forward() {
        // A world target seen from a base drifting at a steady 8 mm/s: the goal slides along a ramp.
        // Long after the forcing term has died out, a critically damped spring-damper following a
        // ramp trails it by (D / K) tau |g'| (the steady state of tau v' = K (g - x) - D v with
        // x' = g'); the velocity fed forward removes that lag.
        let (skill, _) = learned(Method::Udmp);
        let dt = 0.02;
        let g0 = skill.goal();
        let rate = [0.008 * 0.6, -0.008 * 0.8, 0.0];
        let goal_at = |t: f64| Pose::new([g0.position[0] + rate[0] * t, g0.position[1] + rate[1] * t, g0.position[2]], g0.orientation);
        let (mut plain, mut fed) = (skill.executor(skill.start(), g0, dt), skill.executor(skill.start(), g0, dt));
        let steps = ((4.0 * skill.duration()) / dt) as usize;
        let (mut lag_plain, mut lag_fed, mut fed_done) = (0.0, 0.0, false);
        for i in 1..=steps {
            let g = goal_at(i as f64 * dt);
            let a = plain.step(&g);
            let b = fed.step_moving(&g, &rate);
            lag_plain = dist(&a.pose.position, &g.position);
            lag_fed = dist(&b.pose.position, &g.position);
            fed_done = b.done;
        }
        let gains = skill.position.gains;
        let expected = gains.d / gains.k * skill.duration() * norm3(&rate);
        assert!((lag_plain - expected).abs() < 0.02 * expected, "plain lag {lag_plain} vs closed form {expected}");
        assert!(lag_fed < 1e-4, "fed-forward lag {lag_fed}");
        assert!(fed_done, "settled relative to the moving goal");
        // A goal at rest: the same as plain stepping, bit for bit.
        let (mut a, mut b) = (skill.executor(skill.start(), g0, dt), skill.executor(skill.start(), g0, dt));
        for _ in 0..100 {
            assert_eq!(a.step(&g0), b.step_moving(&g0, &[0.0; 3]));
        }
    }

    #[test]
    fn executor_ignores_a_bad_goal_sample() {
        let (skill, _) = learned(Method::Udmp);
        let mut ex = skill.executor(skill.start(), skill.goal(), 0.02);
        let bad = Pose::new([f64::NAN, 0.0, 0.0], [0.0; 4]);
        for _ in 0..10 {
            let st = ex.step(&bad);
            assert!(st.pose.position.iter().all(|v| v.is_finite()));
        }
        assert!(skill.try_executor(skill.start(), bad, 0.02).is_err());
        assert!(skill.try_executor(skill.start(), skill.goal(), 0.0).is_err());
    }

    #[test]
    fn table2_preset_and_bad_parameters() {
        let p = LearnParams::table2(Method::Udmp);
        assert_eq!(p.position.alpha, 0.05);
        assert_eq!(p.position.k, 0.25);
        assert_eq!(p.orientation.k, 900.0);
        assert_eq!(p.weight_fit, WeightFit::Lwr);
        let bad = LearnParams { kmax: 0, ..LearnParams::default() };
        assert!(matches!(learn(demos(), &bad), Err(LearnError::Params(_))));
        let bad = LearnParams { derivative_smoothing_s: -0.1, ..LearnParams::default() };
        assert!(matches!(learn(demos(), &bad), Err(LearnError::Params(_))));
        let bad = LearnParams { em_runs: 0, ..LearnParams::default() };
        assert_eq!(learn(demos(), &bad).unwrap_err(), LearnError::Params("em_runs and baseline_em_runs must be in 1..=64".into()));
        assert_eq!(serde_json::to_string(&GmmState::PoseVelocityAcceleration).unwrap(), "\"pose_velocity_acceleration\"");
        let empty = DemonstrationSet { demonstrations: vec![] };
        assert_eq!(learn(&empty, &LearnParams::default()).unwrap_err(), LearnError::Demo(DemoError::Empty));
    }

    #[test]
    fn method_names_match_the_contract() {
        assert_eq!(serde_json::to_string(&Method::Udmp).unwrap(), "\"udmp\"");
        assert_eq!(serde_json::to_string(&Method::Dmp).unwrap(), "\"dmp\"");
        assert_eq!("dmp".parse::<Method>().unwrap(), Method::Dmp);
        assert!("foo".parse::<Method>().is_err());
        let (_, r) = learned(Method::Udmp);
        let v: serde_json::Value = serde_json::to_value(r).unwrap();
        for key in ["method", "k_position", "k_orientation", "bic_position", "bic_orientation", "reproduction_vs_typical", "reproduction_vs_mean", "timings_ms"] {
            assert!(v.get(key).is_some(), "{key}");
        }
        assert!(v["bic_position"][0][0].as_u64() == Some(1) && v["bic_position"][0][1].is_f64());
        assert!(v["reproduction_vs_mean"]["max_error"]["yaw"].is_f64());
        assert!(v["timings_ms"]["total"].is_f64());
    }
}
