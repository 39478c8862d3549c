//! Simulation speed: one vehicle with its arm at 250 Hz physics / 50 Hz control, for several solver
//! settings, with the arm tracking checked against the IK tolerance; then the cost of N vehicles
//! and of a camera frame (the video stand-in the latency experiment renders twice a second).
//! Prints tables. Run: `cargo bench -p rov-agent --bench sim` (one thread; the simulation is serial).

use std::time::Instant;

use rov_agent::camera::{self, CameraConfig};
use rov_agent::config::{SimConfig, SolverConfig};
use rov_agent::sim::{ArmCommand, ControlInput, Simulation};
use shared::models::scene::Scene;
use shared::pose::Pose;

/// A target that moves like a skill: a slow circle in front of the base, then a hold.
fn target(t: f64) -> Pose {
    let s = (t * 0.4).min(std::f64::consts::TAU);
    Pose::new(
        [1.05 + 0.1 * s.cos(), 0.15 * s.sin(), 0.25],
        [1.0, 0.0, 0.0, 0.0],
    )
}

struct Row {
    label: String,
    realtime_factor: f64,
    us_per_tick: f64,
    moving_err_mm: f64,
    static_err_mm: f64,
}

fn measure(label: &str, cfg: SimConfig, seconds: f64) -> Row {
    let mut sim = Simulation::new(cfg, Scene::default(), 1).expect("sim");
    let ticks = (seconds * sim.config().control_hz) as usize;
    let mut moving: f64 = 0.0;
    let start = Instant::now();
    for k in 0..ticks {
        let t = sim.time();
        let cmd = ControlInput {
            arm: ArmCommand::EndEffector(target(t)),
            ..ControlInput::station_keeping()
        };
        sim.tick(&cmd);
        if k > ticks / 10 && t < std::f64::consts::TAU / 0.4 {
            moving = moving
                .max((sim.ee_pose_base().translation() - target(sim.time()).translation()).norm());
        }
    }
    let wall = start.elapsed().as_secs_f64();
    let static_err = (sim.ee_pose_base().translation() - target(sim.time()).translation()).norm();
    Row {
        label: label.to_string(),
        realtime_factor: sim.time() / wall,
        us_per_tick: wall / ticks as f64 * 1e6,
        moving_err_mm: moving * 1e3,
        static_err_mm: static_err * 1e3,
    }
}

fn main() {
    let seconds = 20.0;
    println!("one work-class vehicle + 6-joint arm multibody, {seconds} s of vehicle time, single thread");
    println!(
        "{:<34} {:>10} {:>10} {:>16} {:>16}",
        "setting", "x realtime", "us/tick", "moving err mm", "static err mm"
    );
    let mut rows = Vec::new();
    for (hz, sub, it) in [
        (50.0, 5, 1),
        (50.0, 5, 2),
        (50.0, 5, 4),
        (50.0, 10, 2),
        (100.0, 5, 2),
    ] {
        let cfg = SimConfig {
            control_hz: hz,
            substeps: sub,
            solver: SolverConfig {
                iterations: it,
                pgs_iterations: 1,
            },
            ..SimConfig::default()
        };
        let label = format!(
            "{hz:.0} Hz x {sub} = {:.0} Hz, {it} it",
            hz * f64::from(sub)
        );
        rows.push(measure(&label, cfg, seconds));
    }
    let bare = SimConfig {
        arm_enabled: false,
        ..SimConfig::default()
    };
    rows.push(measure(
        "no arm, 250 Hz, 1 it (no arm: err n/a)",
        bare,
        seconds,
    ));
    for r in &rows {
        println!(
            "{:<34} {:>10.0} {:>10.1} {:>16.2} {:>16.3}",
            r.label, r.realtime_factor, r.us_per_tick, r.moving_err_mm, r.static_err_mm
        );
    }

    println!("\ncost of N vehicles (each its own world, stepped in turn on one thread, default settings)");
    println!("{:>4} {:>14} {:>18}", "N", "x realtime", "us/tick/vehicle");
    for n in [1usize, 2, 4, 8] {
        let mut sims: Vec<Simulation> = (0..n)
            .map(|i| {
                Simulation::new(SimConfig::default(), Scene::default(), i as u64).expect("sim")
            })
            .collect();
        let ticks = (10.0 * 50.0) as usize;
        let start = Instant::now();
        for _ in 0..ticks {
            for s in &mut sims {
                let cmd = ControlInput {
                    arm: ArmCommand::EndEffector(target(s.time())),
                    ..ControlInput::station_keeping()
                };
                s.tick(&cmd);
            }
        }
        let wall = start.elapsed().as_secs_f64();
        println!(
            "{:>4} {:>14.0} {:>18.1}",
            n,
            10.0 / wall,
            wall / (ticks * n) as f64 * 1e6
        );
    }
    camera_frames();
}

/// The cost of one camera frame (ray casting, then PNG), averaged over frames of a vehicle in the
/// strong current with its arm sweeping across the picture (the frames the culling test checks).
fn camera_frames() {
    let config = SimConfig {
        current: shared::models::vehicle::current::CurrentConfig::named("strong").expect("current"),
        ..SimConfig::default()
    };
    let cfg = CameraConfig::default();
    let mut sim = Simulation::new(config, Scene::default(), 3).expect("sim");
    let ready = sim.joints();
    let (mut render_s, mut png_s, mut png_bytes, mut frames) = (0.0, 0.0, 0usize, 0u32);
    for tick in 0..1500u32 {
        let s = f64::from(tick) / 1500.0;
        let mut joints = ready;
        for (i, q) in joints.iter_mut().enumerate() {
            *q += 0.6 * (6.0 * s + i as f64).sin();
        }
        sim.tick(&ControlInput {
            arm: ArmCommand::Joints(joints),
            ..ControlInput::station_keeping()
        });
        if tick % 25 == 0 {
            let start = Instant::now();
            let image = camera::render(&sim, &cfg);
            let rendered = Instant::now();
            let png = camera::encode_png(&image).expect("png");
            png_s += rendered.elapsed().as_secs_f64();
            render_s += (rendered - start).as_secs_f64();
            png_bytes += png.len();
            frames += 1;
        }
    }
    let per = |s: f64| 1e3 * s / f64::from(frames);
    println!(
        "\ncamera frame {}x{}, {} ray targets, {frames} frames (strong current, arm sweeping)",
        cfg.width,
        cfg.height,
        sim.ray_targets().len()
    );
    println!("{:>12} {:>12} {:>12}", "render ms", "png ms", "png bytes");
    println!(
        "{:>12.2} {:>12.2} {:>12}",
        per(render_s),
        per(png_s),
        png_bytes / frames as usize
    );
}
