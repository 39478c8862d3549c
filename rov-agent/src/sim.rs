//! The simulated vehicle: one rapier world with the vehicle, its arm and the scene, driven by a
//! fixed-step control tick.
//!
//! One call of [`Simulation::tick`] is one control period (default 1/50 s): it runs the teleop
//! mapping, inverse kinematics, the gripper and dynamic positioning once, then `substeps` physics
//! steps (default 5, i.e. 250 Hz), each with fresh hydrodynamic, thruster, buoyancy and joint-servo
//! forces. Simulation time is `ticks * control_dt`, never a clock. Every random source is seeded,
//! so one scene, one config and one seed give one trajectory, bit for bit.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3, Vector6};
use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};
use shared::kinematics::{solve_ik, ArmModel, IkError, Joints, N_JOINTS};
use shared::pose::Pose;
use shared::protocol::{GripperStatus, Mode, Status, PROTOCOL_VERSION};
use shared::scene::Scene;
use shared::teleop::{MasterSample, Teleop, TeleopConfig, TeleopOutput};
use shared::vehicle::{Hydrodynamics, OceanCurrent, ThrustAllocator, ThrusterBank};
use thiserror::Error;

use crate::config::{ConfigError, SimConfig};
use crate::control::{DpController, JointPid};
use crate::convert::{iso_na, iso_r, vec_na, vec_r};
use crate::world::{self, Handles, LinkPhysics, TAG_ARM, TAG_VEHICLE};

#[derive(Debug, Error)]
pub enum SimError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Scene(#[from] shared::scene::SceneError),
    #[error("cannot build the physics world: {0}")]
    Build(String),
    #[error(transparent)]
    Diverged(#[from] Divergence),
}

/// The physics left the range a real vehicle can reach: a numerical explosion (or a bug feeding
/// one), caught at the first tick it shows so that no NaN or 1e14 m value reaches a recording,
/// a status message or a skill.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("the simulation diverged at t = {t:.2} s: {reason}")]
pub struct Divergence {
    /// Simulation time of the first tick that failed the check (s).
    pub t: f64,
    pub reason: String,
}

/// Bounds of the divergence check. A work-class vehicle does about 1.5 m/s and 1 rad/s and its arm
/// joints at most a few rad/s, so these are one order of magnitude beyond anything physical, and
/// far below where the explosion ends (6.7e14 m was seen when torques accumulated).
pub const DIVERGENCE_MAX_SPEED_M_S: f64 = 20.0;
pub const DIVERGENCE_MAX_RATE_RAD_S: f64 = 30.0;
/// The tool cannot be further from the manipulator base than the arm's reach; joints pulled apart
/// by more than this factor mean the multibody has come apart numerically.
pub const DIVERGENCE_MAX_REACH_FACTOR: f64 = 1.5;

/// Checks one rigid body's state: finite and within the speed bounds.
fn check_body(name: &str, pos: &Vector3<f64>, v: &Vector3<f64>, w: &Vector3<f64>) -> Result<(), String> {
    if !pos.iter().chain(v.iter()).chain(w.iter()).all(|x| x.is_finite()) {
        return Err(format!("{name}: non-finite state (position {pos:?}, velocity {v:?}, rate {w:?})"));
    }
    if v.norm() > DIVERGENCE_MAX_SPEED_M_S {
        return Err(format!("{name}: speed {:.3e} m/s (bound {DIVERGENCE_MAX_SPEED_M_S} m/s)", v.norm()));
    }
    if w.norm() > DIVERGENCE_MAX_RATE_RAD_S {
        return Err(format!("{name}: rotation rate {:.3e} rad/s (bound {DIVERGENCE_MAX_RATE_RAD_S} rad/s)", w.norm()));
    }
    Ok(())
}

/// What the vehicle does this tick.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VehicleCommand {
    /// Station keeping at a world pose.
    Hold(Pose),
    /// Station keeping where the vehicle is when this command starts (latched).
    HoldHere,
    /// Body-frame velocity (m/s) and yaw rate (rad/s); roll and pitch are held level.
    Velocity { linear: [f64; 3], yaw_rate: f64 },
    /// Open loop: this body wrench [X, Y, Z, K, M, N] (N, N m) through the thrust allocation.
    Wrench([f64; 6]),
    /// No thrust at all (the thrusters still spin down with their lag).
    ThrustersOff,
}

