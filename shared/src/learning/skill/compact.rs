//! The compact wire form of a skill: what the vehicle needs to execute it (no plot band, no
//! report) as little-endian binary, every number the same `f64` as in the JSON form, so decoding
//! gives back the very same skill and its SHA-256 ([`Skill::upload_document`]) is unchanged.
//!
//! Why binary and not compressed JSON: a skill is ~330 numbers that JSON writes as ~20
//! characters each and no general compressor shrinks by much (deflate: 7,150 -> 3,526 bytes for
//! the bundled UDMP skill), while 8 bytes per number is exact and takes no dependency
//! (2,656 bytes). The layout, version 1:
//!
//! ```text
//! "UDSK" | layout u8 = 1 | method u8 (0 udmp, 1 dmp) | duration f64
//! | start: position 3 f64, orientation 4 f64 | goal: the same | start velocity 6 f64
//! | position part | orientation part
//! part: alpha, k, d (3 f64) | forcing u8
//!   0 basis: n u32 | overlap f64 | fit u8 (0 lwr, 1 least squares) | n x 3 f64 weights
//!   1 gmr:   k u32 | k f64 weights | k x 4 f64 means | k x 16 f64 covariances (row-major)
//! ```

use super::format::{ForcingSpec, GmmSpec, PartSpec, SKILL_FORMAT, SKILL_VERSION};
use super::{LearnError, Method, Skill};
use crate::learning::dmp::{Gains, WeightFit};
use crate::pose::Pose;

const MAGIC: &[u8; 4] = b"UDSK";
const LAYOUT: u8 = 1;
/// More basis functions or components than any learner makes; bounds what a decoder allocates.
const MAX_TERMS: u32 = 4096;

impl Skill {
    /// The compact wire form (see the module documentation). The band is left out.
    pub fn to_compact(&self) -> Vec<u8> {
        let mut w = Writer(Vec::with_capacity(64 + 8 * 400));
        w.0.extend_from_slice(MAGIC);
        w.u8(LAYOUT);
        w.u8(match self.method {
            Method::Udmp => 0,
            Method::Dmp => 1,
        });
        w.f64(self.duration);
        for pose in [self.start, self.goal] {
            w.f64s(&pose.position);
            w.f64s(&pose.orientation);
        }
        w.f64s(&self.start_velocity);
        for part in [&self.position, &self.orientation] {
            w.f64s(&[part.gains.alpha, part.gains.k, part.gains.d]);
            match &part.forcing {
                ForcingSpec::Basis {
                    n,
                    overlap,
                    fit,
                    weights,
                } => {
                    w.u8(0);
                    w.u32(*n as u32);
                    w.f64(*overlap);
                    w.u8(match fit {
                        WeightFit::Lwr => 0,
                        WeightFit::LeastSquares => 1,
                    });
                    weights.iter().for_each(|r| w.f64s(r));
                }
                ForcingSpec::Gmr { gmm } => {
                    w.u8(1);
                    w.u32(gmm.weights.len() as u32);
                    w.f64s(&gmm.weights);
                    gmm.means.iter().for_each(|m| w.f64s(m));
                    gmm.covariances.iter().flatten().for_each(|r| w.f64s(r));
                }
            }
        }
        w.0
    }

    /// Reads the compact wire form and validates the skill as [`Skill::from_json`] does.
    pub fn from_compact(bytes: &[u8]) -> Result<Skill, LearnError> {
        let mut r = Reader { bytes, at: 0 };
        if r.take(4)? != MAGIC {
            return Err(bad("does not start with \"UDSK\"".into()));
        }
        let layout = r.u8()?;
        if layout != LAYOUT {
            return Err(bad(format!(
                "layout version {layout}, this build reads {LAYOUT}"
            )));
        }
        let method = match r.u8()? {
            0 => Method::Udmp,
            1 => Method::Dmp,
            m => return Err(bad(format!("unknown method {m}"))),
        };
        let duration = r.f64()?;
        let mut pose =
            || -> Result<Pose, LearnError> { Ok(Pose::new(r.array::<3>()?, r.array::<4>()?)) };
        let (start, goal) = (pose()?, pose()?);
        let start_velocity = r.array::<6>()?;
        let position = r.part("position")?;
        let orientation = r.part("orientation")?;
        if r.at != bytes.len() {
            return Err(bad(format!(
                "{} bytes after the skill's end",
                bytes.len() - r.at
            )));
        }
        let skill = Skill {
            format: SKILL_FORMAT.to_string(),
            version: SKILL_VERSION,
            method,
            duration,
            start,
            goal,
            start_velocity,
            position,
            orientation,
            band: None,
        };
        skill.validate()?;
        Ok(skill)
    }
}

fn bad(what: String) -> LearnError {
    LearnError::Invalid(format!("compact skill: {what}"))
}

struct Writer(Vec<u8>);

