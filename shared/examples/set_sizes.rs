//! The measurement behind docs/learning.md, "Set size": UDMP with default parameters on seeded
//! valve-grip sets of 2-100 demonstrations at 100 Hz (~1000 samples each). One line per set: the
//! GMR typical trajectory's start and end offsets from the plain mean (mm), reproduction vs
//! typical RMSE / max and vs mean RMSE (x y z, mm), the GMR band against the plain mean at the
//! band's 100 instants, K (position / orientation), wall and CPU ms of the learn, and the skill's
//! start velocity (m/s). Run from the workspace root:
//! `SEEDS=1,2,3,4 SIZES=2,3,6,20,50,100 cargo run --release -p shared --example set_sizes`
//! (defaults: seed 1, those sizes). `GMAX=N` sets `gmm_max_points`; `DUMP=DIR` writes every set
//! to `DIR/s<seed>-n<size>.json` (for bench/peer_gmr_vs_mean.py). One setting at a time, for the
//! measurements of "Set size": `ALIGN=0` (no endpoint alignment), `INIT=bins` (time-bin start of
//! the BIC sweep), `EMSEED=N` (its k-means seed), `KMW=W` (`EmOptions::kmeans_time_weight`),
//! `EMRUNS=N`, `PTS=N` (`gmm_points`), `TOL=X`.
#![allow(clippy::unwrap_used)] // a failed setup step should abort the probe
use shared::learning::align::align;
use shared::learning::sample::{valve_grip_demos, SampleSpec};
use shared::learning::skill::{learn, LearnParams};
use std::time::Instant;

fn main() {
    let seeds: Vec<u64> = std::env::var("SEEDS")
        .unwrap_or("1".into())
        .split(',')
        .filter_map(|a| a.parse().ok())
        .collect();
    let sizes: Vec<usize> = std::env::var("SIZES")
        .unwrap_or("2,3,6,20,50,100".into())
        .split(',')
        .filter_map(|a| a.parse().ok())
        .collect();
    let mut p = LearnParams::default();
    if let Some(v) = std::env::var("GMAX").ok().and_then(|v| v.parse().ok()) {
        p.gmm_max_points = v;
    }
    let env = |k: &str| std::env::var(k).ok();
    if env("ALIGN").as_deref() == Some("0") {
        p.align_endpoints = false;
    }
    if env("INIT").as_deref() == Some("bins") {
        p.em.init = shared::learning::gmm::Init::TimeBins;
    }
    if let Some(v) = env("EMRUNS").and_then(|v| v.parse().ok()) {
        p.em_runs = v;
    }
    if let Some(v) = env("PTS").and_then(|v| v.parse().ok()) {
        p.gmm_points = v;
    }
    if let Some(v) = env("TOL").and_then(|v| v.parse().ok()) {
        p.em.tol = v;
    }
    if let Some(v) = env("KMW").and_then(|v| v.parse().ok()) {
        p.em.kmeans_time_weight = v;
    }
    if let Some(v) = env("EMSEED").and_then(|v| v.parse().ok()) {
        p.em.init = shared::learning::gmm::Init::KMeans { seed: v };
    }
    println!("seed demos | vs typical rmse x y z / max x y z (mm) | vs mean rmse x y z (mm) | typical-vs-mean x y z | K | ms");
    for seed in seeds {
        for &n in &sizes {
            let set = valve_grip_demos(&SampleSpec {
                demonstrations: n,
                rate_hz: 100.0,
                seed,
                ..SampleSpec::default()
            });
            if let Ok(dir) = std::env::var("DUMP") {
                let path = format!("{dir}/s{seed}-n{n}.json");
                std::fs::write(&path, serde_json::to_string(&set).unwrap()).unwrap();
            }
            let c0 = cpu_ms();
            let t = Instant::now();
            let (skill, r) = learn(&set, &p).unwrap();
            let ms = t.elapsed().as_secs_f64() * 1e3;
            let cpu = cpu_ms() - c0;
            let a = r.reproduction_vs_typical.rmse;
            let am = r.reproduction_vs_typical.max_error;
            let m = r.reproduction_vs_mean.rmse;
            // GMR typical itself vs plain mean (band is 100 pts; use the band mean on the same phases)
            let fine = align(&set, p.band_points).unwrap();
            let mean = fine.mean();
            let band = skill.band().unwrap();
            let mut sq = [0.0; 3];
            for (i, bp) in band.position_mean.iter().enumerate() {
                for k in 0..3 {
                    sq[k] += (bp[k] - mean.position[i][k]).powi(2);
                }
            }
            let g = sq.map(|s| (s / band.position_mean.len() as f64).sqrt() * 1e3);
            let sv = skill.start_velocity();
            let nb = band.position_mean.len() - 1;
            let d0: Vec<f64> = (0..3)
                .map(|k| (band.position_mean[0][k] - mean.position[0][k]) * 1e3)
                .collect();
            let d1: Vec<f64> = (0..3)
                .map(|k| (band.position_mean[nb][k] - mean.position[nb][k]) * 1e3)
                .collect();
            print!(
                "start off {:+.2} {:+.2} {:+.2} end off {:+.2} {:+.2} {:+.2} || ",
                d0[0], d0[1], d0[2], d1[0], d1[1], d1[2]
            );
            println!(
                "{seed:>4} {n:>4} | {:.3} {:.3} {:.3} / {:.3} {:.3} {:.3} | {:.2} {:.2} {:.2} | {:.2} {:.2} {:.2} | {:>2}/{:>2} | {:7.1} cpu {:7.0} | v0 {:.4} {:.4} {:.4}",
                a.x * 1e3, a.y * 1e3, a.z * 1e3, am.x * 1e3, am.y * 1e3, am.z * 1e3,
                m.x * 1e3, m.y * 1e3, m.z * 1e3, g[0], g[1], g[2], r.k_position, r.k_orientation, ms, cpu,
                sv[0], sv[1], sv[2]
            );
        }
    }
}

/// User + system CPU time of this process so far (all threads, ended ones included), ms.
fn cpu_ms() -> f64 {
    let s = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let rest = s.rsplit(')').next().unwrap_or("");
    let f: Vec<&str> = rest.split_whitespace().collect();
    // Fields 14 and 15 of stat (utime, stime) are 11 and 12 after the command; ticks of 10 ms.
    let tick = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (tick(11) + tick(12)) * 10.0
}
