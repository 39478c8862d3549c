//! Demonstrations that depart from the others ([`outliers`]): an operator's slip, a grab at the
//! wrong handle, a recording that caught a transit.
//!
//! The distance of a demonstration from the rest is how far it bends away from the others' path:
//! every demonstration is resampled onto the common phase base and its start and end scatter taken
//! out (the DMP re-targets both, [`Aligned::endpoint_aligned`]); at each phase the others' per-axis
//! median stands for "the rest" (one slip among them does not move it), and the demonstration's
//! departure there is the vector to the nearest point of that median path within
//! [`PHASE_TOLERANCE`] of the same phase (operators are faster or slower in different parts of a
//! motion; without the tolerance a demonstration that is merely early would depart where the
//! motion is fast). Its bend at a phase is that departure less the mean of its departures
//! [`BEND_WINDOW`] of the motion before and after. Ordinary variation (a higher lift, a wider
//! swing, a swaying base) departs smoothly over most of the motion and bends little at that scale;
//! a slip (a detour over a third of the motion) bends by its whole size.
//!
//! How much bending is ordinary depends on the phase: the base sways most at the start (the
//! operator compensates as the hand nears the valve), so early in the motion every demonstration
//! bends more. The set's **scale** at a phase is the median over the demonstrations of their
//! largest bend within [`SCALE_WINDOW`] of it, but never below the median of that scale over all
//! phases (so it only rises where the whole set varies more than usual). A demonstration's
//! **excess** is its largest bend relative to the scale at the same phase, and it is flagged when
//! its excess is more than [`OUTLIER_RATIO`] times the set's median excess and its bend there is
//! more than [`OUTLIER_FLOOR_M`] (so a tight set does not flag millimetres). Its distance is that
//! bend.
//!
//! Orientation is not part of the distance: a slip moves the gripper; a wrong grasp orientation at
//! the end is a goal warning ([`super::skill::set_warnings`]).

use crate::learning::align::{align, Aligned};
use crate::learning::demo::{DemoError, DemonstrationSet};
use crate::math::{median, norm3, sub3, Vec3};
use serde::{Deserialize, Serialize};

/// With fewer demonstrations nothing is flagged: with three, the median of the other two is their
/// midpoint, and a slip in one moves it half as far as the slip departs, so every demonstration
/// departs by about the same.
pub const OUTLIER_MIN_DEMONSTRATIONS: usize = 4;

/// Phases the demonstrations are compared at.
pub const OUTLIER_SAMPLES: usize = 200;

/// Half-width of the phase window searched for the nearest point of the others' path, as a
/// fraction of the motion.
pub const PHASE_TOLERANCE: f64 = 0.1;

/// Half the span a bend is measured over, as a fraction of the motion: a departure is compared
/// with the mean of the departures this far before and after it. On generated sets of 6 / 20 / 50
/// (docs/learning.md "Outliers", before the per-phase scale) an 8 cm detour was flagged alone in
/// 12 / 24 / 27 of 30 sets, against 4 / 7 / 7 by the largest departure; 10 % and 22.5 % did worse.
pub const BEND_WINDOW: f64 = 0.15;

/// Half the span over which each demonstration's largest bend enters the set's scale at a phase,
/// as a fraction of the motion. Measured 2.5-30 % (docs/learning.md "Outliers"): wider spans
/// flatten the scale towards one figure for the whole motion, narrower ones follow single
/// corrections.
pub const SCALE_WINDOW: f64 = 0.05;

/// A demonstration is flagged when its excess (its largest bend relative to the set's scale at
/// that phase) is more than this many times the set's median excess... Chosen on generated seeds
/// 1-30 for no flag in clean sets of 4-50 and then checked on seeds 31-90 (docs/learning.md
/// "Outliers").
pub const OUTLIER_RATIO: f64 = 2.4;

/// ... and more than this, metres.
pub const OUTLIER_FLOOR_M: f64 = 0.02;

/// One flagged demonstration (the contracts' learn report `outliers`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Outlier {
    /// 0-based index into the set as given.
    pub index: usize,
    /// Largest bend away from the others' path, metres (module docs).
    pub distance: f64,
    /// In words: how far, where, and against what.
    pub reason: String,
}

