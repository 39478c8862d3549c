//! Does a skill's path stay off the panel? The generalised path (tool poses over time in the
//! manipulator base frame, as a rollout for one goal gives it) is followed by the arm's inverse
//! kinematics, warm-started sample to sample as the vehicle's arm servo is; at every sample the
//! arm's links (capsules between successive joint frames, the sizes of the simulation's colliders)
//! and the gripper (the tool link's capsule, whose end sphere holds the open jaws) are measured
//! against the panel's box. The first sample where a part comes closer than [`CLEARANCE_MARGIN_M`]
//! is a [`Conflict`]; otherwise the smallest clearance over the path.
//!
//! The goal itself stands [`crate::models::standoff::MAX_OFF_FACE_M`] or less in front of the
//! panel's face on a stem (0.1 m for the default valve): the final approach legitimately comes
//! close (the jaws' sphere ends 35 mm off the face at the default goal), but never into the box.
//! The valve's stem and bar are not obstacles here: the jaws close around the bar.

use nalgebra::{Isometry3, Point3, Vector3};

use crate::learning::demo::Trajectory;
use crate::models::kinematics::{solve_ik, ArmModel, IkError, IkOptions, Joints, N_JOINTS};
use crate::models::scene::Scene;
use crate::pose::Pose;

/// The clearance every part keeps from the panel's box (m), except near the goal.
pub const CLEARANCE_MARGIN_M: f64 = 0.01;
/// Within this distance of the path's goal (m, the tool point's) the jaws are on their final
/// approach to the handle, which stands on a stem close to a face: there the parts need only stay
/// out of the box, without the margin. A valve moved 15 mm towards its face already puts the
/// open jaws' sphere within 1 cm of it at the grasp.
pub const GOAL_ZONE_M: f64 = 0.05;
/// Radius of a link with length (m, for the 1.6 m arm; scaled with the reach), and of a joint
/// housing without length (the turret-to-shoulder, elbow and wrist balls): the colliders of
/// `rov_agent::world::link_physics`.
pub const LINK_RADIUS_M: f64 = 0.065;
pub const JOINT_RADIUS_M: f64 = 0.09;
/// The jaws' full opening (m): open, they reach half of it either side of the tool point, inside
/// the tool link's end sphere (`rov_agent::sim::gripper::JAW_MAX_OPENING_M`).
pub const JAW_OPENING_M: f64 = 0.12;

/// Which part of the arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Part {
    /// The tool link with the gripper: from the last joint to the tool point.
    Tool,
    /// Arm link `i` (1-based, 1 = the turret, 5 = the wrist), moved by joints 1..=i.
    Link(usize),
}

impl std::fmt::Display for Part {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Part::Tool => write!(f, "the gripper"),
            Part::Link(i) => write!(f, "arm link {i}"),
        }
    }
}

/// The panel as a box: its centre pose and its size along its own axes (thickness, width,
/// height), world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PanelBox {
    pub pose: Isometry3<f64>,
    pub size: [f64; 3],
}

impl PanelBox {
    pub fn new(pose: &Pose, size: [f64; 3]) -> Self {
        Self {
            pose: pose.to_isometry(),
            size,
        }
    }

    /// Signed distance of a world point from the box: positive outside, negative inside.
    pub fn signed_distance(&self, p: &Point3<f64>) -> f64 {
        let local = self.pose.inverse_transform_point(p).coords.abs();
        let q = local - Vector3::from(self.size) * 0.5;
        let outside = q.map(|v| v.max(0.0)).norm();
        let inside = q.max().min(0.0);
        outside + inside
    }

    /// Signed distance of a world point from the box and the direction in which it grows fastest
    /// (unit, world frame): away from the nearest point of the box outside it, out through the
    /// nearest face inside it.
    pub fn distance_and_normal(&self, p: &Point3<f64>) -> (f64, Vector3<f64>) {
        let local = self.pose.inverse_transform_point(p).coords;
        let half = Vector3::from(self.size) * 0.5;
        let q = local.abs() - half;
        let outward = if q.max() > 0.0 {
            let nearest = local.zip_map(&half, |v, h| v.clamp(-h, h));
            (local - nearest).normalize()
        } else {
            let axis = q.imax();
            let mut n = Vector3::zeros();
            n[axis] = if local[axis] < 0.0 { -1.0 } else { 1.0 };
            n
        };
        (self.signed_distance(p), self.pose.rotation * outward)
    }

