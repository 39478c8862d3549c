//! A seeded generator of noisy multi-demonstration sets for the valve-grip task, in the manipulator
//! base frame (x forward, y starboard, z down, metres).
//!
//! What it models, and why each effect is there (the paper's section 5.1):
//! - The arm starts near its stowed pose about 0.5 m in front of the base and ends gripping a valve
//!   handle about 1.1-1.3 m forward. The intended path lifts over the panel edge and swings slightly
//!   to starboard (a via bump), with a minimum-jerk progress profile.
//! - The operator's speed varies: each demonstration has its own duration (9-13 s) and a monotone
//!   time warp, so demonstrations are not aligned in time.
//! - The vehicle floats in a current: its sway (two sinusoids per axis, 5-20 mm, periods of 3-9 s,
//!   plus small yaw/pitch sway) displaces the hand in the base frame; the operator compensates better
//!   as the hand nears the valve, so the sway fades towards the end and all demonstrations end at
//!   (nearly) the same grasp pose. The starts differ by a few centimetres because the base was
//!   displaced when each demonstration began.
//! - Operator corrections: one to three smooth overshoot-and-correct sub-movements of 5-20 mm.
//! - Sensor noise: 0.5 mm per position axis and 2 mrad per rotation axis, white; values are rounded
//!   to 1e-6 (the sensor resolution), which also keeps example files small.

use crate::learning::demo::{DemonstrationSet, Trajectory};
use crate::math::{from_rpy, qexp, qmul, qnormalize, slerp, Quat, Vec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// Zero-mean Gaussian noise with this standard deviation.
struct Noise(f64);

impl Noise {
    fn sample(&self, rng: &mut ChaCha8Rng) -> f64 {
        let z: f64 = StandardNormal.sample(rng);
        self.0 * z
    }
}

/// What to generate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SampleSpec {
    pub demonstrations: usize,
    pub rate_hz: f64,
    pub seed: u64,
    /// Position sensor noise, metres (standard deviation per axis).
    pub position_noise: f64,
    /// Orientation sensor noise, radians (standard deviation per rotation axis).
    pub orientation_noise: f64,
}

impl Default for SampleSpec {
    fn default() -> Self {
        Self {
            demonstrations: 6,
            rate_hz: 100.0,
            seed: 1,
            position_noise: 0.0005,
            orientation_noise: 0.002,
        }
    }
}

fn min_jerk(u: f64) -> f64 {
    let u = u.clamp(0.0, 1.0);
    u * u * u * (10.0 - 15.0 * u + 6.0 * u * u)
}

/// A smooth bump on [a, b] (zero outside, peak 1 in the middle, continuous velocity).
fn bump(u: f64, a: f64, b: f64) -> f64 {
    if u <= a || u >= b {
        return 0.0;
    }
    let x = (u - a) / (b - a);
    (std::f64::consts::PI * x).sin().powi(2)
}

/// An operator's slip added to `d`: a smooth bump of peak `amp` (metres per axis) over the share
/// `from..to` of its samples (`bump`'s shape), the rest unchanged. For outlier tests and probes.
pub fn detour(d: &mut Trajectory, amp: Vec3, from: f64, to: f64) {
    let last = d.len().saturating_sub(1).max(1) as f64;
    for (k, p) in d.position.iter_mut().enumerate() {
        let b = bump(k as f64 / last, from, to);
        for (x, a) in p.iter_mut().zip(amp) {
            *x += a * b;
        }
    }
}

fn round6(v: f64) -> f64 {
    (v * 1e6).round() / 1e6
}