impl Writer {
    fn u8(&mut self, v: u8) {
        self.0.push(v);
    }
    fn u32(&mut self, v: u32) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn f64(&mut self, v: f64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn f64s(&mut self, vs: &[f64]) {
        vs.iter().for_each(|v| self.f64(*v));
    }
}

struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl Reader<'_> {
    fn take(&mut self, n: usize) -> Result<&[u8], LearnError> {
        let end = self.at.checked_add(n).filter(|e| *e <= self.bytes.len());
        let Some(end) = end else {
            return Err(bad(format!(
                "cut short: {} bytes, needs more than {}",
                self.bytes.len(),
                self.at
            )));
        };
        let s = &self.bytes[self.at..end];
        self.at = end;
        Ok(s)
    }
    fn u8(&mut self) -> Result<u8, LearnError> {
        Ok(self.take(1)?[0])
    }
    fn u32(&mut self) -> Result<u32, LearnError> {
        let mut b = [0u8; 4];
        b.copy_from_slice(self.take(4)?);
        Ok(u32::from_le_bytes(b))
    }
    fn f64(&mut self) -> Result<f64, LearnError> {
        let mut b = [0u8; 8];
        b.copy_from_slice(self.take(8)?);
        Ok(f64::from_le_bytes(b))
    }
    fn array<const N: usize>(&mut self) -> Result<[f64; N], LearnError> {
        let mut a = [0.0; N];
        for v in &mut a {
            *v = self.f64()?;
        }
        Ok(a)
    }
    fn count(&mut self, name: &str) -> Result<usize, LearnError> {
        match self.u32()? {
            0 => Err(bad(format!("{name}: no terms"))),
            n if n > MAX_TERMS => Err(bad(format!("{name}: {n} terms, at most {MAX_TERMS}"))),
            n => Ok(n as usize),
        }
    }
    fn part(&mut self, name: &str) -> Result<PartSpec, LearnError> {
        let [alpha, k, d] = self.array::<3>()?;
        let gains = Gains { alpha, k, d };
        let forcing = match self.u8()? {
            0 => {
                let n = self.count(name)?;
                let overlap = self.f64()?;
                let fit = match self.u8()? {
                    0 => WeightFit::Lwr,
                    1 => WeightFit::LeastSquares,
                    f => return Err(bad(format!("{name}: unknown weight fit {f}"))),
                };
                let weights = (0..n)
                    .map(|_| self.array::<3>())
                    .collect::<Result<_, _>>()?;
                ForcingSpec::Basis {
                    n,
                    overlap,
                    fit,
                    weights,
                }
            }
            1 => {
                let k = self.count(name)?;
                let weights = (0..k).map(|_| self.f64()).collect::<Result<_, _>>()?;
                let means = (0..k)
                    .map(|_| self.array::<4>())
                    .collect::<Result<_, _>>()?;
                let covariances = (0..k)
                    .map(|_| -> Result<[[f64; 4]; 4], LearnError> {
                        Ok([
                            self.array::<4>()?,
                            self.array::<4>()?,
                            self.array::<4>()?,
                            self.array::<4>()?,
                        ])
                    })
                    .collect::<Result<_, _>>()?;
                ForcingSpec::Gmr {
                    gmm: GmmSpec {
                        weights,
                        means,
                        covariances,
                    },
                }
            }
            f => return Err(bad(format!("{name}: unknown forcing term {f}"))),
        };
        Ok(PartSpec { gains, forcing })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learning::skill::test_support::learned;
    use crate::learning::skill::RolloutSpec;

    #[test]
    fn the_compact_form_gives_back_the_same_skill_and_hash_in_a_third_of_the_bytes() {
        for method in [Method::Udmp, Method::Dmp] {
            let (skill, _) = learned(method);
            let compact = skill.to_compact();
            let back = Skill::from_compact(&compact).unwrap();
            assert_eq!(back, skill.without_band(), "{method:?}");
            assert_eq!(
                back.upload_document().unwrap(),
                skill.upload_document().unwrap()
            );
            let spec = RolloutSpec {
                goal: Some(Pose::new([1.1, 0.1, 0.3], skill.goal().orientation)),
                ..RolloutSpec::default()
            };
            assert_eq!(back.rollout(&spec), skill.rollout(&spec));
            let json = skill.without_band().to_json().len();
            println!("{method:?}: JSON {json} B, compact {} B", compact.len());
            assert!(compact.len() * 2 < json, "{} vs {json}", compact.len());
        }
    }

    #[test]
    fn a_damaged_compact_skill_is_refused_with_what_is_wrong() {
        let (skill, _) = learned(Method::Udmp);
        let good = skill.to_compact();
        let refused = |bytes: &[u8], want: &str| {
            let e = Skill::from_compact(bytes).unwrap_err().to_string();
            assert!(e.contains(want), "{e} (wanted {want:?})");
        };
        refused(b"JSON", "does not start with \"UDSK\"");
        refused(&good[..good.len() - 3], "cut short");
        let mut longer = good.clone();
        longer.push(0);
        refused(&longer, "1 bytes after the skill's end");
        let mut layout = good.clone();
        layout[4] = 9;
        refused(&layout, "layout version 9");
        // Duration (after magic, layout, method) made negative: the skill's own validation.
        let mut negative = good.clone();
        negative[6..14].copy_from_slice(&(-1.0f64).to_le_bytes());
        refused(&negative, "duration must be positive");
        // The position part's basis count (after 6 + 8 + 14 * 8 + 6 * 8 + 3 * 8 + 1 bytes).
        let at = 6 + 8 + 14 * 8 + 6 * 8 + 3 * 8 + 1;
        let mut huge = good.clone();
        huge[at..at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
        refused(&huge, "at most 4096");
    }
}