/// What the arm does this tick.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ArmCommand {
    /// Keep the current joint targets.
    Hold,
    /// Joint angle targets (rad), clamped to the limits.
    Joints(Joints),
    /// Tool pose target in the manipulator base frame (IK at the control rate).
    EndEffector(Pose),
    /// Tool pose target in the world frame, re-expressed in the moving base frame every tick.
    EndEffectorWorld(Pose),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum GripperCommand {
    #[default]
    Keep,
    Open,
    Close,
}

/// The commands of one control tick. A skill executor or an operator link sets it every tick.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ControlInput {
    pub vehicle: VehicleCommand,
    pub arm: ArmCommand,
    pub gripper: GripperCommand,
    /// Master device sample: when present and engaged, the teleop mapping (seed eq. 1-2) overrides
    /// the arm command (arm target) or the vehicle command (vehicle target).
    pub master: Option<MasterSample>,
    /// Reported in status.
    pub mode: Mode,
}

impl ControlInput {
    /// Hold the vehicle where it is, the arm where it is, the gripper as it is.
    pub fn station_keeping() -> Self {
        Self {
            vehicle: VehicleCommand::HoldHere,
            arm: ArmCommand::Hold,
            gripper: GripperCommand::Keep,
            master: None,
            mode: Mode::StationKeeping,
        }
    }

    pub fn hold_at(pose: Pose) -> Self {
        Self { vehicle: VehicleCommand::Hold(pose), ..Self::station_keeping() }
    }
}

impl Default for ControlInput {
    fn default() -> Self {
        Self::station_keeping()
    }
}

/// State of the inverse kinematics for the last end-effector target.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum IkStatus {
    /// No end-effector target this tick.
    Idle,
    /// Target reached by the joint targets within the IK tolerance.
    Converged { position_error: f64, orientation_error: f64 },
    /// The joint targets are the closest configuration found; the target may be out of reach.
    NotConverged { position_error: f64, orientation_error: f64 },
}

/// Which part of the vehicle touches the panel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BodyPart {
    Vehicle,
    /// Arm link, 0-based (5 = tool and gripper).
    ArmLink(usize),
}

/// Gripper jaw state: opening 0 (closed) ..= 1 (open).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Gripper {
    opening: f64,
    closing: bool,
    grasped: bool,
}

/// Jaw stroke: full opening (m) and the time for a full stroke (s).
pub const JAW_MAX_OPENING_M: f64 = 0.12;
const JAW_STROKE_TIME_S: f64 = 2.0;
/// The bar must be this close to the tool centre point for the jaws to close on it (m).
pub const GRASP_CAPTURE_M: f64 = 0.03;

pub struct Simulation {
    config: SimConfig,
    scene: Scene,
    hydro: Hydrodynamics,
    arm: ArmModel,
    world: PhysicsWorld,
    h: Handles,
    links: [LinkPhysics; N_JOINTS],
    mount: Isometry3<f64>,
    allocator: ThrustAllocator,
    thrusters: ThrusterBank,
    thrust_cmd: Vec<f64>,
    current: OceanCurrent,
    dp: DpController,
    joint_pid: [JointPid; N_JOINTS],
    joint_targets: Joints,
    joint_rate_ff: Joints,
    ik_status: IkStatus,
    teleop: Teleop,
    arm_target_pose: Pose,
    gripper: Gripper,
    latched_hold: Option<Isometry3<f64>>,
    heading_ref: Option<f64>,
    mode: Mode,
    tick: u64,
    last_wrench: Vector6<f64>,
    /// The first failed divergence check; latched, the simulation is not trusted after it.
    diverged: Option<Divergence>,
}

