//! One run of the latency experiment on one simulated clock: the vehicle (`rov_agent::Simulation`
//! driven by `rov_agent::core::AgentCore`, the same code the real agent runs), the link model
//! (`shared::wire::link`, both directions), and the ground side (`GroundCore`, the same code the server
//! runs: signing, tracking and retransmission, the skill upload, teleoperation forwarding), with the
//! simulated operator at its master device in the teleoperation modes. Nothing waits for the wall
//! clock; a run is a pure function of its spec and seed.

use super::operator::{
    Aid, GripperButton, Operator, OperatorParams, PredictedView, StatusView, VideoView,
};
use super::recording::{Trace, TraceEvent, TraceFrame};
use super::report::{Condition, Mode, RunRecord, Upload};
use super::simlink::SimLink;
use super::vehicle::{grasp_error, Vehicle, Warmups, SITE_SECRET, TELEOP_HZ, VEHICLE};
use crate::ground::{
    ClientId, ExecuteRequest, GroundConfig, GroundCore, GroundEvent, GroundOutput, Incoming,
    KeyStore,
};
use crate::reach::{plan_execute, Avoidance, ExecutePlan};
use anyhow::{Context, Result};
use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rov_agent::SimConfig;
use shared::learning::skill::Skill;
use shared::models::scene::Scene;
use shared::models::vehicle::current::CurrentConfig;
use shared::pose::Pose;
use shared::wire::link::{Direction, DirectionConfig, LinkConfig};
use shared::wire::protocol::{
    CommandState, GripperCommand, LinkHint, SkillUpload, TeleopSample, TeleopTarget, Tolerance,
};
use std::collections::HashMap;

/// Task tolerance (docs/experiment.md): within 1 cm and 3 degrees, gripper closed on the handle.
pub const TOLERANCE_M: f64 = 0.01;
pub const TOLERANCE_DEG: f64 = 3.0;
/// Station keeping before the task starts, so dynamic positioning has settled in the current (s).
/// A pilot starts the task on a settled vehicle. It was chosen when the simulated vehicle still
/// started untrimmed for its arm (it sank ~22 cm and pitched ~8.6 deg in its first 5 s, and a 2 s
/// warm-up had the operator chase a vehicle sinking at up to 9 cm/s); the arm's load is fed forward
/// now, and the warm-up leaves the integrators time to take up the current.
pub const WARMUP_S: f64 = 30.0;
/// Uplink bandwidth of every cell (the GEO profile's 512 kbit/s); the sweep varies the downlink.
pub const UPLINK_BPS: f64 = 512e3;
/// Share of the downlink the vehicle budgets for status and for video each.
const STATUS_SHARE: f64 = 0.3;
const VIDEO_SHARE: f64 = 0.4;

/// Everything shared by the runs of an experiment: the scene of the demonstrations, the skills
/// learned from them, the simulation settings.
pub struct Fixture {
    pub demo_scene: Scene,
    pub sim: SimConfig,
    pub skills: HashMap<Mode, UploadableSkill>,
    pub operator: OperatorParams,
}

/// A skill as it crosses the link: its compact form and content hash.
#[derive(Clone)]
pub struct UploadableSkill {
    pub id: String,
    pub skill: Skill,
    pub upload: SkillUpload,
}

impl UploadableSkill {
    pub fn new(id: &str, skill: &Skill) -> Result<Self> {
        let upload = SkillUpload::of(skill).context("skill JSON")?;
        Ok(Self {
            id: id.to_string(),
            skill: skill.without_band(),
            upload,
        })
    }
}

/// What to run.
#[derive(Debug, Clone)]
pub struct RunSpec {
    pub condition: Condition,
    pub seed: u64,
    /// Keep a trace for an MCAP recording.
    pub record: bool,
}

