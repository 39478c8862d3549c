//! The gripper: jaw travel per tick, and the physical grip on the valve bar.
//!
//! When the jaws close on the bar they grip it: the arm's multibody is re-rooted at the panel's
//! fixed body through a grip joint on the tool link (`world::ArmRoot::Grip`), so the vehicle
//! hangs on the panel through the arm, exactly, in reduced coordinates. The grip joint is rigid
//! across the bar and in tilt (the jaws' faces bear on it) and held by friction along the bar and
//! about it: two motors towards no slip whose force is capped at what the jaws' clamping force
//! and friction give. A pull beyond that slides the jaws; past the bar's end the bar leaves the
//! jaws and the grip is lost. Opening the jaws releases it and roots the arm on the vehicle again.
//! Both changes of root start the arm's joints at rest: the grip is an inelastic catch.
//!
//! The multibody has no constraint force to read, so the wrench of the bar on the jaws comes from
//! the momentum balance of vehicle and arm over each physics step: what changed their momentum
//! less every force the simulation applied to them.

use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};
use rapier3d::prelude::*;

use super::Simulation;
use crate::convert::{iso_na, iso_r, rot_na, scalar_na, scalar_r as f, vec_na};
use crate::world::{self, ArmRoot};
use shared::wire::protocol::GripperCommand;

/// Gripper jaw state: opening 0 (closed) ..= 1 (open).
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Gripper {
    pub(super) opening: f64,
    pub(super) closing: bool,
    /// The physical grip, while the jaws hold the bar.
    pub(super) hold: Option<Hold>,
    /// Why the last grip was lost while the jaws stayed closed (cleared when they open).
    pub(super) lost: Option<String>,
}

/// A grip on the bar and what it carries.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Hold {
    /// Which valve of the scene the jaws hold (index into its valves).
    pub(super) valve: usize,
    /// The grip frame in the tool link's frame (it moves with the jaws).
    on_link: Isometry3<f64>,
    /// The grip frame when the jaws closed, world frame: origin on the bar's axis level with the
    /// tool point, axes those of the valve pose (x into the panel, z along the bar).
    frame: Isometry3<f64>,
    /// Where along the bar the jaws closed (m from the bar's centre).
    closed_at_m: f64,
    /// How far the jaws have slid along the bar since (m, signed along its axis).
    pub(super) slid_m: f64,
    /// What the bar exerts on the jaws, world frame: force (N) and torque about the grip frame's
    /// origin (N m), the mean over the last control tick.
    pub(super) wrench: [f64; 6],
}

/// Momentum of vehicle and arm about a point: linear (N s) and angular (N m s).
#[derive(Debug, Clone, Copy)]
pub(super) struct Momentum {
    linear: Vector3<f64>,
    angular: Vector3<f64>,
}

/// Jaw stroke: full opening (m) and the time for a full stroke (s).
pub const JAW_MAX_OPENING_M: f64 = 0.12;
const JAW_STROKE_TIME_S: f64 = 2.0;
/// The bar must be this close to the tool centre point for the jaws to close on it (m).
pub const GRASP_CAPTURE_M: f64 = 0.03;
/// Friction coefficient of the jaws' pads on the bar (lined jaws on wet steel; an assumption).
pub const JAW_FRICTION: f64 = 0.4;
/// Slip speed at which friction reaches its full value (m/s): below it the grip is a stiff
/// viscous hold, which is how a velocity motor models static friction.
const SLIP_SPEED_M_S: f64 = 1e-3;

impl Simulation {
    pub(super) fn update_gripper(&mut self, cmd: Option<GripperCommand>, dt: f64) {
        match cmd {
            None => {}
            Some(GripperCommand::Open) => self.gripper.closing = false,
            Some(GripperCommand::Close) => self.gripper.closing = true,
        }
        let step = dt / JAW_STROKE_TIME_S;
        if self.gripper.closing {
            // The jaws stop on the bar when it is between them, and stay on it while they hold it.
            let stop = if self.gripper.hold.is_some() || self.valve_between_jaws().is_some() {
                self.opening_on_bar()
            } else {
                0.0
            };
            self.gripper.opening = (self.gripper.opening - step).max(stop);
        } else {
            self.release_hold();
            self.gripper.lost = None;
            self.gripper.opening = (self.gripper.opening + step).min(1.0);
        }
    }

    /// The jaw opening (0..=1) at which the jaws touch the bar.
    fn opening_on_bar(&self) -> f64 {
        2.0 * self.scene.handle_radius_m / JAW_MAX_OPENING_M
    }