impl Simulation {
    /// A vehicle at the scene's start pose, station keeping, arm in its ready configuration,
    /// gripper open. `seed` drives every random source (the current).
    pub fn new(config: SimConfig, scene: Scene, seed: u64) -> Result<Self, SimError> {
        config.validate()?;
        scene.validate()?;
        let hydro = Hydrodynamics::from_profile(&config.profile, config.water_density);
        let arm = ArmModel::with_reach(config.profile.arm.reach_m);
        let ready = arm.ready;
        let built = world::build(
            &scene,
            &config.profile,
            &hydro,
            &arm,
            config.arm_enabled,
            &ready,
            config.physics_dt(),
            &config.solver,
        )?;
        let allocator = ThrustAllocator::new(&config.profile.thrusters);
        // What the thrusters can give on each axis alone: the axis wrench through the allocator.
        let wrench_limit = Vector6::from_fn(|i, _| {
            let mut unit = Vector6::zeros();
            unit[i] = 1e7;
            allocator.allocate(&unit).achieved[i].abs()
        });
        let arm_mass = if config.arm_enabled { config.profile.arm.mass_kg } else { 0.0 };
        let dp = DpController::new(&hydro, arm_mass, wrench_limit);
        let n = config.profile.thrusters.len();
        let thrusters = ThrusterBank::new(&config.profile.thrusters);
        let current = OceanCurrent::new(&config.current, seed);
        let mount = Isometry3::from_parts(Translation3::from(Vector3::from(config.profile.arm.mount_m)), UnitQuaternion::identity());
        let max_speed = config.profile.arm.max_joint_speed;
        let arm_target_pose = Pose::from_isometry(&arm.forward(&ready));
        let start = scene.vehicle_start.to_isometry();
        let mut sim = Self {
            hydro,
            world: built.physics,
            h: built.handles,
            links: built.links,
            mount,
            allocator,
            thrusters,
            thrust_cmd: vec![0.0; n],
            current,
            dp,
            joint_pid: [JointPid::new(max_speed); N_JOINTS],
            joint_targets: ready,
            joint_rate_ff: [0.0; N_JOINTS],
            ik_status: IkStatus::Idle,
            teleop: Teleop::new(TeleopConfig::default()),
            arm_target_pose,
            gripper: Gripper { opening: 1.0, closing: false, grasped: false },
            latched_hold: Some(start),
            heading_ref: None,
            mode: Mode::StationKeeping,
            tick: 0,
            last_wrench: Vector6::zeros(),
            diverged: None,
            arm,
            scene,
            config,
        };
        // Contact and broad-phase data for queries before the first tick.
        sim.world.detect_collisions(&(), &());
        Ok(sim)
    }

    // ----- the tick -------------------------------------------------------------------------

    /// Advances one control period.
    pub fn tick(&mut self, input: &ControlInput) {
        let dt_c = self.config.control_dt();
        self.mode = input.mode;
        let mut vehicle_cmd = input.vehicle;
        let mut arm_cmd = input.arm;

        if let Some(sample) = &input.master {
            // The master moves the target from where the arm can be, not from a target that has
            // wound up beyond the reach: reversing the master at the reach limit moves the arm at once.
            let anchor = match self.ik_status {
                IkStatus::NotConverged { .. } => Pose::from_isometry(&self.arm.forward(&self.joint_targets)),
                IkStatus::Idle | IkStatus::Converged { .. } => self.arm_target_pose,
            };
            match self.teleop.step(sample, &anchor) {
                TeleopOutput::Idle => {}
                TeleopOutput::Arm(target) => arm_cmd = ArmCommand::EndEffector(target),
                TeleopOutput::Vehicle { velocity, heading_change } => {
                    let yaw = self.rpy()[2];
                    let reference = *self.heading_ref.get_or_insert(yaw);
                    let yaw_rate = 0.5 * shared::teleop::wrap_angle(reference + heading_change - yaw);
                    vehicle_cmd = VehicleCommand::Velocity { linear: velocity, yaw_rate };
                }
            }
            if !matches!(sample.target, shared::teleop::TeleopTarget::Vehicle) || !sample.engaged {
                self.heading_ref = None;
            }
        } else {
            self.teleop.reset();
            self.heading_ref = None;
        }

        self.update_arm_targets(&arm_cmd, dt_c);
        self.update_gripper(input.gripper, dt_c);
        let tau = self.vehicle_wrench(&vehicle_cmd, dt_c);
        self.last_wrench = tau;
        self.thrust_cmd = self.allocator.allocate(&tau).thrusts;

        let dt = self.config.physics_dt();
        for _ in 0..self.config.substeps {
            self.current.step(dt);
            self.thrusters.step(&self.thrust_cmd, dt);
            self.apply_vehicle_forces();
            self.apply_arm_forces_and_servo(dt);
            self.world.step();
        }
        self.tick += 1;
        self.check_grasp();
        if self.diverged.is_none() {
            if let Err(reason) = self.check_state() {
                self.diverged = Some(Divergence { t: self.time(), reason });
            }
        }
    }

