//! Time alignment: every demonstration is resampled onto one common normalised time base.
//!
//! Demonstrations differ in length and duration (the operator is faster or slower). Each one is mapped
//! to phase `u = (t - t_0) / (t_end - t_0)` in [0, 1] and sampled at the same `samples` phases
//! (positions linearly, orientations by slerp); the common time axis is `u * T`, with `T` the mean
//! duration. Orientations are made sign-consistent along each demonstration and then across
//! demonstrations (every demonstration's last quaternion in the hemisphere of the first one's), so
//! averages and GMM fits in R^4 or in a tangent space see continuous data.

use crate::learning::demo::{DemoError, DemonstrationSet, Trajectory};
use crate::math::{make_sign_consistent, qdot, qneg, qnormalize, slerp, Quat, Vec3};

/// One demonstration on the common time base.
#[derive(Debug, Clone, PartialEq)]
pub struct AlignedDemo {
    pub position: Vec<Vec3>,
    pub orientation: Vec<Quat>,
}

/// All demonstrations on one time base `t` (seconds, `t[0] = 0`, `t[last] = duration`).
#[derive(Debug, Clone, PartialEq)]
pub struct Aligned {
    pub duration: f64,
    pub t: Vec<f64>,
    pub demos: Vec<AlignedDemo>,
}

impl Aligned {
    /// Uniform step of the time base.
    pub fn dt(&self) -> f64 {
        self.duration / (self.t.len().saturating_sub(1).max(1)) as f64
    }

    /// The plain sample-by-sample mean of the aligned demonstrations: positions averaged, orientations
    /// averaged in R^4 (they are sign-consistent) and re-normalised.
    // Index loops over samples and axes read like the formulas they implement.
    #[allow(clippy::needless_range_loop)]
    pub fn mean(&self) -> Trajectory {
        let n = self.t.len();
        let m = self.demos.len() as f64;
        let mut position = vec![[0.0; 3]; n];
        let mut orientation = vec![[0.0; 4]; n];
        for d in &self.demos {
            for i in 0..n {
                for a in 0..3 {
                    position[i][a] += d.position[i][a] / m;
                }
                for a in 0..4 {
                    orientation[i][a] += d.orientation[i][a] / m;
                }
            }
        }
        for q in &mut orientation {
            *q = qnormalize(q).unwrap_or([1.0, 0.0, 0.0, 0.0]);
        }
        Trajectory {
            t: self.t.clone(),
            position,
            orientation,
        }
    }

    /// The same demonstrations with their start and end scatter taken out of the positions: each one's
    /// offset from the mean start is blended out along the time base, and its offset from the mean end
    /// blended in, by the minimum-jerk profile `w(u) = 10u^3 - 15u^4 + 6u^5`:
    /// `p'(u) = p(u) - (1 - w) (p(0) - mean p(0)) - w (p(1) - mean p(1))`.
    ///
    /// Every demonstration then starts at the mean start and ends at the mean end, and the mean is
    /// unchanged (the offsets sum to zero over the demonstrations). This is what the extended DMP does
    /// to the baseline's forcing terms anyway (eq. 12 refers every demonstration to its own start and
    /// goal), and what UDMP's GMM needs: the DMP re-targets start and goal, so the skill's shape is
    /// what the demonstrations share between their own ends, and a GMM over the raw positions spends
    /// its components on the scatter of the starts (docs/learning.md, "UDMP against the plain
    /// mean"). Orientations are left as they are. `w` has zero slope at both ends, so no
    /// demonstration's start or end velocity changes.
    // Index loops over samples and axes read like the formula they implement.
    #[allow(clippy::needless_range_loop)]
    pub fn endpoint_aligned(&self) -> Aligned {
        let n = self.t.len();
        let mean = self.mean();
        let (m0, m1) = (mean.position[0], mean.position[n - 1]);
        let mut out = self.clone();
        for d in &mut out.demos {
            let (a0, a1) = (d.position[0], d.position[n - 1]);
            for i in 0..n {
                let u = i as f64 / (n - 1).max(1) as f64;
                let w = u * u * u * (10.0 - 15.0 * u + 6.0 * u * u);
                for a in 0..3 {
                    d.position[i][a] -= (1.0 - w) * (a0[a] - m0[a]) + w * (a1[a] - m1[a]);
                }
            }
        }
        out
    }
}

/// Validates the set and resamples every demonstration onto `samples` (at least 2) common phases.
pub fn align(set: &DemonstrationSet, samples: usize) -> Result<Aligned, DemoError> {
    set.validate()?;
    let samples = samples.max(2);
    let duration = set
        .demonstrations
        .iter()
        .map(Trajectory::duration)
        .sum::<f64>()
        / set.demonstrations.len() as f64;
    let t: Vec<f64> = (0..samples)
        .map(|j| duration * j as f64 / (samples - 1) as f64)
        .collect();
    let mut demos = Vec::with_capacity(set.demonstrations.len());
    for (index, d) in set.demonstrations.iter().enumerate() {
        let mut qs: Vec<Quat> = Vec::with_capacity(d.len());
        for (i, q) in d.orientation.iter().enumerate() {
            qs.push(qnormalize(q).ok_or(DemoError::ZeroQuaternion {
                demo: index,
                index: i,
            })?);
        }
        make_sign_consistent(&mut qs);
        demos.push(resample(&d.t, &d.position, &qs, samples));
    }
    // Across demonstrations: put every demonstration in the hemisphere of the first one's goal.
    if let Some(reference) = demos.first().and_then(|d| d.orientation.last().copied()) {
        for d in demos.iter_mut().skip(1) {
            if d.orientation
                .last()
                .is_some_and(|q| qdot(q, &reference) < 0.0)
            {
                d.orientation.iter_mut().for_each(|q| *q = qneg(q));
            }
        }
    }
    Ok(Aligned { duration, t, demos })
}