/// The valve moved from where it was during the demonstrations: along the panel face (y, z) by up
/// to 12 cm / 8 cm, off it by up to 3 cm, turned by up to 5 degrees about the panel normal, by seed.
pub fn moved_valve(demo: &Pose, seed: u64) -> Pose {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7a1e_0000);
    let mut u = |a: f64| a * (2.0 * rng.random::<f64>() - 1.0);
    let (dx, dy, dz, roll) = (u(0.03), u(0.12), u(0.08), u(5f64.to_radians()));
    let p = demo.to_isometry();
    let moved = Isometry3::from_parts(
        (p.translation.vector + Vector3::new(dx, dy, dz)).into(),
        p.rotation * UnitQuaternion::from_euler_angles(roll, 0.0, 0.0),
    );
    Pose::from_isometry(&moved)
}

/// The link of a cell: the same delay and loss both ways, the cell's downlink bandwidth, a fixed
/// uplink; queues hold about two seconds of traffic (a modem buffer), at least 32 kB.
pub fn link_config(c: &Condition) -> LinkConfig {
    let dir = |bps: f64| DirectionConfig {
        delay_ms: c.delay_s * 1e3,
        bandwidth_bps: bps,
        loss: c.loss,
        queue_bytes: ((2.0 * bps / 8.0) as usize).max(32_768),
        ..DirectionConfig::direct()
    };
    let mut uplink = dir(UPLINK_BPS);
    // A whole skill upload must fit the uplink queue.
    uplink.queue_bytes = uplink.queue_bytes.max(512 * 1024);
    LinkConfig {
        uplink,
        downlink: dir(c.bandwidth_bps),
        profile: None,
    }
}

/// Status and video rates that fit the downlink budget (a vehicle configured for its link).
pub fn telemetry_rates(bandwidth_bps: f64, status_bytes: usize, frame_bytes: usize) -> (f64, f64) {
    let per_s = bandwidth_bps / 8.0;
    let status = (STATUS_SHARE * per_s / status_bytes.max(1) as f64).min(20.0);
    let video = (VIDEO_SHARE * per_s / frame_bytes.max(1) as f64).min(2.0);
    (status, video)
}

/// The vehicle's simulation settings of a cell (the fixture's, with the cell's current).
pub fn sim_config(fixture: &Fixture, c: &Condition) -> Result<SimConfig> {
    let mut sim_config = fixture.sim.clone();
    sim_config.current = CurrentConfig::named(&c.current)?;
    Ok(sim_config)
}

/// The scene of a run: the demonstrations' scene with the valve moved by seed.
pub fn run_scene(fixture: &Fixture, seed: u64) -> Scene {
    fixture
        .demo_scene
        .clone()
        .with_valve(moved_valve(&fixture.demo_scene.valve(), seed))
}

/// How long a task may take before the run counts as failed (s): 90 s plus 25 round trips.
pub fn max_task_s(delay_s: f64) -> f64 {
    90.0 + 50.0 * delay_s
}

/// The simulated operator's console, as the ground core sees it.
const CONSOLE: ClientId = ClientId(0);

/// The ground station's side of a run beyond the core: the operator watching status and video,
/// the trace, and what the run counts.
struct Station {
    operator: Operator,
    /// What each video frame in flight shows, by frame number (the image itself is not parsed).
    frames: HashMap<u64, VideoView>,
    trace: Option<Trace>,
    failure: Option<String>,
    operator_inputs: u64,
}

impl Station {
    fn note(&mut self, t: f64, text: String) {
        if let Some(tr) = self.trace.as_mut() {
            tr.events.push(TraceEvent { t, text });
        }
    }

