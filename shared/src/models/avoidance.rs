//! Bending a skill's path off the panels: an obstacle coupling term on the position DMP
//! ([`crate::learning::dmp::Coupling`]), the dynamic potential field of Park, Hoffmann, Pastor and
//! Schaal (2008, "Movement reproduction and obstacle avoidance with dynamic movement primitives
//! and potential fields", IEEE-RAS Humanoids).
//!
//! Their potential is `U(x, v) = lambda (-cos theta)^beta |v| / p(x)` while the motion heads
//! towards the obstacle (`cos theta = v . grad p / |v| < 0`) and zero otherwise, with `p` the
//! distance to the obstacle. Its push `-grad_x U` is, for a panel's flat face (where the gradient
//! of `cos theta` vanishes; near an edge this drops that term),
//! `a = lambda (-cos theta)^beta |v| / p^2 n`, `n` the face's outward normal. Here `p` is the
//! clearance of the jaws' sphere at the tool point (the tool link's radius and
//! [`CLEARANCE_MARGIN_M`] off the box). The push grows with the speed towards the panel and
//! vanishes at rest, and fades out over the last [`FADE_M`] to the goal, so the DMP still
//! converges to its goal, which may itself stand close to a face (the valve's handle is on a
//! stem).
//!
//! Only the tool point is pushed; the links follow by inverse kinematics. Whether the whole arm
//! then keeps off every panel is what [`crate::models::clearance::site_clearance`] checks.

use nalgebra::{Isometry3, Point3, Vector3};

use crate::learning::dmp::Coupling;
use crate::math::Vec3;
use crate::models::clearance::{ArmShape, PanelBox, CLEARANCE_MARGIN_M};
use crate::models::kinematics::ArmModel;
use crate::models::scene::Scene;
use crate::pose::Pose;

/// `lambda` (m^2/s): how hard the field pushes. Heading straight at a face at speed `v` from
/// `p0` off, the push alone stops the jaws at `1/p = 1/p0 + v / lambda` (7 cm off from 0.2 m at
/// 0.1 m/s). Chosen with [`BETA`] on boxes that the default skill's path to `valve-1` grazes
/// (`occ_server::reach`'s tests): 1e-3 with beta 2 (the paper's beta) bent 2 of 8 clear, 1e-2 with
/// beta 1 all 8.
pub const GAIN_M2_S: f64 = 1.0e-2;
/// `beta`: how sharply the push falls off as the motion turns parallel to the face. 1 keeps a
/// grazing approach (the common case at a panel: the jaws move along a box's top or side) pushed.
pub const BETA: f64 = 1.0;
/// The distance the push is computed with never falls below this (m): a tool already touching a
/// panel (left there by teleoperation) is pushed out hard, not infinitely.
pub const MIN_DISTANCE_M: f64 = 0.005;
/// Within this distance of the goal (m) the push fades linearly to nothing: the final approach,
/// where the clearance check asks only that the jaws stay out of the box.
pub const FADE_M: f64 = crate::models::clearance::GOAL_ZONE_M;
/// The push is capped (m/s^2) so a fixed control step stays stable.
pub const MAX_ACCELERATION_M_S2: f64 = 2.0;
/// A bent path takes longer than the skill's duration: the arm follows it until it is this near
/// the goal (m), and only then tracks the goal itself (the vehicle's terminal servo), so the arm
/// never cuts the corner the bend went around.
pub const REACHED_M: f64 = 0.005;
/// ... or until this many skill durations have passed. A bent path must reach the goal by then
/// to be flown (`occ_server::reach::plan_execute`).
pub const MAX_STRETCH: f64 = 2.0;

/// Whether an arm following a bent path (its commanded position `at`, the goal `goal`, both base
/// frame, `t` seconds into a skill of `duration`) hands over to the terminal servo.
pub fn bent_path_done(at: &Vec3, goal: &Vec3, t: f64, duration: f64) -> bool {
    t >= duration
        && (crate::math::norm3(&crate::math::sub3(at, goal)) < REACHED_M
            || t >= MAX_STRETCH * duration)
}

/// The panels of a site as obstacles for a DMP that runs in the arm's base frame.
#[derive(Debug, Clone, PartialEq)]
pub struct PanelAvoidance {
    /// World frame.
    panels: Vec<PanelBox>,
    /// The arm base in the world; the DMP's positions and velocities are in this frame.
    base: Isometry3<f64>,
    /// Radius of the jaws' sphere plus the clearance margin (m).
    radius_m: f64,
}

impl PanelAvoidance {
    /// Every panel of `scene`, for `arm` with its base at `base` (world).
    pub fn new(scene: &Scene, base: &Pose, arm: &ArmModel) -> Self {
        Self {
            panels: scene
                .panels
                .iter()
                .map(|p| PanelBox::new(&p.pose, p.size_m))
                .collect(),
            base: base.to_isometry(),
            radius_m: ArmShape::of(arm).tool_radius() + CLEARANCE_MARGIN_M,
        }
    }

    /// The arm base has moved (a floating base): the panels stay put in the world.
    pub fn set_base(&mut self, base: &Isometry3<f64>) {
        self.base = *base;
    }
}

