//! The rapier world of one vehicle: the vehicle body, the manipulator as a multibody rooted on it,
//! the panel, the valve handle and the seabed. Built once from the scene and the profile; the
//! simulation applies the forces and steps it.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rapier3d::prelude::*;
use shared::models::kinematics::{ArmModel, Joints, N_JOINTS};
use shared::models::scene::{Scene, Valve};
use shared::models::vehicle::{Hydrodynamics, VehicleProfile, G};
use thiserror::Error;

use crate::convert::{iso_r, scalar_r as f, vec_r};

/// Collider tags in `user_data`: what a camera ray or a contact hit.
pub const TAG_VEHICLE: u128 = 1;
pub const TAG_PANEL: u128 = 2;
pub const TAG_VALVE: u128 = 3;
pub const TAG_SEABED: u128 = 4;
/// Arm link i (0-based) is tagged `TAG_ARM + i`.
pub const TAG_ARM: u128 = 10;

const GROUP_ENV: Group = Group::GROUP_1;
const GROUP_VEHICLE: Group = Group::GROUP_2;
const GROUP_ARM: Group = Group::GROUP_3;

/// Mass fractions of the six links (turret, upper arm, elbow, forearm, wrist, tool with gripper):
/// heavy shoulder, light wrist, as on hydraulic work-class arms.
const LINK_MASS_FRACTION: [f64; N_JOINTS] = [0.15, 0.35, 0.10, 0.25, 0.08, 0.07];

/// One arm link's physical data, in its own frame (origin on its joint axis, axes parallel to the
/// base frame in the home configuration).
#[derive(Debug, Clone)]
pub struct LinkPhysics {
    pub mass: f64,
    pub volume: f64,
    /// Centre of mass (and of buoyancy) in the link frame.
    pub com: Vector3<f64>,
    /// Segment end in the link frame (start is the origin): the next joint or the tool point.
    pub end: Vector3<f64>,
    pub radius: f64,
}

impl LinkPhysics {
    /// Weight less buoyancy in water of density `rho` (N, positive down).
    pub fn net_weight(&self, rho: f64) -> f64 {
        (self.mass - rho * self.volume) * G
    }
}

pub fn link_physics(model: &ArmModel, profile: &VehicleProfile) -> [LinkPhysics; N_JOINTS] {
    let scale = model.reach() / 1.6;
    std::array::from_fn(|i| {
        let start = Vector3::from(model.joints[i].point);
        let end = if i + 1 < N_JOINTS {
            Vector3::from(model.joints[i + 1].point)
        } else {
            Vector3::from(model.tool_home)
        };
        let seg = end - start;
        let radius = if seg.norm() < 1e-9 {
            0.09 * scale
        } else {
            0.065 * scale
        };
        LinkPhysics {
            mass: profile.arm.mass_kg * LINK_MASS_FRACTION[i],
            volume: profile.arm.displaced_volume_m3 * LINK_MASS_FRACTION[i],
            com: seg * 0.5,
            end: seg,
            radius,
        }
    })
}

/// Principal inertia of a link modelled as a solid rod along x (or a ball when it has no length).
fn link_inertia(l: &LinkPhysics) -> Vector3<f64> {
    let len = l.end.norm();
    let r = l.radius;
    if len < 1e-9 {
        let i = 0.4 * l.mass * r * r;
        return Vector3::new(i, i, i);
    }
    let axial = 0.5 * l.mass * r * r;
    let transverse = l.mass * (len * len / 12.0 + r * r / 4.0);
    Vector3::new(axial, transverse, transverse)
}

/// Why the world could not be built.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum BuildError {
    /// rapier refused to insert the joint of this arm link (1-based).
    #[error("rapier refused arm joint {0}")]
    ArmJoint(usize),
    /// rapier refused the grip's joint from the panel to the tool link.
    #[error("rapier refused the grip joint")]
    Grip,
}

/// The sensor colliders of one valve.
#[derive(Clone)]
pub struct ValveColliders {
    pub handle: ColliderHandle,
    pub stem: ColliderHandle,
}

#[derive(Clone)]
pub struct Handles {
    pub vehicle: RigidBodyHandle,
    /// A fixed body without colliders at the default panel's pose: the root of the arm's multibody while
    /// the jaws grip the valve (the panel's own body stays out of the multibody, so contacts of
    /// the arm with the panel stay contacts with a fixed body, not self-contacts of the chain).
    pub grip_anchor: RigidBodyHandle,
    /// One collider per panel, in the scene's order.
    pub panels: Vec<ColliderHandle>,
    /// Handle and stem of each valve, in the scene's order.
    pub valves: Vec<ValveColliders>,
    pub links: Vec<RigidBodyHandle>,
    /// The arm's joints in arm order (joint 1 first), as rapier holds them now: see [`ArmJoints`].
    pub joints: ArmJoints,
}

