//! The measurement behind docs/learning.md, "Why UDMP is not closer to the plain mean": UDMP's and the
//! baseline's `reproduction_vs_mean` RMSE (x y z, mm) for the settings and GMM states that could move
//! the GMR typical trajectory towards the plain mean, and the component layout of the BIC-chosen
//! position GMMs. Run from the workspace root:
//! `cargo run --release -p shared --example fidelity_probe [settings|layout|states [SMOOTHING_S ...]]`
//! (no argument: all three sections, a few minutes).
//! - `settings`: EM/BIC settings of the `[t, position]` GMM on the example file and seeds 2, 3, 5, 11 at 50 Hz.
//! - `layout`: on the example, how many components of the BIC model follow one demonstration, for
//!   `[t, p]`, `[t, p, p']` and `[t, p, p', p'']`, and the GMR of time-slice GMMs.
//! - `states`: `GmmState::{Pose, PoseVelocity, PoseVelocityAcceleration}` on the example file and
//!   seeds 1-5 and 11 at 50 and 100 Hz, for each derivative smoothing half-width given (default 0 and
//!   0.1 s; 0 = central differences on the GMM's 100-point grid).
use nalgebra::SVector;
use shared::align::{align, Aligned};
use shared::demo::DemonstrationSet;
use shared::gmm::{bic_sweep, fit, EmOptions, Gmm, Init};
use shared::gmr::Gmr;
use shared::sample::{valve_grip_demos, SampleSpec};
use shared::skill::{learn, GmmState, LearnParams, LearnReport, Method};

fn report(set: &DemonstrationSet, p: &LearnParams) -> Option<LearnReport> {
    learn(set, p).map(|(_, r)| r).map_err(|e| println!("error: {e}")).ok()
}

fn row(name: &str, set: &DemonstrationSet, p: &LearnParams) {
    let Some(r) = report(set, p) else { return };
    let m = r.reproduction_vs_mean.rmse;
    let t = r.reproduction_vs_typical.rmse;
    println!(
        "{name:<24} K={:>2}/{:>2} vs mean {:.2} {:.2} {:.2} mm  vs typical {:.3} {:.3} {:.3} mm",
        r.k_position, r.k_orientation, m.x * 1e3, m.y * 1e3, m.z * 1e3, t.x * 1e3, t.y * 1e3, t.z * 1e3
    );
}

/// Weighted density of component `k` at `x` (without the common (2 pi)^(-D/2)).
fn density<const D: usize>(g: &Gmm<D>, k: usize, x: &SVector<f64, D>) -> f64 {
    let Some(ch) = g.covariances[k].cholesky() else { return 0.0 };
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
    shared::skill::state_points::<D>(&al.t, &positions, &every, al.dt(), 1)
}

/// The BIC model over `rows::<D>` and the share of each demonstration in each component.
fn layout<const D: usize>(al: &Aligned, d: &LearnParams, name: &str, verbose: bool) {
    let data = rows::<D>(al);
    let Ok(sweep) = bic_sweep(&data, d.kmax, &d.em, 2) else { return };
    let g = &sweep.best.gmm;
    println!("== {name}: BIC picks K = {}, BIC {:.0}; GMR vs plain mean (mm) {:.2?}", sweep.best_k, sweep.best.bic, gmr_vs_mean(g, al));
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
            println!("  t {:5.2} s  sd {:4.2} s  w {:.3}  {:?}", g.means[k][0], g.covariances[k][(0, 0)].sqrt(), g.weights[k], pct);
        }
    }
    println!(
        "{single} of {} components take >= 80 % of their points from one demonstration; {even} take >= 8 % from every one",
        g.components()
    );
}

fn settings(sets: &[(String, DemonstrationSet)]) {
    let d = LearnParams::default();
    let tb = EmOptions { init: Init::TimeBins, ..d.em };
    for (name, set) in sets {
        println!("== {name}");
        row("dmp (baseline)", set, &LearnParams { method: Method::Dmp, ..d.clone() });
        row("udmp default", set, &d);
        row("udmp time bins", set, &LearnParams { em: tb, ..d.clone() });
        row("udmp kmax 40", set, &LearnParams { kmax: 40, ..d.clone() });
        row("udmp time bins kmax 40", set, &LearnParams { kmax: 40, em: tb, ..d.clone() });
        row("udmp gmm_points 200", set, &LearnParams { gmm_points: 200, ..d.clone() });
        row("udmp reg_covar 1e-4", set, &LearnParams { em: EmOptions { reg_covar: 1e-4, ..d.em }, ..d.clone() });
    }
}

fn layouts(ex: &DemonstrationSet) {
    let d = LearnParams::default();
    let al = match align(ex, d.gmm_points) {
        Ok(a) => a,
        Err(e) => return println!("align: {e}"),
    };
    layout::<4>(&al, &d, "example, [t, p]", true);
    layout::<7>(&al, &d, "example, [t, p, p']", false);
    layout::<10>(&al, &d, "example, [t, p, p', p'']", false);
    let data = rows::<4>(&al);
    let tb = EmOptions { init: Init::TimeBins, ..d.em };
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
        let Some(b) = report(set, &LearnParams { method: Method::Dmp, ..LearnParams::default() }) else { continue };
        let bm = b.reproduction_vs_mean.rmse;
        for &sm in smoothings {
            runs += 1;
            print!("{name:<9} {sm:>5.2} s | dmp {:.2} {:.2} {:.2} |", bm.x * 1e3, bm.y * 1e3, bm.z * 1e3);
            for (i, st) in [GmmState::Pose, GmmState::PoseVelocity, GmmState::PoseVelocityAcceleration].into_iter().enumerate() {
                let p = LearnParams { gmm_state: st, derivative_smoothing_s: sm, ..LearnParams::default() };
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
                    r.k_position, r.k_orientation, m.x * 1e3, m.y * 1e3, m.z * 1e3, t.x.max(t.y).max(t.z) * 1e3,
                    m.roll * 1e3, m.pitch * 1e3, m.yaw * 1e3, t.roll.max(t.pitch).max(t.yaw) * 1e3
                );
            }
            println!();
        }
    }
    for (i, name) in ["pose", "pose_velocity", "pose_velocity_acceleration"].iter().enumerate() {
        println!("{name}: goal met on {} of {runs} runs, {} of {} axes below the baseline", met[i], won[i], 3 * runs);
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let section = args.first().map(String::as_str).unwrap_or("all");
    let example = std::fs::read_to_string("examples/valve-grip-demos.json")
        .ok()
        .and_then(|text| serde_json::from_str::<DemonstrationSet>(&text).ok());
    if example.is_none() {
        println!("examples/valve-grip-demos.json not found or invalid: run from the workspace root");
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
                v.push((format!("s{seed}@{rate_hz}"), valve_grip_demos(&SampleSpec { rate_hz, seed, ..SampleSpec::default() })));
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
    if section == "all" || section == "states" {
        let mut smoothings: Vec<f64> = args.iter().skip(1).filter_map(|a| a.parse().ok()).collect();
        if smoothings.is_empty() {
            smoothings = vec![0.0, 0.1];
        }
        states(&with_example(generated(&[50.0, 100.0], &[1, 2, 3, 4, 5, 11])), &smoothings);
    }
}
