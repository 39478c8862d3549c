//! The GMR typical trajectory of the aligned demonstrations and its band (UDMP's reference, and the
//! shared reference both methods are reported against).
//!
//! Orientation encoding for the GMM: every quaternion `q` becomes the rotation vector
//! `r = 2 log(q * conj(g_ref))` in the tangent space at `g_ref`, the normalised mean of the
//! demonstrations' final orientations (they all end gripping the same valve, so `r` stays small and
//! far from the cut at 180 degrees). GMR's mean `r(t)` maps back with `q = exp(r / 2) * g_ref`, which
//! is a unit quaternion by construction; the band's orientation variance is the GMR variance of `r`
//! (rad^2 per axis).

use super::encode::encode_both;
use super::{GmmState, GmrBand, LearnError, LearnParams};
use crate::learning::align::Aligned;
use crate::learning::demo::Trajectory;
use crate::learning::gmr::Gmr;
use crate::math::{local_quadratic, qnormalize, rotate_by, rotation_error, Quat, Vec3};
use nalgebra::SVector;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

pub(super) struct Typical {
    pub(super) k_p: usize,
    pub(super) k_o: usize,
    pub(super) curve_p: Vec<(usize, f64)>,
    pub(super) curve_o: Vec<(usize, f64)>,
    pub(super) g_ref: Quat,
    pub(super) traj: Trajectory,
    pub(super) band: GmrBand,
}

