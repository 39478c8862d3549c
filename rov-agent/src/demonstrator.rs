//! The scripted demonstrator: a simulated operator who performs the valve grip through the master
//! device and the heteromorphic mapping (seed eq. 2), never by writing arm poses directly.
//!
//! The operator model is a delayed, speed-limited human in the loop. Every control tick the operator
//! looks at the (delayed) video: where the tool is and where the valve is, both relative to the
//! arm's base, which sways with the vehicle under the current. They move the master handle so that
//! the tool heads for the current sub-goal (pre-grasp point 15 cm in front of the bar, then the bar),
//! at a hand speed they are comfortable with, with hand tremor; they re-clutch when the master runs
//! into the edge of its small workspace; when the bar is between the jaws they close the gripper.
//! The recording is the tool pose in the manipulator base frame at the control rate: the paper's
//! demonstration data, with the floating-base noise of its Figures 4-5.

use std::collections::VecDeque;

use nalgebra::{UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use shared::learning::demo::{DemonstrationSet, Trajectory};
use shared::models::scene::Scene;
use shared::models::teleop::{MasterSample, TeleopConfig, TeleopTarget};
use shared::pose::Pose;
use shared::wire::protocol::Mode;
use thiserror::Error;

use crate::config::SimConfig;
use crate::sim::{ArmCommand, ControlInput, SimError, Simulation, VehicleCommand};
use shared::wire::protocol::GripperCommand;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OperatorConfig {
    /// Reaction delay of the operator plus the video chain (s).
    pub reaction_s: f64,
    /// Proportional gain of the hand on the observed tool error (1/s).
    pub gain: f64,
    /// Largest tool speed the operator asks for (m/s, arm side).
    pub max_speed: f64,
    /// Largest tool rotation rate the operator asks for (rad/s).
    pub max_rate: f64,
    /// Hand tremor: standard deviation of the master position noise (m) and its correlation time (s).
    pub tremor_m: f64,
    pub tremor_s: f64,
    /// Distance of the pre-grasp point in front of the bar (m).
    pub pregrasp_m: f64,
    /// Station keeping before recording starts (s), so the current has set the vehicle swaying.
    pub settle_s: f64,
    /// Give up after this long (s).
    pub timeout_s: f64,
}

impl Default for OperatorConfig {
    fn default() -> Self {
        Self {
            reaction_s: 0.3,
            gain: 0.9,
            max_speed: 0.12,
            max_rate: 0.3,
            tremor_m: 0.0006,
            tremor_s: 0.15,
            pregrasp_m: 0.15,
            settle_s: 3.0,
            timeout_s: 60.0,
        }
    }
}

#[derive(Debug, Error)]
pub enum DemoError {
    #[error(transparent)]
    Sim(#[from] SimError),
    #[error("demonstration {seed}: the operator did not grasp the valve within {timeout_s} s (tool {distance_m:.3} m from it)")]
    Timeout {
        seed: u64,
        timeout_s: f64,
        distance_m: f64,
    },
}

/// One recorded demonstration and how it ended.
#[derive(Debug, Clone)]
pub struct Recording {
    pub trajectory: Trajectory,
    /// The gripper closed on the valve at the end.
    pub grasped: bool,
    /// Distance of the final tool position from the valve bar axis point (m).
    pub final_distance_m: f64,
    /// Largest sway of the manipulator base from its start position during the recording (m).
    pub max_base_sway_m: f64,
    /// Number of times the operator re-centred the master.
    pub clutches: u32,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Approach,
    Insert,
    Close,
    Done,
}

/// Records one demonstration in a fresh simulation with seed `seed` (current and operator).
pub fn record(
    config: &SimConfig,
    scene: &Scene,
    seed: u64,
    op: &OperatorConfig,
) -> Result<Recording, DemoError> {
    let mut sim = Simulation::new(config.clone(), scene.clone(), seed)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x0DE0_0DE0);
    let dt = config.control_dt();
    // Every demonstration is a slightly different person on a slightly different day.
    let jitter = |rng: &mut ChaCha8Rng, v: f64, rel: f64| v * (1.0 + rng.random_range(-rel..rel));
    let reaction = jitter(&mut rng, op.reaction_s, 0.25);
    let gain = jitter(&mut rng, op.gain, 0.2);
    let max_speed = jitter(&mut rng, op.max_speed, 0.2);
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
    let delay_ticks = ((reaction / dt).round() as usize).max(1);
    let tc = TeleopConfig::default();
    let hold = ControlInput {
        mode: Mode::Teleoperation,
        ..ControlInput::hold_at(scene.vehicle_start)
    };

    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
    for _ in 0..((op.settle_s / dt) as usize) {
        sim.tick(&ControlInput {
            mode: Mode::StationKeeping,
            ..hold
        });
        sim.check()?;
    }

    let mut seen: VecDeque<(Pose, Pose)> = VecDeque::new();
    let mut master = Vector3::zeros();
    let mut master_q = UnitQuaternion::identity();
    let mut tremor = Vector3::zeros();
    let mut recentring = 0u32;
    let mut clutches = 0u32;
    let mut phase = Phase::Approach;
    let mut done_ticks = 0u32;
    let mut traj = Trajectory {
        t: Vec::new(),
        position: Vec::new(),
        orientation: Vec::new(),
    };
    let mut last_q: Option<[f64; 4]> = None;
    let base0 = sim.arm_base_pose().translation();
    let mut max_sway: f64 = 0.0;
    let t0 = sim.time();
    let edge = 0.9 * 0.5;

    loop {
        let t = sim.time() - t0;
        let ee = sim.ee_pose_base();
        // Record the tool in the base frame, quaternion sign kept continuous.
        let mut q = ee.orientation;
        if let Some(prev) = last_q {
            if q.iter().zip(prev.iter()).map(|(a, b)| a * b).sum::<f64>() < 0.0 {
                q = q.map(|v| -v);
            }
        }
        last_q = Some(q);
        traj.t.push(t);
        traj.position.push(ee.position);
        traj.orientation.push(q);
        max_sway = max_sway.max((sim.arm_base_pose().translation() - base0).norm());

        if phase == Phase::Done {
            done_ticks += 1;
            if f64::from(done_ticks) * dt >= 0.5 {
                break;
            }
        }
        if t > op.timeout_s {
            let valve = Pose::from_isometry(
                &(sim.arm_base_isometry().inverse() * scene.valve().to_isometry()),
            );
            return Err(DemoError::Timeout {
                seed,
                timeout_s: op.timeout_s,
                distance_m: (ee.translation() - valve.translation()).norm(),
            });
        }

        // What the video shows now, and what the operator acts on (the view `reaction` s ago).
        let valve_now = Pose::from_isometry(
            &(sim.arm_base_isometry().inverse() * sim.scene().valve().to_isometry()),
        );
        seen.push_back((ee, valve_now));
        while seen.len() > delay_ticks {
            seen.pop_front();
        }
        let (ee_seen, valve_seen) = seen.front().copied().unwrap_or((ee, valve_now));
        let approach = valve_seen.rotation() * Vector3::x();
        let goal = match phase {
            Phase::Approach => valve_seen.translation() - approach * op.pregrasp_m,
            _ => valve_seen.translation(),
        };
        let err = goal - ee_seen.translation();
        let rot_err = (valve_seen.rotation() * ee_seen.rotation().inverse()).scaled_axis();
        match phase {
            Phase::Approach if err.norm() < 0.02 && rot_err.norm() < 0.08 => phase = Phase::Insert,
            Phase::Insert if sim.handle_between_jaws() && err.norm() < 0.012 => {
                phase = Phase::Close
            }
            Phase::Close if sim.gripper().grasped => phase = Phase::Done,
            _ => {}
        }

        // The hand: speed-limited proportional motion, scaled down by the mapping gain, plus tremor.
        let mut v = err * gain;
        if v.norm() > max_speed {
            v *= max_speed / v.norm();
        }
        let mut w = rot_err * gain;
        if w.norm() > op.max_rate {
            w *= op.max_rate / w.norm();
        }
        if matches!(phase, Phase::Close | Phase::Done) {
            v *= 0.3;
            w *= 0.3;
        }
        let a = (-dt / op.tremor_s).exp();
        let spread = op.tremor_m * (1.0 - a * a).sqrt();
        tremor = tremor * a
            + Vector3::new(
                spread * rng.sample::<f64, _>(rand_distr::StandardNormal),
                spread * rng.sample::<f64, _>(rand_distr::StandardNormal),
                spread * rng.sample::<f64, _>(rand_distr::StandardNormal),
            );

        let engaged;
        if recentring > 0 {
            // Clutch released: bring the hand back to the middle of the master workspace.
            recentring -= 1;
            master *= 0.7;
            engaged = false;
        } else {
            let next = master + v * (dt / tc.k_arm);
            let out = (0..3).any(|i| next[i].abs() > edge * tc.workspace[i]);
            if out {
                recentring = 12;
                clutches += 1;
                engaged = false;
            } else {
                master = next;
                engaged = true;
            }
            master_q = UnitQuaternion::from_scaled_axis(w * dt) * master_q;
        }
        let hand = master + tremor;
        let sample = MasterSample {
            position: [hand.x, hand.y, hand.z],
            orientation: [master_q.w, master_q.i, master_q.j, master_q.k],
            target: TeleopTarget::Arm,
            engaged,
        };
        let gripper = Some(if matches!(phase, Phase::Close | Phase::Done) {
            GripperCommand::Close
        } else {
            GripperCommand::Open
        });
        sim.tick(&ControlInput {
            vehicle: VehicleCommand::Hold(scene.vehicle_start),
            arm: ArmCommand::Hold,
            gripper,
            master: Some(sample),
            mode: Mode::Teleoperation,
        });
        // A diverged simulation is an error, never a recording of NaN or 1e14 m poses.
        sim.check()?;
    }

    let valve =
        Pose::from_isometry(&(sim.arm_base_isometry().inverse() * scene.valve().to_isometry()));
    let final_distance_m = (sim.ee_pose_base().translation() - valve.translation()).norm();
    Ok(Recording {
        trajectory: traj,
        grasped: sim.gripper().grasped,
        final_distance_m,
        max_base_sway_m: max_sway,
        clutches,
    })
}

/// Records `count` demonstrations with seeds `seed, seed + 1, ...` (the paper collects six).
pub fn record_set(
    config: &SimConfig,
    scene: &Scene,
    count: usize,
    seed: u64,
    op: &OperatorConfig,
) -> Result<(DemonstrationSet, Vec<Recording>), DemoError> {
    let mut recordings = Vec::with_capacity(count);
    for k in 0..count as u64 {
        recordings.push(record(config, scene, seed.wrapping_add(k), op)?);
    }
    let set = DemonstrationSet {
        demonstrations: recordings.iter().map(|r| r.trajectory.clone()).collect(),
    };
    Ok((set, recordings))
}
