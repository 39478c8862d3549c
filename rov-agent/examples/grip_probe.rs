//! Where the final grip error of a skill execution comes from: runs the vehicle (`Simulation`) and
//! its command handling (`AgentCore`, the code the real agent runs) directly, no network, with a
//! UDMP skill learned from the bundled demonstrations (`examples/valve-grip-demos.json`), and prints
//! per tick near the end of each run:
//!
//! - `cmd-goal`: the executor's commanded pose (the arm target, base frame) vs the goal (the world
//!   target re-expressed in the moving base);
//! - `ee-cmd`: the actual tool vs the commanded pose (the arm's tracking lag);
//! - `ee-tgt`: the actual tool vs the world target (what the result reports);
//! - `base v`, `base w`: the base's translational (mm/s) and angular (mrad/s) speed;
//! - the jaw opening and the grasp flag.
//!
//! Then one summary line per seed: the error when the jaws start to close and when they report the
//! grasp, and the time. `cargo run --release -p rov-agent --example grip_probe [-- SEEDS [ROWS]]`.

use anyhow::{bail, Context, Result};
use rov_agent::core::{AgentCore, CoreConfig, Message};
use rov_agent::{SimConfig, Simulation};
use shared::learning::demo::DemonstrationSet;
use shared::learning::skill::{learn, LearnParams};
use shared::models::scene::Scene;
use shared::pose::Pose;
use shared::wire::keys;
use shared::wire::protocol::{
    AuthKey, Command, Reply, ReplyBody, SignedCommand, SkillUpload, Tolerance,
};

const VEHICLE: &str = "rov-1";

struct Row {
    t: f64,
    cmd_goal_mm: f64,
    ee_cmd_mm: f64,
    ee_tgt_mm: f64,
    base_v_mm_s: f64,
    base_w_mrad_s: f64,
    opening: f64,
    grasped: bool,
}

fn dist_mm(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt() * 1e3
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let seeds: u64 = args
        .get(1)
        .map(|s| s.parse())
        .transpose()
        .context("SEEDS")?
        .unwrap_or(5);
    let rows_shown: usize = args
        .get(2)
        .map(|s| s.parse())
        .transpose()
        .context("ROWS")?
        .unwrap_or(40);

    let demos = DemonstrationSet::bundled()?;
    let (skill, _) = learn(&demos, &LearnParams::default())?;
    let upload = SkillUpload::of(&skill)?;
    let sha256 = upload.sha256.clone();
    let key = AuthKey::derive(b"grip probe site secret (local)..", VEHICLE)?;
    println!(
        "skill duration {:.2} s, learned goal (base) {:?}",
        skill.duration(),
        skill.goal().position
    );

    let mut summary = Vec::new();
    for seed in 1..=seeds {
        let scene = Scene::default();
        let target = scene.valve();
        let mut sim = Simulation::new(SimConfig::default(), scene, seed)?;
        let mut core = AgentCore::new(CoreConfig::new(VEHICLE, key.clone()));
        // Station keeping first, as the tests do (the agent is up before the command arrives).
        for _ in 0..100 {
            core.step(&mut sim, Vec::new());
        }
        let exec = Command::Execute {
            skill_id: "grip".into(),
            sha256: sha256.clone(),
            target,
            tolerance: Tolerance::default(),
            deadline_s: 60.0,
            upload: None,
            avoid_panels: false,
        };
        let inbox = |id: &str, seq: u64, c: Command| {
            let kind = c.kind();
            Message::new(
                keys::cmd(VEHICLE, kind),
                SignedCommand::sign(&key, VEHICLE, id, seq, c).to_bytes(),
            )
        };
        core.step(&mut sim, upload.messages(&key, VEHICLE, "grip", "u", 1));
        let t0 = sim.time();
        let mut out = core.step(&mut sim, vec![inbox("x", 2, exec)]);
        let mut rows: Vec<Row> = Vec::new();
        let (mut close_at, mut close_err) = (None, f64::NAN);
        let result = loop {
            let ee = sim.ee_pose_base();
            let cmd = sim.arm_target();
            let goal =
                Pose::from_isometry(&(sim.arm_base_isometry().inverse() * target.to_isometry()));
            let ee_w = sim.ee_pose_world();
            let nu = sim.body_velocity();
            let g = sim.gripper();
            let ee_tgt_mm = dist_mm(&ee_w.position, &target.position);
            if close_at.is_none() && g.opening < 1.0 {
                close_at = Some(sim.time() - t0);
                close_err = ee_tgt_mm;
            }
            rows.push(Row {
                t: sim.time() - t0,
                cmd_goal_mm: dist_mm(&cmd.position, &goal.position),
                ee_cmd_mm: dist_mm(&ee.position, &cmd.position),
                ee_tgt_mm,
                base_v_mm_s: nu.fixed_rows::<3>(0).norm() * 1e3,
                base_w_mrad_s: nu.fixed_rows::<3>(3).norm() * 1e3,
                opening: g.opening,
                grasped: g.grasped,
            });
            let reply = out
                .messages
                .iter()
                .filter(|m| m.key == keys::reply(VEHICLE))
                .find_map(|m| {
                    let r: Reply = serde_json::from_slice(&m.payload).ok()?;
                    match r.body {
                        ReplyBody::Result {
                            outcome,
                            final_error,
                            reason,
                        } if r.command_id == "x" => Some((outcome, final_error, reason)),
                        _ => None,
                    }
                });
            if let Some(r) = reply {
                break r;
            }
            if sim.time() - t0 > 70.0 {
                bail!("seed {seed}: no result after 70 s");
            }
            out = core.step(&mut sim, Vec::new());
        };
        println!("\nseed {seed}: last {rows_shown} ticks (every tick, 20 ms)");
        println!(
            "{:>7} {:>9} {:>8} {:>8} {:>9} {:>10} {:>7} {:>4}",
            "t s", "cmd-goal", "ee-cmd", "ee-tgt", "base v", "base w", "jaws", "grsp"
        );
        for r in rows.iter().skip(rows.len().saturating_sub(rows_shown)) {
            println!(
                "{:7.2} {:7.2}mm {:6.2}mm {:6.2}mm {:5.1}mm/s {:5.2}mrad/s {:7.3} {:>4}",
                r.t,
                r.cmd_goal_mm,
                r.ee_cmd_mm,
                r.ee_tgt_mm,
                r.base_v_mm_s,
                r.base_w_mrad_s,
                r.opening,
                r.grasped
            );
        }
        let (outcome, err, reason) = result;
        let final_mm = err.map_or(f64::NAN, |e| e.position_m * 1e3);
        let final_deg = err.map_or(f64::NAN, |e| e.orientation_rad.to_degrees());
        println!("result {outcome:?} {final_mm:.2} mm {final_deg:.2} deg {reason:?}");
        summary.push((
            seed,
            close_at.unwrap_or(f64::NAN),
            close_err,
            sim.time() - t0,
            final_mm,
            final_deg,
        ));
    }
    println!(
        "\n{:>4} {:>10} {:>12} {:>10} {:>10} {:>9}",
        "seed", "close at s", "err@close mm", "result s", "final mm", "final deg"
    );
    for (seed, ca, ce, rt, fm, fd) in summary {
        println!("{seed:>4} {ca:>10.2} {ce:>12.2} {rt:>10.2} {fm:>10.2} {fd:>9.2}");
    }
    Ok(())
}