/// GMM rows `[t, v, v', v'']` of every demonstration's series `v` (as many derivative orders as
/// `D = 1 + 3 (orders + 1)` holds) at the sample indices `picks` of the time base `t` (step `dt`).
/// The values are the series' own samples; the derivatives come from a local quadratic over
/// `2 half + 1` samples (a Savitzky-Golay differentiator; `half` 1 = central differences).
pub fn state_points<const D: usize>(
    t: &[f64],
    series: &[Vec<Vec3>],
    picks: &[usize],
    dt: f64,
    half: usize,
) -> Vec<SVector<f64, D>> {
    let orders = (D - 1) / 3 - 1;
    let mut out = Vec::with_capacity(picks.len() * series.len());
    for v in series {
        let (_, d1, d2) = if orders > 0 {
            local_quadratic(v, dt, half)
        } else {
            (Vec::new(), Vec::new(), Vec::new())
        };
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

/// The phase of the point in bin `j` of `m` that takes slot `slot` of the bin's `n` (one per
/// demonstration): `u = (j + (slot + shift) / n) / m`, `shift` in (0, 1). Every demonstration
/// covers each of the `m` equal bins of the phase once, and the demonstrations take turns within a
/// bin, so the `n m` points lie at `n m` distinct, evenly spread instants, none at exactly 0 or 1.
pub fn staggered_phase(slot: usize, n: usize, j: usize, m: usize, shift: f64) -> f64 {
    (j as f64 + (slot as f64 + shift) / n.max(1) as f64) / m.max(1) as f64
}

/// `slots[j][i]`: the slot of demonstration `i` in bin `j` of `m` ([`staggered_phase`]), a
/// permutation of `0..n` shuffled anew for every bin (seeded by `run`). With one fixed order a
/// demonstration would sit at the same place in every bin, so whatever sets it apart from the
/// others (its sway, its offset) would recur once per bin as a sawtooth in time that the GMM's
/// components, a few bins wide, partly follow: with 10 points each from 100 demonstrations (bins
/// of 1.1 s) the reproduction was 0.5 mm further from their mean per axis (medians over 4 sets:
/// 1.28 0.99 1.01 mm in one order, 0.75 0.50 0.54 shuffled).
pub fn staggered_slots(n: usize, m: usize, run: usize) -> Vec<Vec<usize>> {
    let mut rng = ChaCha8Rng::seed_from_u64(run as u64);
    (0..m)
        .map(|_| {
            let mut p: Vec<usize> = (0..n).collect();
            p.shuffle(&mut rng);
            p
        })
        .collect()
}

/// Linear interpolation of a series sampled uniformly over the phase [0, 1].
fn interpolate(v: &[Vec3], u: f64) -> Vec3 {
    let last = v.len().saturating_sub(1);
    if last == 0 {
        return v.first().copied().unwrap_or([0.0; 3]);
    }
    let x = (u.clamp(0.0, 1.0) * last as f64).min(last as f64);
    let a = (x.floor() as usize).min(last - 1);
    let f = x - a as f64;
    [0, 1, 2].map(|k| v[a][k] + f * (v[a + 1][k] - v[a][k]))
}

/// The share of the duration at each end whose GMM points are also mirrored beyond that end
/// ([`staggered_state_points`]): 0.33 s of an 11 s skill, about the standard deviation in time of
/// the components there (0.06-0.3 s). Measured 0.02-0.08 (docs/learning.md, "Set size").
pub const END_REFLECTION: f64 = 0.03;

/// GMM rows `[t, v, v', v'']` (as many derivative orders as `D = 1 + 3 (orders + 1)` holds) of
/// every demonstration's series `v`, sampled uniformly over `duration`, at `m` staggered phases per
/// demonstration ([`staggered_phase`]): values and derivatives (a local quadratic over
/// `2 half + 1` samples of the series) interpolated linearly between the series' samples. Points
/// within [`END_REFLECTION`] of either end are also mirrored through that end of their own
/// demonstration: `(t, v)` near the start adds `(-t, 2 v(0) - v)` (velocity kept, acceleration
/// negated, as the mirrored curve's own derivatives), and likewise about `(T, v(T))`.
///
/// Why staggered: sampled at common instants, all demonstrations put a point at every instant of
/// one grid, so every slice of the data at one grid instant has zero spread in `t` (and, after
/// endpoint alignment, zero spread in position too at `t = 0` and `t = T`). EM can then shrink a
/// component onto a slice until only `reg_covar` bounds it, and the likelihood it gains grows with
/// the number of points in the slice, that is with the number of demonstrations; with 50 of them
/// BIC keeps such a component at `t = 0`, and the GMR mean jumps from it to its neighbours' within
/// a few milliseconds (docs/learning.md, "Set size").
///
/// Why mirrored: the components at either end see data on one side only, and GMR's mean is linear
/// in `t` within each component, so where the motion curves there (it starts and ends at rest) the
/// mean at the end is the component's line extrapolated: 1-7 mm off the demonstrations' mean start
/// and 1-3 mm off their mean end, in the direction of travel. Each DMP reproduction starts at its
/// reference's start, so that offset becomes a transient fading with the phase. Mirrored, the data
/// near an end are point-symmetric about it and the end components' lines pass through it.
pub fn staggered_state_points<const D: usize>(
    duration: f64,
    series: &[Vec<Vec3>],
    m: usize,
    (run, runs): (usize, usize),
    half: usize,
) -> Vec<SVector<f64, D>> {
    let orders = (D - 1) / 3 - 1;
    let n = series.len();
    let slots = staggered_slots(n, m, run);
    let shift = (run as f64 + 0.5) / runs.max(1) as f64;
    let mut out = Vec::with_capacity(m * n + m * n / 5);
    for (i, v) in series.iter().enumerate() {
        let (Some(first), Some(last)) = (v.first().copied(), v.last().copied()) else {
            continue;
        };
        let dt = duration / (v.len().saturating_sub(1).max(1)) as f64;
        let (_, d1, d2) = if orders > 0 {
            local_quadratic(v, dt, half)
        } else {
            (Vec::new(), Vec::new(), Vec::new())
        };
        for (j, bin) in slots.iter().enumerate() {
            let u = staggered_phase(bin[i], n, j, m, shift);
            let mut row = SVector::<f64, D>::zeros();
            row[0] = u * duration;
            let x = interpolate(v, u);
            let x1 = if orders >= 1 {
                interpolate(&d1, u)
            } else {
                [0.0; 3]
            };
            let x2 = if orders >= 2 {
                interpolate(&d2, u)
            } else {
                [0.0; 3]
            };
            for a in 0..3 {
                row[1 + a] = x[a];
                if orders >= 1 {
                    row[4 + a] = x1[a];
                }
                if orders >= 2 {
                    row[7 + a] = x2[a];
                }
            }
            out.push(row);
            for (near, t_end, v_end) in [
                (u < END_REFLECTION, 0.0, first),
                (u > 1.0 - END_REFLECTION, duration, last),
            ] {
                if near {
                    let mut r = row;
                    r[0] = 2.0 * t_end - row[0];
                    for a in 0..3 {
                        r[1 + a] = 2.0 * v_end[a] - row[1 + a];
                        if orders >= 2 {
                            r[7 + a] = -row[7 + a];
                        }
                    }
                    out.push(r);
                }
            }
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

/// The GMR typical trajectory (on `fine.t`) and its band, from GMMs over the state `params.gmm_state`.
///
/// Every demonstration contributes [`LearnParams::points_per_demo`] points at staggered phases
/// ([`staggered_state_points`]), interpolated in `fine` (at `rate_hz`); the derivative states
/// differentiate `fine` by a local quadratic over +-`derivative_smoothing_s` (enough samples to
/// smooth the sensor noise), or with `derivative_smoothing_s` = 0 by plain central differences on
/// `coarse` (the `gmm_points` grid: no smoothing beyond the resampling's own).
pub(super) fn typical(
    coarse: &Aligned,
    fine: &Aligned,
    params: &LearnParams,
) -> Result<Typical, LearnError> {
    let (src, half) = if params.gmm_state != GmmState::Pose && params.derivative_smoothing_s == 0.0
    {
        (coarse, 1)
    } else {
        let half = ((params.derivative_smoothing_s * params.rate_hz).round() as usize).max(1);
        (fine, half)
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
    let sampled = Sampled {
        al: src,
        points: params.points_per_demo(fine.demos.len()),
        half,
        g_ref,
    };
    match params.gmm_state {
        GmmState::Pose => typical_over::<4>(&sampled, &fine.t, params),
        GmmState::PoseVelocity => typical_over::<7>(&sampled, &fine.t, params),
        GmmState::PoseVelocityAcceleration => typical_over::<10>(&sampled, &fine.t, params),
    }
}

/// Where the typical trajectory's GMM samples come from: `points` staggered phases per
/// demonstration ([`staggered_state_points`]) of these aligned demonstrations, differentiated over
/// `2 half + 1` samples, orientations in the tangent space at `g_ref`.
struct Sampled<'a> {
    al: &'a Aligned,
    points: usize,
    half: usize,
    g_ref: Quat,
}

fn typical_over<const D: usize>(
    src: &Sampled,
    fine_t: &[f64],
    params: &LearnParams,
) -> Result<Typical, LearnError> {
    let (al, g_ref) = (src.al, src.g_ref);
    let positions: Vec<Vec<Vec3>> = al.demos.iter().map(|d| d.position.clone()).collect();
    let rotations: Vec<Vec<Vec3>> = al
        .demos
        .iter()
        .map(|d| {
            d.orientation
                .iter()
                .map(|q| rotation_error(q, &g_ref))
                .collect()
        })
        .collect();
    let runs = params.em_runs.max(1);
    let sample = |series: &[Vec<Vec3>]| -> Vec<Vec<SVector<f64, D>>> {
        (0..runs)
            .map(|r| {
                staggered_state_points::<D>(al.duration, series, src.points, (r, runs), src.half)
            })
            .collect()
    };
    let (pts_p, pts_o) = (sample(&positions), sample(&rotations));
    let scale = params.bic_scale(al.demos.len());
    // Bounded: every run's model is refined on all `gmm_points` per demonstration.
    let full = (src.points < params.gmm_points).then(|| {
        let all = |series: &[Vec<Vec3>]| {
            staggered_state_points::<D>(al.duration, series, params.gmm_points, (0, 1), src.half)
        };
        (all(&positions), all(&rotations))
    });
    let full_refs = full.as_ref().map(|(p, o)| (p.as_slice(), o.as_slice()));
    let (enc_p, enc_o) = encode_both(&pts_p, &pts_o, full_refs, scale, params, runs)?;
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
        band.orientation_mean
            .push(rotate_by(&[r[1], r[2], r[3]], &g_ref));
        band.orientation_var
            .push([rc[(1, 1)], rc[(2, 2)], rc[(3, 3)]]);
    }
    Ok(Typical {
        k_p: enc_p.sweep.best_k,
        k_o: enc_o.sweep.best_k,
        curve_p: enc_p.sweep.curve,
        curve_o: enc_o.sweep.curve,
        g_ref,
        traj: Trajectory {
            t: fine_t.to_vec(),
            position,
            orientation,
        },
        band,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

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
                assert!(
                    (r10[4 + k] - v(ti)[k]).abs() < 1e-12,
                    "velocity {k} at {ti}"
                );
                assert!(
                    (r10[7 + k] - a[k]).abs() < 1e-10,
                    "acceleration {k} at {ti}"
                );
            }
        }
        let p7 = state_points::<7>(&t, &series, &picks, dt, 1);
        assert!((p7[2][4] - v(t[20])[0]).abs() < 1e-12);
    }

    #[test]
    fn staggered_phases_are_distinct_evenly_spread_and_inside_the_ends() {
        let (n, m) = (3, 4);
        let mut u: Vec<f64> = (0..n)
            .flat_map(|i| (0..m).map(move |j| staggered_phase(i, n, j, m, 0.5)))
            .collect();
        u.sort_by(f64::total_cmp);
        for (k, v) in u.iter().enumerate() {
            // The union is the midpoints of n m equal bins: no two demonstrations share an instant.
            assert!((v - (k as f64 + 0.5) / 12.0).abs() < 1e-12, "{k}: {v}");
        }
        // Each demonstration has one point per 1/m bin.
        for i in 0..n {
            for j in 0..m {
                let v = staggered_phase(i, n, j, m, 0.5);
                assert!(v > j as f64 / m as f64 && v < (j + 1) as f64 / m as f64);
            }
        }
    }

    #[test]
    fn staggered_points_interpolate_and_mirror_through_each_end() {
        // Two series on 201 samples over 10 s: a parabola and the same shifted by 1 m.
        let duration = 10.0;
        let f = |t: f64, c: f64| [c + 0.1 * t * t, -0.2 * t, 0.5];
        let series: Vec<Vec<Vec3>> = [0.0, 1.0]
            .iter()
            .map(|c| (0..201).map(|k| f(k as f64 * 0.05, *c)).collect())
            .collect();
        let m = 50;
        let pts = staggered_state_points::<10>(duration, &series, m, (0, 1), 3);
        let (inside, mirrored): (Vec<&SVector<f64, 10>>, Vec<&SVector<f64, 10>>) =
            pts.iter().partition(|r| (0.0..=duration).contains(&r[0]));
        assert_eq!(inside.len(), 2 * m);
        // Phases within END_REFLECTION (3 %) of an end, in bins of 2 %: series 0 at 0.5 % and
        // 2.5 %, series 1 at 1.5 % (its next at 3.5 %), and likewise at the other end.
        assert_eq!(mirrored.len(), 6, "{mirrored:?}");
        for r in &inside {
            let c = if r[1] - 0.1 * r[0] * r[0] > 0.5 {
                1.0
            } else {
                0.0
            };
            let want = f(r[0], c);
            // Linear interpolation of a parabola sampled every 0.05 s: within 0.1 * 0.05^2 / 4.
            assert!((r[1] - want[0]).abs() < 1e-4 && (r[2] - want[1]).abs() < 1e-12);
            assert!((r[4] - 0.2 * r[0]).abs() < 1e-9, "velocity {r:?}");
            assert!((r[7] - 0.2).abs() < 1e-9, "acceleration {r:?}");
        }
        for r in &mirrored {
            // Mirrored through (0, v(0)) or (T, v(T)) of its own series; the original is the one
            // point at the mirrored instant (staggered: no two share one).
            let t_end = if r[0] < 0.0 { 0.0 } else { duration };
            let o = inside
                .iter()
                .find(|o| (o[0] - (2.0 * t_end - r[0])).abs() < 1e-12)
                .expect("the mirrored point's original");
            let c = (o[1] - 0.1 * o[0] * o[0]).round();
            let end = f(t_end, c);
            for a in 0..3 {
                assert!((r[1 + a] - (2.0 * end[a] - o[1 + a])).abs() < 1e-12);
                assert_eq!(r[4 + a], o[4 + a], "velocity kept");
                assert_eq!(r[7 + a], -o[7 + a], "acceleration negated");
            }
        }
    }
}