    /// Puts the ground's messages on the uplink and hands its events to the operator and the trace.
    fn deliver(&mut self, t: f64, out: GroundOutput, link: &mut SimLink, during_task: bool) {
        for m in out.messages {
            // Every command or sample the ground sends during the task is an operator input.
            self.operator_inputs += u64::from(during_task);
            link.send(t, Direction::Uplink, m);
        }
        for e in out.events {
            match e {
                GroundEvent::Status { status, .. } => self.operator.see_status(
                    t,
                    StatusView {
                        stamp: status.t,
                        ee_base: status.ee_base,
                        ee_world: status.ee,
                        gripper_opening: status.gripper.opening,
                        grasped: status.gripper.grasped,
                    },
                ),
                // The predictive display's ghost, as the console draws it.
                GroundEvent::Prediction { prediction, .. } => {
                    self.operator.see_prediction(PredictedView {
                        made_at: t,
                        ee_base: prediction.ee_base,
                    })
                }
                GroundEvent::Video {
                    meta: Some(meta), ..
                } => {
                    if let Some(view) = self.frames.remove(&meta.seq) {
                        self.operator.see_video(t, view);
                    }
                }
                GroundEvent::Command(update) => {
                    self.note(
                        t,
                        format!(
                            "{} {}: {:?} (attempt {})",
                            update.kind, update.command_id, update.state, update.attempts
                        ),
                    );
                    // A command the vehicle never acknowledged: the ground gave up retransmitting.
                    if update.state == CommandState::Failed && update.acknowledged_at_s.is_none() {
                        let reason = update.reason.unwrap_or_default();
                        self.failure.get_or_insert(format!(
                            "{} {} failed: {reason}",
                            update.kind, update.command_id
                        ));
                    }
                }
                _ => {}
            }
        }
    }
}

/// The ground's plan of an execute at `target` from the vehicle's latest status, or the refusal
/// in words (no status yet, out of reach, or a path that cannot be kept off the panels).
fn execute_plan(ground: &GroundCore, target: &Pose, skill: &Skill) -> Result<ExecutePlan, String> {
    let status = ground
        .vehicle(VEHICLE)
        .and_then(|v| v.status)
        .ok_or_else(|| "refused: no status from the vehicle yet".to_string())?;
    let plan = plan_execute(&status, target, skill, ground.scene())
        .map_err(|e| format!("refused: {e}"))?;
    match &plan.clearance {
        Ok(_) => Ok(plan),
        Err(conflict) => Err(match &plan.avoidance {
            Avoidance::Failed(why) => format!("refused: {conflict}; {why}"),
            _ => format!("refused: {conflict}"),
        }),
    }
}

/// Runs one cell's run. Errors only for a broken setup (e.g. an invalid scene), never for a failed
/// task: that is a result.
pub fn run(fixture: &Fixture, spec: &RunSpec) -> Result<(RunRecord, Option<Trace>)> {
    run_in(fixture, spec, run_scene(fixture, spec.seed))
}

/// [`run`] with the vehicle's warm-up shared with the sweep's other runs of the same vehicle
/// (`experiment::vehicle`): the same result to the last bit, without simulating the warm-up again.
pub fn run_sharing(
    fixture: &Fixture,
    spec: &RunSpec,
    warmups: &Warmups,
) -> Result<(RunRecord, Option<Trace>)> {
    let vehicle = warmups.vehicle(fixture, spec)?;
    run_with(fixture, spec, run_scene(fixture, spec.seed), vehicle)
}

/// [`run`] in a given scene (the valve and panel where the caller puts them, e.g. the map of where
/// the skill works) instead of the demonstrations' scene with the valve moved by seed; the seed
/// still draws the current and the link.
pub fn run_in(
    fixture: &Fixture,
    spec: &RunSpec,
    scene: Scene,
) -> Result<(RunRecord, Option<Trace>)> {
    let vehicle = Vehicle::simulated(fixture, &spec.condition, scene.clone(), spec.seed)?;
    run_with(fixture, spec, scene, vehicle)
}

