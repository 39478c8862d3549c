//! The measurement behind docs/learning.md, "Why UDMP is not closer to the plain mean": UDMP's and the
//! baseline's `reproduction_vs_mean` RMSE (x y z, mm) on the example file and a few generated sets for
//! the GMM settings that could move the GMR typical trajectory towards the plain mean; then, on the
//! example, the component layout of the BIC-chosen position GMM and the GMR of time-slice GMMs.
//! Run from the workspace root: `cargo run --release -p shared --example fidelity_probe` (1-3 min).
use nalgebra::SVector;
use shared::align::{align, Aligned};
use shared::demo::DemonstrationSet;
use shared::gmm::{bic_sweep, fit, EmOptions, Gmm, Init};
use shared::gmr::Gmr;
use shared::sample::{valve_grip_demos, SampleSpec};
use shared::skill::{learn, LearnParams, Method};

fn row(name: &str, set: &DemonstrationSet, p: &LearnParams) {
    let (_, r) = match learn(set, p) {
        Ok(v) => v,
        Err(e) => return println!("{name:<24} error: {e}"),
    };
    let m = r.reproduction_vs_mean.rmse;
    let t = r.reproduction_vs_typical.rmse;
    println!(
        "{name:<24} K={:>2}/{:>2} vs mean {:.2} {:.2} {:.2} mm  vs typical {:.3} {:.3} {:.3} mm",
        r.k_position, r.k_orientation, m.x * 1e3, m.y * 1e3, m.z * 1e3, t.x * 1e3, t.y * 1e3, t.z * 1e3
    );
}

/// Weighted density of component `k` at `x` (without the common (2 pi)^(-D/2)).
fn density(g: &Gmm<4>, k: usize, x: &SVector<f64, 4>) -> f64 {
    let c = g.covariances[k];
    let Some(inv) = c.try_inverse() else { return 0.0 };
    let d = x - g.means[k];
    g.weights[k] * (-0.5 * (d.transpose() * inv * d)[0]).exp() / c.determinant().sqrt()
}

/// RMSE (mm per axis) of the GMR mean against the plain mean of the aligned demonstrations.
fn gmr_vs_mean(g: &Gmm<4>, al: &Aligned) -> [f64; 3] {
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

fn main() {
    let mut sets = Vec::new();
    if let Ok(text) = std::fs::read_to_string("examples/valve-grip-demos.json") {
        if let Ok(ex) = serde_json::from_str::<DemonstrationSet>(&text) {
            sets.push(("example".to_string(), ex));
        }
    }
    for seed in [2u64, 3, 5, 11] {
        sets.push((format!("seed {seed}"), valve_grip_demos(&SampleSpec { rate_hz: 50.0, seed, ..SampleSpec::default() })));
    }
    let d = LearnParams::default();
    let tb = EmOptions { init: Init::TimeBins, ..d.em };
    for (name, set) in &sets {
        println!("== {name}");
        row("dmp (baseline)", set, &LearnParams { method: Method::Dmp, ..d.clone() });
        row("udmp default", set, &d);
        row("udmp time bins", set, &LearnParams { em: tb, ..d.clone() });
        row("udmp kmax 40", set, &LearnParams { kmax: 40, ..d.clone() });
        row("udmp time bins kmax 40", set, &LearnParams { kmax: 40, em: tb, ..d.clone() });
        row("udmp gmm_points 200", set, &LearnParams { gmm_points: 200, ..d.clone() });
        row("udmp reg_covar 1e-4", set, &LearnParams { em: EmOptions { reg_covar: 1e-4, ..d.em }, ..d.clone() });
    }

    let Some((_, ex)) = sets.first() else { return };
    let al = match align(ex, d.gmm_points) {
        Ok(a) => a,
        Err(e) => return println!("align: {e}"),
    };
    let data: Vec<SVector<f64, 4>> = al
        .demos
        .iter()
        .flat_map(|dm| al.t.iter().zip(&dm.position).map(|(t, p)| SVector::<f64, 4>::new(*t, p[0], p[1], p[2])))
        .collect();
    let Ok(sweep) = bic_sweep(&data, d.kmax, &d.em, 2) else { return };
    let g = &sweep.best.gmm;
    println!("== {}: position GMM chosen by BIC, K = {}, BIC {:.0}", sets[0].0, sweep.best_k, sweep.best.bic);
    println!("GMR vs plain mean (mm): {:.2?}", gmr_vs_mean(g, &al));
    println!("component: time mean, time sd, weight, share of each demonstration in its responsibility (%)");
    let mut single = 0;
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
        println!("  t {:5.2} s  sd {:4.2} s  w {:.3}  {:?}", g.means[k][0], g.covariances[k][(0, 0)].sqrt(), g.weights[k], pct);
    }
    println!("{single} of {} components take >= 80 % of their points from one demonstration", g.components());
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
