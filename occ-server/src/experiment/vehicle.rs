//! The vehicle side of a latency-experiment run, and the warm-up that runs of the same vehicle
//! share.
//!
//! A run starts with [`WARMUP_S`] of station keeping before the task, in which the ground sends
//! the vehicle nothing: what the vehicle does then depends on its simulation (the cell's current,
//! the scene and seed of the run) and its telemetry rates (the cell's downlink), not on the delay,
//! the loss or the mode. The 50 runs of a full sweep that share those (5 modes and uploads x 5
//! delays x 2 losses) therefore share one warm-up: it is simulated once ([`Warmup::record`]), each
//! run replays what the vehicle sent in it through its own link to its own ground, and then goes
//! on from a copy of the vehicle as the warm-up left it (`rov_agent::Simulation` and
//! `AgentCore` are `Clone`; a copy continues bit for bit). A run's results are the same to the
//! last bit either way (`a_shared_warm_up_gives_every_run_the_result_of_its_own` checks it over
//! every mode); 38.6 % of a full sweep's simulated time is warm-up.

use super::harness::{run_scene, sim_config, telemetry_rates, Fixture, RunSpec, WARMUP_S};
use super::operator::VideoView;
use super::report::Condition;
use anyhow::{Context, Result};
use rov_agent::camera::{self, CameraConfig};
use rov_agent::core::{AgentCore, CoreConfig};
use rov_agent::Simulation;
use shared::models::scene::Scene;
use shared::pose::Pose;
use shared::wire::protocol::{AuthKey, Message};
use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

/// The vehicle of every run.
pub const VEHICLE: &str = "rov-1";
/// The site secret of every run (the vehicle's key is derived from it as in a deployment).
pub const SITE_SECRET: &[u8] = b"latency-experiment-site-secret!!";
/// Console input rate of the master device (MAVLink MANUAL_CONTROL: 25 Hz).
pub const TELEOP_HZ: f64 = 25.0;

/// What one control tick of the vehicle put out, and what the run measures of it.
#[derive(Clone)]
pub struct VehicleTick {
    /// Vehicle time after the tick.
    pub now: f64,
    /// Status and replies, in the order the core sent them.
    pub messages: Vec<Message>,
    /// The video frame of this tick: its number, what it shows, the message.
    pub video: Option<(u64, VideoView, Message)>,
    /// The skill's own error when its motion ended this tick (position m, angle deg).
    pub motion_end: Option<(f64, f64)>,
    /// Whether the jaws hold the handle after the tick.
    pub grasped: bool,
    /// Whether the vehicle or its arm touches a panel.
    pub touching: bool,
}

/// The jaws' error from the valve's grasp pose, ground truth (position m, angle deg).
pub fn grasp_error(sim: &Simulation) -> (f64, f64) {
    let ee = sim.ee_isometry_world();
    let target = sim.scene().valve().to_isometry();
    (
        (ee.translation.vector - target.translation.vector).norm(),
        ee.rotation.angle_to(&target.rotation).to_degrees(),
    )
}

/// What a video frame shows: the handle's grasp pose and the jaws, relative to the vehicle body.
fn video_view(sim: &Simulation, stamp: f64) -> VideoView {
    let vehicle = sim.vehicle_isometry().inverse();
    VideoView {
        stamp,
        target_in_vehicle: Pose::from_isometry(&(vehicle * sim.scene().valve().to_isometry())),
        jaws_in_vehicle: Pose::from_isometry(&(vehicle * sim.ee_isometry_world())),
    }
}

/// The simulated vehicle and the agent's core that runs it (the real agent's code).
#[derive(Clone)]
struct Live {
    sim: Simulation,
    core: AgentCore,
}

impl Live {
    /// The vehicle of a run in `scene`, with telemetry sized to the cell's downlink like a
    /// vehicle configured for its link; and where its arm's base sits on it.
    fn new(fixture: &Fixture, c: &Condition, scene: Scene, seed: u64) -> Result<(Self, Pose)> {
        let sim = Simulation::new(sim_config(fixture, c)?, scene, seed)
            .context("building the simulation")?;
        let key = AuthKey::derive(SITE_SECRET, VEHICLE).context("deriving the vehicle key")?;
        let status_bytes = serde_json::to_vec(&sim.status(VEHICLE))
            .map(|v| v.len())
            .unwrap_or(1000);
        let frame_bytes = camera::encode_png(&camera::render(&sim, &CameraConfig::default()))
            .map_or(0, |png| png.len())
            + 120;
        let (status_hz, video_hz) = telemetry_rates(c.bandwidth_bps, status_bytes, frame_bytes);
        let mut core_config = CoreConfig::new(VEHICLE, key);
        core_config.status_hz = status_hz;
        core_config.video_hz = video_hz;
        // Teleoperation input crosses the same link; a slow status stream is no reason to hold.
        core_config.teleop_timeout_s = 3.0_f64.max(2.0 / TELEOP_HZ);
        let arm_base =
            Pose::from_isometry(&(sim.vehicle_isometry().inverse() * sim.arm_base_isometry()));
        let core = AgentCore::new(core_config);
        Ok((Self { sim, core }, arm_base))
    }

