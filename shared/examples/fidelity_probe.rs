//! The measurement behind docs/learning.md, "UDMP against the plain mean": UDMP's and the
//! baseline's `reproduction_vs_mean` RMSE (x y z, mm) for the settings and GMM states that could move
//! the GMR typical trajectory towards the plain mean, and the component layout of the BIC-chosen
//! position GMMs. Run from the workspace root:
//! `cargo run --release -p shared --example fidelity_probe [settings|layout|states [SMOOTHING_S ...]|endpoints|dtw]`
//! (no argument: the first three sections, a few minutes).
//! - `settings`: EM/BIC settings of the `[t, position]` GMM on the example file and seeds 2, 3, 5, 11 at 50 Hz.
//! - `layout`: on the example, how many components of the BIC model follow one demonstration, for
//!   `[t, p]`, `[t, p, p']` and `[t, p, p', p'']`, and the GMR of time-slice GMMs.
//! - `states`: `GmmState::{Pose, PoseVelocity, PoseVelocityAcceleration}` on the example file and
//!   seeds 1-5 and 11 at 50 and 100 Hz, for each derivative smoothing half-width given (default 0 and
//!   0.1 s; 0 = central differences on the GMM's 100-point grid).
//! - `endpoints`: UDMP on demonstrations whose start and end offsets from the mean start and end are
//!   blended out along their time (the mean is unchanged), on the example and 20 generated sets.
//! - `dtw`: both methods on demonstrations retimed by dynamic time warping onto their iterated mean.
//! - `runs`: UDMP with 1-16 EM runs pooled into its GMMs (`LearnParams::em_runs`) against the
//!   baseline with 1 and 8 (`baseline_em_runs`), on the example and 20 generated sets.
use nalgebra::SVector;
use shared::learning::align::{align, Aligned};
use shared::learning::demo::DemonstrationSet;
use shared::learning::gmm::{bic_sweep, fit, EmOptions, Gmm, Init};
use shared::learning::gmr::Gmr;
use shared::learning::sample::{valve_grip_demos, SampleSpec};
use shared::learning::skill::{learn, GmmState, LearnParams, LearnReport, Method};

/// The defaults as docs/learning.md's items 1-7 measured them: one EM run (pooled runs came after,
/// item 8), and without learn's own endpoint alignment: the sections before `endpoints` measured the
/// GMM over the demonstrations as they are (items 1-4), and `endpoints` and `dtw` align (or not)
/// themselves.
fn unaligned() -> LearnParams {
    LearnParams {
        align_endpoints: false,
        em_runs: 1,
        ..LearnParams::default()
    }
}

fn report(set: &DemonstrationSet, p: &LearnParams) -> Option<LearnReport> {
    learn(set, p)
        .map(|(_, r)| r)
        .map_err(|e| println!("error: {e}"))
        .ok()
}

fn row(name: &str, set: &DemonstrationSet, p: &LearnParams) {
    let Some(r) = report(set, p) else { return };
    let m = r.reproduction_vs_mean.rmse;
    let t = r.reproduction_vs_typical.rmse;
    println!(
        "{name:<24} K={:>2}/{:>2} vs mean {:.2} {:.2} {:.2} mm  vs typical {:.3} {:.3} {:.3} mm",
        r.k_position,
        r.k_orientation,
        m.x * 1e3,
        m.y * 1e3,
        m.z * 1e3,
        t.x * 1e3,
        t.y * 1e3,
        t.z * 1e3
    );
}

/// UDMP against the baseline over several sets: on how many position axes and sets it is below the
/// baseline's `reproduction_vs_mean`, and the medians of both.
#[derive(Default)]
struct Tally {
    sets: usize,
    met: usize,
    won: usize,
    udmp: [Vec<f64>; 3],
    base: [Vec<f64>; 3],
}

impl Tally {
    /// Adds one set (`b` the baseline's report, `a` UDMP's); returns the axes UDMP is below on.
    /// "Met" = below on all three with vs-typical under 0.5 mm.
    fn add(&mut self, b: &LearnReport, a: &LearnReport) -> usize {
        let (bm, am, at) = (
            b.reproduction_vs_mean.rmse,
            a.reproduction_vs_mean.rmse,
            a.reproduction_vs_typical.rmse,
        );
        let axes = (am.x < bm.x) as usize + (am.y < bm.y) as usize + (am.z < bm.z) as usize;
        self.sets += 1;
        self.won += axes;
        self.met += (axes == 3 && at.x.max(at.y).max(at.z) < 0.5e-3) as usize;
        for (v, e) in self.udmp.iter_mut().zip([am.x, am.y, am.z]) {
            v.push(e * 1e3);
        }
        for (v, e) in self.base.iter_mut().zip([bm.x, bm.y, bm.z]) {
            v.push(e * 1e3);
        }
        axes
    }