    /// The divergence check of every tick: vehicle and arm links finite and within physical speed
    /// bounds, the tool within reach of the manipulator base.
    fn check_state(&self) -> Result<(), String> {
        if let Some(rb) = self.world.bodies.get(self.h.vehicle) {
            check_body("vehicle", &vec_na(rb.translation()), &vec_na(rb.linvel()), &vec_na(rb.angvel()))?;
        }
        for (i, h) in self.h.links.iter().enumerate() {
            if let Some(rb) = self.world.bodies.get(*h) {
                check_body(&format!("arm link {}", i + 1), &vec_na(rb.translation()), &vec_na(rb.linvel()), &vec_na(rb.angvel()))?;
            }
        }
        if self.config.arm_enabled {
            let reach = (self.ee_isometry_world().translation.vector - self.arm_base_isometry().translation.vector).norm();
            let bound = DIVERGENCE_MAX_REACH_FACTOR * self.arm.reach();
            if !reach.is_finite() || reach > bound {
                return Err(format!("tool {reach:.3e} m from the manipulator base (reach {:.2} m)", self.arm.reach()));
            }
        }
        Ok(())
    }

    /// The first divergence seen, if any (latched: once diverged, always diverged).
    pub fn divergence(&self) -> Option<&Divergence> {
        self.diverged.as_ref()
    }

    /// `Err` once the simulation has diverged; callers that record or act on the state check it.
    pub fn check(&self) -> Result<(), SimError> {
        self.diverged.clone().map_or(Ok(()), |d| Err(SimError::Diverged(d)))
    }

    fn update_arm_targets(&mut self, cmd: &ArmCommand, dt: f64) {
        if !self.config.arm_enabled {
            return;
        }
        let previous = self.joint_targets;
        let target_pose = match cmd {
            ArmCommand::Hold => None,
            ArmCommand::Joints(q) => {
                self.joint_targets = self.arm.clamp(q);
                self.arm_target_pose = Pose::from_isometry(&self.arm.forward(&self.joint_targets));
                self.ik_status = IkStatus::Idle;
                None
            }
            ArmCommand::EndEffector(p) => Some(*p),
            ArmCommand::EndEffectorWorld(p) => {
                let base = self.arm_base_isometry();
                Some(Pose::from_isometry(&(base.inverse() * p.to_isometry())))
            }
        };
        if let Some(target) = target_pose {
            self.arm_target_pose = target;
            match solve_ik(&self.arm, &target, &self.joint_targets, &self.config.ik) {
                Ok(sol) => {
                    self.joint_targets = sol.joints;
                    self.ik_status = IkStatus::Converged {
                        position_error: sol.position_error,
                        orientation_error: sol.orientation_error,
                    };
                }
                Err(IkError::Unreachable { position_error, orientation_error, best }) => {
                    self.joint_targets = best;
                    self.ik_status = IkStatus::NotConverged { position_error, orientation_error };
                }
                Err(IkError::InvalidTarget) => {
                    self.ik_status = IkStatus::NotConverged { position_error: f64::INFINITY, orientation_error: f64::INFINITY };
                }
            }
        } else if matches!(cmd, ArmCommand::Hold) {
            self.ik_status = IkStatus::Idle;
        }
        // Feed the target's rate forward so the servo does not lag a moving target.
        let max = self.config.profile.arm.max_joint_speed;
        self.joint_rate_ff = std::array::from_fn(|i| ((self.joint_targets[i] - previous[i]) / dt).clamp(-max, max));
    }

    fn update_gripper(&mut self, cmd: GripperCommand, dt: f64) {
        match cmd {
            GripperCommand::Keep => {}
            GripperCommand::Open => self.gripper.closing = false,
            GripperCommand::Close => self.gripper.closing = true,
        }
        let step = dt / JAW_STROKE_TIME_S;
        if self.gripper.closing {
            // The jaws stop on the bar when it is between them.
            let stop = if self.handle_between_jaws() { 2.0 * self.scene.handle_radius_m / JAW_MAX_OPENING_M } else { 0.0 };
            self.gripper.opening = (self.gripper.opening - step).max(stop);
        } else {
            self.gripper.opening = (self.gripper.opening + step).min(1.0);
            self.gripper.grasped = false;
        }
    }