    /// Signed distance of a capsule (segment `a`-`b`, radius `r`) from the box. The signed
    /// distance of a convex set is convex along the segment, so a golden-section search finds its
    /// minimum.
    pub fn capsule_distance(&self, a: &Point3<f64>, b: &Point3<f64>, r: f64) -> f64 {
        let at = |s: f64| self.signed_distance(&(a + (b - a) * s));
        let (mut lo, mut hi) = (0.0_f64, 1.0_f64);
        if (b - a).norm() > 1e-9 {
            const PHI: f64 = 0.618_033_988_749_895;
            let mut x1 = hi - PHI * (hi - lo);
            let mut x2 = lo + PHI * (hi - lo);
            let (mut f1, mut f2) = (at(x1), at(x2));
            // 40 steps narrow the segment by 0.618^40 ~ 4e-9.
            for _ in 0..40 {
                if f1 < f2 {
                    hi = x2;
                    x2 = x1;
                    f2 = f1;
                    x1 = hi - PHI * (hi - lo);
                    f1 = at(x1);
                } else {
                    lo = x1;
                    x1 = x2;
                    f1 = f2;
                    x2 = lo + PHI * (hi - lo);
                    f2 = at(x2);
                }
            }
        }
        let best = at(0.5 * (lo + hi)).min(at(0.0)).min(at(1.0));
        best - r
    }
}

/// The arm's collision shape: one capsule per link, in the link's own frame at home (the base
/// frame's axes): from its joint's point to the next joint's (the tool point for the last).
#[derive(Debug, Clone, PartialEq)]
pub struct ArmShape {
    /// Segment start and end (base frame at home) and radius, per link.
    links: [([f64; 3], [f64; 3], f64); N_JOINTS],
}

impl ArmShape {
    /// The shape the simulation gives `arm`: links with length [`LINK_RADIUS_M`] thick, joint
    /// housings [`JOINT_RADIUS_M`] balls, scaled with the reach; the tool link at least half the
    /// jaws' opening.
    pub fn of(arm: &ArmModel) -> Self {
        let scale = arm.reach() / 1.6;
        let links = std::array::from_fn(|i| {
            let a = arm.joints[i].point;
            let b = if i + 1 < N_JOINTS {
                arm.joints[i + 1].point
            } else {
                arm.tool_home
            };
            let len = (Vector3::from(b) - Vector3::from(a)).norm();
            let mut r = if len < 1e-9 {
                JOINT_RADIUS_M * scale
            } else {
                LINK_RADIUS_M * scale
            };
            if i + 1 == N_JOINTS {
                r = r.max(0.5 * JAW_OPENING_M * scale);
            }
            (a, b, r)
        });
        Self { links }
    }

    /// Radius of the tool link's capsule (m), whose end sphere holds the open jaws.
    pub fn tool_radius(&self) -> f64 {
        self.links[N_JOINTS - 1].2
    }

    /// Radius of each link's capsule (m), turret first, tool last.
    pub fn radii(&self) -> [f64; N_JOINTS] {
        self.links.map(|l| l.2)
    }

    /// The smallest clearance of any part in configuration `q` with the base at `base` (world),
    /// and which part it is.
    pub fn clearance(
        &self,
        arm: &ArmModel,
        q: &Joints,
        base: &Isometry3<f64>,
        panel: &PanelBox,
    ) -> (f64, Part) {
        let poses = arm.link_poses(q);
        let mut worst = (f64::INFINITY, Part::Tool);
        for (i, (a, b, r)) in self.links.iter().enumerate() {
            let frame = base * poses[i];
            let pa = frame * Point3::from(*a);
            let pb = frame * Point3::from(*b);
            let d = panel.capsule_distance(&pa, &pb, *r);
            if d < worst.0 {
                worst = (
                    d,
                    if i + 1 == N_JOINTS {
                        Part::Tool
                    } else {
                        Part::Link(i + 1)
                    },
                );
            }
        }
        worst
    }
}

/// How close the path came to the panel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Clearance {
    /// The smallest clearance over the path (m), at least [`CLEARANCE_MARGIN_M`].
    pub min_m: f64,
    /// Where: the sample, and the part.
    pub sample: usize,
    pub part: Part,
}

/// A path that runs into the panel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Conflict {
    pub sample: usize,
    pub time_s: f64,
    pub part: Part,
    /// How far the part reaches past the clearance it must keep (m, > 0).
    pub penetration_m: f64,
    /// The clearance it must keep (m): [`CLEARANCE_MARGIN_M`], or less when the arm already
    /// stood closer at the start (see [`path_clearance`]).
    pub kept_m: f64,
}