    /// One control tick with what the uplink delivered.
    fn step(&mut self, inbox: Vec<Message>) -> Result<VehicleTick> {
        let out = self.core.step(&mut self.sim, inbox);
        let motion_end = out
            .motion_end_error
            .map(|e| (e.position_m, e.orientation_rad.to_degrees()));
        // A diverged simulation ends the run with an error naming the body, never with NaN results.
        self.sim.check().context("the vehicle simulation")?;
        let now = self.sim.time();
        // Encoding an in-memory RGB image cannot fail for a valid size; a run without the frame
        // would only make the link cheaper, never the operator better informed.
        let video = out.video.and_then(|meta| {
            let seq = meta.seq;
            camera::video_frame(&self.sim, &CameraConfig::default(), meta)
                .ok()
                .map(|frame| (seq, video_view(&self.sim, now), frame))
        });
        Ok(VehicleTick {
            now,
            messages: out.messages,
            video,
            motion_end,
            grasped: self.sim.gripper().grasped,
            touching: !self.sim.panel_contacts().is_empty(),
        })
    }
}

/// A vehicle's warm-up, simulated once: every tick's output, and the vehicle as it left it.
pub struct Warmup {
    arm_base: Pose,
    start_time: f64,
    ticks: Vec<VehicleTick>,
    end: Live,
}

impl Warmup {
    /// Simulates the warm-up of run `spec`'s vehicle (the ground sends nothing in it).
    pub fn record(fixture: &Fixture, spec: &RunSpec) -> Result<Self> {
        let scene = run_scene(fixture, spec.seed);
        let (mut live, arm_base) = Live::new(fixture, &spec.condition, scene, spec.seed)?;
        let start_time = live.sim.time();
        let mut ticks = Vec::new();
        while live.sim.time() < WARMUP_S {
            ticks.push(live.step(Vec::new())?);
        }
        Ok(Self {
            arm_base,
            start_time,
            ticks,
            end: live,
        })
    }
}

/// The vehicle of one run: replaying a shared warm-up, then simulated.
pub struct Vehicle {
    source: Source,
    arm_base: Pose,
}

enum Source {
    Replaying { warmup: Arc<Warmup>, next: usize },
    Simulated(Box<Live>),
}

impl Vehicle {
    /// A vehicle simulated from the start in `scene`.
    pub fn simulated(fixture: &Fixture, c: &Condition, scene: Scene, seed: u64) -> Result<Self> {
        let (live, arm_base) = Live::new(fixture, c, scene, seed)?;
        Ok(Self {
            source: Source::Simulated(Box::new(live)),
            arm_base,
        })
    }

    /// A vehicle that replays `warmup`, then goes on from a copy of where it left the vehicle.
    pub fn after(warmup: Arc<Warmup>) -> Self {
        let arm_base = warmup.arm_base;
        let mut v = Self {
            source: Source::Replaying { warmup, next: 0 },
            arm_base,
        };
        v.simulate_after_replay();
        v
    }

    /// Past the warm-up's last tick, the vehicle goes on from a copy of where it left it (and the
    /// run lets go of the warm-up).
    fn simulate_after_replay(&mut self) {
        if let Source::Replaying { warmup, next } = &self.source {
            if *next == warmup.ticks.len() {
                self.source = Source::Simulated(Box::new(warmup.end.clone()));
            }
        }
    }

    /// Where the arm's base sits on the vehicle body.
    pub fn arm_base(&self) -> Pose {
        self.arm_base
    }

    /// Vehicle time now.
    pub fn time(&self) -> f64 {
        match &self.source {
            Source::Replaying { warmup, next: 0 } => warmup.start_time,
            Source::Replaying { warmup, next } => warmup.ticks[next - 1].now,
            Source::Simulated(live) => live.sim.time(),
        }
    }

    /// One control tick with what the uplink delivered. In a shared warm-up the ground must have
    /// sent nothing: what it sent there would change the vehicle that every run shares.
    pub fn step(&mut self, inbox: Vec<Message>) -> Result<VehicleTick> {
        let tick = match &mut self.source {
            Source::Simulated(live) => return live.step(inbox),
            Source::Replaying { warmup, next } => {
                anyhow::ensure!(
                    inbox.is_empty(),
                    "the ground sent the vehicle {} message(s) during the warm-up, which the runs \
                     of the sweep share on the premise that it sends none",
                    inbox.len()
                );
                *next += 1;
                warmup.ticks[*next - 1].clone()
            }
        };
        self.simulate_after_replay();
        Ok(tick)
    }