/// One run with `vehicle` in `scene`: the ground, the link and the operator around it.
fn run_with(
    fixture: &Fixture,
    spec: &RunSpec,
    scene: Scene,
    mut vehicle: Vehicle,
) -> Result<(RunRecord, Option<Trace>)> {
    let c = &spec.condition;
    let mut link = SimLink::new(link_config(c), spec.seed);
    let rtt = 2.0 * c.delay_s;
    let upload = fixture.skills.get(&c.mode);
    let ground_config = GroundConfig {
        keys: KeyStore {
            site_secret: Some(SITE_SECRET.to_vec()),
            ..KeyStore::default()
        },
        // A ground station configured for its link, as the server is: its timers wait for the
        // upload's serialisation and for replies behind the downlink's telemetry.
        link: LinkHint::of(&link_config(c)),
        scene,
        ..GroundConfig::default()
    };
    let mut ground = GroundCore::new(ground_config, 1);

    let mut params = fixture.operator.clone();
    params.arm_base_in_vehicle = vehicle.arm_base();
    let mut station = Station {
        operator: Operator::with_aid(
            params,
            spec.seed,
            match c.mode {
                Mode::TeleopPredictive => Aid::Predictive,
                _ => Aid::None,
            },
        ),
        frames: HashMap::new(),
        trace: spec.record.then(Trace::default),
        failure: None,
        operator_inputs: 0,
    };

    let max_task_s = max_task_s(c.delay_s);
    let mut task_start: Option<f64> = None;
    let mut upload_id: Option<String> = None;
    let mut execute_id: Option<String> = None;
    let mut completion: Option<f64> = None;
    let mut setup_up = (0u64, 0u64);
    let mut setup_down = (0u64, 0u64);
    let mut next_input = 0.0;
    let mut in_contact = false;
    // Error of the jaws when the current grasp took (see the end of the run).
    let mut grip: Option<(f64, f64)> = None;
    // The skill's own error when its motion ended, before terminal servoing (position m, angle deg).
    let mut motion_end: Option<(f64, f64)> = None;
    let mut contacts = 0u32;
    let mut last_hand = None;

    loop {
        let t = vehicle.time();
        // ---- ground side: what arrived (the operator sees it), then the operator's or the
        // script's requests, sent in the same instant.
        let inbox = link
            .receive(t, Direction::Downlink)
            .into_iter()
            .map(Incoming::Sample)
            .collect();
        let out = ground.step(t, inbox);
        station.deliver(t, out, &mut link, task_start.is_some());
        if t >= WARMUP_S {
            match c.mode {
                Mode::Skill | Mode::SkillDmp => {
                    let Some(skill) = upload else {
                        anyhow::bail!("no {} skill in the fixture", c.mode.as_str())
                    };
                    // Setup (not timed): upload the skill once; the task is the one execute
                    // command. On its first use the execute itself uploads it (the ground does,
                    // for a vehicle without the skill), inside the task.
                    let in_task = c.upload == Some(Upload::InTask);
                    if in_task {
                        if execute_id.is_none() {
                            ground.register_skill(&skill.id, skill.upload.clone());
                        }
                    } else if upload_id.is_none() {
                        upload_id = Some(ground.upload_skill(
                            t,
                            VEHICLE,
                            &skill.id,
                            skill.upload.clone(),
                        )?);
                    }
                    let uploaded = upload_id
                        .as_deref()
                        .and_then(|id| ground.command(id))
                        .map(|c| c.state);
                    if uploaded == Some(CommandState::Failed) {
                        station.failure.get_or_insert("skill upload failed".into());
                    }
                    if execute_id.is_none()
                        && (in_task || uploaded == Some(CommandState::Succeeded))
                    {
                        setup_up = (link.uplink.bytes, link.uplink.messages);
                        setup_down = (link.downlink.bytes, link.downlink.messages);
                        task_start = Some(t);
                        // The ground's foresight, as the API's execute has it: refused when the
                        // path cannot be kept off the panels, bent when it must be.
                        let target = ground.scene().valve();
                        let plan = match execute_plan(&ground, &target, &skill.skill) {
                            Ok(plan) => plan,
                            Err(refused) => {
                                station.failure.get_or_insert(refused);
                                break;
                            }
                        };
                        let request = ExecuteRequest {
                            skill_id: skill.id.clone(),
                            target,
                            tolerance: Tolerance {
                                position_m: TOLERANCE_M,
                                orientation_rad: TOLERANCE_DEG.to_radians(),
                            },
                            deadline_s: max_task_s,
                            avoid_panels: plan.bends(),
                        };
                        execute_id = Some(ground.execute(t, VEHICLE, request)?);
                        station.note(
                            t,
                            if plan.bends() {
                                "execute sent, its path bent off the panels".into()
                            } else {
                                "execute sent".into()
                            },
                        );
                    }
                }
                Mode::Teleop | Mode::TeleopPredictive => {
                    if task_start.is_none() {
                        task_start = Some(t);
                        setup_up = (link.uplink.bytes, link.uplink.messages);
                        setup_down = (link.downlink.bytes, link.downlink.messages);
                    }
                    if t + 1e-9 >= next_input {
                        next_input = t + 1.0 / TELEOP_HZ;
                        let hand = station.operator.step(t);
                        let sample = TeleopSample {
                            master: hand.position,
                            master_orientation: hand.orientation,
                            target: TeleopTarget::Arm,
                            gripper: Some(match hand.gripper {
                                GripperButton::Open => GripperCommand::Open,
                                GripperButton::Close => GripperCommand::Close,
                            }),
                            deadman: hand.engaged,
                        };
                        ground.teleop(t, CONSOLE, VEHICLE, sample)?;
                        last_hand = Some(hand);
                    }
                }
            }
        }
        let out = ground.step(t, Vec::new());
        station.deliver(t, out, &mut link, task_start.is_some());

        match c.mode {
            Mode::Skill | Mode::SkillDmp => {
                if let Some(state) = execute_id.as_deref().and_then(|id| ground.command(id)) {
                    if state.state.is_terminal() {
                        if state.state == CommandState::Succeeded {
                            completion = task_start.map(|s| t - s);
                        } else {
                            station.failure.get_or_insert(format!(
                                "skill {:?}: {}",
                                state.state,
                                state.reason.clone().unwrap_or_default()
                            ));
                        }
                        break;
                    }
                }
            }
            Mode::Teleop | Mode::TeleopPredictive => {
                if task_start.is_some() && station.operator.is_finished() {
                    match station.operator.stats().done_at {
                        Some(_) => completion = task_start.map(|s| t - s),
                        None => {
                            station.failure.get_or_insert(
                                "the operator gave up after repeated failed grasps".into(),
                            );
                        }
                    }
                    break;
                }
            }
        }
        if let Some(start) = task_start {
            if t - start > max_task_s {
                station
                    .failure
                    .get_or_insert(format!("not done within {max_task_s:.0} s"));
                break;
            }
        } else if t > WARMUP_S + 60.0 + 10.0 * rtt {
            station
                .failure
                .get_or_insert("the skill upload never completed".into());
            break;
        }

        // ---- vehicle side: one control tick.
        let tick = vehicle.step(link.receive(t, Direction::Uplink))?;
        if let Some(e) = tick.motion_end {
            motion_end = Some(e);
        }
        let now = tick.now;
        for m in tick.messages {
            link.send(now, Direction::Downlink, m);
        }
        if let Some((seq, view, frame)) = tick.video {
            station.frames.insert(seq, view);
            link.send(now, Direction::Downlink, frame);
        }
        // No grasp happens in a shared warm-up, so the simulation is there when one does.
        if !tick.grasped {
            grip = None;
        } else if grip.is_none() {
            grip = Some(grasp_error(vehicle.sim()?));
        }
        if tick.touching && !in_contact {
            contacts += 1;
            station.note(now, "contact with the panel".into());
        }
        in_contact = tick.touching;
        if let Some(tr) = station.trace.as_mut() {
            let sim = vehicle.sim()?;
            tr.frames.push(TraceFrame {
                t: now,
                vehicle: sim.vehicle_pose(),
                ee: sim.ee_pose_world(),
                ee_base: sim.ee_pose_base(),
                target: sim.scene().valve(),
                gripper_opening: sim.gripper().opening,
                grasped: sim.gripper().grasped,
                hand: last_hand,
                uplink_bytes: link.uplink.bytes,
                downlink_bytes: link.downlink.bytes,
            });
        }
    }

    // The jaws clamp the handle when they close on it; from then on the grip, not the arm's servo,
    // holds them there. The simulation models the grasp as a check (the bar between the jaws), not
    // as a clamp that ties the vehicle to the panel, so after the grasp the station-keeping sway
    // would drag the jaws along the bar for as long as the news takes to reach the ground (a
    // downlink delay's worth, for both modes alike). The error that counts is therefore the one at
    // the moment the grasp took, provided the grip still holds at the end.
    let sim = vehicle.sim()?;
    let grasped = sim.gripper().grasped;
    let (pos_err, ang_err) = match grip {
        Some(e) if grasped => e,
        _ => grasp_error(sim),
    };
    let success =
        completion.is_some() && grasped && pos_err <= TOLERANCE_M && ang_err <= TOLERANCE_DEG;
    if completion.is_some() && !success {
        station.failure.get_or_insert(format!(
            "reported done, but the ground truth is {:.1} mm / {:.2} deg, grasped {grasped}",
            pos_err * 1e3,
            ang_err
        ));
    }
    let record = RunRecord {
        condition: c.clone(),
        seed: spec.seed,
        success,
        completion_time_s: if success { completion } else { None },
        final_position_error_m: pos_err,
        final_orientation_error_deg: ang_err,
        motion_end_position_error_m: motion_end.map(|e| e.0),
        motion_end_orientation_error_deg: motion_end.map(|e| e.1),
        operator_inputs: station.operator_inputs,
        operator_moves: station.operator.stats().moves,
        uplink_bytes: link.uplink.bytes - setup_up.0,
        downlink_bytes: link.downlink.bytes - setup_down.0,
        uplink_messages: link.uplink.messages - setup_up.1,
        downlink_messages: link.downlink.messages - setup_down.1,
        panel_contacts: contacts,
        sim_time_s: sim.time(),
        failure: if success {
            None
        } else {
            station.failure.or(Some("unknown".into()))
        },
    };
    Ok((record, station.trace))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiment::fixture;
    use crate::reach::test_sites::with_bracket;

    fn run_at(fixture: &Fixture, scene: Scene) -> RunRecord {
        let spec = RunSpec {
            condition: Condition {
                mode: Mode::Skill,
                delay_s: 0.0,
                bandwidth_bps: 1e6,
                loss: 0.0,
                current: "moderate".into(),
                upload: Some(Upload::BeforeTask),
            },
            seed: 1,
            record: false,
        };
        run_in(fixture, &spec, scene).unwrap().0
    }

    /// A box under valve-1 that the skill's own path would graze: the ground bends the path, the
    /// vehicle flies the bent one and grips the valve without touching the box. A box up to the
    /// handle is refused before anything is sent.
    #[test]
    fn a_path_bent_off_a_box_grips_the_valve_and_a_box_before_the_valve_is_refused() {
        let fixture = fixture::build(&[Mode::Skill]).unwrap();
        let grazed = with_bracket(2.20, 95.74);
        let skill = &fixture.skills[&Mode::Skill].skill;
        let status = {
            let sim = rov_agent::Simulation::new(fixture.sim.clone(), grazed.clone(), 1).unwrap();
            sim.status(VEHICLE)
        };
        let plan = plan_execute(&status, &grazed.valve(), skill, &grazed).unwrap();
        assert!(plan.bends(), "{:?}", plan.avoidance);
        let r = run_at(&fixture, grazed);
        println!(
            "bent: success {} in {:?} s, error {:.1} mm, {} panel contacts, {:?}",
            r.success,
            r.completion_time_s,
            1e3 * r.final_position_error_m,
            r.panel_contacts,
            r.failure
        );
        assert!(r.success, "{:?}", r.failure);
        assert_eq!(r.panel_contacts, 0);
        assert!(r.final_position_error_m < 0.01);
        let r = run_at(&fixture, with_bracket(2.20, 95.64));
        assert!(!r.success);
        let said = r.failure.unwrap_or_default();
        assert!(
            said.starts_with("refused: ") && said.contains("bent off the panels"),
            "{said}"
        );
    }
}
