use shared::sample::{valve_grip_demos, SampleSpec};
use shared::skill::{learn, LearnParams, Method};
use std::time::Instant;

fn main() {
    let seed: u64 = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(1);
    let set = valve_grip_demos(&SampleSpec { seed, ..SampleSpec::default() });
    use shared::gmm::{EmOptions, Init};
    let d = LearnParams::default();
    let v = |init, pts, tol| LearnParams { gmm_points: pts, em: EmOptions { init, tol, ..d.em }, ..d.clone() };
    for (name, p) in [
        ("udmp", LearnParams::default()),
        ("km100-4", v(Init::KMeans { seed: 7 }, 100, 1e-4)),
        ("tb100-4", v(Init::TimeBins, 100, 1e-4)),
        ("km200-4", v(Init::KMeans { seed: 7 }, 200, 1e-4)),
        ("tb200-4", v(Init::TimeBins, 200, 1e-4)),
        ("km50-4", v(Init::KMeans { seed: 7 }, 50, 1e-4)),
        ("dmp", LearnParams { method: Method::Dmp, ..LearnParams::default() }),
        ("udmp-t2", LearnParams::table2(Method::Udmp)),
        ("dmp-t2", LearnParams::table2(Method::Dmp)),
    ] {
        let t0 = Instant::now();
        let (skill, r) = learn(&set, &p).unwrap();
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        let a = r.reproduction_vs_typical.rmse;
        let b = r.reproduction_vs_mean.rmse;
        println!(
            "{name:8} {ms:7.1} ms K {}/{} (typ {}/{}) typ rmse mm {:.3} {:.3} {:.3} mrad {:.2} {:.2} {:.2} | mean rmse mm {:.3} {:.3} {:.3} mrad {:.2} {:.2} {:.2} | bytes {} / {}",
            r.k_position, r.k_orientation, r.k_typical_position, r.k_typical_orientation,
            a.x * 1e3, a.y * 1e3, a.z * 1e3, a.roll * 1e3, a.pitch * 1e3, a.yaw * 1e3,
            b.x * 1e3, b.y * 1e3, b.z * 1e3, b.roll * 1e3, b.pitch * 1e3, b.yaw * 1e3,
            r.skill_bytes, r.skill_bytes_without_band
        );
        let _ = skill;
    }
}