/// How far one demonstration bends away from the others, and where.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Departure {
    /// Its bend away from the others' path where it most exceeds the set's scale, metres.
    pub distance: f64,
    /// Where, as a fraction of the motion.
    pub phase: f64,
    /// That bend divided by the set's scale at that phase (module docs), and by the median of
    /// this figure over the set: the ratio compared with [`OUTLIER_RATIO`].
    pub excess: f64,
    /// The set's scale at that phase, metres.
    pub scale: f64,
}

/// Each demonstration's departure from the others. Fewer than [`OUTLIER_MIN_DEMONSTRATIONS`]: empty.
pub fn departures(set: &DemonstrationSet) -> Result<Vec<Departure>, DemoError> {
    let n = set.demonstrations.len();
    if n < OUTLIER_MIN_DEMONSTRATIONS {
        return Ok(Vec::new());
    }
    let aligned: Aligned = align(set, OUTLIER_SAMPLES)?.endpoint_aligned();
    let m = aligned.t.len();
    let window = ((PHASE_TOLERANCE * (m - 1) as f64).round() as usize).max(1);
    let bend = ((BEND_WINDOW * (m - 1) as f64).round() as usize).max(1);
    let mut column = Vec::with_capacity(n);
    // r[i][k]: demonstration i's bend at phase k away from the others' per-axis median path.
    let mut r = vec![vec![0.0; m]; n];
    for (i, ri) in r.iter_mut().enumerate() {
        let median: Vec<Vec3> = (0..m)
            .map(|k| {
                [0, 1, 2].map(|a| {
                    column.clear();
                    column.extend(
                        aligned
                            .demos
                            .iter()
                            .enumerate()
                            .filter(|(j, _)| *j != i)
                            .map(|(_, d)| d.position[k][a]),
                    );
                    median(&mut column)
                })
            })
            .collect();
        let p = &aligned.demos[i].position;
        // The departure: to the nearest point of the median path within the phase window.
        let e: Vec<Vec3> = (0..m)
            .map(|k| {
                let lo = k.saturating_sub(window);
                let hi = (k + window).min(m - 1);
                (lo..=hi)
                    .map(|k2| sub3(&p[k], &median[k2]))
                    .min_by(|a, b| norm3(a).total_cmp(&norm3(b)))
                    .unwrap_or([0.0; 3])
            })
            .collect();
        for (k, rik) in ri.iter_mut().enumerate() {
            let (before, after) = (&e[k.saturating_sub(bend)], &e[(k + bend).min(m - 1)]);
            let around = [0, 1, 2].map(|a| 0.5 * (before[a] + after[a]));
            *rik = norm3(&sub3(&e[k], &around));
        }
    }
    Ok(relative_to_the_set(&r, SCALE_WINDOW))
}

/// Each demonstration's largest bend relative to the set's scale at the same phase, that ratio
/// relative to its median over the set (module docs). `r[i][k]`: demonstration `i`'s bend at
/// phase `k`.
fn relative_to_the_set(r: &[Vec<f64>], window: f64) -> Vec<Departure> {
    let m = r.first().map_or(0, Vec::len);
    if m == 0 {
        return Vec::new();
    }
    let w = ((window * (m - 1) as f64).round() as usize).max(1);
    // Each demonstration's largest bend within the window around each phase.
    let envelope: Vec<Vec<f64>> = r
        .iter()
        .map(|ri| {
            (0..m)
                .map(|k| {
                    ri[k.saturating_sub(w)..=(k + w).min(m - 1)]
                        .iter()
                        .fold(0.0f64, |a, b| a.max(*b))
                })
                .collect()
        })
        .collect();
    let mut column = Vec::with_capacity(r.len());
    let mut scale: Vec<f64> = (0..m)
        .map(|k| {
            column.clear();
            column.extend(envelope.iter().map(|e| e[k]));
            median(&mut column)
        })
        .collect();
    let mut sorted = scale.clone();
    let typical = median(&mut sorted).max(1e-12);
    for s in &mut scale {
        *s = s.max(typical);
    }
    let mut out: Vec<Departure> = r
        .iter()
        .map(|ri| {
            let (mut excess, mut at) = (0.0f64, 0usize);
            for (k, (rik, sk)) in ri.iter().zip(&scale).enumerate() {
                if rik / sk > excess {
                    excess = rik / sk;
                    at = k;
                }
            }
            Departure {
                distance: ri[at],
                phase: at as f64 / (m - 1).max(1) as f64,
                excess,
                scale: scale[at],
            }
        })
        .collect();
    column.clear();
    column.extend(out.iter().map(|d| d.excess));
    let set_median = median(&mut column).max(1e-12);
    for d in &mut out {
        d.excess /= set_median;
    }
    out
}

