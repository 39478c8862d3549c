//! One run of the latency experiment on one simulated clock: the vehicle (`rov_agent::Simulation`
//! driven by `rov_agent::core::AgentCore`, the same code the real agent runs), the link model
//! (`shared::link`, both directions), and the ground side (the protocol's command tracker with its
//! retransmissions, or the simulated operator at its master device). Nothing waits for the wall
//! clock; a run is a pure function of its spec and seed.

use super::recording::{Trace, TraceEvent, TraceFrame};
use super::report::{Condition, Mode, RunRecord};
use super::simlink::SimLink;
use anyhow::{Context, Result};
use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rov_agent::core::{AgentCore, CoreConfig, Message};
use rov_agent::{SimConfig, Simulation};
use shared::keys;
use shared::link::{Direction, DirectionConfig, LinkConfig};
use shared::operator::{GripperButton, Operator, OperatorParams, StatusView, VideoView};
use shared::pose::Pose;
use shared::protocol::{
    skill_sha256, AuthKey, Command, CommandState, CommandTracker, RetransmitPolicy, GripperCommand, Reply, SignedCommand, Status, TeleopTarget, Tolerance, VideoFrameMeta,
};
use shared::scene::Scene;
use shared::skill::Skill;
use shared::vehicle::current::CurrentConfig;
use std::collections::HashMap;

/// The vehicle of every run.
pub const VEHICLE: &str = "rov-1";
/// Task tolerance (issue 7): within 1 cm and 3 degrees, gripper closed on the handle.
pub const TOLERANCE_M: f64 = 0.01;
pub const TOLERANCE_DEG: f64 = 3.0;
/// Station keeping before the task starts, so dynamic positioning has settled in the current (s).
/// A pilot starts the task on a settled vehicle. It was chosen when the simulated vehicle still
/// started untrimmed for its arm (it sank ~22 cm and pitched ~8.6 deg in its first 5 s, and a 2 s
/// warm-up had the operator chase a vehicle sinking at up to 9 cm/s); the arm's load is fed forward
/// now, and the warm-up leaves the integrators time to take up the current.
pub const WARMUP_S: f64 = 30.0;
/// Console input rate of the master device (MAVLink MANUAL_CONTROL: 25 Hz).
const TELEOP_HZ: f64 = 25.0;
/// Uplink bandwidth of every cell (the GEO profile's 512 kbit/s); the sweep varies the downlink.
pub const UPLINK_BPS: f64 = 512e3;
/// Share of the downlink the vehicle budgets for status and for video each.
const STATUS_SHARE: f64 = 0.3;
const VIDEO_SHARE: f64 = 0.4;

/// A named current strength of the sweep.
pub fn current_profile(name: &str) -> Result<CurrentConfig> {
    let base = CurrentConfig::default();
    match name {
        // The default scenario: 0.25 m/s with slow variation.
        "moderate" => Ok(base),
        // Twice the speed and more variation: about a knot.
        "strong" => Ok(CurrentConfig { speed: 0.5, speed_std: 0.08, angle_std: 0.15, ..base }),
        "still" => Ok(CurrentConfig::still()),
        other => anyhow::bail!("unknown current profile {other:?} (moderate, strong, still)"),
    }
}

/// Everything shared by the runs of an experiment: the scene of the demonstrations, the skills
/// learned from them, the simulation settings.
pub struct Fixture {
    pub demo_scene: Scene,
    pub sim: SimConfig,
    pub skills: HashMap<Mode, UploadableSkill>,
    pub operator: OperatorParams,
}

/// A skill as it crosses the link: its JSON document and content hash.
#[derive(Clone)]
pub struct UploadableSkill {
    pub id: String,
    pub skill: Skill,
    pub document: serde_json::Value,
    pub sha256: String,
}

