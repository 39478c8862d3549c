//! The versioned `udmp-skill` JSON format: the header ([`SKILL_FORMAT`], [`SKILL_VERSION`]), the
//! stored parts of a [`Skill`] ([`PartSpec`], [`ForcingSpec`], [`GmmSpec`], [`GmrBand`]), and
//! [`Skill::to_json`] / [`Skill::from_json`] with validation.

use super::{LearnError, Skill};
use crate::learning::dmp::{Basis, Forcing, Gains, WeightFit};
use crate::learning::gmm::Gmm;
use crate::learning::gmr::Gmr;
use nalgebra::{SMatrix, SVector};
use serde::{Deserialize, Serialize};

/// Name written into every skill file.
pub const SKILL_FORMAT: &str = "udmp-skill";
/// Version of the skill file format this build reads and writes.
pub const SKILL_VERSION: u32 = 1;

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
    pub(super) fn from_gmm(g: &Gmm<4>) -> Self {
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
            means: self
                .means
                .iter()
                .map(|m| SVector::<f64, 4>::from(*m))
                .collect(),
            covariances: self
                .covariances
                .iter()
                .map(|c| SMatrix::<f64, 4, 4>::from_fn(|i, j| c[i][j]))
                .collect(),
        }
    }
}

/// The forcing term as stored.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ForcingSpec {
    /// Basis functions (eq. 11): `n` Gaussians over the phase, overlap, how the weights were fitted.
    Basis {
        n: usize,
        overlap: f64,
        fit: WeightFit,
        weights: Vec<[f64; 3]>,
    },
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
    pub(super) fn forcing(&self) -> Forcing {
        match &self.forcing {
            ForcingSpec::Basis {
                n,
                overlap,
                weights,
                ..
            } => Forcing::Basis {
                basis: Basis::new(*n, self.gains.alpha, *overlap),
                weights: weights.clone(),
            },
            ForcingSpec::Gmr { gmm } => Forcing::Gmr {
                gmr: Gmr::new(&gmm.to_gmm()),
                gate: self.gains.phase(1.0, 1.0),
            },
        }
    }

    fn validate(&self, name: &str) -> Result<(), LearnError> {
        let bad = |m: String| Err(LearnError::Invalid(format!("{name}: {m}")));
        let g = &self.gains;
        if !(g.alpha.is_finite()
            && g.alpha > 0.0
            && g.k.is_finite()
            && g.k > 0.0
            && g.d.is_finite()
            && g.d >= 0.0)
        {
            return bad("gains must be positive and finite".into());
        }
        match &self.forcing {
            ForcingSpec::Basis {
                n,
                overlap,
                weights,
                ..
            } => {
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
                let finite = gmm
                    .weights
                    .iter()
                    .chain(gmm.means.iter().flatten())
                    .chain(gmm.covariances.iter().flatten().flatten());
                if finite.clone().any(|v| !v.is_finite()) {
                    return bad("GMM values must be finite".into());
                }
                if gmm.weights.iter().any(|w| *w < 0.0)
                    || gmm.covariances.iter().any(|c| c[0][0] <= 0.0)
                {
                    return bad(
                        "GMM weights must be non-negative and phase variances positive".into(),
                    );
                }
            }
        }
        Ok(())
    }
}

impl Skill {
    /// Compact JSON with the format name and version.
    pub fn to_json(&self) -> String {
        // A Skill holds only finite numbers and strings, which always serialise.
        serde_json::to_string(self).unwrap_or_default()
    }

    /// What an upload carries: the skill without its plot band, as the JSON document the vehicle
    /// parses, and that document's SHA-256 (canonical JSON), by which `execute` names it.
    pub fn upload_document(&self) -> serde_json::Result<(serde_json::Value, String)> {
        // Through text, as the vehicle receives it, so both sides hash the same parsed numbers.
        let document: serde_json::Value = serde_json::from_str(&self.without_band().to_json())?;
        let sha256 = crate::wire::protocol::skill_sha256(&document);
        Ok((document, sha256))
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
        let header: Header =
            serde_json::from_str(text).map_err(|e| LearnError::Json(e.to_string()))?;
        let format = header.format.unwrap_or_default();
        if format != SKILL_FORMAT {
            return Err(LearnError::Format { found: format });
        }
        match header.version {
            Some(SKILL_VERSION) => {}
            Some(found) => return Err(LearnError::Version { found }),
            None => return Err(LearnError::Invalid("missing version".into())),
        }
        let skill: Skill =
            serde_json::from_str(text).map_err(|e| LearnError::Json(e.to_string()))?;
        skill.validate()?;
        Ok(skill)
    }

    pub(super) fn validate(&self) -> Result<(), LearnError> {
        if !(self.duration.is_finite() && self.duration > 0.0) {
            return Err(LearnError::Invalid("duration must be positive".into()));
        }
        if !self.start.is_valid() || !self.goal.is_valid() {
            return Err(LearnError::Invalid(
                "start and goal must be finite poses with non-zero quaternions".into(),
            ));
        }
        if self.start_velocity.iter().any(|v| !v.is_finite()) {
            return Err(LearnError::Invalid("start velocity must be finite".into()));
        }
        self.position.validate("position")?;
        self.orientation.validate("orientation")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learning::skill::test_support::learned;
    use crate::learning::skill::{Method, RolloutSpec};
    use crate::pose::Pose;

    #[test]
    fn a_saved_skill_reloads_to_the_same_rollout() {
        for method in [Method::Udmp, Method::Dmp] {
            let (skill, _) = learned(method);
            let text = skill.to_json();
            assert!(text.contains("\"format\":\"udmp-skill\"") && text.contains("\"version\":1"));
            let back = Skill::from_json(&text).unwrap();
            assert_eq!(&back, skill);
            let spec = RolloutSpec {
                goal: Some(Pose::new([1.1, 0.1, 0.3], skill.goal().orientation)),
                ..RolloutSpec::default()
            };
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
        assert!(matches!(
            Skill::from_json(&other),
            Err(LearnError::Format { .. })
        ));
        let v2 = text.replace("\"version\":1", "\"version\":2");
        assert_eq!(Skill::from_json(&v2), Err(LearnError::Version { found: 2 }));
        let mut broken = skill.clone();
        if let ForcingSpec::Basis { weights, .. } = &mut broken.position.forcing {
            weights.pop();
        }
        assert!(matches!(
            Skill::from_json(&broken.to_json()),
            Err(LearnError::Invalid(_))
        ));
    }
}