/// Generates a demonstration set. Same spec, same set: the only randomness is the seeded RNG.
pub fn valve_grip_demos(spec: &SampleSpec) -> DemonstrationSet {
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed);
    let unit = |rng: &mut ChaCha8Rng, lo: f64, hi: f64| lo + (hi - lo) * rng.random::<f64>();
    // The task of this set: one valve, one stowed pose.
    let valve: Vec3 = [
        unit(&mut rng, 1.1, 1.3),
        unit(&mut rng, -0.1, 0.1),
        unit(&mut rng, 0.25, 0.4),
    ];
    let grasp: Quat = from_rpy(
        unit(&mut rng, -0.05, 0.05),
        unit(&mut rng, 0.05, 0.15),
        unit(&mut rng, -0.1, 0.1),
    );
    let stowed: Vec3 = [
        unit(&mut rng, 0.45, 0.55),
        unit(&mut rng, -0.05, 0.05),
        unit(&mut rng, 0.45, 0.55),
    ];
    let stowed_q: Quat = from_rpy(0.0, 0.45, 0.0);
    // Standard normal samples scaled by the deviation (a non-finite or negative one means no noise).
    let sd = |v: f64| if v.is_finite() && v > 0.0 { v } else { 0.0 };
    let pos_noise = Noise(sd(spec.position_noise));
    let rot_noise = Noise(sd(spec.orientation_noise));
    let rate = if spec.rate_hz.is_finite() && spec.rate_hz > 0.0 {
        spec.rate_hz
    } else {
        100.0
    };

    let mut demonstrations = Vec::with_capacity(spec.demonstrations);
    for _ in 0..spec.demonstrations {
        let duration = unit(&mut rng, 9.0, 13.0);
        let n = (duration * rate).round() as usize + 1;
        let warp = unit(&mut rng, -0.25, 0.25);
        let start: Vec3 = [
            stowed[0] + unit(&mut rng, -0.04, 0.04),
            stowed[1] + unit(&mut rng, -0.04, 0.04),
            stowed[2] + unit(&mut rng, -0.03, 0.03),
        ];
        let start_q = qmul(
            &from_rpy(
                unit(&mut rng, -0.05, 0.05),
                unit(&mut rng, -0.05, 0.05),
                unit(&mut rng, -0.05, 0.05),
            ),
            &stowed_q,
        );
        let lift = unit(&mut rng, 0.08, 0.14);
        let swing = unit(&mut rng, 0.03, 0.08);
        // Base sway: two sinusoids per axis (translation) and per yaw/pitch (rotation).
        let mut sway = [[(0.0, 0.0, 0.0); 2]; 5];
        for axis in sway.iter_mut() {
            for s in axis.iter_mut() {
                *s = (
                    unit(&mut rng, 0.005, 0.02),
                    std::f64::consts::TAU / unit(&mut rng, 3.0, 9.0),
                    unit(&mut rng, 0.0, 6.3),
                );
            }
        }
        for s in sway[3..].iter_mut().flatten() {
            s.0 *= 0.5; // rotation sway amplitude in radians: 2.5-10 mrad
        }
        let corrections: Vec<(f64, f64, Vec3)> = (0..rng.random_range(1..=3))
            .map(|_| {
                let c = unit(&mut rng, 0.2, 0.8);
                let w = unit(&mut rng, 0.05, 0.12);
                let a = [
                    unit(&mut rng, -0.02, 0.02),
                    unit(&mut rng, -0.02, 0.02),
                    unit(&mut rng, -0.015, 0.015),
                ];
                (c - w, c + w, a)
            })
            .collect();
        let mut t = Vec::with_capacity(n);
        let mut position = Vec::with_capacity(n);
        let mut orientation = Vec::with_capacity(n);
        for i in 0..n {
            let ti = duration * i as f64 / (n - 1) as f64;
            let lin = ti / duration;
            // Operator speed: monotone warp of progress (|warp| < 1/(2 pi) * 2 pi keeps it monotone).
            let u = lin + warp * (std::f64::consts::TAU * lin).sin() / std::f64::consts::TAU;
            let p = min_jerk(u);
            let fade = (1.0 - u).powi(2);
            let mut x = [0.0; 3];
            for a in 0..3 {
                x[a] = start[a] + (valve[a] - start[a]) * p;
            }
            x[2] -= lift * bump(u, 0.0, 0.85);
            x[1] += swing * bump(u, 0.1, 0.9);
            for a in 0..3 {
                let s: f64 = sway[a]
                    .iter()
                    .map(|(amp, w, ph)| amp * (w * ti + ph).sin())
                    .sum();
                x[a] += fade * s;
                for (lo, hi, amp) in &corrections {
                    x[a] += amp[a] * bump(u, *lo, *hi);
                }
                x[a] += pos_noise.sample(&mut rng);
                x[a] = round6(x[a]);
            }
            let yaw_s: f64 = sway[3]
                .iter()
                .map(|(amp, w, ph)| amp * (w * ti + ph).sin())
                .sum();
            let pitch_s: f64 = sway[4]
                .iter()
                .map(|(amp, w, ph)| amp * (w * ti + ph).sin())
                .sum();
            let mut q = slerp(&start_q, &grasp, min_jerk(u));
            q = qmul(&from_rpy(0.0, fade * pitch_s, fade * yaw_s), &q);
            let nz = [
                rot_noise.sample(&mut rng),
                rot_noise.sample(&mut rng),
                rot_noise.sample(&mut rng),
            ];
            q = qmul(&qexp(&[0.5 * nz[0], 0.5 * nz[1], 0.5 * nz[2]]), &q);
            let q = qnormalize(&q).unwrap_or(q);
            t.push(round6(ti));
            position.push(x);
            orientation.push([round6(q[0]), round6(q[1]), round6(q[2]), round6(q[3])]);
        }
        demonstrations.push(Trajectory {
            t,
            position,
            orientation,
        });
    }
    DemonstrationSet { demonstrations }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sets_are_seeded_valid_and_plausible() {
        let spec = SampleSpec {
            rate_hz: 50.0,
            ..SampleSpec::default()
        };
        let a = valve_grip_demos(&spec);
        assert_eq!(a, valve_grip_demos(&spec));
        assert_ne!(a, valve_grip_demos(&SampleSpec { seed: 2, ..spec }));
        a.validate().unwrap();
        assert_eq!(a.demonstrations.len(), 6);
        let durations: Vec<f64> = a.demonstrations.iter().map(Trajectory::duration).collect();
        assert!(durations.iter().all(|d| (9.0..=13.0).contains(d)));
        assert!(
            durations.iter().any(|d| (d - durations[0]).abs() > 0.05),
            "durations differ"
        );
        for d in &a.demonstrations {
            let s = d.position[0];
            let e = d.position[d.len() - 1];
            assert!((0.38..0.62).contains(&s[0]), "start {s:?}");
            assert!((1.08..1.32).contains(&e[0]), "end {e:?}");
        }
        // Starts spread more than goals (the floating base disturbs the start, the valve is fixed).
        let spread = |f: &dyn Fn(&Trajectory) -> Vec3| {
            let pts: Vec<Vec3> = a.demonstrations.iter().map(f).collect();
            let m: Vec3 =
                [0, 1, 2].map(|k| pts.iter().map(|p| p[k]).sum::<f64>() / pts.len() as f64);
            pts.iter()
                .map(|p| crate::math::norm3(&crate::math::sub3(p, &m)))
                .sum::<f64>()
                / pts.len() as f64
        };
        let start_spread = spread(&|d: &Trajectory| d.position[0]);
        let goal_spread = spread(&|d: &Trajectory| d.position[d.len() - 1]);
        assert!(
            start_spread > 3.0 * goal_spread,
            "start {start_spread}, goal {goal_spread}"
        );
    }
}