/// Where the arm's multibody is rooted. Rooted on the vehicle, the arm is a chain from the
/// vehicle's free body out to the jaws. While the jaws grip the valve bar the chain runs the
/// other way: from a fixed anchor at the panel through the grip, the jaws and the arm to the vehicle,
/// its free end. Vehicle, arm and panel make a chain, not a loop, so the grip is exact in rapier's
/// reduced coordinates (a loop-closing joint on the tool link crept 25 mm in 3 s).
#[derive(Debug, Clone)]
pub enum ArmRoot {
    Vehicle,
    /// The grip: a joint from the grip anchor to the tool link (boxed: a joint is ten times the
    /// size of the other variant).
    Grip {
        anchor: RigidBodyHandle,
        grip: Box<GenericJoint>,
    },
}

/// The arm's multibody joints in arm order, and the grip's when it is rooted at the panel.
#[derive(Debug, Clone, Default)]
pub struct ArmJoints {
    pub arm: Vec<MultibodyJointHandle>,
    /// The grip joint (panel to tool link) while the jaws hold the bar.
    pub grip: Option<MultibodyJointHandle>,
}

impl ArmJoints {
    /// +1 when joint angles are rapier's coordinates, -1 when the chain runs from the panel (each
    /// joint then turns its parent link relative to its child).
    pub fn sign(&self) -> f64 {
        if self.grip.is_some() {
            -1.0
        } else {
            1.0
        }
    }

    pub fn is_empty(&self) -> bool {
        self.arm.is_empty()
    }
}

/// What an arm link's collider touches: the environment (panel, seabed), not the vehicle or the
/// other links.
pub fn arm_collision_groups() -> InteractionGroups {
    InteractionGroups::new(GROUP_ARM, GROUP_ENV, InteractionTestMode::And)
}

/// Switches the tool link's contacts off while the jaws grip the bar, and on again after. Held at
/// the bar, the tool link has one degree of freedom left (the slide along the bar); a contact of it
/// with the panel would be a constraint on directions it cannot move in, which the solver turns into
/// an unbounded impulse (a teleoperated grasp with the tool touching the panel face diverged at
/// 3.6e10 m/s in the first physics step of the grip).
pub fn set_tool_contacts(w: &mut PhysicsWorld, tool: RigidBodyHandle, on: bool) {
    let groups = if on {
        arm_collision_groups()
    } else {
        InteractionGroups::new(Group::NONE, Group::NONE, InteractionTestMode::And)
    };
    let colliders: Vec<ColliderHandle> = w
        .bodies
        .get(tool)
        .map(|b| b.colliders().to_vec())
        .unwrap_or_default();
    for c in colliders {
        if let Some(collider) = w.colliders.get_mut(c) {
            collider.set_collision_groups(groups);
        }
    }
}

/// Joint i (0-based) of the arm: a revolute between the previous link (the vehicle for the first)
/// and link i, or, `reversed`, the same joint seen from link i.
fn arm_joint(model: &ArmModel, profile: &VehicleProfile, i: usize, reversed: bool) -> GenericJoint {
    let spec = &model.joints[i];
    let point = Vector3::from(spec.point);
    let parent_point = if i == 0 {
        -Vector3::from(profile.arm.mount_m) // the vehicle origin relative to the base frame
    } else {
        Vector3::from(model.joints[i - 1].point)
    };
    let limit = profile.arm.torque_limit_nm[i];
    let (on_parent, on_child) = (vec_r(&(point - parent_point)), Vector::ZERO);
    let (anchor1, anchor2, limits) = if reversed {
        (on_child, on_parent, [f(-spec.max), f(-spec.min)])
    } else {
        (on_parent, on_child, [f(spec.min), f(spec.max)])
    };
    RevoluteJointBuilder::new(vec_r(&Vector3::from(spec.axis).normalize()))
        .local_anchor1(anchor1)
        .local_anchor2(anchor2)
        .limits(limits)
        .motor_model(MotorModel::ForceBased)
        .motor_velocity(0.0, f(limit / 0.02))
        .motor_max_force(f(limit))
        .build()
        .into()
}

