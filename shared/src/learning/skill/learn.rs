//! [`learn`]: a skill from demonstrations, by UDMP or by the baseline.
//!
//! UDMP (the paper's method): align the demonstrations in time, fit one GMM over `[t, position]` and
//! one over `[t, orientation]` (BIC picks K), take the GMR typical trajectory, and learn it with the
//! extended position DMP and the quaternion DMP.
//!
//! Baseline `dmp` (the paper's reference [12]): the target forcing term of every (time-aligned,
//! lightly smoothed) demonstration is computed with its own start and goal; all `(s, f(s))` pairs
//! are stacked, one GMM per part (position, orientation) is fitted over them (BIC again), and the
//! GMR `E[f | s]` is the forcing term. The transformation systems are the same as UDMP's.
//!
//! Both methods are reported against the same two references (the contracts' learn report): the GMR
//! typical trajectory and the plain mean of the aligned demonstrations, each reproduced from the
//! reference's own start (position and velocity) to its own goal over its duration.

use super::encode::{encode_both, pick, Encoded};
use super::report::{
    named_set_warnings, pose_at, reference_start_velocity, reproduce, START_VELOCITY_WINDOW_S,
};
use super::typical::typical;
use super::{
    ForcingSpec, GmmSpec, LearnError, LearnParams, LearnReport, Method, PartSpec, Skill, Timings,
    SKILL_FORMAT, SKILL_VERSION,
};
use crate::learning::align::{align, Aligned};
use crate::learning::demo::{DemonstrationSet, Trajectory};
use crate::learning::dmp::{position_targets, Basis};
use crate::learning::gmm::EmOptions;
use crate::learning::outliers::outliers;
use crate::learning::qdmp::orientation_targets;
use crate::math::{local_quadratic, qdot, rotate_by, rotation_error, Quat, Vec3};
use nalgebra::SVector;

/// Smooths orientations with a local quadratic in the tangent space at the last sample.
fn smooth_orientation(q: &[Quat], dt: f64, half: usize) -> Vec<Quat> {
    let Some(g) = q.last().copied() else {
        return Vec::new();
    };
    let r: Vec<Vec3> = q.iter().map(|qi| rotation_error(qi, &g)).collect();
    let (val, _, _) = local_quadratic(&r, dt, half);
    val.iter().map(|ri| rotate_by(ri, &g)).collect()
}

/// The baseline's forcing-term GMMs: stacked (s, f_d(s)) of every demonstration.
fn baseline_sweeps(
    fine: &Aligned,
    params: &LearnParams,
) -> Result<(Encoded<4>, Encoded<4>), LearnError> {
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
        for i in pick(n, params.points_per_demo(fine.demos.len())) {
            pts_p.push(SVector::<f64, 4>::new(
                tp.s[i], tp.f[i][0], tp.f[i][1], tp.f[i][2],
            ));
            pts_o.push(SVector::<f64, 4>::new(
                to.s[i], to.f[i][0], to.f[i][1], to.f[i][2],
            ));
        }
    }
    // The baseline samples every demonstration's forcing term at the same phases (as its
    // reference [12] does), so its points are not scaled for BIC: one sample stands for itself.
    // Its k-means start is the plain one (all dimensions alike), as published: the time weight
    // is UDMP's ([`super::params::TYPICAL_KMEANS_TIME_WEIGHT`]).
    let params = &LearnParams {
        em: EmOptions {
            kmeans_time_weight: 1.0,
            ..params.em
        },
        ..params.clone()
    };
    encode_both(
        &[pts_p],
        &[pts_o],
        None,
        1.0,
        params,
        params.baseline_em_runs,
    )
}

/// Learns a skill from demonstrations. Pure: the caller times it and fills `timings_ms`.
pub fn learn(
    demos: &DemonstrationSet,
    params: &LearnParams,
) -> Result<(Skill, LearnReport), LearnError> {
    learn_excluding(demos, &[], params)
}

