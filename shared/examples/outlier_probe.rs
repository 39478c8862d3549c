//! Probe behind docs/learning.md's "Outliers": how far the demonstrations of generated sets depart
//! from each other ([`departures`]: how far each bends away from the others), and how often one demonstration detoured by a smooth bump is
//! the one flagged, over seeds, set sizes and detour sizes.
//!
//!     cargo run --release -p shared --example outlier_probe
//!
//! `SEED0=N` takes seeds N+1..=N+30 instead of 1..=30 (the held-out check of docs/learning.md).
#![allow(clippy::unwrap_used)] // a failed setup step should abort the probe
use shared::learning::outliers::{departures, outliers};
use shared::learning::sample::{detour, valve_grip_demos, SampleSpec};

const SEEDS: u64 = 30;

fn main() {
    println!("set size | median bend (mm, min-max over sets) | largest excess, clean | clean sets flagged | detoured and flagged alone, by detour peak: 5 / 8 / 12 / 16 cm");
    for n in [4usize, 6, 20, 50] {
        let (mut ratio_max, mut false_sets) = (0.0f64, 0);
        let mut medians = Vec::new();
        let mut found = [0; 4];
        let first: u64 = std::env::var("SEED0")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(0);
        for seed in first + 1..=first + SEEDS {
            let spec = SampleSpec {
                demonstrations: n,
                rate_hz: 50.0,
                seed,
                ..SampleSpec::default()
            };
            let set = valve_grip_demos(&spec);
            let mut v: Vec<f64> = departures(&set)
                .unwrap()
                .iter()
                .map(|x| x.distance)
                .collect();
            v.sort_by(f64::total_cmp);
            let med = v[v.len() / 2];
            medians.push(med);
            ratio_max = departures(&set)
                .unwrap()
                .iter()
                .fold(ratio_max, |a, x| a.max(x.excess));
            false_sets += usize::from(!outliers(&set).unwrap().is_empty());
            for (slot, peak) in [0.05, 0.08, 0.12, 0.16].iter().enumerate() {
                let dir = [
                    [0.0, 1.0, 0.0],
                    [0.0, 0.0, -1.0],
                    [0.0, 0.707, 0.707],
                    [0.0, -1.0, 0.0],
                    [0.0, 0.0, 1.0],
                ][seed as usize % 5];
                let from = 0.2 + 0.05 * (seed % 6) as f64;
                let mut bad = set.clone();
                let i = seed as usize % n;
                detour(
                    &mut bad.demonstrations[i],
                    dir.map(|a| a * peak),
                    from,
                    from + 0.3,
                );
                let o = outliers(&bad).unwrap();
                found[slot] += usize::from(o.len() == 1 && o[0].index == i);
            }
        }
        medians.sort_by(f64::total_cmp);
        println!(
            "{n:8} | {:.0}-{:.0} | {ratio_max:.2} | {false_sets}/{SEEDS} | {}",
            medians[0] * 1e3,
            medians[medians.len() - 1] * 1e3,
            found.map(|f| format!("{f}/{SEEDS}")).join(" / ")
        );
    }
}