    fn summary(&self) -> String {
        let median = |v: &[Vec<f64>; 3]| {
            v.clone().map(|mut v| {
                v.sort_by(f64::total_cmp);
                v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
            })
        };
        let (m, b) = (median(&self.udmp), median(&self.base));
        format!(
            "goal met on {} of {} sets, {} of {} axes below the baseline, median vs mean {:.2} {:.2} {:.2} mm (baseline {:.2} {:.2} {:.2})",
            self.met, self.sets, self.won, 3 * self.sets, m[0], m[1], m[2], b[0], b[1], b[2]
        )
    }
}

/// Weighted density of component `k` at `x` (without the common (2 pi)^(-D/2)).
fn density<const D: usize>(g: &Gmm<D>, k: usize, x: &SVector<f64, D>) -> f64 {
    let Some(ch) = g.covariances[k].cholesky() else {
        return 0.0;
    };
    let d = x - g.means[k];
    let sqrt_det: f64 = (0..D).map(|i| ch.l()[(i, i)]).product();
    g.weights[k] * (-0.5 * d.dot(&ch.solve(&d))).exp() / sqrt_det
}

/// RMSE (mm per axis) of the GMR position mean against the plain mean of the aligned demonstrations.
fn gmr_vs_mean<const D: usize>(g: &Gmm<D>, al: &Aligned) -> [f64; 3] {
    let gmr = Gmr::new(g);
    let mean = al.mean();
    let mut s = [0.0; 3];
    for (i, t) in al.t.iter().enumerate() {
        let m = gmr.mean(*t);
        for a in 0..3 {
            s[a] += (m[a + 1] - mean.position[i][a]).powi(2);
        }
    }
    s.map(|v| (v / al.t.len() as f64).sqrt() * 1e3)
}

/// Rows `[t, p, p', p'']` (as many derivatives as D holds) of every demonstration of `al`, derivatives
/// by central differences on its grid (the same as `GmmState` with `derivative_smoothing_s` = 0).
fn rows<const D: usize>(al: &Aligned) -> Vec<SVector<f64, D>> {
    let positions: Vec<Vec<_>> = al.demos.iter().map(|d| d.position.clone()).collect();
    let every: Vec<usize> = (0..al.t.len()).collect();
    shared::learning::skill::state_points::<D>(&al.t, &positions, &every, al.dt(), 1)
}

/// The BIC model over `rows::<D>` and the share of each demonstration in each component.
fn layout<const D: usize>(al: &Aligned, d: &LearnParams, name: &str, verbose: bool) {
    let data = rows::<D>(al);
    let Ok(sweep) = bic_sweep(&data, d.kmax, &d.em, 2) else {
        return;
    };
    let g = &sweep.best.gmm;
    println!(
        "== {name}: BIC picks K = {}, BIC {:.0}; GMR vs plain mean (mm) {:.2?}",
        sweep.best_k,
        sweep.best.bic,
        gmr_vs_mean(g, al)
    );
    if verbose {
        println!("component: time mean, time sd, weight, share of each demonstration in its responsibility (%)");
    }
    let mut single = 0;
    let mut even = 0;
    for k in 0..g.components() {
        let mut share = vec![0.0; al.demos.len()];
        for (i, x) in data.iter().enumerate() {
            let tot: f64 = (0..g.components()).map(|j| density(g, j, x)).sum();
            share[i / al.t.len()] += density(g, k, x) / tot.max(f64::MIN_POSITIVE);
        }
        let s: f64 = share.iter().sum();
        let pct: Vec<f64> = share.iter().map(|v| (v / s * 100.0).round()).collect();
        if pct.iter().any(|p| *p >= 80.0) {
            single += 1;
        }
        if pct.iter().all(|p| *p >= 8.0) {
            even += 1;
        }
        if verbose {
            println!(
                "  t {:5.2} s  sd {:4.2} s  w {:.3}  {:?}",
                g.means[k][0],
                g.covariances[k][(0, 0)].sqrt(),
                g.weights[k],
                pct
            );
        }
    }
    println!(
        "{single} of {} components take >= 80 % of their points from one demonstration; {even} take >= 8 % from every one",
        g.components()
    );
}