/// [`learn`] from the demonstrations of `given` other than those at the indices in `exclude`. The
/// report's outliers are those of the set as given, its warnings those of the demonstrations
/// learned from, both naming demonstrations by their index in `given`.
pub fn learn_excluding(
    given: &DemonstrationSet,
    exclude: &[usize],
    params: &LearnParams,
) -> Result<(Skill, LearnReport), LearnError> {
    params.check()?;
    given.validate()?;
    let n_given = given.demonstrations.len();
    let mut excluded = exclude.to_vec();
    excluded.sort_unstable();
    if let Some(bad) = excluded.iter().find(|i| **i >= n_given) {
        return Err(LearnError::Exclude(format!(
            "demonstration {bad} does not exist (the set has {n_given}, numbered from 0)"
        )));
    }
    if excluded.windows(2).any(|w| w[0] == w[1]) {
        return Err(LearnError::Exclude(
            "a demonstration is left out twice".to_string(),
        ));
    }
    let kept: Vec<usize> = (0..n_given)
        .filter(|i| excluded.binary_search(i).is_err())
        .collect();
    if kept.is_empty() {
        return Err(LearnError::Exclude(format!(
            "all {n_given} demonstrations are left out: nothing to learn from"
        )));
    }
    let outliers = outliers(given)?;
    let subset;
    let demos = if excluded.is_empty() {
        given
    } else {
        subset = DemonstrationSet {
            demonstrations: kept
                .iter()
                .map(|i| given.demonstrations[*i].clone())
                .collect(),
        };
        &subset
    };
    let mean_duration = demos
        .demonstrations
        .iter()
        .map(Trajectory::duration)
        .sum::<f64>()
        / demos.demonstrations.len() as f64;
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
                    forcing: ForcingSpec::Basis {
                        n: params.basis,
                        overlap: params.basis_overlap,
                        fit: params.weight_fit,
                        weights: wp,
                    },
                },
                PartSpec {
                    gains: params.orientation,
                    forcing: ForcingSpec::Basis {
                        n: params.basis,
                        overlap: params.basis_overlap,
                        fit: params.weight_fit,
                        weights: wo,
                    },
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
                PartSpec {
                    gains: params.position,
                    forcing: ForcingSpec::Gmr {
                        gmm: GmmSpec::from_gmm(&sp.model),
                    },
                },
                PartSpec {
                    gains: params.orientation,
                    forcing: ForcingSpec::Gmr {
                        gmm: GmmSpec::from_gmm(&so.model),
                    },
                },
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
        warnings: named_set_warnings(demos, &kept),
        outliers,
        excluded,
    };
    Ok((skill, report))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learning::sample::{valve_grip_demos, SampleSpec};
    use crate::learning::skill::test_support::{demos, dist, learned};
    use crate::learning::skill::{GmmState, RolloutSpec};

    #[test]
    fn udmp_reproduces_the_typical_trajectory_within_the_papers_table_3() {
        let (_, r) = learned(Method::Udmp);
        let e = r.reproduction_vs_typical.rmse;
        // Paper, Table 3 UDMP: x 1.6 mm, y 0.7, z 0.7; roll 3.0, pitch 5.7, yaw 7.2 mrad; and < 0.5 mm.
        assert!(e.x < 0.5e-3 && e.y < 0.5e-3 && e.z < 0.5e-3, "{e:?}");
        assert!(
            e.roll < 3.0e-3 && e.pitch < 5.7e-3 && e.yaw < 7.2e-3,
            "{e:?}"
        );
        assert_eq!(r.bic_position.len(), 20);
        assert_eq!(r.bic_orientation.len(), 20);
        assert!(r.k_position >= 2 && r.k_orientation >= 2);
        assert_eq!(
            r.bic_position[r.k_position - 1].1,
            r.bic_position
                .iter()
                .map(|b| b.1)
                .fold(f64::INFINITY, f64::min)
        );
    }

    /// The learning goal "UDMP's reproduction_vs_mean RMSE is below the baseline's on every position
    /// axis", on the example file's set (seed 1 at 50 Hz) and three more. It failed with the GMR of
    /// one EM run (its components split the demonstrations differently along the trajectory:
    /// medians 2.12 / 1.50 / 1.64 mm off the mean over 21 sets, on all three axes below the
    /// baseline on 5); with 8 pooled runs (the default `em_runs`) it holds on 20 of 21 sets
    /// (docs/learning.md, "Pooled EM runs"; `fidelity_probe runs`).
    #[test]
    fn udmp_is_closer_to_the_mean_than_the_baseline_on_every_position_axis() {
        let mut failures = Vec::new();
        for seed in [1u64, 2, 3, 11] {
            let set = valve_grip_demos(&SampleSpec {
                rate_hz: 50.0,
                seed,
                ..SampleSpec::default()
            });
            let (_, u) = learn(&set, &LearnParams::default()).unwrap();
            let (_, b) = learn(
                &set,
                &LearnParams {
                    method: Method::Dmp,
                    ..LearnParams::default()
                },
            )
            .unwrap();
            let (u, b) = (u.reproduction_vs_mean.rmse, b.reproduction_vs_mean.rmse);
            for (axis, ue, be) in [("x", u.x, b.x), ("y", u.y, b.y), ("z", u.z, b.z)] {
                if ue >= be {
                    failures.push(format!(
                        "seed {seed} {axis}: udmp {:.2} mm >= dmp {:.2} mm",
                        ue * 1e3,
                        be * 1e3
                    ));
                }
            }
        }
        assert!(failures.is_empty(), "{failures:?}");
    }

    /// The set-size issue: with 50 demonstrations of ~1000 samples the skill was worse than with
    /// 20 (reproduction vs typical 1.3 / 0.2 / 0.8 mm RMSE, 5.3 / 0.9 / 3.1 mm max on seed 1; vs
    /// mean 7.65 / 1.45 / 4.67 mm; start velocity 0.1 m/s from a kink at t = 0). Over set sizes
    /// 2 to 50 and three seeds: vs typical under 0.5 mm RMSE and 2 mm max per axis, vs mean
    /// under 2.5 mm per axis, no start velocity above 30 mm/s per axis (the demonstrations start
    /// near rest), and the 50-demonstration skill no further from the mean than the
    /// 6-demonstration one plus 0.5 mm (docs/learning.md, "Set size").
    #[test]
    fn quality_does_not_fall_as_demonstrations_are_added() {
        // The Python peer's GMR typical trajectory against the plain mean on the same sets (RMSE
        // x y z, mm; seeds 1-3 by row, 2 / 3 / 6 / 20 / 50 demonstrations by column), measured
        // with `DUMP=/tmp/sets SEEDS=1,2,3 cargo run --release -p shared --example set_sizes`
        // and then `bench/peer_gmr_vs_mean.py /tmp/sets/*.json` (scikit-learn 1.9.1, gmr 2.0.3;
        // docs/learning.md, "Set size"). UDMP must come within it + 0.5 mm on every set and axis.
        const PEER_MM: [[[f64; 3]; 5]; 3] = [
            [
                [1.38, 1.14, 1.94],
                [1.52, 1.75, 1.81],
                [1.21, 2.25, 2.41],
                [0.92, 0.57, 0.83],
                [0.40, 0.29, 0.33],
            ],
            [
                [2.60, 1.26, 1.92],
                [1.71, 0.94, 1.12],
                [1.76, 1.04, 1.45],
                [1.02, 0.60, 1.26],
                [0.63, 0.35, 0.55],
            ],
            [
                [1.45, 1.62, 1.21],
                [4.38, 2.23, 2.09],
                [2.57, 1.63, 1.47],
                [1.06, 0.97, 0.87],
                [0.39, 0.38, 0.27],
            ],
        ];
        let mut failures = Vec::new();
        for (row, seed) in [1u64, 2, 3].into_iter().enumerate() {
            let mut vs_mean = Vec::new();
            for (col, n) in [2usize, 3, 6, 20, 50].into_iter().enumerate() {
                let set = valve_grip_demos(&SampleSpec {
                    demonstrations: n,
                    rate_hz: 100.0,
                    seed,
                    ..SampleSpec::default()
                });
                let (skill, r) = learn(&set, &LearnParams::default()).unwrap();
                let (t, m) = (&r.reproduction_vs_typical, &r.reproduction_vs_mean);
                let v0 = skill.start_velocity();
                let checks = [
                    ("vs typical rmse", [t.rmse.x, t.rmse.y, t.rmse.z], 0.5e-3),
                    (
                        "vs typical max",
                        [t.max_error.x, t.max_error.y, t.max_error.z],
                        2e-3,
                    ),
                    ("vs mean rmse", [m.rmse.x, m.rmse.y, m.rmse.z], 2.5e-3),
                    (
                        "start velocity",
                        [v0[0].abs(), v0[1].abs(), v0[2].abs()],
                        0.03,
                    ),
                ];
                for (what, v, bound) in checks {
                    if v.iter().any(|e| *e >= bound) {
                        failures.push(format!("seed {seed}, {n} demos: {what} {v:?} >= {bound}"));
                    }
                }
                let udmp = [m.rmse.x, m.rmse.y, m.rmse.z];
                let peer = PEER_MM[row][col];
                for a in 0..3 {
                    if udmp[a] * 1e3 > peer[a] + 0.5 {
                        failures.push(format!(
                            "seed {seed}, {n} demos: vs mean {:.2} mm on axis {a} > the peer's {:.2} + 0.5",
                            udmp[a] * 1e3,
                            peer[a]
                        ));
                    }
                }
                vs_mean.push(udmp);
            }
            for a in 0..3 {
                if vs_mean[4][a] > vs_mean[2][a] + 0.5e-3 {
                    failures.push(format!(
                        "seed {seed}: vs mean with 50 demos {:?} > with 6 {:?} + 0.5 mm",
                        vs_mean[4], vs_mean[2]
                    ));
                }
            }
        }
        assert!(failures.is_empty(), "{failures:#?}");
    }

    #[test]
    fn a_velocity_state_gives_its_own_typical_reference_and_reproduces_it() {
        let p = LearnParams {
            gmm_state: GmmState::PoseVelocity,
            ..LearnParams::default()
        };
        let (skill, r) = learn(demos(), &p).unwrap();
        // The report's typical reference is the GMR of this [t, p, v] model: the skill starts at its
        // t = 0 mean, which is also the first sample of the band this model drew.
        let band = skill.band().unwrap();
        assert_eq!(band.position_mean[0], skill.start().position);
        assert_eq!(r.k_typical_position, r.k_position);
        assert_eq!(r.bic_position.len(), 20);
        let e = r.reproduction_vs_typical.rmse;
        assert!(e.x < 0.5e-3 && e.y < 0.5e-3 && e.z < 0.5e-3, "{e:?}");
        assert!(
            e.roll < 3.0e-3 && e.pitch < 5.7e-3 && e.yaw < 7.2e-3,
            "{e:?}"
        );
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
}