    /// The simulation, once the vehicle is past any shared warm-up.
    pub fn sim(&self) -> Result<&Simulation> {
        match &self.source {
            Source::Simulated(live) => Ok(&live.sim),
            Source::Replaying { .. } => anyhow::bail!("the run ended inside the shared warm-up"),
        }
    }
}

/// What makes two runs' warm-ups the same: the vehicle's current, the run's scene and seed (the
/// seed moves the valve), and the downlink its telemetry is sized for.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
struct WarmupKey {
    current: String,
    seed: u64,
    downlink_bps_bits: u64,
}

impl WarmupKey {
    fn of(spec: &RunSpec) -> Self {
        Self {
            current: spec.condition.current.clone(),
            seed: spec.seed,
            downlink_bps_bits: spec.condition.bandwidth_bps.to_bits(),
        }
    }
}

type SharedWarmup = Arc<OnceLock<Result<Arc<Warmup>, String>>>;

/// The warm-ups of a sweep, each simulated by the first run that needs it and dropped when the
/// last run that shares it has taken it.
#[derive(Default)]
pub struct Warmups {
    slots: Mutex<HashMap<WarmupKey, (usize, SharedWarmup)>>,
}

impl Warmups {
    /// The warm-ups `specs` share (a run that keeps a trace is simulated whole, for its recording).
    pub fn for_runs(specs: &[RunSpec]) -> Self {
        let mut slots: HashMap<WarmupKey, (usize, SharedWarmup)> = HashMap::new();
        for spec in specs.iter().filter(|s| !s.record) {
            slots.entry(WarmupKey::of(spec)).or_default().0 += 1;
        }
        Self {
            slots: Mutex::new(slots),
        }
    }

    /// The vehicle of `spec`: after its shared warm-up when it has one, else simulated whole.
    pub fn vehicle(&self, fixture: &Fixture, spec: &RunSpec) -> Result<Vehicle> {
        let shared = {
            let mut slots = self.slots.lock().unwrap_or_else(|e| e.into_inner());
            let key = WarmupKey::of(spec);
            match slots.get_mut(&key) {
                Some((users, cell)) if !spec.record => {
                    let cell = cell.clone();
                    *users -= 1;
                    if *users == 0 {
                        slots.remove(&key);
                    }
                    Some(cell)
                }
                _ => None,
            }
        };
        let Some(cell) = shared else {
            return Vehicle::simulated(
                fixture,
                &spec.condition,
                run_scene(fixture, spec.seed),
                spec.seed,
            );
        };
        let warmup = cell.get_or_init(|| {
            Warmup::record(fixture, spec)
                .map(Arc::new)
                .map_err(|e| format!("{e:#}"))
        });
        match warmup {
            Ok(w) => Ok(Vehicle::after(w.clone())),
            Err(e) => anyhow::bail!("the shared warm-up: {e}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiment::fixture;
    use crate::experiment::harness::{run, run_sharing};
    use crate::experiment::report::{Mode, Upload};

    fn spec(mode: Mode, upload: Option<Upload>, delay_s: f64, bw: f64, loss: f64) -> RunSpec {
        RunSpec {
            condition: Condition {
                mode,
                delay_s,
                bandwidth_bps: bw,
                loss,
                current: "strong".into(),
                upload,
            },
            seed: 2,
            record: false,
        }
    }

    /// Every mode, both uploads, with and without loss and delay, on a good and on a 10 kbit/s
    /// downlink: each run after the shared warm-up ends with the record of the run simulated
    /// whole, to the last bit of every figure; and every warm-up is let go once its runs took it.
    #[test]
    fn a_shared_warm_up_gives_every_run_the_result_of_its_own() {
        let fixture = fixture::build(&Mode::ALL).unwrap();
        let before = Some(Upload::BeforeTask);
        let specs = [
            spec(Mode::Skill, before, 1.0, 1e6, 0.02),
            spec(Mode::Skill, Some(Upload::InTask), 1.0, 1e6, 0.02),
            spec(Mode::SkillDmp, before, 0.3, 1e6, 0.0),
            spec(Mode::Teleop, None, 0.3, 1e6, 0.02),
            spec(Mode::TeleopPredictive, None, 1.0, 1e6, 0.0),
            spec(Mode::Skill, before, 0.3, 1e4, 0.0),
            spec(Mode::TeleopPredictive, None, 0.1, 1e4, 0.02),
        ];
        let warmups = Warmups::for_runs(&specs);
        for s in &specs {
            let (shared, _) = run_sharing(&fixture, s, &warmups).unwrap();
            let (whole, _) = run(&fixture, s).unwrap();
            assert!(shared.sim_time_s > WARMUP_S, "{shared:?}");
            assert_eq!(
                serde_json::to_string(&shared).unwrap(),
                serde_json::to_string(&whole).unwrap(),
                "{:?}",
                s.condition
            );
        }
        assert!(warmups.slots.lock().unwrap().is_empty());
    }
}