    fn check_grasp(&mut self) {
        let on_bar = 2.0 * self.scene.handle_radius_m / JAW_MAX_OPENING_M;
        self.gripper.grasped =
            self.gripper.closing && self.handle_between_jaws() && (self.gripper.opening - on_bar).abs() < 1e-9;
    }

    /// True when the valve bar lies between the jaws: within the capture distance of the tool centre
    /// point, and across the jaws (the bar is not along the approach or the closing direction).
    pub fn handle_between_jaws(&self) -> bool {
        if !self.config.arm_enabled {
            return false;
        }
        let tool = self.ee_isometry_world();
        let valve = self.scene.valve.to_isometry();
        let bar_axis = valve.rotation * Vector3::z();
        let half = 0.5 * self.scene.handle_length_m;
        let c = valve.translation.vector;
        let p = tool.translation.vector;
        let s = (p - c).dot(&bar_axis).clamp(-half, half);
        let distance = (p - (c + bar_axis * s)).norm();
        let approach = tool.rotation * Vector3::x();
        let closing = tool.rotation * Vector3::y();
        distance <= GRASP_CAPTURE_M && approach.dot(&bar_axis).abs() < 0.5 && closing.dot(&bar_axis).abs() < 0.5
    }

    fn vehicle_wrench(&mut self, cmd: &VehicleCommand, dt: f64) -> Vector6<f64> {
        let pose = self.vehicle_isometry();
        let nu = self.body_velocity();
        // The DP modes feed the arm's net weight and its moment about the vehicle forward (from the
        // links' poses and the arm's mass model), so the vehicle does not sink and pitch with every
        // change of the arm's pose until the integrators catch up (without it the vehicle sank 22 cm
        // and pitched 8.6 degrees in its first 5 s).
        match cmd {
            VehicleCommand::Hold(target) => {
                self.latched_hold = None;
                self.dp.hold(&self.hydro, &pose, &nu, &target.to_isometry(), dt) - self.arm_static_wrench_body()
            }
            VehicleCommand::HoldHere => {
                let target = *self.latched_hold.get_or_insert(pose);
                self.dp.hold(&self.hydro, &pose, &nu, &target, dt) - self.arm_static_wrench_body()
            }
            VehicleCommand::Velocity { linear, yaw_rate } => {
                // When the vehicle next holds "here", here is where it stops.
                self.latched_hold = None;
                self.dp.velocity(&self.hydro, &pose, &nu, &Vector3::from(*linear), *yaw_rate, dt)
                    - self.arm_static_wrench_body()
            }
            VehicleCommand::Wrench(w) => {
                self.latched_hold = None;
                Vector6::from_column_slice(w)
            }
            VehicleCommand::ThrustersOff => {
                self.latched_hold = None;
                Vector6::zeros()
            }
        }
    }

    /// The static wrench the arm puts on the vehicle (body frame, about the vehicle's centre of mass):
    /// every link's weight less its buoyancy at the link's centre of mass. Zero without an arm.
    pub fn arm_static_wrench_body(&self) -> Vector6<f64> {
        if !self.config.arm_enabled {
            return Vector6::zeros();
        }
        let Some(vehicle) = self.world.bodies.get(self.h.vehicle) else { return Vector6::zeros() };
        let com = vec_na(vehicle.center_of_mass());
        let rho = self.config.water_density;
        let (mut force, mut torque) = (Vector3::zeros(), Vector3::zeros());
        for (i, handle) in self.h.links.iter().enumerate() {
            let lp = &self.links[i];
            if let Some(rb) = self.world.bodies.get(*handle) {
                let w = Vector3::z() * lp.net_weight(rho);
                force += w;
                torque += (vec_na(rb.center_of_mass()) - com).cross(&w);
            }
        }
        let r_inv = self.vehicle_isometry().rotation.inverse();
        let (f, t) = (r_inv * force, r_inv * torque);
        Vector6::new(f.x, f.y, f.z, t.x, t.y, t.z)
    }

    fn apply_vehicle_forces(&mut self) {
        let pose = self.vehicle_isometry();
        let r = pose.rotation.to_rotation_matrix();
        let nu = self.body_velocity();
        let nu_c = r.inverse() * self.current.velocity();
        let tau = self.thrusters.wrench();
        let w = self.hydro.integrator_wrench(&nu, &nu_c, &r, &tau);
        let (force, torque) = (r * w.force, r * w.torque);
        if let Some(rb) = self.world.bodies.get_mut(self.h.vehicle) {
            // rapier keeps user forces and torques across steps: both are reset every substep.
            // (Resetting only the forces summed the torques of every substep until the vehicle
            // spun up and the arm multibody exploded: the "tool 6.7e14 m from the valve" failure.)
            rb.reset_forces(false);
            rb.reset_torques(false);
            rb.add_force(vec_r(&force), false);
            rb.add_torque(vec_r(&torque), false);
        }
    }

