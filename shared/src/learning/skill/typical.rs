//! The GMR typical trajectory of the aligned demonstrations and its band (UDMP's reference, and the
//! shared reference both methods are reported against).
//!
//! Orientation encoding for the GMM: every quaternion `q` becomes the rotation vector
//! `r = 2 log(q * conj(g_ref))` in the tangent space at `g_ref`, the normalised mean of the
//! demonstrations' final orientations (they all end gripping the same valve, so `r` stays small and
//! far from the cut at 180 degrees). GMR's mean `r(t)` maps back with `q = exp(r / 2) * g_ref`, which
//! is a unit quaternion by construction; the band's orientation variance is the GMR variance of `r`
//! (rad^2 per axis).

use super::encode::{encode_both, pick};
use super::{GmmState, GmrBand, LearnError, LearnParams};
use crate::learning::align::Aligned;
use crate::learning::demo::Trajectory;
use crate::learning::gmr::Gmr;
use crate::math::{local_quadratic, qnormalize, rotate_by, rotation_error, Quat, Vec3};
use nalgebra::SVector;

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
/// `Pose` fits the `gmm_points` samples per demonstration of `coarse`. The derivative states fit the
/// same number of samples, evenly picked from `fine` (at `rate_hz`), with derivatives from a local
/// quadratic over +-`derivative_smoothing_s` there (enough samples to smooth the sensor noise); with
/// `derivative_smoothing_s` = 0 they take plain central differences on `coarse` instead (no
/// smoothing beyond the resampling's own).
pub(super) fn typical(
    coarse: &Aligned,
    fine: &Aligned,
    params: &LearnParams,
) -> Result<Typical, LearnError> {
    let all = |al: &Aligned| (0..al.t.len()).collect::<Vec<usize>>();
    let (src, picks, half) =
        if params.gmm_state == GmmState::Pose || params.derivative_smoothing_s == 0.0 {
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
    let sampled = Sampled {
        al: src,
        picks: &picks,
        half,
        g_ref,
    };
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
}