impl std::error::Error for Conflict {}

impl std::fmt::Display for Conflict {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let mm = |m: f64| 1e3 * m;
        // Where the part gets to: its distance from the panel's box (negative inside it).
        let at = self.kept_m - self.penetration_m;
        let how = if at < 0.0 {
            format!("{:.0} mm into", mm(-at))
        } else {
            format!("within {:.0} mm of", mm(at))
        };
        write!(
            f,
            "{} would come {how} the panel at {:.2} s into the skill (sample {}), {:.0} mm inside \
             the {:.0} mm clearance it must keep",
            self.part,
            self.time_s,
            self.sample,
            mm(self.penetration_m),
            mm(self.kept_m)
        )
    }
}

/// How much closer than where it starts a path may bring a part that already stands within
/// [`CLEARANCE_MARGIN_M`] of the panel (m). An arm left touching the panel (by teleoperation)
/// presses on it while the skill's motion starts: the simulation's contact stops it at the face,
/// the check's arm follows the path through it (measured: 21 mm deep in the console's end-to-end
/// test, where the skill then grips the valve). Up to half of a 10 cm panel is a press, not a
/// passage.
pub const START_SLACK_M: f64 = 0.05;

/// Checks `path` (tool poses in the base frame over time) with the arm base at `base` (world)
/// against `panel`. The arm starts in `start` (the joints it stands in when the motion starts) and
/// follows the path by damped least squares warm-started from the previous sample; a sample the
/// arm cannot reach exactly is measured where the arm gets closest (as the arm servo does). A part
/// closer than [`CLEARANCE_MARGIN_M`] at the first sample lowers the clearance kept to that
/// distance less [`START_SLACK_M`]. Samples within [`GOAL_ZONE_M`] of the path's last one (the goal)
/// need only keep out of the box.
pub fn path_clearance(
    path: &Trajectory,
    base: &Pose,
    arm: &ArmModel,
    start: &Joints,
    panel: &PanelBox,
) -> Result<Clearance, Conflict> {
    let shape = ArmShape::of(arm);
    let base = base.to_isometry();
    let mut q = *start;
    let mut best = Clearance {
        min_m: f64::INFINITY,
        sample: 0,
        part: Part::Tool,
    };
    let follow = IkOptions {
        restarts: false,
        ..IkOptions::default()
    };
    let mut keep: Option<f64> = None;
    let goal = path.position.last().copied().unwrap_or([f64::NAN; 3]);
    for (i, (position, orientation)) in path.position.iter().zip(&path.orientation).enumerate() {
        let target = Pose::new(*position, *orientation);
        // The first sample may need the restarts (the motion starts wherever the arm is).
        let opts = if i == 0 { IkOptions::default() } else { follow };
        q = match solve_ik(arm, &target, &q, &opts) {
            Ok(s) => s.joints,
            Err(IkError::Unreachable { best, .. }) => best,
            Err(IkError::InvalidTarget) => q,
        };
        let (d, part) = shape.clearance(arm, &q, &base, panel);
        // An arm that already stands within the margin when the motion starts (left there by
        // teleoperation) may leave from there, but not come closer.
        let mut kept = *keep.get_or_insert(CLEARANCE_MARGIN_M.min(d - START_SLACK_M));
        if crate::math::norm3(&crate::math::sub3(position, &goal)) < GOAL_ZONE_M {
            kept = kept.min(0.0);
        }
        if d < kept {
            return Err(Conflict {
                sample: i,
                time_s: path.t.get(i).copied().unwrap_or(f64::NAN),
                part,
                penetration_m: kept - d,
                kept_m: kept,
            });
        }
        if d < best.min_m {
            best = Clearance {
                min_m: d,
                sample: i,
                part,
            };
        }
    }
    Ok(best)
}