    fn apply_arm_forces_and_servo(&mut self, dt: f64) {
        if !self.config.arm_enabled {
            return;
        }
        let current = self.current.velocity();
        let rho = self.config.water_density;
        for (i, handle) in self.h.links.iter().enumerate() {
            let lp = &self.links[i];
            if let Some(rb) = self.world.bodies.get_mut(*handle) {
                // Weight and buoyancy at the link's centre (the two coincide for a uniform link),
                // and cross-flow drag of a cylinder (C_d = 1.0) on the velocity relative to the water.
                let v_rel = vec_na(rb.linvel()) - current;
                let area = (lp.end.norm() + lp.radius) * 2.0 * lp.radius;
                let drag = -v_rel * (0.5 * rho * 1.0 * area * v_rel.norm());
                let net_weight = Vector3::z() * lp.net_weight(rho);
                rb.reset_forces(false);
                rb.reset_torques(false);
                rb.add_force(vec_r(&(net_weight + drag)), false);
            }
        }
        let angles = self.joints();
        for (i, h) in self.h.joints.iter().enumerate() {
            let rate = self.joint_pid[i].rate(self.joint_targets[i], angles[i], self.joint_rate_ff[i], dt);
            let limit = self.config.profile.arm.torque_limit_nm[i];
            if let Some((mb, link_id)) = self.world.multibody_joints.get_mut(*h) {
                if let Some(link) = mb.link_mut(link_id) {
                    #[allow(clippy::cast_possible_truncation)]
                    link.joint.data.set_motor_velocity(JointAxis::AngX, rate as f32, (limit / 0.02) as f32);
                }
            }
        }
    }

    // ----- accessors ------------------------------------------------------------------------

    /// Mass and principal inertia of the vehicle body as rapier holds them (diagnostics).
    pub fn vehicle_mass_properties(&self) -> (f64, [f64; 3]) {
        let Some(rb) = self.world.bodies.get(self.h.vehicle) else { return (0.0, [0.0; 3]) };
        let mp = rb.mass_properties().local_mprops;
        let i = mp.principal_inertia();
        (f64::from(rb.mass()), [f64::from(i.x), f64::from(i.y), f64::from(i.z)])
    }

    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    pub fn arm_model(&self) -> &ArmModel {
        &self.arm
    }

    pub fn hydrodynamics(&self) -> &Hydrodynamics {
        &self.hydro
    }

    /// Number of control ticks run.
    pub fn ticks(&self) -> u64 {
        self.tick
    }

    /// Simulation time (s): ticks times the control period.
    #[allow(clippy::cast_precision_loss)]
    pub fn time(&self) -> f64 {
        self.tick as f64 * self.config.control_dt()
    }

    pub fn vehicle_isometry(&self) -> Isometry3<f64> {
        self.world.bodies.get(self.h.vehicle).map_or_else(Isometry3::identity, |rb| iso_na(rb.position()))
    }

    /// Vehicle body pose in the world frame (NED).
    pub fn vehicle_pose(&self) -> Pose {
        Pose::from_isometry(&self.vehicle_isometry())
    }

    /// Body-frame velocity [u, v, w, p, q, r].
    pub fn body_velocity(&self) -> Vector6<f64> {
        let Some(rb) = self.world.bodies.get(self.h.vehicle) else { return Vector6::zeros() };
        let r = crate::convert::rot_na(*rb.rotation());
        let v = r.inverse() * vec_na(rb.linvel());
        let w = r.inverse() * vec_na(rb.angvel());
        Vector6::new(v.x, v.y, v.z, w.x, w.y, w.z)
    }

    /// Roll, pitch, yaw (rad), ZYX convention.
    pub fn rpy(&self) -> [f64; 3] {
        let (r, p, y) = self.vehicle_isometry().rotation.euler_angles();
        [r, p, y]
    }

    pub fn arm_base_isometry(&self) -> Isometry3<f64> {
        self.vehicle_isometry() * self.mount
    }

