//! The simulated vehicle: one rapier world with the vehicle, its arm and the scene, driven by a
//! fixed-step control tick.
//!
//! One call of [`Simulation::tick`] is one control period (default 1/50 s): it runs the teleop
//! mapping, inverse kinematics, the gripper and dynamic positioning once, then `substeps` physics
//! steps (default 5, i.e. 250 Hz), each with fresh hydrodynamic, thruster, buoyancy and joint-servo
//! forces. Simulation time is `ticks * control_dt`, never a clock. Every random source is seeded,
//! so one scene, one config and one seed give one trajectory, bit for bit.
//!
//! The code is split along the jobs of one tick:
//! - `command`: what a skill executor or an operator asks for in one tick;
//! - `arm`: inverse kinematics to joint targets, and the joint servo;
//! - `gripper`: the jaws and the grasp check;
//! - `positioning`: dynamic positioning, the vehicle command to a body wrench;
//! - `plant`: the rapier world, the hydrodynamic, thruster and link forces applied to it, and the
//!   state read back from it;
//! - `divergence`: the check every tick that the physics is still physical;
//! - `status`: the status message.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3, Vector6};
use rapier3d::prelude::*;
use shared::models::kinematics::{ArmModel, Joints, N_JOINTS};
use shared::models::scene::Scene;
use shared::models::teleop::{Teleop, TeleopConfig, TeleopOutput};
use shared::models::vehicle::{Hydrodynamics, OceanCurrent, ThrustAllocator, ThrusterBank};
use shared::pose::Pose;
use shared::wire::protocol::{GripperStatus, Mode};
use thiserror::Error;

use crate::config::{ConfigError, SimConfig};
use crate::control::{DpController, JointPid};
use crate::world::{self, Handles, LinkPhysics};

mod arm;
mod command;
mod divergence;
mod gripper;
mod physics;
mod plant;
mod positioning;
mod status;

pub use arm::IkStatus;
pub use command::{ArmCommand, ControlInput, VehicleCommand};
pub use divergence::{
    Divergence, DivergenceReason, DIVERGENCE_MAX_RATE_RAD_S, DIVERGENCE_MAX_REACH_FACTOR,
    DIVERGENCE_MAX_SPEED_M_S,
};
pub use gripper::{GRASP_CAPTURE_M, JAW_FRICTION, JAW_MAX_OPENING_M};
pub use plant::{BodyPart, RayTarget, RAY_TARGET_MARGIN_M, RAY_TIE_M};

use gripper::Gripper;

#[derive(Debug, Error)]
pub enum SimError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Scene(#[from] shared::models::scene::SceneError),
    #[error("cannot build the physics world: {0}")]
    Build(String),
    #[error("a saved vehicle state to resume from is not physical: {0}")]
    Resume(String),
    #[error(transparent)]
    Diverged(#[from] Divergence),
}

#[derive(Clone)]
pub struct Simulation {
    config: SimConfig,
    scene: Scene,
    hydro: Hydrodynamics,
    arm: ArmModel,
    world: physics::Physics,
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
    /// The pose dynamic positioning held the vehicle at in the last tick (None while it flies at a
    /// commanded velocity or wrench): reported in status as `hold_position`.
    station: Option<Isometry3<f64>>,
    heading_ref: Option<f64>,
    mode: Mode,
    tick: u64,
    last_wrench: Vector6<f64>,
    /// The first failed divergence check; latched, the simulation is not trusted after it.
    diverged: Option<Divergence>,
}

/// What of the simulated world outlives a restart of the vehicle's computer: where the vehicle is,
/// its arm and its jaws ([`Simulation::physical_state`], [`Simulation::resume`]).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PhysicalState {
    /// Vehicle body pose, world frame (NED).
    pub pose: Pose,
    /// Arm joint angles (rad).
    pub joints: Joints,
    /// Jaw opening, 0 (closed) ..= 1 (open).
    pub gripper_opening: f64,
    /// The jaws were driven closed (they stay closed: the gripper holds what it held).
    pub gripper_closing: bool,
}

impl Simulation {
    /// A vehicle at the scene's start pose, station keeping, arm in its ready configuration,
    /// gripper open. `seed` drives every random source (the current).
    pub fn new(config: SimConfig, scene: Scene, seed: u64) -> Result<Self, SimError> {
        Self::build(config, scene, seed, None)
    }

    /// The vehicle where `state` left it, at rest: holding station at its pose, the arm at its
    /// joint angles, the jaws as they were. What a vehicle looks like to its restarted computer.
    pub fn resume(
        config: SimConfig,
        scene: Scene,
        seed: u64,
        state: &PhysicalState,
    ) -> Result<Self, SimError> {
        Self::build(config, scene, seed, Some(state))
    }

    /// The state [`Simulation::resume`] continues from.
    pub fn physical_state(&self) -> PhysicalState {
        PhysicalState {
            pose: self.vehicle_pose(),
            joints: self.joints(),
            gripper_opening: self.gripper.opening,
            gripper_closing: self.gripper.closing,
        }
    }