impl Coupling for PanelAvoidance {
    fn acceleration(&self, x: &Vec3, xdot: &Vec3, goal: &Vec3) -> Vec3 {
        let at = self.base * Point3::from(*x);
        let v = self.base.rotation * Vector3::from(*xdot);
        let speed = v.norm();
        if !speed.is_finite() || speed <= 1e-9 || !at.coords.iter().all(|c| c.is_finite()) {
            return [0.0; 3];
        }
        let mut push = Vector3::zeros();
        for panel in &self.panels {
            let (d, n) = panel.distance_and_normal(&at);
            let cos = n.dot(&v) / speed;
            if cos < 0.0 {
                let p = (d - self.radius_m).max(MIN_DISTANCE_M);
                push += n * (GAIN_M2_S * (-cos).powf(BETA) * speed / (p * p));
            }
        }
        // Near the goal the push fades out: the jaws must get onto the handle, which may stand
        // close to a face, and the plan checks that last stretch like the rest.
        push *= (crate::math::norm3(&crate::math::sub3(x, goal)) / FADE_M).min(1.0);
        let norm = push.norm();
        if norm > MAX_ACCELERATION_M_S2 {
            push *= MAX_ACCELERATION_M_S2 / norm;
        }
        (self.base.rotation.inverse() * push).into()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::models::scene::Panel;

    /// A goal far from everything: no fading.
    const FAR: Vec3 = [-10.0, 0.0, 0.0];

    /// One panel 0.1 m thick whose face is the plane x = 1.0 (world = base frame).
    fn wall() -> PanelAvoidance {
        let scene = Scene {
            panels: vec![Panel {
                id: "wall".into(),
                pose: Pose::new([1.05, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]),
                size_m: [0.1, 4.0, 4.0],
            }],
            ..Scene::default()
        };
        PanelAvoidance::new(&scene, &Pose::default(), &ArmModel::work_class())
    }

    #[test]
    fn the_push_is_parks_dynamic_potential_on_a_face_and_nothing_when_moving_away_or_along() {
        let a = wall();
        let r = a.radius_m;
        // Heading straight at the face at 0.1 m/s, 5 cm of clearance: lambda |v| / p^2 back.
        let x = [1.0 - r - 0.05, 0.0, 0.0];
        let got = a.acceleration(&x, &[0.1, 0.0, 0.0], &FAR);
        let want = GAIN_M2_S * 0.1 / (0.05 * 0.05);
        assert!((got[0] + want).abs() < 1e-9 * want, "{got:?} vs {want}");
        assert!(got[1].abs() < 1e-12 && got[2].abs() < 1e-12);
        // At 60 deg from the normal: (-cos)^beta of it, still along the normal only.
        let slant = a.acceleration(&x, &[0.05, 0.1 * 0.75f64.sqrt(), 0.0], &FAR);
        let share = 0.5f64.powf(BETA);
        assert!((slant[0] + share * want).abs() < 1e-9 * want, "{slant:?}");
        assert!(slant[1].abs() < 1e-12);
        // Away from the face, or along it, or at rest: nothing.
        assert_eq!(a.acceleration(&x, &[-0.1, 0.0, 0.0], &FAR), [0.0; 3]);
        assert_eq!(a.acceleration(&x, &[0.0, 0.1, 0.0], &FAR), [0.0; 3]);
        assert_eq!(a.acceleration(&x, &[0.0; 3], &FAR), [0.0; 3]);
        // Touching: capped, still outward.
        let touching = a.acceleration(&[1.0, 0.0, 0.0], &[0.1, 0.0, 0.0], &FAR);
        assert!(
            (touching[0] + MAX_ACCELERATION_M_S2).abs() < 1e-9,
            "{touching:?}"
        );
        // Half the fade distance from the goal: half the push.
        let goal = [x[0] - 0.5 * FADE_M, 0.0, 0.0];
        let near = a.acceleration(&x, &[0.1, 0.0, 0.0], &goal);
        assert!((near[0] + 0.5 * want).abs() < 1e-9 * want, "{near:?}");
    }

    #[test]
    fn the_push_follows_the_panel_into_the_base_frame() {
        // The base yawed 90 deg and 0.2 m along the world's x: the base's -y axis is the world's
        // +x, so heading along it is heading at the face, and the push comes back along +y.
        let mut a = wall();
        let yaw =
            nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        a.set_base(&Isometry3::from_parts(
            nalgebra::Translation3::new(0.2, 0.0, 0.0),
            yaw,
        ));
        // World x = 1 - r - 0.05 is base y = -(0.8 - r - 0.05).
        let x = [0.0, -(0.8 - a.radius_m - 0.05), 0.0];
        let got = a.acceleration(&x, &[0.0, -0.1, 0.0], &FAR);
        let want = GAIN_M2_S * 0.1 / (0.05 * 0.05);
        assert!((got[1] - want).abs() < 1e-9 * want, "{got:?}");
        assert!(got[0].abs() < 1e-12 && got[2].abs() < 1e-12, "{got:?}");
    }
}
