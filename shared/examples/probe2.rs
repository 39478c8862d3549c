use shared::gmm::{EmOptions, Init};
use shared::sample::{valve_grip_demos, SampleSpec};
use shared::skill::{learn, LearnParams, Method};

fn main() {
    let d = LearnParams::default();
    let variants: Vec<(String, LearnParams)> = vec![
        ("dmp".into(), LearnParams { method: Method::Dmp, em: EmOptions { tol: 1e-4, ..d.em }, ..d.clone() }),
        ("dmp-sm".into(), LearnParams { method: Method::Dmp, baseline_smoothing_s: 0.1, em: EmOptions { tol: 1e-4, ..d.em }, ..d.clone() }),
        ("tbslab".into(), LearnParams { em: EmOptions { init: Init::TimeBins, max_iter: 1, ..d.em }, ..d.clone() }),
        ("tbslab5".into(), LearnParams { em: EmOptions { init: Init::TimeBins, max_iter: 5, ..d.em }, ..d.clone() }),
        ("km100".into(), LearnParams { em: EmOptions { tol: 1e-4, ..d.em }, ..d.clone() }),
        ("tb100".into(), LearnParams { em: EmOptions { init: Init::TimeBins, tol: 1e-4, ..d.em }, ..d.clone() }),
        ("tb60".into(), LearnParams { gmm_points: 60, em: EmOptions { init: Init::TimeBins, tol: 1e-4, ..d.em }, ..d.clone() }),
        ("km60".into(), LearnParams { gmm_points: 60, em: EmOptions { tol: 1e-4, ..d.em }, ..d.clone() }),
        ("km100k30".into(), LearnParams { kmax: 30, em: EmOptions { tol: 1e-4, ..d.em }, ..d.clone() }),
    ];
    for seed in 1..=3 {
        let set = valve_grip_demos(&SampleSpec { seed, ..SampleSpec::default() });
        for (name, p) in &variants {
            let (_, r) = learn(&set, p).unwrap();
            let b = r.reproduction_vs_mean.rmse;
            let a = r.reproduction_vs_typical.rmse;
            println!("seed {seed} {name:9} K {:2}/{:2} mean mm {:.2} {:.2} {:.2} mrad {:.1} {:.1} {:.1} | typ mm {:.3} {:.3} {:.3}", r.k_position, r.k_orientation, b.x * 1e3, b.y * 1e3, b.z * 1e3, b.roll * 1e3, b.pitch * 1e3, b.yaw * 1e3, a.x*1e3, a.y*1e3, a.z*1e3);
        }
    }
}
