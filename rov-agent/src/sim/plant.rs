//! The plant: the rapier world with the vehicle, its arm and the scene. Every physics step gets
//! fresh hydrodynamic and thruster forces on the vehicle and weight, buoyancy and drag on the arm
//! links; the vehicle's and the arm's state, contacts and rays are read back from it.

use nalgebra::{Isometry3, Point3, Translation3, Vector3, Vector6};
use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};
use shared::models::kinematics::{Joints, N_JOINTS};
use shared::models::scene::Scene;
use shared::pose::Pose;

use super::{SimError, Simulation};
use crate::convert::{iso_na, iso_r, rot_na, scalar_na, scalar_r, vec_na, vec_r};
use crate::world::{self, TAG_ARM, TAG_VEHICLE};

/// A part of the vehicle: what touches the panel, or what failed the divergence check.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BodyPart {
    Vehicle,
    /// Arm link, 0-based (5 = tool and gripper).
    ArmLink(usize),
}

/// "vehicle", or "arm link N" numbered from 1 as the joints are.
impl std::fmt::Display for BodyPart {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            BodyPart::Vehicle => write!(f, "vehicle"),
            BodyPart::ArmLink(i) => write!(f, "arm link {}", i + 1),
        }
    }
}

impl Simulation {
    pub(super) fn apply_vehicle_forces(&mut self) {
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

    /// Weight, buoyancy and drag of the arm links for one physics step.
    pub(super) fn apply_arm_forces(&mut self) {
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
    }

    // ----- state -----------------------------------------------------------------------------

    /// Mass and principal inertia of the vehicle body as rapier holds them (diagnostics).
    pub fn vehicle_mass_properties(&self) -> (f64, [f64; 3]) {
        let Some(rb) = self.world.bodies.get(self.h.vehicle) else {
            return (0.0, [0.0; 3]);
        };
        let mp = rb.mass_properties().local_mprops;
        let i = vec_na(mp.principal_inertia());
        (scalar_na(rb.mass()), [i.x, i.y, i.z])
    }

    pub fn vehicle_isometry(&self) -> Isometry3<f64> {
        self.world
            .bodies
            .get(self.h.vehicle)
            .map_or_else(Isometry3::identity, |rb| iso_na(rb.position()))
    }

    /// Vehicle body pose in the world frame (NED).
    pub fn vehicle_pose(&self) -> Pose {
        Pose::from_isometry(&self.vehicle_isometry())
    }

    /// Body-frame velocity [u, v, w, p, q, r].
    pub fn body_velocity(&self) -> Vector6<f64> {
        let Some(rb) = self.world.bodies.get(self.h.vehicle) else {
            return Vector6::zeros();
        };
        let r = rot_na(*rb.rotation());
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
        let offset =
            Vector3::from(self.arm.tool_home) - Vector3::from(self.arm.joints[N_JOINTS - 1].point);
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
        let sign = self.h.joints.sign();
        for (i, h) in self.h.joints.arm.iter().enumerate() {
            if let Some((mb, link_id)) = self.world.multibody_joints.get(*h) {
                if let Some(link) = mb.link(link_id) {
                    q[i] = sign * scalar_na(link.joint.coords()[3]);
                }
            }
        }
        if self.h.joints.is_empty() {
            return self.arm.ready;
        }
        q
    }

    /// Parts of the vehicle in contact with a panel now.
    pub fn panel_contacts(&self) -> Vec<BodyPart> {
        let mut parts = Vec::new();
        for &panel in &self.h.panels {
            for pair in self.world.narrow_phase.contact_pairs_with(panel) {
                if !pair.has_any_active_contact() {
                    continue;
                }
                let other = if pair.collider1 == panel {
                    pair.collider2
                } else {
                    pair.collider1
                };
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
        }
        parts
    }

    /// Moves the default valve (a new target in the same site).
    pub fn set_valve(&mut self, valve: Pose) -> Result<(), SimError> {
        let scene = self.scene.clone().with_valve(valve);
        scene.validate()?;
        self.place_valves(scene);
        Ok(())
    }

    /// Moves the valve `id` onto whichever panel's face holds `pose`.
    pub fn move_valve(&mut self, id: &str, pose: Pose) -> Result<(), SimError> {
        let mut scene = self.scene.clone();
        scene.move_valve(id, pose)?;
        self.place_valves(scene);
        Ok(())
    }

    /// Puts every valve's colliders where `scene` has it; a valve that moves leaves the jaws
    /// that held it.
    fn place_valves(&mut self, scene: Scene) {
        if let Some(i) = self.gripper.hold.as_ref().map(|h| h.valve) {
            if self.scene.valves.get(i) != scene.valves.get(i) {
                self.release_hold();
                self.gripper.lost = Some("the valve was moved out of the jaws".to_string());
            }
        }
        self.scene = scene;
        for (v, c) in self.scene.valves.iter().zip(&self.h.valves) {
            let iso = v.pose.to_isometry();
            let stem_len = world::stem_length(&self.scene, v);
            if let Some(c) = self.world.colliders.get_mut(c.handle) {
                c.set_position(iso_r(&world::handle_pose(&iso)));
            }
            if let Some(c) = self.world.colliders.get_mut(c.stem) {
                c.set_position(iso_r(&world::stem_pose(&iso, stem_len)));
            }
        }
        self.world.detect_collisions(&(), &());
    }

    /// Kinetic energy of vehicle (with its added mass, relative to still water) and arm links (J).
    pub fn kinetic_energy(&self) -> f64 {
        let mut e = self.hydro.kinetic_energy(&self.body_velocity());
        for h in &self.h.links {
            if let Some(rb) = self.world.bodies.get(*h) {
                e += scalar_na(rb.kinetic_energy());
            }
        }
        e
    }

    /// Casts one ray into the scene, ignoring the vehicle's own hull (the camera sits on it): the
    /// tag of the collider hit, the distance and the surface normal (world frame).
    pub fn cast_ray(
        &self,
        origin: &Point3<f64>,
        dir: &Vector3<f64>,
        max: f64,
    ) -> Option<(u128, f64, Vector3<f64>)> {
        let qp = self
            .world
            .query_pipeline_with_filter(QueryFilter::default().exclude_rigid_body(self.h.vehicle));
        let ray = Ray::new(vec_r(&origin.coords), vec_r(dir));
        let hit = qp.cast_ray_and_get_normal(&ray, scalar_r(max), true)?;
        let tag = self.world.colliders.get(hit.0).map_or(0, |c| c.user_data);
        Some((tag, scalar_na(hit.1.time_of_impact), vec_na(hit.1.normal)))
    }

    /// Every collider [`cast_ray`](Self::cast_ray) considers (all but the vehicle's own body),
    /// with its world bounds grown by [`RAY_TARGET_MARGIN_M`]: what a camera frame culls per pixel
    /// before [`cast_ray_among`](Self::cast_ray_among).
    pub fn ray_targets(&self) -> Vec<RayTarget> {
        let filter = QueryFilter::default().exclude_rigid_body(self.h.vehicle);
        self.world
            .colliders
            .iter()
            .filter(|(h, co)| co.is_enabled() && filter.test(&self.world.bodies, *h, co))
            .map(|(handle, co)| {
                let aabb = co.compute_aabb();
                let grow = Vector3::repeat(RAY_TARGET_MARGIN_M);
                RayTarget {
                    handle,
                    min: Point3::from(vec_na(aabb.mins) - grow),
                    max: Point3::from(vec_na(aabb.maxs) + grow),
                }
            })
            .collect()
    }

    /// [`cast_ray`](Self::cast_ray) tested against `candidates` only, with the same answer to the
    /// last bit as long as they include every collider the ray can hit (the camera's per-pixel
    /// culling guarantees that with a margin). Each candidate is cast exactly as the query
    /// pipeline casts its leaves; the nearest hit wins. When the two nearest hits lie within
    /// [`RAY_TIE_M`] of each other, which one the query pipeline's tree walk keeps is its own
    /// business, so the pipeline answers that ray itself.
    pub fn cast_ray_among<'a>(
        &self,
        candidates: impl Iterator<Item = &'a RayTarget>,
        origin: &Point3<f64>,
        dir: &Vector3<f64>,
        max: f64,
    ) -> Option<(u128, f64, Vector3<f64>)> {
        let ray = Ray::new(vec_r(&origin.coords), vec_r(dir));
        let max_r = scalar_r(max);
        let mut best: Option<(&Collider, RayIntersection)> = None;
        let mut runner_up = f32::MAX;
        let inv_dir = dir.map(|d| 1.0 / d);
        for t in candidates {
            // Where the ray enters the target's bounds: a target it misses, or enters beyond the
            // nearest hit so far by more than a tie, can be neither the nearest hit nor a tie.
            let Some(enter) = t.entry(origin, &inv_dir, max) else {
                continue;
            };
            if best
                .as_ref()
                .is_some_and(|(_, b)| enter > scalar_na(b.time_of_impact) + RAY_TIE_M)
            {
                continue;
            }
            let Some(co) = self.world.colliders.get(t.handle) else {
                continue;
            };
            let Some(hit) = co
                .shape()
                .cast_ray_and_get_normal(co.position(), &ray, max_r, true)
            else {
                continue;
            };
            if hit.time_of_impact >= max_r {
                continue;
            }
            match &best {
                Some((_, b)) if b.time_of_impact <= hit.time_of_impact => {
                    runner_up = runner_up.min(hit.time_of_impact);
                }
                _ => {
                    if let Some((_, b)) = &best {
                        runner_up = runner_up.min(b.time_of_impact);
                    }
                    best = Some((co, hit));
                }
            }
        }
        let (co, hit) = best?;
        if scalar_na(runner_up - hit.time_of_impact) <= RAY_TIE_M {
            return self.cast_ray(origin, dir, max);
        }
        Some((
            co.user_data,
            scalar_na(hit.time_of_impact),
            vec_na(hit.normal),
        ))
    }
}

/// How much a ray target's bounds are grown (m): far more than f32 rounding of a pose.
pub const RAY_TARGET_MARGIN_M: f64 = 0.01;
/// Two hits nearer than this (m) along one ray are left to the query pipeline to order.
pub const RAY_TIE_M: f64 = 1e-3;

/// A collider that rays may hit, with its world bounds (grown by [`RAY_TARGET_MARGIN_M`]).
#[derive(Debug, Clone, Copy)]
pub struct RayTarget {
    handle: ColliderHandle,
    pub min: Point3<f64>,
    pub max: Point3<f64>,
}

impl RayTarget {
    /// The distance along the ray (unit `dir`, given as its component-wise inverse) at which it
    /// enters these bounds, if it does within `max` (slab test).
    fn entry(&self, origin: &Point3<f64>, inv_dir: &Vector3<f64>, max: f64) -> Option<f64> {
        let (mut near, mut far) = (0.0_f64, max);
        for k in 0..3 {
            let a = (self.min[k] - origin[k]) * inv_dir[k];
            let b = (self.max[k] - origin[k]) * inv_dir[k];
            // NaN (a zero direction component on a slab's face) keeps the ray in: min/max skip it.
            near = near.max(a.min(b));
            far = far.min(a.max(b));
        }
        (near <= far).then_some(near)
    }

    /// The distance from `p` to these bounds (0 inside them): no ray from `p` enters them nearer.
    pub fn distance_to(&self, p: &Point3<f64>) -> f64 {
        let outside =
            Vector3::from_fn(|k, _| (self.min[k] - p[k]).max(p[k] - self.max[k]).max(0.0));
        outside.norm()
    }
}