fn settings(sets: &[(String, DemonstrationSet)]) {
    let d = unaligned();
    let tb = EmOptions {
        init: Init::TimeBins,
        ..d.em
    };
    for (name, set) in sets {
        println!("== {name}");
        row(
            "dmp (baseline)",
            set,
            &LearnParams {
                method: Method::Dmp,
                ..d.clone()
            },
        );
        row("udmp default", set, &d);
        row(
            "udmp time bins",
            set,
            &LearnParams {
                em: tb,
                ..d.clone()
            },
        );
        row(
            "udmp kmax 40",
            set,
            &LearnParams {
                kmax: 40,
                ..d.clone()
            },
        );
        row(
            "udmp time bins kmax 40",
            set,
            &LearnParams {
                kmax: 40,
                em: tb,
                ..d.clone()
            },
        );
        row(
            "udmp gmm_points 200",
            set,
            &LearnParams {
                gmm_points: 200,
                ..d.clone()
            },
        );
        row(
            "udmp reg_covar 1e-4",
            set,
            &LearnParams {
                em: EmOptions {
                    reg_covar: 1e-4,
                    ..d.em
                },
                ..d.clone()
            },
        );
    }
}

fn layouts(ex: &DemonstrationSet) {
    let d = unaligned();
    let al = match align(ex, d.gmm_points) {
        Ok(a) => a,
        Err(e) => return println!("align: {e}"),
    };
    layout::<4>(&al, &d, "example, [t, p]", true);
    layout::<7>(&al, &d, "example, [t, p, p']", false);
    layout::<10>(&al, &d, "example, [t, p, p', p'']", false);
    let data = rows::<4>(&al);
    let tb = EmOptions {
        init: Init::TimeBins,
        ..d.em
    };
    println!("time-slice GMMs (time-bin start, one EM step) against EM run to convergence from the same start:");
    for k in [10usize, 20, 30, 40] {
        let slices = fit(&data, k, &EmOptions { max_iter: 1, ..tb });
        let full = fit(&data, k, &tb);
        if let (Ok(a), Ok(b)) = (slices, full) {
            println!(
                "  K={k:>2}: slices vs mean {:.2?} mm, BIC {:.0} | converged vs mean {:.2?} mm, BIC {:.0}",
                gmr_vs_mean(&a.gmm, &al), a.bic, gmr_vs_mean(&b.gmm, &al), b.bic
            );
        }
    }
}