    /// Manipulator base pose in the world frame.
    pub fn arm_base_pose(&self) -> Pose {
        Pose::from_isometry(&self.arm_base_isometry())
    }

    /// Tool pose in the world frame, from the physics (the tool link's body pose).
    pub fn ee_isometry_world(&self) -> Isometry3<f64> {
        let Some(tool) = self.h.links.last().and_then(|h| self.world.bodies.get(*h)) else {
            return self.arm_base_isometry() * self.arm.forward(&self.arm.ready);
        };
        let offset = Vector3::from(self.arm.tool_home) - Vector3::from(self.arm.joints[N_JOINTS - 1].point);
        iso_na(tool.position()) * Translation3::from(offset)
    }

    pub fn ee_pose_world(&self) -> Pose {
        Pose::from_isometry(&self.ee_isometry_world())
    }

    /// Tool pose in the manipulator base frame (the frame demonstrations are recorded in).
    pub fn ee_pose_base(&self) -> Pose {
        Pose::from_isometry(&(self.arm_base_isometry().inverse() * self.ee_isometry_world()))
    }

    /// Measured joint angles (rad).
    pub fn joints(&self) -> Joints {
        let mut q = [0.0; N_JOINTS];
        for (i, h) in self.h.joints.iter().enumerate() {
            if let Some((mb, link_id)) = self.world.multibody_joints.get(*h) {
                if let Some(link) = mb.link(link_id) {
                    q[i] = f64::from(link.joint.coords()[3]);
                }
            }
        }
        if self.h.joints.is_empty() {
            return self.arm.ready;
        }
        q
    }

    pub fn joint_targets(&self) -> Joints {
        self.joint_targets
    }

    /// The arm's current tool target in the base frame.
    pub fn arm_target(&self) -> Pose {
        self.arm_target_pose
    }

    pub fn ik_status(&self) -> IkStatus {
        self.ik_status
    }

    pub fn gripper(&self) -> GripperStatus {
        GripperStatus { opening: self.gripper.opening, grasped: self.gripper.grasped }
    }

    /// Actual thrust of every thruster (N).
    pub fn thrusts(&self) -> &[f64] {
        self.thrusters.thrusts()
    }

    /// The body wrench dynamic positioning asked for in the last tick.
    pub fn commanded_wrench(&self) -> Vector6<f64> {
        self.last_wrench
    }

    /// Ocean current at the vehicle, world frame (m/s).
    pub fn current(&self) -> Vector3<f64> {
        self.current.velocity()
    }

    /// Parts of the vehicle in contact with the panel now.
    pub fn panel_contacts(&self) -> Vec<BodyPart> {
        let mut parts = Vec::new();
        for pair in self.world.narrow_phase.contact_pairs_with(self.h.panel) {
            if !pair.has_any_active_contact() {
                continue;
            }
            let other = if pair.collider1 == self.h.panel { pair.collider2 } else { pair.collider1 };
            if let Some(c) = self.world.colliders.get(other) {
                match c.user_data {
                    TAG_VEHICLE => parts.push(BodyPart::Vehicle),
                    t if (TAG_ARM..TAG_ARM + N_JOINTS as u128).contains(&t) => {
                        #[allow(clippy::cast_possible_truncation)]
                        parts.push(BodyPart::ArmLink((t - TAG_ARM) as usize));
                    }
                    _ => {}
                }
            }
        }
        parts
    }

    /// Moves the valve (a new target in the same scene).
    pub fn set_valve(&mut self, valve: Pose) -> Result<(), SimError> {
        let scene = self.scene.clone().with_valve(valve);
        scene.validate()?;
        self.scene = scene;
        let iso = self.scene.valve.to_isometry();
        let stem_len = world::stem_length(&self.scene);
        if let Some(c) = self.world.colliders.get_mut(self.h.valve_handle) {
            c.set_position(iso_r(&world::handle_pose(&iso)));
        }
        if let Some(c) = self.world.colliders.get_mut(self.h.valve_stem) {
            c.set_position(iso_r(&world::stem_pose(&iso, stem_len)));
        }
        self.world.detect_collisions(&(), &());
        Ok(())
    }