    fn build(
        config: SimConfig,
        mut scene: Scene,
        seed: u64,
        resumed: Option<&PhysicalState>,
    ) -> Result<Self, SimError> {
        config.validate()?;
        scene.validate()?;
        let hydro = Hydrodynamics::from_profile(&config.profile, config.water_density);
        let arm = ArmModel::with_reach(config.profile.arm.reach_m);
        let ready = match resumed {
            Some(state) => {
                if !(state.joints.iter().all(|q| q.is_finite())
                    && state.pose.position.iter().all(|x| x.is_finite())
                    && (0.0..=1.0).contains(&state.gripper_opening))
                {
                    return Err(SimError::Resume(format!("{state:?}")));
                }
                // The world is built around the vehicle where it is.
                scene.vehicle_start = state.pose;
                state.joints
            }
            None => arm.ready,
        };
        let built = world::build(
            &scene,
            &config.profile,
            &hydro,
            &arm,
            config.arm_enabled,
            &ready,
            config.physics_dt(),
            &config.solver,
        )
        .map_err(|e| SimError::Build(e.to_string()))?;
        let allocator = ThrustAllocator::new(&config.profile.thrusters);
        // What the thrusters can give on each axis alone: the axis wrench through the allocator.
        let wrench_limit = Vector6::from_fn(|i, _| {
            let mut unit = Vector6::zeros();
            unit[i] = 1e7;
            allocator.allocate(&unit).achieved[i].abs()
        });
        let arm_mass = if config.arm_enabled {
            config.profile.arm.mass_kg
        } else {
            0.0
        };
        let dp = DpController::new(&hydro, arm_mass, wrench_limit);
        let n = config.profile.thrusters.len();
        let thrusters = ThrusterBank::new(&config.profile.thrusters);
        let current = OceanCurrent::new(&config.current, seed);
        let mount = Isometry3::from_parts(
            Translation3::from(Vector3::from(config.profile.arm.mount_m)),
            UnitQuaternion::identity(),
        );
        let max_speed = config.profile.arm.max_joint_speed;
        let arm_target_pose = Pose::from_isometry(&arm.forward(&ready));
        let start = scene.vehicle_start.to_isometry();
        let mut sim = Self {
            hydro,
            world: physics::Physics(built.physics),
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
            gripper: Gripper {
                opening: resumed.map_or(1.0, |r| r.gripper_opening),
                closing: resumed.is_some_and(|r| r.gripper_closing),
                hold: None,
                lost: None,
            },
            latched_hold: Some(start),
            station: Some(start),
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
        sim.check_grasp();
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
                IkStatus::NotConverged { .. } => {
                    Pose::from_isometry(&self.arm.forward(&self.joint_targets))
                }
                IkStatus::Idle | IkStatus::Converged { .. } => self.arm_target_pose,
            };
            match self.teleop.step(sample, &anchor) {
                TeleopOutput::Idle => {}
                TeleopOutput::Arm(target) => arm_cmd = ArmCommand::EndEffector(target),
                TeleopOutput::Vehicle {
                    velocity,
                    heading_change,
                } => {
                    let yaw = self.rpy()[2];
                    let reference = *self.heading_ref.get_or_insert(yaw);
                    let yaw_rate =
                        0.5 * shared::models::teleop::wrap_angle(reference + heading_change - yaw);
                    vehicle_cmd = VehicleCommand::Velocity {
                        linear: velocity,
                        yaw_rate,
                    };
                }
            }
            if !matches!(sample.target, shared::models::teleop::TeleopTarget::Vehicle)
                || !sample.engaged
            {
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
        let grip_at = self.grip_point();
        let mut grip_wrench = [0.0; 6];
        for _ in 0..self.config.substeps {
            self.current.step(dt);
            self.thrusters.step(&self.thrust_cmd, dt);
            self.apply_vehicle_forces();
            self.apply_arm_forces();
            self.servo_joints(dt);
            let balance = grip_at.map(|g| (g, self.momentum_and_applied(&g)));
            self.world.step();
            if let Some((g, (before, applied))) = balance {
                let w = self.grip_wrench_of_step(&g, &before, &applied, dt);
                for (sum, x) in grip_wrench.iter_mut().zip(w) {
                    *sum += x / f64::from(self.config.substeps);
                }
            }
        }
        self.tick += 1;
        if let Some(hold) = self.gripper.hold.as_mut() {
            hold.wrench = grip_wrench;
        }
        self.check_grasp();
        if self.diverged.is_none() {
            if let Err(reason) = self.check_state() {
                self.diverged = Some(Divergence {
                    t: self.time(),
                    reason,
                });
            }
        }
    }

    // ----- accessors ------------------------------------------------------------------------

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
        let hold = self.gripper.hold.as_ref();
        GripperStatus {
            opening: self.gripper.opening,
            grasped: hold.is_some(),
            grip_force_n: if hold.is_some() {
                self.config.profile.arm.grip_force_n
            } else {
                0.0
            },
            hold_wrench: hold.map(|h| h.wrench),
            slid_m: hold.map(|h| h.slid_m),
            valve: self.held_valve().map(str::to_string),
        }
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
}