/// One line per set and smoothing: the baseline, then each state with K (position/orientation), UDMP
/// vs mean x y z (mm), the number of axes on which it beats the baseline, the worst position axis vs
/// typical (mm), vs mean roll pitch yaw and the worst orientation axis vs typical (mrad).
fn states(sets: &[(String, DemonstrationSet)], smoothings: &[f64]) {
    println!("set       smoothing | dmp vs mean x y z | per state: K p/o, vs mean x y z (axes won), vs typical max; vs mean r p y, vs typical max");
    let mut met = [0usize; 3];
    let mut won = [0usize; 3];
    let mut runs = 0;
    for (name, set) in sets {
        let Some(b) = report(
            set,
            &LearnParams {
                method: Method::Dmp,
                ..LearnParams::default()
            },
        ) else {
            continue;
        };
        let bm = b.reproduction_vs_mean.rmse;
        for &sm in smoothings {
            runs += 1;
            print!(
                "{name:<9} {sm:>5.2} s | dmp {:.2} {:.2} {:.2} |",
                bm.x * 1e3,
                bm.y * 1e3,
                bm.z * 1e3
            );
            for (i, st) in [
                GmmState::Pose,
                GmmState::PoseVelocity,
                GmmState::PoseVelocityAcceleration,
            ]
            .into_iter()
            .enumerate()
            {
                let p = LearnParams {
                    gmm_state: st,
                    derivative_smoothing_s: sm,
                    ..unaligned()
                };
                let Some(r) = report(set, &p) else { continue };
                let m = r.reproduction_vs_mean.rmse;
                let t = r.reproduction_vs_typical.rmse;
                let axes = (m.x < bm.x) as usize + (m.y < bm.y) as usize + (m.z < bm.z) as usize;
                won[i] += axes;
                if axes == 3 && t.x.max(t.y).max(t.z) < 0.5e-3 {
                    met[i] += 1;
                }
                print!(
                    " K{:>2}/{:>2} {:.2} {:.2} {:.2} ({axes}) {:.3}; {:.1} {:.1} {:.1} {:.2} |",
                    r.k_position,
                    r.k_orientation,
                    m.x * 1e3,
                    m.y * 1e3,
                    m.z * 1e3,
                    t.x.max(t.y).max(t.z) * 1e3,
                    m.roll * 1e3,
                    m.pitch * 1e3,
                    m.yaw * 1e3,
                    t.roll.max(t.pitch).max(t.yaw) * 1e3
                );
            }
            println!();
        }
    }
    for (i, name) in ["pose", "pose_velocity", "pose_velocity_acceleration"]
        .iter()
        .enumerate()
    {
        println!(
            "{name}: goal met on {} of {runs} runs, {} of {} axes below the baseline",
            met[i],
            won[i],
            3 * runs
        );
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let section = args.first().map(String::as_str).unwrap_or("all");
    let example = std::fs::read_to_string("examples/valve-grip-demos.json")
        .ok()
        .and_then(|text| serde_json::from_str::<DemonstrationSet>(&text).ok());
    if example.is_none() {
        println!(
            "examples/valve-grip-demos.json not found or invalid: run from the workspace root"
        );
    }
    let with_example = |mut v: Vec<(String, DemonstrationSet)>| {
        if let Some(ex) = &example {
            v.insert(0, ("example".to_string(), ex.clone()));
        }
        v
    };
    let generated = |rates: &[f64], seeds: &[u64]| {
        let mut v = Vec::new();
        for &rate_hz in rates {
            for &seed in seeds {
                v.push((
                    format!("s{seed}@{rate_hz}"),
                    valve_grip_demos(&SampleSpec {
                        rate_hz,
                        seed,
                        ..SampleSpec::default()
                    }),
                ));
            }
        }
        v
    };
    if section == "all" || section == "settings" {
        settings(&with_example(generated(&[50.0], &[2, 3, 5, 11])));
    }
    if section == "all" || section == "layout" {
        if let Some(ex) = &example {
            layouts(ex);
        }
    }
    if section == "endpoints" {
        let mut sets = with_example(generated(&[50.0, 100.0], &[1, 2, 3, 4, 5, 11]));
        sets.extend(generated(&[50.0], &[6, 7, 8, 9, 10, 12, 13, 14]));
        endpoints(&sets);
    }
    if section == "dtw" {
        let mut sets = with_example(generated(&[50.0, 100.0], &[1, 2, 3, 4, 5, 11]));
        sets.extend(generated(&[50.0], &[6, 7, 8, 9, 10, 12, 13, 14]));
        dtw_probe(&sets, false);
        dtw_probe(&sets, true);
    }
    if section == "runs" {
        let mut sets = with_example(generated(&[50.0, 100.0], &[1, 2, 3, 4, 5, 11]));
        sets.extend(generated(&[50.0], &[6, 7, 8, 9, 10, 12, 13, 14]));
        runs(&sets);
    }
    if section == "all" || section == "states" {
        let mut smoothings: Vec<f64> = args.iter().skip(1).filter_map(|a| a.parse().ok()).collect();
        if smoothings.is_empty() {
            smoothings = vec![0.0, 0.1];
        }
        states(
            &with_example(generated(&[50.0, 100.0], &[1, 2, 3, 4, 5, 11])),
            &smoothings,
        );
    }
}

#[derive(Debug, Clone, Copy)]
enum Blend {
    /// No alignment: UDMP over the demonstrations as they are, for comparison.
    None,
    /// `learn`'s own alignment (`LearnParams::align_endpoints`, minimum jerk): must equal `MinimumJerk`.
    Learn,
    Linear,
    Phase,
    MinimumJerk,
}

/// A copy of `set` with every demonstration's start and end offsets from the set's mean start and
/// mean end blended out along its normalised time (smoothstep): the mean is unchanged.
fn endpoint_aligned(set: &DemonstrationSet, blend: Blend) -> DemonstrationSet {
    let m = set.demonstrations.len() as f64;
    let mut s0 = [0.0; 3];
    let mut s1 = [0.0; 3];
    for d in &set.demonstrations {
        for a in 0..3 {
            s0[a] += d.position[0][a] / m;
            s1[a] += d.position[d.position.len() - 1][a] / m;
        }
    }
    let mut out = set.clone();
    for d in &mut out.demonstrations {
        let n = d.position.len();
        let a0 = d.position[0];
        let a1 = d.position[n - 1];
        let t0 = d.t[0];
        let tn = d.t[n - 1];
        for i in 0..n {
            let u = (d.t[i] - t0) / (tn - t0);
            let w = match blend {
                Blend::None | Blend::Learn => return out,
                Blend::Linear => u,
                // The DMP's own phase (alpha 4.6), scaled to reach 1 at the end.
                Blend::Phase => (1.0 - (-4.6 * u).exp()) / (1.0 - (-4.6f64).exp()),
                Blend::MinimumJerk => u * u * u * (10.0 - 15.0 * u + 6.0 * u * u),
            };
            for a in 0..3 {
                d.position[i][a] -= (1.0 - w) * (a0[a] - s0[a]) + w * (a1[a] - s1[a]);
            }
        }
    }
    out
}

/// UDMP on endpoint-aligned demonstrations against the baseline on the demonstrations as they are
/// (the mean is the same): one line per set for the minimum-jerk blend at kmax 20, then a summary
/// line per blend and kmax.
fn endpoints(sets: &[(String, DemonstrationSet)]) {
    for blend in [
        Blend::None,
        Blend::Learn,
        Blend::MinimumJerk,
        Blend::Linear,
        Blend::Phase,
    ] {
        for kmax in [20usize, 30] {
            let mut tally = Tally::default();
            for (name, set) in sets {
                let Some(b) = report(
                    set,
                    &LearnParams {
                        method: Method::Dmp,
                        ..LearnParams::default()
                    },
                ) else {
                    continue;
                };
                let Some(a) = report(
                    &endpoint_aligned(set, blend),
                    &LearnParams {
                        kmax,
                        align_endpoints: matches!(blend, Blend::Learn),
                        ..unaligned()
                    },
                ) else {
                    continue;
                };
                let axes = tally.add(&b, &a);
                let (bm, am, at) = (
                    b.reproduction_vs_mean.rmse,
                    a.reproduction_vs_mean.rmse,
                    a.reproduction_vs_typical.rmse,
                );
                if matches!(blend, Blend::MinimumJerk) && kmax == 20 {
                    println!(
                        "{name:<9} dmp {:.2} {:.2} {:.2} | aligned udmp K{:>2} {:.2} {:.2} {:.2} ({axes}) vs typical max {:.3} mm",
                        bm.x * 1e3, bm.y * 1e3, bm.z * 1e3, a.k_position, am.x * 1e3, am.y * 1e3, am.z * 1e3, at.x.max(at.y).max(at.z) * 1e3
                    );
                }
            }
            println!("endpoints {blend:?} kmax {kmax}: {}", tally.summary());
        }
    }
}

/// Samples of `d` at normalised times `v` in [0, 1] (linear interpolation; orientation nlerp).
fn sample_at(d: &shared::learning::demo::Trajectory, v: f64) -> ([f64; 3], [f64; 4]) {
    let n = d.t.len();
    let t0 = d.t[0];
    let tt = t0 + v.clamp(0.0, 1.0) * (d.t[n - 1] - t0);
    let j = d.t.partition_point(|x| *x <= tt).clamp(1, n - 1);
    let (a, b) = (d.t[j - 1], d.t[j]);
    let w = if b > a {
        ((tt - a) / (b - a)).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let p = std::array::from_fn(|k| d.position[j - 1][k] * (1.0 - w) + d.position[j][k] * w);
    let q0 = d.orientation[j - 1];
    let mut q1 = d.orientation[j];
    if q0.iter().zip(&q1).map(|(x, y)| x * y).sum::<f64>() < 0.0 {
        q1 = q1.map(|x| -x);
    }
    let q: [f64; 4] = std::array::from_fn(|k| q0[k] * (1.0 - w) + q1[k] * w);
    let nq = q.iter().map(|x| x * x).sum::<f64>().sqrt();
    (p, q.map(|x| x / nq))
}

/// Warp (normalised ref time -> normalised demo time, on `l` points) of `x` onto `r` by DTW with a
/// Sakoe-Chiba band, path averaged per reference index, smoothed, strictly monotone, ends fixed.
fn dtw_warp(r: &[[f64; 3]], x: &[[f64; 3]], band: usize, smooth: usize) -> Vec<f64> {
    let l = r.len();
    let inf = f64::INFINITY;
    let mut c = vec![inf; l * l];
    let d2 = |a: &[f64; 3], b: &[f64; 3]| (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>();
    for i in 0..l {
        let lo = i.saturating_sub(band);
        let hi = (i + band).min(l - 1);
        for j in lo..=hi {
            let cost = d2(&r[i], &x[j]);
            let prev = if i == 0 && j == 0 {
                0.0
            } else {
                let mut m = inf;
                if i > 0 {
                    m = m.min(c[(i - 1) * l + j]);
                }
                if j > 0 {
                    m = m.min(c[i * l + j - 1]);
                }
                if i > 0 && j > 0 {
                    m = m.min(c[(i - 1) * l + j - 1]);
                }
                m
            };
            c[i * l + j] = cost + prev;
        }
    }
    // Backtrack.
    let (mut i, mut j) = (l - 1, l - 1);
    let mut sum = vec![0.0; l];
    let mut cnt = vec![0.0; l];
    loop {
        sum[i] += j as f64;
        cnt[i] += 1.0;
        if i == 0 && j == 0 {
            break;
        }
        let mut best = (inf, 0usize, 0usize);
        if i > 0 && j > 0 && c[(i - 1) * l + j - 1] < best.0 {
            best = (c[(i - 1) * l + j - 1], i - 1, j - 1);
        }
        if i > 0 && c[(i - 1) * l + j] < best.0 {
            best = (c[(i - 1) * l + j], i - 1, j);
        }
        if j > 0 && c[i * l + j - 1] < best.0 {
            best = (c[i * l + j - 1], i, j - 1);
        }
        i = best.1;
        j = best.2;
    }
    let raw: Vec<f64> = (0..l).map(|i| sum[i] / cnt[i] / (l - 1) as f64).collect();
    let mut w: Vec<f64> = (0..l)
        .map(|i| {
            let lo = i.saturating_sub(smooth);
            let hi = (i + smooth).min(l - 1);
            raw[lo..=hi].iter().sum::<f64>() / (hi - lo + 1) as f64
        })
        .collect();
    w[0] = 0.0;
    w[l - 1] = 1.0;
    for i in 1..l {
        if w[i] <= w[i - 1] {
            w[i] = w[i - 1] + 1e-6;
        }
    }
    let top = w[l - 1];
    w.iter().map(|v| v / top).collect()
}

/// `set` retimed by DTW onto an iterated mean (3 rounds): each demonstration keeps its duration and
/// sample count; after linear time normalisation its samples line up with the others.
fn dtw_aligned(
    set: &DemonstrationSet,
    l: usize,
    band_frac: f64,
    smooth: usize,
) -> DemonstrationSet {
    let m = set.demonstrations.len();
    let mut warps: Vec<Vec<f64>> = vec![(0..l).map(|i| i as f64 / (l - 1) as f64).collect(); m];
    let lin: Vec<Vec<[f64; 3]>> = set
        .demonstrations
        .iter()
        .map(|d| {
            (0..l)
                .map(|i| sample_at(d, i as f64 / (l - 1) as f64).0)
                .collect()
        })
        .collect();
    for _ in 0..3 {
        let mut mean = vec![[0.0; 3]; l];
        for (d, w) in set.demonstrations.iter().zip(&warps) {
            for i in 0..l {
                let p = sample_at(d, w[i]).0;
                for k in 0..3 {
                    mean[i][k] += p[k] / m as f64;
                }
            }
        }
        let band = ((band_frac * l as f64) as usize).max(1);
        warps = lin
            .iter()
            .map(|x| dtw_warp(&mean, x, band, smooth))
            .collect();
    }
    let mut out = set.clone();
    for (d, w) in out.demonstrations.iter_mut().zip(&warps) {
        let src = d.clone();
        let n = src.t.len();
        let (t0, tn) = (src.t[0], src.t[n - 1]);
        for k in 0..n {
            let u = k as f64 / (n - 1) as f64;
            let x = u * (l - 1) as f64;
            let i = (x.floor() as usize).min(l - 2);
            let f = x - i as f64;
            let v = w[i] * (1.0 - f) + w[i + 1] * f;
            let (p, q) = sample_at(&src, v);
            d.t[k] = t0 + u * (tn - t0);
            d.position[k] = p;
            d.orientation[k] = q;
        }
    }
    out
}

/// Both methods on the DTW-retimed demonstrations (so the mean is the DTW-aligned mean for both),
/// UDMP optionally also endpoint-aligned.
fn dtw_probe(sets: &[(String, DemonstrationSet)], endpoints_too: bool) {
    let mut met = 0;
    let mut won = 0;
    // 200-point warps, a band of 15 % of the length, the path smoothed over +-5 points.
    let (l, bf, sm) = (200, 0.15, 5);
    for (name, set) in sets {
        let warped = dtw_aligned(set, l, bf, sm);
        let Some(b) = report(
            &warped,
            &LearnParams {
                method: Method::Dmp,
                ..LearnParams::default()
            },
        ) else {
            continue;
        };
        let input = if endpoints_too {
            endpoint_aligned(&warped, Blend::MinimumJerk)
        } else {
            warped.clone()
        };
        let Some(a) = report(&input, &unaligned()) else {
            continue;
        };
        let (bm, am, at) = (
            b.reproduction_vs_mean.rmse,
            a.reproduction_vs_mean.rmse,
            a.reproduction_vs_typical.rmse,
        );
        let axes = (am.x < bm.x) as usize + (am.y < bm.y) as usize + (am.z < bm.z) as usize;
        won += axes;
        if axes == 3 {
            met += 1;
        }
        println!(
            "{name:<9} dtw dmp {:.2} {:.2} {:.2} | udmp K{:>2} {:.2} {:.2} {:.2} ({axes}) typ {:.3} | ori udmp {:.1} {:.1} {:.1} dmp {:.1} {:.1} {:.1}",
            bm.x * 1e3, bm.y * 1e3, bm.z * 1e3, a.k_position, am.x * 1e3, am.y * 1e3, am.z * 1e3, at.x.max(at.y).max(at.z) * 1e3,
            am.roll * 1e3, am.pitch * 1e3, am.yaw * 1e3, bm.roll * 1e3, bm.pitch * 1e3, bm.yaw * 1e3
        );
    }
    println!(
        "dtw{}: goal met on {met} of {} sets, {won} of {} axes",
        if endpoints_too { " + endpoints" } else { "" },
        sets.len(),
        3 * sets.len()
    );
}

/// UDMP with `em_runs` pooled EM runs against the baseline with `baseline_em_runs` (the default
/// alignment otherwise): one line per set for the default, a summary line per combination.
fn runs(sets: &[(String, DemonstrationSet)]) {
    for baseline_em_runs in [1usize, 8] {
        let base: Vec<Option<LearnReport>> = sets
            .iter()
            .map(|(_, set)| {
                report(
                    set,
                    &LearnParams {
                        method: Method::Dmp,
                        baseline_em_runs,
                        ..LearnParams::default()
                    },
                )
            })
            .collect();
        for em_runs in [1usize, 2, 4, 8, 16] {
            let mut tally = Tally::default();
            for ((name, set), b) in sets.iter().zip(&base) {
                let Some(b) = b else { continue };
                let Some(a) = report(
                    set,
                    &LearnParams {
                        em_runs,
                        ..LearnParams::default()
                    },
                ) else {
                    continue;
                };
                let axes = tally.add(b, &a);
                let (bm, am, at) = (
                    b.reproduction_vs_mean.rmse,
                    a.reproduction_vs_mean.rmse,
                    a.reproduction_vs_typical.rmse,
                );
                if em_runs == LearnParams::default().em_runs {
                    println!(
                        "{name:<9} dmp (runs {baseline_em_runs}) {:.2} {:.2} {:.2} | udmp K{:>2} runs {em_runs} {:.2} {:.2} {:.2} ({axes}) vs typical max {:.3} mm",
                        bm.x * 1e3, bm.y * 1e3, bm.z * 1e3, a.k_position, am.x * 1e3, am.y * 1e3, am.z * 1e3, at.x.max(at.y).max(at.z) * 1e3
                    );
                }
            }
            println!(
                "em_runs {em_runs:>2} vs baseline_em_runs {baseline_em_runs}: {}",
                tally.summary()
            );
        }
    }
}