/// Builds the arm's multibody from `root` at joint angles `q`, over links whose bodies exist, with
/// every joint and link at rest. Rooted at the vehicle, the links are placed from the vehicle's
/// pose; rooted at the grip, the tool link keeps its pose and the rest (vehicle included) follow.
pub fn link_arm(
    w: &mut PhysicsWorld,
    vehicle: RigidBodyHandle,
    links: &[RigidBodyHandle],
    model: &ArmModel,
    profile: &VehicleProfile,
    root: &ArmRoot,
    q: &Joints,
) -> Result<ArmJoints, BuildError> {
    let mut joints = ArmJoints::default();
    // The joints are pushed into `joints` as rapier takes them, so that a refusal halfway can
    // take back those already inserted.
    let parent_of = |i: usize| if i == 0 { vehicle } else { links[i - 1] };
    let insert = |w: &mut PhysicsWorld, joints: &mut ArmJoints| -> Result<(), BuildError> {
        // Inserting a joint between a body already in a multibody and a fresh body never makes
        // a loop; if rapier refused anyway the arm would be incomplete, so that is an error.
        match root {
            ArmRoot::Vehicle => {
                for (i, link) in links.iter().enumerate() {
                    let handle = w
                        .multibody_joints
                        .insert(
                            parent_of(i),
                            *link,
                            arm_joint(model, profile, i, false),
                            true,
                        )
                        .ok_or(BuildError::ArmJoint(i + 1))?;
                    joints.arm.push(handle);
                }
            }
            ArmRoot::Grip { anchor, grip } => {
                let tool = *links.last().ok_or(BuildError::ArmJoint(N_JOINTS))?;
                joints.grip = Some(
                    w.multibody_joints
                        .insert(*anchor, tool, **grip, true)
                        .ok_or(BuildError::Grip)?,
                );
                for i in (0..links.len()).rev() {
                    let handle = w
                        .multibody_joints
                        .insert(
                            links[i],
                            parent_of(i),
                            arm_joint(model, profile, i, true),
                            true,
                        )
                        .ok_or(BuildError::ArmJoint(i + 1))?;
                    joints.arm.insert(0, handle);
                }
            }
        }
        Ok(())
    };
    if let Err(e) = insert(w, &mut joints) {
        unlink_arm(w, &joints);
        return Err(e);
    }
    let sign = joints.sign();
    for (i, h) in joints.arm.iter().enumerate() {
        if let Some((mb, link_id)) = w.multibody_joints.get_mut(*h) {
            if let Some(link) = mb.link_mut(link_id) {
                link.joint.apply_displacement(&[f(sign * q[i])]);
            }
        }
    }
    if let Some(h) = joints.arm.first() {
        if let Some((mb, _)) = w.multibody_joints.get_mut(*h) {
            mb.set_self_contacts_enabled(false);
            mb.generalized_velocity_mut().fill(0.0);
            mb.forward_kinematics(&w.bodies, true);
            mb.update_rigid_bodies(&mut w.bodies, true);
        }
    }
    Ok(joints)
}

/// Dissolves the arm's multibody: every link becomes a free body where it is.
pub fn unlink_arm(w: &mut PhysicsWorld, joints: &ArmJoints) {
    for h in joints.arm.iter().chain(joints.grip.iter()) {
        w.multibody_joints.remove(*h, true);
    }
}

pub struct BuiltWorld {
    pub physics: PhysicsWorld,
    pub handles: Handles,
    pub links: [LinkPhysics; N_JOINTS],
}

/// Pose of the valve handle bar: rapier cylinders lie along their local y, the bar along the valve
/// pose's z.
pub fn handle_pose(valve: &Isometry3<f64>) -> Isometry3<f64> {
    valve * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2)
}

/// The stem from the panel face to the bar, along the valve's x (into the panel).
pub fn stem_pose(valve: &Isometry3<f64>, length: f64) -> Isometry3<f64> {
    valve
        * Translation3::new(0.5 * length, 0.0, 0.0)
        * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2)
}