/// [`path_clearance`] against every panel of `scene`: the first conflict with any of them, else
/// the least clearance over all.
pub fn site_clearance(
    path: &Trajectory,
    base: &Pose,
    arm: &ArmModel,
    start: &Joints,
    scene: &Scene,
) -> Result<Clearance, Conflict> {
    let mut least: Option<Clearance> = None;
    for p in &scene.panels {
        let c = path_clearance(path, base, arm, start, &PanelBox::new(&p.pose, p.size_m))?;
        if least.is_none_or(|l| c.min_m < l.min_m) {
            least = Some(c);
        }
    }
    Ok(least.unwrap_or(Clearance {
        min_m: f64::INFINITY,
        sample: 0,
        part: Part::Tool,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    /// A panel 0.1 m thick, its face at x = 1.3 in the base frame (base at the world origin).
    fn panel() -> PanelBox {
        PanelBox::new(
            &Pose::new([1.35, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]),
            [0.1, 2.0, 1.6],
        )
    }

    /// A straight path of the tool, pointing along +x, from `a` to `b` in `n` samples 0.1 s apart.
    fn straight(a: [f64; 3], b: [f64; 3], n: usize) -> Trajectory {
        let t: Vec<f64> = (0..n).map(|i| 0.1 * i as f64).collect();
        let position = (0..n)
            .map(|i| {
                let s = i as f64 / (n - 1) as f64;
                std::array::from_fn(|k| a[k] + s * (b[k] - a[k]))
            })
            .collect();
        Trajectory {
            t,
            position,
            orientation: vec![[1.0, 0.0, 0.0, 0.0]; n],
        }
    }

    fn start_for(arm: &ArmModel, path: &Trajectory) -> Joints {
        let first = Pose::new(path.position[0], path.orientation[0]);
        solve_ik(arm, &first, &arm.ready, &IkOptions::default())
            .map(|s| s.joints)
            .unwrap_or(arm.ready)
    }

    #[test]
    fn distances_to_a_box_match_closed_forms() {
        let p = panel();
        // In front of the face, beside its edge, inside.
        assert!((p.signed_distance(&Point3::new(1.0, 0.3, 0.1)) - 0.3).abs() < 1e-12);
        let corner = p.signed_distance(&Point3::new(1.0, 1.3, 0.0));
        assert!((corner - (0.3f64.hypot(0.3))).abs() < 1e-12);
        assert!((p.signed_distance(&Point3::new(1.33, 0.0, 0.0)) + 0.03).abs() < 1e-12);
        // A capsule slanting towards the face: its nearer end decides; one crossing it is inside
        // by its radius at least.
        let d = p.capsule_distance(
            &Point3::new(0.5, 0.0, 0.0),
            &Point3::new(1.1, 0.4, 0.0),
            0.05,
        );
        assert!((d - 0.15).abs() < 1e-9, "{d}");
        let d = p.capsule_distance(
            &Point3::new(1.2, 0.0, 0.0),
            &Point3::new(1.5, 0.0, 0.0),
            0.05,
        );
        assert!(d <= -0.05 - 0.05 + 1e-9, "{d}");
        // A turned box: 45 deg about z, its corner 0.707 of a unit half-diagonal from the centre.
        let turned = PanelBox {
            pose: Isometry3::from_parts(
                Translation3::new(0.0, 0.0, 0.0),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 45f64.to_radians()),
            ),
            size: [1.0, 1.0, 1.0],
        };
        let d = turned.signed_distance(&Point3::new(1.0, 0.0, 0.0));
        assert!((d - (1.0 - 0.5 * 2f64.sqrt())).abs() < 1e-12, "{d}");
    }

    #[test]
    fn a_path_parallel_to_the_face_keeps_its_distance() {
        let arm = ArmModel::work_class();
        // The tool point 0.2 m off the face, the tool pointing at it, moving 0.6 m across: the
        // gripper's sphere (0.065) ends 0.135 m off the face at every sample, and no link comes
        // nearer than the tool.
        let path = straight([1.1, -0.3, 0.1], [1.1, 0.3, 0.1], 31);
        let start = start_for(&arm, &path);
        let c = path_clearance(&path, &Pose::IDENTITY, &arm, &start, &panel()).unwrap();
        assert!((c.min_m - 0.135).abs() < 2e-3, "{c:?}");
        assert_eq!(c.part, Part::Tool);
        assert!((ArmShape::of(&arm).radii()[5] - 0.065).abs() < 1e-12);
    }

    #[test]
    fn near_its_goal_a_path_need_only_keep_out_of_the_box() {
        let arm = ArmModel::work_class();
        // Straight at the face, ending with the gripper's sphere 5 mm off it (tool point at
        // x = 1.23): inside the 1 cm margin, but only within 5 cm of the goal.
        let path = straight([0.9, 0.0, 0.1], [1.23, 0.0, 0.1], 34);
        let start = start_for(&arm, &path);
        let c = path_clearance(&path, &Pose::IDENTITY, &arm, &start, &panel()).unwrap();
        assert!((c.min_m - 0.005).abs() < 2e-3, "{c:?}");
        // 1 cm further the sphere is 5 mm into the box: a conflict, with no margin asked.
        let path = straight([0.9, 0.0, 0.1], [1.24, 0.0, 0.1], 35);
        let e = path_clearance(&path, &Pose::IDENTITY, &arm, &start, &panel()).unwrap_err();
        assert_eq!(e.kept_m, 0.0, "{e:?}");
        assert!((e.penetration_m - 0.005).abs() < 2e-3, "{e:?}");
        assert!(e.to_string().contains("5 mm into the panel"), "{e}");
    }

    #[test]
    fn a_path_that_crosses_the_face_conflicts_at_the_right_sample() {
        let arm = ArmModel::work_class();
        // From 0.4 m off the face straight into it, 1 cm per sample: the gripper's sphere is within
        // the 1 cm margin once the tool point is nearer than 0.075 m, i.e. x > 1.225: sample 33
        // (x = 0.9 + 0.01 i).
        let path = straight([0.9, 0.0, 0.1], [1.3, 0.0, 0.1], 41);
        let start = start_for(&arm, &path);
        let e = path_clearance(&path, &Pose::IDENTITY, &arm, &start, &panel()).unwrap_err();
        assert_eq!(e.sample, 33, "{e}");
        assert_eq!(e.part, Part::Tool);
        assert!((e.time_s - 3.3).abs() < 1e-9);
        assert!((e.penetration_m - 0.005).abs() < 2e-3, "{e:?}");
        let text = e.to_string();
        assert!(
            text.contains("the gripper") && text.contains("3.30 s"),
            "{text}"
        );
        // The same path with the base 0.5 m back: clear, 0.1 m less the sphere at the end.
        let back = Pose::new([-0.5, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]);
        let c = path_clearance(&path, &back, &arm, &start, &panel()).unwrap();
        assert!((c.min_m - (0.5 - 0.065)).abs() < 2e-3, "{c:?}");
        assert_eq!(c.sample, 40);
    }

    #[test]
    fn a_link_that_sweeps_into_the_panel_is_named() {
        let arm = ArmModel::work_class();
        // The tool well clear in front of the base, the panel lying just above the arm (a ceiling
        // 0.1 m above the base, in NED: z = -0.1 - 0.05): the elbow rises into it first.
        let ceiling = PanelBox::new(
            &Pose::new([0.6, 0.0, -0.25], [1.0, 0.0, 0.0, 0.0]),
            [1.2, 2.0, 0.1],
        );
        // Starting there, the arm may stay (it stood there already) but not go deeper: raising
        // the tool 0.3 m pushes the elbow further into the ceiling.
        let path = straight([0.9, 0.0, 0.4], [0.9, 0.0, 0.1], 31);
        let start = start_for(&arm, &path);
        let e = path_clearance(&path, &Pose::IDENTITY, &arm, &start, &ceiling).unwrap_err();
        assert!(e.sample > 0, "{e}");
        assert!(matches!(e.part, Part::Link(_)), "{e}");
        assert!(e.kept_m < 0.0, "it started inside: {e:?}");
        let stay = straight([0.9, 0.0, 0.4], [0.9, 0.0, 0.4], 3);
        assert!(path_clearance(&stay, &Pose::IDENTITY, &arm, &start, &ceiling).is_ok());
    }

    #[test]
    fn an_arm_that_starts_at_the_face_may_leave_it_but_not_press_into_it() {
        let arm = ArmModel::work_class();
        // The gripper's sphere touching the face (tool point 0.065 m off it, x = 1.235), then
        // backing off 0.3 m: allowed. Pressing on 8 cm into it: not.
        let leave = straight([1.235, 0.0, 0.1], [0.935, 0.0, 0.1], 31);
        let start = start_for(&arm, &leave);
        let c = path_clearance(&leave, &Pose::IDENTITY, &arm, &start, &panel()).unwrap();
        assert!(c.min_m.abs() < 2e-3 && c.sample == 0, "{c:?}");
        let press = straight([1.235, 0.0, 0.1], [1.315, 0.0, 0.1], 41);
        let e = path_clearance(&press, &Pose::IDENTITY, &arm, &start, &panel()).unwrap_err();
        assert!((e.kept_m + START_SLACK_M).abs() < 2e-3, "{e:?}");
        assert!(e.to_string().contains("into the panel"), "{e}");
    }
}