/// The demonstrations of `set` that depart from the others (module docs: distance and threshold).
pub fn outliers(set: &DemonstrationSet) -> Result<Vec<Outlier>, DemoError> {
    let n = set.demonstrations.len();
    let d = departures(set)?;
    if d.is_empty() {
        return Ok(Vec::new());
    }
    let duration = set.demonstrations.iter().map(|t| t.duration()).sum::<f64>() / n as f64;
    Ok(d.iter()
        .enumerate()
        .filter(|(_, x)| x.excess > OUTLIER_RATIO && x.distance > OUTLIER_FLOOR_M)
        .map(|(index, x)| Outlier {
            index,
            distance: x.distance,
            reason: format!(
                "bends {:.0} mm away from the other {} demonstrations' path, at {:.0} % of the \
                 motion (t = {:.1} s of {:.1} s), where the set's bends reach {:.0} mm: {:.1} \
                 times the set's median excess over its bends (an outlier bends more than \
                 {OUTLIER_RATIO} times that, and more than {:.0} mm)",
                x.distance * 1e3,
                n - 1,
                x.phase * 100.0,
                x.phase * duration,
                duration,
                x.scale * 1e3,
                x.excess,
                OUTLIER_FLOOR_M * 1e3,
            ),
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learning::demo::Trajectory;
    use crate::learning::sample::{detour, valve_grip_demos, SampleSpec};
    use crate::learning::skill::{learn, learn_excluding, LearnParams};

    /// Five identical straight moves along x, one with an 8 cm bump across over 40 % of the motion:
    /// the others bend by nothing, the bumped one at its peak by the peak less the bump's mean
    /// height a bend window before and after (sin^2 bump: 80 mm x sin^2(pi x 0.15 / 0.4), 68 mm),
    /// and only it is flagged.
    #[test]
    fn a_bump_across_identical_moves_bends_by_its_peak_less_its_flanks() {
        let n = 201;
        let straight = Trajectory {
            t: (0..n).map(|k| k as f64 * 0.05).collect(),
            position: (0..n).map(|k| [k as f64 * 0.005, 0.0, 0.3]).collect(),
            orientation: vec![[1.0, 0.0, 0.0, 0.0]; n],
        };
        let mut set = DemonstrationSet {
            demonstrations: vec![straight; 5],
        };
        detour(&mut set.demonstrations[2], [0.0, 0.08, 0.0], 0.3, 0.7);
        let d = departures(&set).unwrap();
        let w = (BEND_WINDOW * (OUTLIER_SAMPLES - 1) as f64).round() / (OUTLIER_SAMPLES - 1) as f64;
        let bend = 0.08 * (std::f64::consts::PI * w / 0.4).sin().powi(2);
        for (i, x) in d.iter().enumerate() {
            if i == 2 {
                assert!((x.distance - bend).abs() < 1e-3, "{x:?} vs {bend}");
                assert!((x.phase - 0.5).abs() < 0.01, "{x:?}");
            } else {
                assert!(x.distance < 1e-12, "{i}: {x:?}");
            }
        }
        let o = outliers(&set).unwrap();
        assert_eq!(o.len(), 1, "{o:#?}");
        assert_eq!(o[0].index, 2);
        assert!(
            o[0].reason
                .starts_with(&format!("bends {:.0} mm away from the other 4", bend * 1e3)),
            "{}",
            o[0].reason
        );
        // Three demonstrations cannot say which one departs.
        set.demonstrations.truncate(3);
        assert!(outliers(&set).unwrap().is_empty());
    }

    /// The case on generated sets: one of six demonstrations detoured. Clean sets of six
    /// (seeds 1-5) flag nothing; with demonstration 3 of seed 1 detoured by 15 cm across the path
    /// (the generated sets' median bends are 22-40 mm, the largest up to 70 mm, docs/learning.md
    /// "Outliers"), it alone is flagged, and learning without it gives exactly the skill of the
    /// other five.
    #[test]
    fn a_detoured_demonstration_among_six_is_flagged_and_can_be_left_out() {
        let spec = |seed| SampleSpec {
            rate_hz: 20.0,
            seed,
            ..SampleSpec::default()
        };
        for seed in 1..=5 {
            let o = outliers(&valve_grip_demos(&spec(seed))).unwrap();
            assert!(o.is_empty(), "seed {seed}: {o:#?}");
        }
        let clean = valve_grip_demos(&spec(1));
        let mut set = clean.clone();
        detour(&mut set.demonstrations[3], [0.0, 0.15, 0.0], 0.3, 0.6);
        let p = LearnParams {
            rate_hz: 20.0,
            ..LearnParams::default()
        };
        let (with, report) = learn(&set, &p).unwrap();
        assert_eq!(report.outliers.len(), 1, "{:#?}", report.outliers);
        assert_eq!(report.outliers[0].index, 3);
        assert!(
            report.outliers[0].distance > 0.1,
            "{:?}",
            report.outliers[0]
        );
        assert!(report.excluded.is_empty());
        let (without, r) = learn_excluding(&set, &[3], &p).unwrap();
        let five = DemonstrationSet {
            demonstrations: [0, 1, 2, 4, 5]
                .map(|i| set.demonstrations[i].clone())
                .to_vec(),
        };
        let (of_five, _) = learn(&five, &p).unwrap();
        assert_eq!(without, of_five);
        assert_ne!(with, of_five);
        assert_eq!(r.excluded, vec![3]);
        assert_eq!(r.demonstrations, 5);
        // Still flagged (over the set as given), so the operator sees why it was left out.
        assert_eq!(r.outliers, report.outliers);
        let v = serde_json::to_value(&r).unwrap();
        assert_eq!(v["outliers"][0]["index"], 3);
        assert!(v["outliers"][0]["distance"].is_f64() && v["outliers"][0]["reason"].is_string());
    }

    /// An 8 cm slip in the middle of the motion, among six generated demonstrations whose swaying
    /// base makes every one of them bend by 30-40 mm early on: measured against the set's scale at
    /// its own phase it stands out (excess 2.6-2.9), where against one figure for the whole motion
    /// (the set's median bend) it did not (2.3-2.5 times it, under the 2.5 then required). The
    /// probe's sets (`outlier_probe`: seed % 5 picks the direction, seed % 6 the start).
    #[test]
    fn an_8_cm_slip_is_measured_against_the_sets_variation_at_its_own_phase() {
        for (seed, dir) in [(2u64, [0.0, 0.707, 0.707]), (8, [0.0, -1.0, 0.0])] {
            let spec = SampleSpec {
                rate_hz: 50.0,
                seed,
                ..SampleSpec::default()
            };
            let clean = valve_grip_demos(&spec);
            assert!(outliers(&clean).unwrap().is_empty(), "seed {seed}");
            let mut set = clean;
            let from = 0.2 + 0.05 * (seed % 6) as f64;
            detour(
                &mut set.demonstrations[2],
                dir.map(|a| a * 0.08),
                from,
                from + 0.3,
            );
            let d = departures(&set).unwrap();
            let mut bends: Vec<f64> = d.iter().map(|x| x.distance).collect();
            let median_bend = median(&mut bends);
            // The former test: more than 2.5 times the set's median bend.
            assert!(d[2].distance < 2.5 * median_bend, "seed {seed}: {d:?}");
            let o = outliers(&set).unwrap();
            assert_eq!(o.len(), 1, "seed {seed}: {o:#?}");
            assert_eq!(o[0].index, 2, "seed {seed}: {o:#?}");
            assert!(
                d[2].excess > OUTLIER_RATIO && d[2].scale < d[2].distance,
                "{d:?}"
            );
        }
    }

    #[test]
    fn leaving_out_what_is_not_there_is_refused() {
        let set = valve_grip_demos(&SampleSpec {
            rate_hz: 10.0,
            ..SampleSpec::default()
        });
        let p = LearnParams::default();
        for (exclude, says) in [
            (
                vec![6],
                "demonstration 6 does not exist (the set has 6, numbered from 0)",
            ),
            (vec![1, 1], "a demonstration is left out twice"),
            ((0..6).collect(), "all 6 demonstrations are left out"),
        ] {
            let e = learn_excluding(&set, &exclude, &p).unwrap_err().to_string();
            assert!(e.contains(says), "{exclude:?}: {e}");
        }
    }
}