// The world is built from these independent parts in one place; a struct would only rename them.
#[allow(clippy::too_many_arguments)]
pub fn build(
    scene: &Scene,
    profile: &VehicleProfile,
    hydro: &Hydrodynamics,
    model: &ArmModel,
    arm_enabled: bool,
    initial_joints: &Joints,
    physics_dt: f64,
    solver: &crate::config::SolverConfig,
) -> Result<BuiltWorld, BuildError> {
    let mut w = PhysicsWorld {
        gravity: Vector::ZERO,
        ..PhysicsWorld::default()
    };
    w.integration_parameters.dt = f(physics_dt);
    w.integration_parameters.num_solver_iterations = solver.iterations;
    w.integration_parameters.num_internal_pgs_iterations = solver.pgs_iterations;

    let env_groups = InteractionGroups::new(
        GROUP_ENV,
        GROUP_VEHICLE | GROUP_ARM,
        InteractionTestMode::And,
    );
    let vehicle_groups = InteractionGroups::new(GROUP_VEHICLE, GROUP_ENV, InteractionTestMode::And);
    let arm_groups = arm_collision_groups();
    let nothing = InteractionGroups::new(Group::NONE, Group::NONE, InteractionTestMode::And);

    // Seabed: a thick slab whose top is the seabed depth (z down).
    let seabed_half = 2.0;
    let (_, _) = w.insert(
        RigidBodyBuilder::fixed().translation(Vector::new(
            0.0,
            0.0,
            f(scene.seabed_depth_m + seabed_half),
        )),
        ColliderBuilder::cuboid(200.0, 200.0, f(seabed_half))
            .user_data(TAG_SEABED)
            .collision_groups(env_groups),
    );

    // The arm's root while gripping is a fixed body without colliders; its pose only sets the
    // frame the grip joint is expressed in.
    let grip_anchor =
        w.insert_body(RigidBodyBuilder::fixed().pose(iso_r(&scene.panel().pose.to_isometry())));
    let mut panels = Vec::new();
    for p in &scene.panels {
        let [px, py, pz] = p.size_m;
        let (_, panel) = w.insert(
            RigidBodyBuilder::fixed().pose(iso_r(&p.pose.to_isometry())),
            ColliderBuilder::cuboid(f(0.5 * px), f(0.5 * py), f(0.5 * pz))
                .user_data(TAG_PANEL)
                .collision_groups(env_groups),
        );
        panels.push(panel);
    }

    // A valve's handle and stem are sensors: the jaws close around the bar without the contact
    // solver fighting them, and once closed on it the grip is a joint (see sim/gripper.rs).
    let mut valves = Vec::new();
    for v in &scene.valves {
        let valve_iso = v.pose.to_isometry();
        let handle = w.insert_collider(
            ColliderBuilder::cylinder(f(0.5 * scene.handle_length_m), f(scene.handle_radius_m))
                .position(iso_r(&handle_pose(&valve_iso)))
                .sensor(true)
                .user_data(TAG_VALVE)
                .collision_groups(nothing),
            None,
        );
        let stem_len = stem_length(scene, v);
        let stem = w.insert_collider(
            ColliderBuilder::cylinder(f(0.5 * stem_len), f(0.6 * scene.handle_radius_m))
                .position(iso_r(&stem_pose(&valve_iso, stem_len)))
                .sensor(true)
                .user_data(TAG_VALVE)
                .collision_groups(nothing),
            None,
        );
        valves.push(ValveColliders { handle, stem });
    }

    let start = scene.vehicle_start.to_isometry();
    let m_int = hydro.integrator_mass();
    let i_int = hydro.integrator_inertia();
    let [sx, sy, sz] = profile.size_m;
    let (vehicle, _) = w.insert(
        RigidBodyBuilder::dynamic()
            .pose(iso_r(&start))
            .additional_mass_properties(MassProperties::new(Vector::ZERO, f(m_int), vec_r(&i_int)))
            .can_sleep(false)
            .user_data(TAG_VEHICLE),
        ColliderBuilder::cuboid(f(0.5 * sx), f(0.5 * sy), f(0.5 * sz))
            .density(0.0)
            .user_data(TAG_VEHICLE)
            .collision_groups(vehicle_groups),
    );

    let links = link_physics(model, profile);
    let mut link_handles = Vec::new();
    let mut joint_handles = ArmJoints::default();
    if arm_enabled {
        let mount = Vector3::from(profile.arm.mount_m);
        let base = start * Translation3::from(mount);
        for (i, lp) in links.iter().enumerate() {
            let pose = base * Translation3::from(Vector3::from(model.joints[i].point));
            let inertia = link_inertia(lp);
            let body = w.insert_body(
                RigidBodyBuilder::dynamic()
                    .pose(iso_r(&pose))
                    .additional_mass_properties(MassProperties::new(
                        vec_r(&lp.com),
                        f(lp.mass),
                        vec_r(&inertia),
                    ))
                    .can_sleep(false)
                    .user_data(TAG_ARM + i as u128),
            );
            let shape = if lp.end.norm() < 1e-9 {
                ColliderBuilder::ball(f(lp.radius))
            } else {
                ColliderBuilder::capsule_from_endpoints(Vector::ZERO, vec_r(&lp.end), f(lp.radius))
            };
            w.insert_collider(
                shape
                    .density(0.0)
                    .user_data(TAG_ARM + i as u128)
                    .collision_groups(arm_groups),
                Some(body),
            );
            link_handles.push(body);
        }
        // Start in the given configuration: the links are placed by forward kinematics from the
        // vehicle's pose.
        joint_handles = link_arm(
            &mut w,
            vehicle,
            &link_handles,
            model,
            profile,
            &ArmRoot::Vehicle,
            initial_joints,
        )?;
    }

    Ok(BuiltWorld {
        physics: w,
        handles: Handles {
            vehicle,
            grip_anchor,
            panels,
            valves,
            links: link_handles,
            joints: joint_handles,
        },
        links,
    })
}

/// Length of a valve's stem, to the face of its panel.
pub fn stem_length(scene: &Scene, valve: &Valve) -> f64 {
    scene
        .panel_of(valve)
        .map_or(0.1, |p| p.stem_length(&valve.pose))
}