    /// After the physics steps: make the grip when the jaws have closed on the bar, read what a
    /// grip carries, and lose it when the bar has slid out of the jaws.
    pub(super) fn check_grasp(&mut self) {
        if self.gripper.hold.is_some() {
            self.read_hold();
        } else if self.gripper.closing
            && (self.gripper.opening - self.opening_on_bar()).abs() < 1e-9
        {
            if let Some(valve) = self.valve_between_jaws() {
                self.make_hold(valve);
            }
        }
    }

    /// The grasp pose of valve `i` (world frame).
    fn valve_iso(&self, i: usize) -> Isometry3<f64> {
        self.scene
            .valves
            .get(i)
            .map_or(Isometry3::identity(), |v| v.pose.to_isometry())
    }

    /// The tool point's position along valve `i`'s bar axis (m from its centre) and that axis.
    fn along_bar(&self, i: usize) -> (f64, Vector3<f64>) {
        let valve = self.valve_iso(i);
        let bar_axis = valve.rotation * Vector3::z();
        let p = self.ee_isometry_world().translation.vector;
        ((p - valve.translation.vector).dot(&bar_axis), bar_axis)
    }

    fn make_hold(&mut self, i: usize) {
        let Some(&tool) = self.h.links.last() else {
            return;
        };
        let (Some(link), Some(panel)) = (
            self.world.bodies.get(tool),
            self.world.bodies.get(self.h.grip_anchor),
        ) else {
            return;
        };
        let valve = self.valve_iso(i);
        let (s, bar_axis) = self.along_bar(i);
        let frame = Isometry3::from_parts(
            Translation3::from(valve.translation.vector + bar_axis * s),
            valve.rotation,
        );
        let on_link = iso_na(link.position()).inverse() * frame;
        let slide_force = 2.0 * JAW_FRICTION * self.config.profile.arm.grip_force_n;
        // Along the bar the joint is a prismatic one whose motor is the jaws' friction; every
        // other direction is held by the jaws' faces. Its free axis is the joint frame's x, so
        // the joint frame is the grip frame turned to put x along the bar.
        let along_x =
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -std::f64::consts::FRAC_PI_2);
        let joint_frame = frame * along_x;
        let grip = GenericJointBuilder::new(JointAxesMask::LOCKED_PRISMATIC_AXES)
            .local_frame1(iso_r(&(iso_na(panel.position()).inverse() * joint_frame)))
            .local_frame2(iso_r(&(on_link * along_x)))
            .motor_model(JointAxis::LinX, MotorModel::ForceBased)
            .motor_velocity(JointAxis::LinX, 0.0, f(slide_force / SLIP_SPEED_M_S))
            .motor_max_force(JointAxis::LinX, f(slide_force))
            .build();
        let root = ArmRoot::Grip {
            anchor: self.h.grip_anchor,
            grip: Box::new(grip),
        };
        if self.reroot_arm(&root).is_ok() {
            self.gripper.hold = Some(Hold {
                valve: i,
                on_link,
                frame,
                closed_at_m: s,
                slid_m: 0.0,
                wrench: [0.0; 6],
            });
            self.gripper.lost = None;
        }
    }

    /// Builds the arm's multibody again from `root`, at the joint angles it has now. When rapier
    /// refuses, the arm is rooted on the vehicle as before and the refusal is reported.
    fn reroot_arm(&mut self, root: &ArmRoot) -> Result<(), world::BuildError> {
        let q = self.joints();
        world::unlink_arm(&mut self.world, &self.h.joints);
        let relink = |sim: &mut Self, root: &ArmRoot| {
            world::link_arm(
                &mut sim.world,
                sim.h.vehicle,
                &sim.h.links,
                &sim.arm,
                &sim.config.profile,
                root,
                &q,
            )
        };
        match relink(self, root) {
            Ok(joints) => {
                let gripping = joints.grip.is_some();
                self.h.joints = joints;
                if let Some(&tool) = self.h.links.last() {
                    world::set_tool_contacts(&mut self.world, tool, !gripping);
                }
                self.world.detect_collisions(&(), &());
                Ok(())
            }
            Err(e) => {
                self.gripper.lost = Some(format!("the grip could not be made: {e}"));
                if let Ok(joints) = relink(self, &ArmRoot::Vehicle) {
                    self.h.joints = joints;
                }
                Err(e)
            }
        }
    }

    pub(super) fn release_hold(&mut self) {
        if self.gripper.hold.take().is_some() {
            // Rooting on the vehicle cannot be refused where the same arm was rooted on it before.
            let _ = self.reroot_arm(&ArmRoot::Vehicle);
        }
    }

    /// After the physics steps: how far the jaws slid, and the grip lost past the bar's end.
    fn read_hold(&mut self) {
        let half = 0.5 * self.scene.handle_length_m;
        let slid = self
            .h
            .joints
            .grip
            .and_then(|h| self.world.multibody_joints.get(h))
            .and_then(|(mb, id)| mb.link(id))
            .map_or(0.0, |link| scalar_na(link.joint.coords()[0]));
        let Some(hold) = self.gripper.hold.as_mut() else {
            return;
        };
        hold.slid_m = slid;
        if (hold.closed_at_m + slid).abs() > half + GRASP_CAPTURE_M {
            let lost = format!(
                "the valve bar slid out of the jaws ({:.0} mm along it): the grip is lost",
                slid.abs() * 1e3
            );
            self.release_hold();
            self.gripper.lost = Some(lost);
        }
    }

    /// The grip point (world frame) while the jaws hold the bar.
    pub(super) fn grip_point(&self) -> Option<Vector3<f64>> {
        self.gripper
            .hold
            .as_ref()
            .map(|h| h.frame.translation.vector)
    }

    /// Momentum of vehicle and arm about `g`, and the wrench about `g` of every force the
    /// simulation has applied to them for the coming physics step.
    pub(super) fn momentum_and_applied(&self, g: &Vector3<f64>) -> (Momentum, Momentum) {
        let mut m = Momentum {
            linear: Vector3::zeros(),
            angular: Vector3::zeros(),
        };
        let mut applied = m;
        for h in std::iter::once(&self.h.vehicle).chain(self.h.links.iter()) {
            let Some(rb) = self.world.bodies.get(*h) else {
                continue;
            };
            let r = vec_na(rb.center_of_mass()) - g;
            let p = vec_na(rb.linvel()) * scalar_na(rb.mass());
            let mp = &rb.mass_properties().local_mprops;
            let axes = (rot_na(*rb.rotation()) * rot_na(mp.principal_inertia_local_frame))
                .to_rotation_matrix()
                .into_inner();
            let inv = vec_na(mp.inv_principal_inertia);
            let inertia = Matrix3::from_diagonal(&inv.map(|x| if x > 0.0 { 1.0 / x } else { 0.0 }));
            let spin = axes * inertia * axes.transpose() * vec_na(rb.angvel());
            m.linear += p;
            m.angular += r.cross(&p) + spin;
            let force = vec_na(rb.user_force());
            applied.linear += force;
            applied.angular += vec_na(rb.user_torque()) + r.cross(&force);
        }
        (m, applied)
    }

    /// The wrench of the bar on the jaws over one physics step of `dt`: the change of momentum
    /// less what the applied forces gave.
    pub(super) fn grip_wrench_of_step(
        &self,
        g: &Vector3<f64>,
        before: &Momentum,
        applied: &Momentum,
        dt: f64,
    ) -> [f64; 6] {
        let (after, _) = self.momentum_and_applied(g);
        let force = (after.linear - before.linear) / dt - applied.linear;
        let torque = (after.angular - before.angular) / dt - applied.angular;
        [force.x, force.y, force.z, torque.x, torque.y, torque.z]
    }

    /// While the jaws hold the bar: how far their grip point has moved from where they closed on
    /// it (m): any slide along the bar and whatever give the physics step leaves in the grip.
    pub fn grip_drift_m(&self) -> Option<f64> {
        let hold = self.gripper.hold.as_ref()?;
        let link = self
            .h
            .links
            .last()
            .and_then(|h| self.world.bodies.get(*h))?;
        let grip = iso_na(link.position()) * hold.on_link;
        Some((grip.translation.vector - hold.frame.translation.vector).norm())
    }

    /// True when a valve bar lies between the jaws.
    pub fn handle_between_jaws(&self) -> bool {
        self.valve_between_jaws().is_some()
    }

    /// The valve (index into the scene's valves) whose bar lies between the jaws: within the
    /// capture distance of the tool centre point, and across the jaws (the bar is not along the
    /// approach or the closing direction). Valves stand far apart, so at most one does.
    pub fn valve_between_jaws(&self) -> Option<usize> {
        if !self.config.arm_enabled {
            return None;
        }
        let tool = self.ee_isometry_world();
        let half = 0.5 * self.scene.handle_length_m;
        let p = tool.translation.vector;
        let approach = tool.rotation * Vector3::x();
        let closing = tool.rotation * Vector3::y();
        (0..self.scene.valves.len()).find(|&i| {
            let valve = self.valve_iso(i);
            let bar_axis = valve.rotation * Vector3::z();
            let c = valve.translation.vector;
            let s = (p - c).dot(&bar_axis).clamp(-half, half);
            let distance = (p - (c + bar_axis * s)).norm();
            distance <= GRASP_CAPTURE_M
                && approach.dot(&bar_axis).abs() < 0.5
                && closing.dot(&bar_axis).abs() < 0.5
        })
    }

    /// The id of the valve the jaws hold.
    pub fn held_valve(&self) -> Option<&str> {
        let i = self.gripper.hold.as_ref()?.valve;
        self.scene.valves.get(i).map(|v| v.id.as_str())
    }
}