impl UploadableSkill {
    pub fn new(id: &str, skill: &Skill) -> Result<Self> {
        let skill = skill.without_band();
        let document: serde_json::Value = serde_json::from_str(&skill.to_json()).context("skill JSON")?;
        let sha256 = skill_sha256(&document);
        Ok(Self { id: id.to_string(), skill, document, sha256 })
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
    LinkConfig { uplink, downlink: dir(c.bandwidth_bps), profile: None }
}

/// Status and video rates that fit the downlink budget (a vehicle configured for its link).
pub fn telemetry_rates(bandwidth_bps: f64, status_bytes: usize, frame_bytes: usize) -> (f64, f64) {
    let per_s = bandwidth_bps / 8.0;
    let status = (STATUS_SHARE * per_s / status_bytes.max(1) as f64).min(20.0);
    let video = (VIDEO_SHARE * per_s / frame_bytes.max(1) as f64).min(2.0);
    (status, video)
}

/// Ground-side signing and sequence numbers.
struct Sender {
    key: AuthKey,
    seq: u64,
}

impl Sender {
    fn sign(&mut self, command_id: &str, command: Command) -> SignedCommand {
        self.seq += 1;
        SignedCommand::sign(&self.key, VEHICLE, command_id, self.seq, command)
    }
}

fn grasp_error(sim: &Simulation) -> (f64, f64) {
    let ee = sim.ee_isometry_world();
    let target = sim.scene().valve.to_isometry();
    ((ee.translation.vector - target.translation.vector).norm(), ee.rotation.angle_to(&target.rotation).to_degrees())
}

/// What a video frame shows: the handle's grasp pose and the jaws, relative to the vehicle body.
fn video_view(sim: &Simulation, stamp: f64) -> VideoView {
    let vehicle = sim.vehicle_isometry().inverse();
    VideoView {
        stamp,
        target_in_vehicle: Pose::from_isometry(&(vehicle * sim.scene().valve.to_isometry())),
        jaws_in_vehicle: Pose::from_isometry(&(vehicle * sim.ee_isometry_world())),
    }
}

/// Renders the video frame of this instant with the vehicle's camera: (PNG, width, height).
fn render_frame(sim: &Simulation) -> (Vec<u8>, u32, u32) {
    let img = rov_agent::camera::render(sim, &rov_agent::camera::CameraConfig::default());
    // Encoding an in-memory RGB image cannot fail for a valid size; an empty frame would only
    // make the link cheaper, never the operator better informed.
    let png = rov_agent::camera::encode_png(&img).unwrap_or_default();
    (png, img.width, img.height)
}

/// The vehicle's simulation settings of a cell (the fixture's, with the cell's current).
pub fn sim_config(fixture: &Fixture, c: &Condition) -> Result<SimConfig> {
    let mut sim_config = fixture.sim.clone();
    sim_config.current = current_profile(&c.current)?;
    Ok(sim_config)
}

/// The scene of a run: the demonstrations' scene with the valve moved by seed.
pub fn run_scene(fixture: &Fixture, seed: u64) -> Scene {
    fixture.demo_scene.clone().with_valve(moved_valve(&fixture.demo_scene.valve, seed))
}

/// The ground's retransmission policy for a link of one-way delay `delay_s` and a first upload of
/// `upload_bytes`: a ground station configured for its link starts retransmitting after a round
/// trip plus the time the upload takes to serialise, with margin (RFC 6298's 1 s would fire
/// needlessly on GEO).
pub fn retransmit_policy(delay_s: f64, upload_bytes: usize) -> RetransmitPolicy {
    let upload_s = upload_bytes as f64 * 8.0 / UPLINK_BPS;
    RetransmitPolicy { initial_rto_s: (3.0 * delay_s + upload_s + 1.0).max(2.0), ..RetransmitPolicy::default() }
}

/// How long a task may take before the run counts as failed (s): 90 s plus 25 round trips.
pub fn max_task_s(delay_s: f64) -> f64 {
    90.0 + 50.0 * delay_s
}

/// Runs one cell's run. Errors only for a broken setup (e.g. an invalid scene), never for a failed
/// task: that is a result.
pub fn run(fixture: &Fixture, spec: &RunSpec) -> Result<(RunRecord, Option<Trace>)> {
    let c = &spec.condition;
    let scene = run_scene(fixture, spec.seed);
    let mut sim = Simulation::new(sim_config(fixture, c)?, scene, spec.seed).context("building the simulation")?;
    let key = AuthKey::derive(b"latency-experiment-site-secret!!", VEHICLE).context("deriving the vehicle key")?;

    // Size the telemetry to the downlink like a vehicle configured for its link.
    let status_bytes = serde_json::to_vec(&sim.status(VEHICLE)).map(|v| v.len()).unwrap_or(1000);
    let frame_bytes = render_frame(&sim).0.len() + 120;
    let (status_hz, video_hz) = telemetry_rates(c.bandwidth_bps, status_bytes, frame_bytes);
    let mut core_config = CoreConfig::new(VEHICLE, key.clone());
    core_config.status_hz = status_hz;
    core_config.video_hz = video_hz;
    // Teleoperation input crosses the same link; a slow status stream is no reason to hold.
    core_config.teleop_timeout_s = 3.0_f64.max(2.0 / TELEOP_HZ);
    let mut core = AgentCore::new(core_config);

    let mut link = SimLink::new(link_config(c), spec.seed);
    let rtt = 2.0 * c.delay_s;
    let upload = fixture.skills.get(&c.mode);
    let mut tracker =
        CommandTracker::new(retransmit_policy(c.delay_s, upload.map_or(0, |u| u.document.to_string().len())));
    let mut sender = Sender { key, seq: 0 };
    let mut pending: HashMap<String, Command> = HashMap::new();

    let mut params = fixture.operator.clone();
    params.arm_base_in_vehicle =
        Pose::from_isometry(&(sim.vehicle_isometry().inverse() * sim.arm_base_isometry()));
    let mut operator = Operator::new(params, spec.seed);
    let mut frames: HashMap<u64, VideoView> = HashMap::new();

    let max_task_s = max_task_s(c.delay_s);
    let mut trace = spec.record.then(Trace::default);
    let mut task_start: Option<f64> = None;
    let mut upload_id: Option<String> = None;
    let mut execute_id: Option<String> = None;
    let mut completion: Option<f64> = None;
    let mut failure: Option<String> = None;
    let mut operator_inputs = 0u64;
    let mut setup_up = (0u64, 0u64);
    let mut setup_down = (0u64, 0u64);
    let mut next_input = 0.0;
    let mut in_contact = false;
    // Error of the jaws when the current grasp took (see the end of the run).
    let mut grip: Option<(f64, f64)> = None;
    let mut contacts = 0u32;
    let mut last_hand = None;

    let event = |trace: &mut Option<Trace>, t: f64, text: String| {
        if let Some(tr) = trace.as_mut() {
            tr.events.push(TraceEvent { t, text });
        }
    };

    loop {
        let t = sim.time();
        // ---- ground side: what arrived, then what to send.
        for wire in link.receive(t, Direction::Downlink) {
            match keys::parse(&wire.key).map(|(_, k)| k) {
                Some(keys::KeyKind::Status) => {
                    if let Ok(status) = serde_json::from_slice::<Status>(&wire.payload) {
                        operator.see_status(
                            t,
                            StatusView {
                                stamp: status.t,
                                ee_base: status.ee_base,
                                ee_world: status.ee,
                                gripper_opening: status.gripper.opening,
                                grasped: status.gripper.grasped,
                            },
                        );
                        for report in &status.commands {
                            tracker.on_report(t, VEHICLE, report);
                        }
                    }
                }
                Some(keys::KeyKind::Video) => {
                    // The frame's metadata (a zenoh attachment on the real network) travels ahead
                    // of the image; the scene the image shows is in the side table by frame number.
                    let meta_len = wire.payload.iter().position(|b| *b == b'\n').unwrap_or(wire.payload.len());
                    if let Ok(meta) = serde_json::from_slice::<VideoFrameMeta>(&wire.payload[..meta_len]) {
                        if let Some(view) = frames.remove(&meta.seq) {
                            operator.see_video(t, view);
                        }
                    }
                }
                Some(keys::KeyKind::Reply) => {
                    if let Ok(reply) = serde_json::from_slice::<Reply>(&wire.payload) {
                        if let Some(update) = tracker.on_reply(t, &reply) {
                            event(&mut trace, t, format!("{} {}: {:?}", update.kind, update.command_id, update.state));
                        }
                    }
                }
                _ => {}
            }
        }

        // Retransmit what is due (a retransmission is signed again with a new sequence number).
        let (resend, gave_up) = tracker.due(t);
        for id in resend {
            if let Some(command) = pending.get(&id).cloned() {
                let kind = command.kind();
                let msg = sender.sign(&id, command);
                link.send(t, Direction::Uplink, keys::cmd(VEHICLE, kind), msg.to_bytes());
                operator_inputs += u64::from(task_start.is_some());
                event(&mut trace, t, format!("retransmit {id}"));
            }
        }
        for g in gave_up {
            failure.get_or_insert(format!("{} {} failed: {}", g.kind, g.command_id, g.reason.unwrap_or_default()));
        }

        if t >= WARMUP_S {
            match c.mode {
                Mode::Skill | Mode::SkillDmp => {
                    let Some(skill) = upload else { anyhow::bail!("no {} skill in the fixture", c.mode.as_str()) };
                    // Setup (not timed): upload the skill once; the task is the one execute command.
                    if upload_id.is_none() {
                        let id = format!("upload-{}", spec.seed);
                        let command = Command::UploadSkill {
                            skill_id: skill.id.clone(),
                            sha256: skill.sha256.clone(),
                            skill: skill.document.clone(),
                        };
                        let msg = sender.sign(&id, command.clone());
                        link.send(t, Direction::Uplink, keys::cmd(VEHICLE, command.kind()), msg.to_bytes());
                        tracker.track(t, &id, VEHICLE, command.kind(), Some(&skill.id), true);
                        pending.insert(id.clone(), command);
                        upload_id = Some(id);
                    }
                    let uploaded = upload_id.as_ref().and_then(|id| tracker.get(id)).map(|c| c.state);
                    if uploaded == Some(CommandState::Failed) {
                        failure.get_or_insert("skill upload failed".into());
                    }
                    if execute_id.is_none() && uploaded == Some(CommandState::Succeeded) {
                        setup_up = (link.uplink.bytes, link.uplink.messages);
                        setup_down = (link.downlink.bytes, link.downlink.messages);
                        task_start = Some(t);
                        let id = format!("execute-{}", spec.seed);
                        let command = Command::Execute {
                            skill_id: skill.id.clone(),
                            sha256: skill.sha256.clone(),
                            target: sim.scene().valve,
                            tolerance: Tolerance { position_m: TOLERANCE_M, orientation_rad: TOLERANCE_DEG.to_radians() },
                            deadline_s: max_task_s,
                        };
                        let msg = sender.sign(&id, command.clone());
                        link.send(t, Direction::Uplink, keys::cmd(VEHICLE, command.kind()), msg.to_bytes());
                        tracker.track(t, &id, VEHICLE, command.kind(), Some(&skill.id), true);
                        pending.insert(id.clone(), command);
                        operator_inputs += 1;
                        execute_id = Some(id);
                        event(&mut trace, t, "execute sent".into());
                    }
                    if let Some(state) = execute_id.as_ref().and_then(|id| tracker.get(id)) {
                        if state.state.is_terminal() {
                            if state.state == CommandState::Succeeded {
                                completion = task_start.map(|s| t - s);
                            } else {
                                failure.get_or_insert(format!(
                                    "skill {:?}: {}",
                                    state.state,
                                    state.reason.clone().unwrap_or_default()
                                ));
                            }
                            break;
                        }
                    }
                }
                Mode::Teleop => {
                    if task_start.is_none() {
                        task_start = Some(t);
                        setup_up = (link.uplink.bytes, link.uplink.messages);
                        setup_down = (link.downlink.bytes, link.downlink.messages);
                    }
                    let start = task_start.unwrap_or(t);
                    if t + 1e-9 >= next_input {
                        next_input = t + 1.0 / TELEOP_HZ;
                        let hand = operator.step(t);
                        let command = Command::Teleop {
                            master: hand.position,
                            master_orientation: hand.orientation,
                            target: TeleopTarget::Arm,
                            gripper: Some(match hand.gripper {
                                GripperButton::Open => GripperCommand::Open,
                                GripperButton::Close => GripperCommand::Close,
                            }),
                            deadman: hand.engaged,
                        };
                        let id = format!("teleop-{}", sender.seq + 1);
                        let msg = sender.sign(&id, command);
                        link.send(t, Direction::Uplink, keys::cmd(VEHICLE, "teleop"), msg.to_bytes());
                        operator_inputs += 1;
                        last_hand = Some(hand);
                    }
                    if operator.is_finished() {
                        match operator.stats().done_at {
                            Some(_) => completion = Some(t - start),
                            None => {
                                failure.get_or_insert("the operator gave up after repeated failed grasps".into());
                            }
                        }
                        break;
                    }
                }
            }
        }
        if let Some(start) = task_start {
            if t - start > max_task_s {
                failure.get_or_insert(format!("not done within {max_task_s:.0} s"));
                break;
            }
        } else if t > WARMUP_S + 60.0 + 10.0 * rtt {
            failure.get_or_insert("the skill upload never completed".into());
            break;
        }

        // ---- vehicle side: one control tick.
        let inbox: Vec<Message> =
            link.receive(t, Direction::Uplink).into_iter().map(|w| Message { key: w.key, payload: w.payload }).collect();
        let out = core.step(&mut sim, inbox);
        // A diverged simulation ends the run with an error naming the body, never with NaN results.
        sim.check().context("the vehicle simulation")?;
        let now = sim.time();
        for m in out.messages {
            link.send(now, Direction::Downlink, m.key, m.payload);
        }
        if let Some(mut meta) = out.video {
            let (png, width, height) = render_frame(&sim);
            meta.width = width;
            meta.height = height;
            let mut payload = serde_json::to_vec(&meta).unwrap_or_default();
            payload.push(b'\n');
            payload.extend(png);
            frames.insert(meta.seq, video_view(&sim, now));
            link.send(now, Direction::Downlink, keys::video(VEHICLE), payload);
        }
        if sim.gripper().grasped {
            grip.get_or_insert_with(|| grasp_error(&sim));
        } else {
            grip = None;
        }
        let touching = !sim.panel_contacts().is_empty();
        if touching && !in_contact {
            contacts += 1;
            event(&mut trace, now, "contact with the panel".into());
        }
        in_contact = touching;
        if let Some(tr) = trace.as_mut() {
            tr.frames.push(TraceFrame {
                t: now,
                vehicle: sim.vehicle_pose(),
                ee: sim.ee_pose_world(),
                ee_base: sim.ee_pose_base(),
                target: sim.scene().valve,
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
    let grasped = sim.gripper().grasped;
    let (pos_err, ang_err) = match grip {
        Some(e) if grasped => e,
        _ => grasp_error(&sim),
    };
    let success = completion.is_some() && grasped && pos_err <= TOLERANCE_M && ang_err <= TOLERANCE_DEG;
    if completion.is_some() && !success {
        failure.get_or_insert(format!(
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
        operator_inputs,
        operator_moves: operator.stats().moves,
        uplink_bytes: link.uplink.bytes - setup_up.0,
        downlink_bytes: link.downlink.bytes - setup_down.0,
        uplink_messages: link.uplink.messages - setup_up.1,
        downlink_messages: link.downlink.messages - setup_down.1,
        panel_contacts: contacts,
        sim_time_s: sim.time(),
        failure: if success { None } else { failure.or(Some("unknown".into())) },
    };
    Ok((record, trace))
}