fn resample(t: &[f64], position: &[Vec3], orientation: &[Quat], samples: usize) -> AlignedDemo {
    let t0 = t[0];
    let span = t[t.len() - 1] - t0;
    let mut out_p = Vec::with_capacity(samples);
    let mut out_q = Vec::with_capacity(samples);
    let mut seg = 0usize;
    for j in 0..samples {
        let target = t0 + span * j as f64 / (samples - 1) as f64;
        while seg + 2 < t.len() && t[seg + 1] < target {
            seg += 1;
        }
        let (a, b) = (seg, seg + 1);
        let u = ((target - t[a]) / (t[b] - t[a])).clamp(0.0, 1.0);
        let pa = position[a];
        let pb = position[b];
        out_p.push([
            pa[0] + u * (pb[0] - pa[0]),
            pa[1] + u * (pb[1] - pa[1]),
            pa[2] + u * (pb[2] - pa[2]),
        ]);
        out_q.push(slerp(&orientation[a], &orientation[b], u));
    }
    make_sign_consistent(&mut out_q);
    AlignedDemo {
        position: out_p,
        orientation: out_q,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::from_rpy;

    #[test]
    fn demos_of_different_duration_land_on_one_time_base() {
        // x(t) linear over 2 s in one demo and over 4 s in the other; same path in phase.
        let make = |dur: f64, n: usize| {
            let t: Vec<f64> = (0..n).map(|i| dur * i as f64 / (n - 1) as f64).collect();
            let position = t.iter().map(|ti| [ti / dur, 0.0, 0.0]).collect();
            let orientation = t
                .iter()
                .map(|ti| from_rpy(0.0, 0.0, 0.5 * ti / dur))
                .collect();
            Trajectory {
                t,
                position,
                orientation,
            }
        };
        let mut b = make(4.0, 17);
        // Shift the second demo's clock and flip the sign of its quaternions: neither may matter.
        b.t.iter_mut().for_each(|t| *t += 100.0);
        b.orientation.iter_mut().for_each(|q| *q = qneg(q));
        let set = DemonstrationSet {
            demonstrations: vec![make(2.0, 9), b],
        };
        let al = align(&set, 11).unwrap();
        assert!((al.duration - 3.0).abs() < 1e-12);
        assert_eq!(al.t.len(), 11);
        for j in 0..11 {
            let u = j as f64 / 10.0;
            for d in &al.demos {
                assert!((d.position[j][0] - u).abs() < 1e-12);
                let want = from_rpy(0.0, 0.0, 0.5 * u);
                assert!((qdot(&d.orientation[j], &want) - 1.0).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn endpoint_alignment_keeps_the_mean_and_takes_out_offsets_of_the_ends() {
        // One shape, three demonstrations: the shape with a constant offset (c_m, sum zero), and one
        // with an offset that grows linearly from 0 at the start to e at the end.
        let shape = |u: f64| [u, (std::f64::consts::PI * u).sin() * 0.1, u * u];
        let make = |off: &dyn Fn(f64) -> [f64; 3]| {
            let t: Vec<f64> = (0..41).map(|i| 0.25 * i as f64).collect();
            let position = t
                .iter()
                .map(|ti| {
                    let (s, o) = (shape(ti / 10.0), off(ti / 10.0));
                    [s[0] + o[0], s[1] + o[1], s[2] + o[2]]
                })
                .collect();
            Trajectory {
                t,
                position,
                orientation: vec![[1.0, 0.0, 0.0, 0.0]; 41],
            }
        };
        let set = DemonstrationSet {
            demonstrations: vec![
                make(&|_| [0.03, -0.02, 0.01]),
                make(&|_| [-0.03, 0.02, -0.01]),
                make(&|u| [0.0, 0.06 * u, 0.0]),
            ],
        };
        let al = align(&set, 41).unwrap();
        let ea = al.endpoint_aligned();
        let (before, after) = (al.mean(), ea.mean());
        let n = al.t.len();
        for i in 0..n {
            for a in 0..3 {
                assert!(
                    (before.position[i][a] - after.position[i][a]).abs() < 1e-12,
                    "mean changed at {i}"
                );
            }
        }
        for d in &ea.demos {
            for a in 0..3 {
                assert!((d.position[0][a] - before.position[0][a]).abs() < 1e-12);
                assert!((d.position[n - 1][a] - before.position[n - 1][a]).abs() < 1e-12);
            }
        }
        // The two constant-offset demonstrations become the same curve: the shape plus the mean's
        // offset at the ends, blended, w(u) (0.02 at the end in y from the third one).
        for i in 0..n {
            let u = i as f64 / (n - 1) as f64;
            let w = u * u * u * (10.0 - 15.0 * u + 6.0 * u * u);
            let s = shape(u);
            for d in &ea.demos[..2] {
                assert!((d.position[i][0] - s[0]).abs() < 1e-12);
                assert!((d.position[i][1] - (s[1] + 0.02 * w)).abs() < 1e-12);
                assert!((d.position[i][2] - s[2]).abs() < 1e-12);
            }
        }
        // Orientations are untouched.
        assert_eq!(ea.demos[2].orientation, al.demos[2].orientation);
    }

    #[test]
    fn invalid_sets_are_rejected() {
        let set = DemonstrationSet {
            demonstrations: vec![],
        };
        assert_eq!(align(&set, 10), Err(DemoError::Empty));
    }
}