    /// Kinetic energy of vehicle (with its added mass, relative to still water) and arm links (J).
    pub fn kinetic_energy(&self) -> f64 {
        let mut e = self.hydro.kinetic_energy(&self.body_velocity());
        for h in &self.h.links {
            if let Some(rb) = self.world.bodies.get(*h) {
                e += f64::from(rb.kinetic_energy());
            }
        }
        e
    }

    /// Casts one ray into the scene, ignoring the vehicle's own hull (the camera sits on it): the
    /// tag of the collider hit, the distance and the surface normal (world frame).
    pub fn cast_ray(&self, origin: &Point3<f64>, dir: &Vector3<f64>, max: f64) -> Option<(u128, f64, Vector3<f64>)> {
        let qp = self.world.query_pipeline_with_filter(QueryFilter::default().exclude_rigid_body(self.h.vehicle));
        let ray = Ray::new(vec_r(&origin.coords), vec_r(dir));
        #[allow(clippy::cast_possible_truncation)]
        let hit = qp.cast_ray_and_get_normal(&ray, max as f32, true)?;
        let tag = self.world.colliders.get(hit.0).map_or(0, |c| c.user_data);
        Some((tag, f64::from(hit.1.time_of_impact), vec_na(hit.1.normal)))
    }

    /// Status as published on `rov/<id>/status`. `seq` is left 0: the publisher numbers messages.
    pub fn status(&self, vehicle_id: &str) -> Status {
        let mut alerts = Vec::new();
        if let Some(d) = &self.diverged {
            alerts.push(d.to_string());
        }
        if let IkStatus::NotConverged { position_error, .. } = self.ik_status {
            alerts.push(format!("arm target out of reach (closest by {position_error:.3} m)"));
        }
        if !self.panel_contacts().is_empty() {
            alerts.push("in contact with the panel".to_string());
        }
        let pose = self.vehicle_pose();
        let c = self.current();
        let v = self.body_velocity();
        Status {
            v: PROTOCOL_VERSION,
            vehicle: vehicle_id.to_string(),
            t: self.time(),
            mode: self.mode,
            pose,
            ee: self.ee_pose_world(),
            ee_base: self.ee_pose_base(),
            velocity: [v[0], v[1], v[2], v[3], v[4], v[5]],
            depth_m: pose.position[2],
            rpy: self.rpy(),
            joints: self.joints().to_vec(),
            gripper: self.gripper(),
            thrust_n: self.thrusts().to_vec(),
            current: [c.x, c.y, c.z],
            alerts,
            seq: 0,
            commands: Vec::new(),
            command_gate: Default::default(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_divergence_check_passes_physical_states_and_names_the_body_of_a_runaway_one() {
        let z = Vector3::zeros();
        assert!(check_body("vehicle", &Vector3::new(0.0, 0.0, 100.0), &Vector3::new(1.5, 0.0, 0.0), &Vector3::new(0.0, 0.0, 1.0)).is_ok());
        let nan = check_body("arm link 3", &Vector3::new(f64::NAN, 0.0, 0.0), &z, &z).unwrap_err();
        assert!(nan.contains("arm link 3") && nan.contains("non-finite"), "{nan}");
        let fast = check_body("vehicle", &z, &Vector3::new(6.7e14, 0.0, 0.0), &z).unwrap_err();
        assert!(fast.contains("vehicle") && fast.contains("speed"), "{fast}");
        let spin = check_body("arm link 6", &z, &z, &Vector3::new(0.0, 0.0, 1e3)).unwrap_err();
        assert!(spin.contains("rotation rate"), "{spin}");
        let inf = check_body("vehicle", &z, &Vector3::new(f64::INFINITY, 0.0, 0.0), &z).unwrap_err();
        assert!(inf.contains("non-finite"), "{inf}");
    }

    #[test]
    fn a_fresh_simulation_passes_the_check_and_a_latched_divergence_is_an_error() {
        let mut sim = Simulation::new(SimConfig::default(), Scene::default(), 1).unwrap();
        for _ in 0..50 {
            sim.tick(&ControlInput::station_keeping());
        }
        assert!(sim.check().is_ok() && sim.divergence().is_none());
        sim.diverged = Some(Divergence { t: 1.0, reason: "vehicle: speed 6.7e14 m/s".into() });
        let e = sim.check().unwrap_err().to_string();
        assert!(e.contains("diverged at t = 1.00 s") && e.contains("6.7e14"), "{e}");
        assert!(sim.status("rov1").alerts.iter().any(|a| a.contains("diverged")));
    }
}
