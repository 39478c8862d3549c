//! Kinematics of the six-revolute-joint manipulator (the gripper is the seventh function and has no
//! effect on the tool pose): forward kinematics by product of exponentials, the geometric Jacobian,
//! and damped-least-squares inverse kinematics with joint limits that says when a target cannot be
//! reached.
//!
//! Frames. Everything here is in the *manipulator base frame*: origin on the azimuth (joint 1) axis at
//! the mount, axes parallel to the vehicle body frame (x forward, y starboard, z down). In the home
//! configuration (all joints zero) the arm is stretched straight forward along +x, and the tool frame
//! is parallel to the base frame: tool x is the approach direction, the jaws close along tool y.

use nalgebra::{Isometry3, Matrix6, Translation3, Unit, UnitQuaternion, Vector3, Vector6};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::pose::Pose;

/// Number of revolute joints.
pub const N_JOINTS: usize = 6;

/// Joint angles, radians.
pub type Joints = [f64; N_JOINTS];

/// One revolute joint in the home configuration: its axis and a point on it (base frame), and its
/// limits.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct JointSpec {
    pub axis: [f64; 3],
    pub point: [f64; 3],
    pub min: f64,
    pub max: f64,
}

/// The arm's geometry. Link lengths of the default arm (metres, reach 1.6 m as in the seed's Table 1):
/// shoulder offset 0.15, upper arm 0.70, forearm 0.55, wrist to tool centre point 0.20.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ArmModel {
    pub joints: [JointSpec; N_JOINTS],
    /// Tool centre point position in the home configuration (base frame); its orientation at home
    /// is the identity.
    pub tool_home: [f64; 3],
    /// A folded configuration in front of the vehicle, away from singularities: start pose and
    /// first IK seed.
    pub ready: Joints,
}

/// Link lengths of the default (1.6 m) arm: shoulder offset, upper arm, forearm, wrist-to-tool.
const DEFAULT_LINKS: [f64; 4] = [0.15, 0.70, 0.55, 0.20];
const DEFAULT_REACH: f64 = 1.6;
/// Upper limit of the elbow (rad): bent at least this far (3 degrees), never straight or mirrored.
pub const ELBOW_MAX: f64 = -0.05;

impl ArmModel {
    /// The seed's seven-function manipulator, 1.6 m reach.
    pub fn work_class() -> Self {
        Self::with_reach(DEFAULT_REACH)
    }

    /// The same kinematic layout scaled so that the distance from the azimuth axis to the tool
    /// centre point at full extension is `reach` metres.
    pub fn with_reach(reach: f64) -> Self {
        let s = reach / DEFAULT_REACH;
        let [l0, l1, l2, l3] = DEFAULT_LINKS.map(|l| l * s);
        let x = [0.0, l0, l0 + l1, l0 + l1, l0 + l1 + l2, l0 + l1 + l2];
        let axes = [
            [0.0, 0.0, 1.0],
            [0.0, 1.0, 0.0],
            [0.0, 1.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [1.0, 0.0, 0.0],
        ];
        // Limits in the range of hydraulic work-class arms (azimuth +-100 deg, shoulder and elbow
        // pitch, continuous-ish wrist roll limited to keep hoses untwisted). The elbow bends one way
        // only and stops 3 degrees short of straight (ELBOW_MAX): an arm that may pass through the
        // stretched singularity lands on the mirrored elbow branch, from which no continuous IK
        // path leads back to targets in front of it (a skill after teleoperation at the reach limit
        // ran the jaws 849 mm away). The reach given up is 0.8 mm.
        let limits = [
            (-1.75, 1.75),
            (-1.4, 1.6),
            (-2.6, ELBOW_MAX),
            (-2.8, 2.8),
            (-1.9, 1.9),
            (-3.0, 3.0),
        ];
        let joints = std::array::from_fn(|i| JointSpec {
            axis: axes[i],
            point: [x[i], 0.0, 0.0],
            min: limits[i].0,
            max: limits[i].1,
        });
        Self {
            joints,
            tool_home: [l0 + l1 + l2 + l3, 0.0, 0.0],
            ready: [0.0, -0.35, -1.2, 0.0, 1.55, 0.0],
        }
    }

    /// Distance from the shoulder (joint 2 axis) to the tool centre point at full extension.
    pub fn reach(&self) -> f64 {
        self.tool_home[0] - self.joints[0].point[0]
    }

    pub fn clamp(&self, q: &Joints) -> Joints {
        std::array::from_fn(|i| q[i].clamp(self.joints[i].min, self.joints[i].max))
    }

    pub fn within_limits(&self, q: &Joints) -> bool {
        q.iter()
            .zip(&self.joints)
            .all(|(v, j)| *v >= j.min - 1e-9 && *v <= j.max + 1e-9)
    }

    /// The transform of each joint's screw motion, `exp([S_i] q_i)`.
    fn joint_motion(&self, i: usize, angle: f64) -> Isometry3<f64> {
        let j = &self.joints[i];
        let axis = Unit::new_normalize(Vector3::from(j.axis));
        let r = UnitQuaternion::from_axis_angle(&axis, angle);
        let p = Vector3::from(j.point);
        Isometry3::from_parts(Translation3::from(p - r * p), r)
    }

    /// Forward kinematics: the tool pose in the base frame.
    pub fn forward(&self, q: &Joints) -> Isometry3<f64> {
        let mut t = Isometry3::identity();
        for (i, angle) in q.iter().enumerate() {
            t *= self.joint_motion(i, *angle);
        }
        t * Isometry3::translation(self.tool_home[0], self.tool_home[1], self.tool_home[2])
    }

    /// Pose of every link in the base frame (link i is moved by joints 1..=i), plus the tool: used to
    /// place bodies and to check a physics model against this one.
    pub fn link_poses(&self, q: &Joints) -> [Isometry3<f64>; N_JOINTS] {
        let mut t = Isometry3::identity();
        std::array::from_fn(|i| {
            t *= self.joint_motion(i, q[i]);
            t
        })
    }

    /// Geometric Jacobian in the base frame: rows 0..3 the tool-centre-point linear velocity, rows
    /// 3..6 the angular velocity, per unit joint rate.
    pub fn jacobian(&self, q: &Joints) -> Matrix6<f64> {
        let tool = self.forward(q).translation.vector;
        let mut jac = Matrix6::zeros();
        let mut t = Isometry3::identity();
        #[allow(clippy::needless_range_loop)] // i indexes both the joint specs and the angles
        for i in 0..N_JOINTS {
            let j = &self.joints[i];
            let axis = t.rotation * Vector3::from(j.axis).normalize();
            let point = t
                .transform_point(&nalgebra::Point3::from(Vector3::from(j.point)))
                .coords;
            let lin = axis.cross(&(tool - point));
            jac.fixed_view_mut::<3, 1>(0, i).copy_from(&lin);
            jac.fixed_view_mut::<3, 1>(3, i).copy_from(&axis);
            t *= self.joint_motion(i, q[i]);
        }
        jac
    }
}

/// Settings of the inverse kinematics.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct IkOptions {
    /// Converged when the tool centre point is within this distance of the target (m).
    pub position_tolerance: f64,
    /// ... and the orientation within this angle (rad).
    pub orientation_tolerance: f64,
    /// Iterations per start configuration.
    pub max_iterations: usize,
    /// Damping of the least-squares step (m); grows with the error to stay calm far from the target.
    pub damping: f64,
    /// Largest joint change per iteration (rad), so one step never jumps across the workspace.
    pub max_step: f64,
    /// Weight of an orientation error (m per rad) against a position error.
    pub orientation_weight: f64,
    /// Try further start configurations when the first one does not converge.
    pub restarts: bool,
}

impl Default for IkOptions {
    fn default() -> Self {
        Self {
            position_tolerance: 1e-3,
            orientation_tolerance: 2e-3,
            max_iterations: 150,
            damping: 0.02,
            max_step: 0.25,
            orientation_weight: 0.3,
            restarts: true,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct IkSolution {
    pub joints: Joints,
    pub position_error: f64,
    pub orientation_error: f64,
    pub iterations: usize,
}

#[derive(Debug, Clone, Error, PartialEq)]
pub enum IkError {
    #[error("target pose is not finite or has a zero quaternion")]
    InvalidTarget,
    /// No configuration within the joint limits reaches the target. `best` is the closest
    /// configuration found, for callers that want to move as close as they can.
    #[error("target is unreachable: closest configuration misses by {position_error:.4} m and {orientation_error:.4} rad")]
    Unreachable {
        position_error: f64,
        orientation_error: f64,
        best: Joints,
    },
}

/// Pose error of a tool pose against a target, in the base frame: [position; rotation vector].
fn pose_error(current: &Isometry3<f64>, target: &Isometry3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let dp = target.translation.vector - current.translation.vector;
    // Rotation taking the current orientation to the target, as a rotation vector in the base
    // frame; `scaled_axis` is safe for antipodal quaternions.
    let dr = (target.rotation * current.rotation.inverse()).scaled_axis();
    (dp, dr)
}

/// Damped least squares from one start configuration. Joint limits are enforced by clamping after
/// every step (the projected-gradient form of DLS). Returns the best iterate, not the last: against
/// a joint limit the clamped steps can wander away from the target, and a caller that moves to the
/// result each tick must never be taken further from the target than its own start.
fn dls_from(
    model: &ArmModel,
    target: &Isometry3<f64>,
    start: &Joints,
    opts: &IkOptions,
) -> IkSolution {
    let mut q = model.clamp(start);
    let w = opts.orientation_weight;
    let mut iterations = 0;
    let mut best: Option<IkSolution> = None;
    loop {
        let (dp, dr) = pose_error(&model.forward(&q), target);
        let (pe, re) = (dp.norm(), dr.norm());
        let here = IkSolution {
            joints: q,
            position_error: pe,
            orientation_error: re,
            iterations,
        };
        if best
            .as_ref()
            .is_none_or(|b| pe + w * re < b.position_error + w * b.orientation_error)
        {
            best = Some(here);
        }
        if (pe <= opts.position_tolerance && re <= opts.orientation_tolerance)
            || iterations >= opts.max_iterations
        {
            return best.unwrap_or(here);
        }
        iterations += 1;
        let mut jac = model.jacobian(&q);
        for c in 0..N_JOINTS {
            for r in 3..6 {
                jac[(r, c)] *= w;
            }
        }
        let e = Vector6::new(dp.x, dp.y, dp.z, w * dr.x, w * dr.y, w * dr.z);
        let lambda = opts.damping * (1.0 + 10.0 * e.norm()).min(20.0);
        let a = jac * jac.transpose() + Matrix6::identity() * (lambda * lambda);
        let Some(chol) = a.cholesky() else {
            return best.unwrap_or(here);
        };
        let mut dq = jac.transpose() * chol.solve(&e);
        let largest = dq.amax();
        if largest > opts.max_step {
            dq *= opts.max_step / largest;
        }
        let next: Joints = std::array::from_fn(|i| q[i] + dq[i]);
        q = model.clamp(&next);
    }
}

/// Inverse kinematics: joint angles that put the tool at `target` (base frame), within the limits.
/// Starts from `seed` (the current joints, so successive solutions are continuous), then, if that
/// does not converge and `opts.restarts` is set, from a fixed list of configurations. Deterministic.
pub fn solve_ik(
    model: &ArmModel,
    target: &Pose,
    seed: &Joints,
    opts: &IkOptions,
) -> Result<IkSolution, IkError> {
    if !target.is_valid() {
        return Err(IkError::InvalidTarget);
    }
    let goal = target.to_isometry();
    let converged = |s: &IkSolution| {
        s.position_error <= opts.position_tolerance
            && s.orientation_error <= opts.orientation_tolerance
    };
    let mut best = dls_from(model, &goal, seed, opts);
    if converged(&best) {
        return Ok(best);
    }
    if opts.restarts {
        let r = model.ready;
        let starts: [Joints; 8] = [
            r,
            [0.0, -0.35, -1.2, 0.0, -1.0, 0.0],
            [0.8, -0.6, -2.0, 0.0, -1.3, -1.5],
            [-0.8, -0.6, -2.0, 0.0, -1.3, 1.5],
            [0.0, -0.8, -1.6, 0.0, 0.8, 0.0],
            [0.0, 0.3, -0.6, 0.0, 0.3, 0.0],
            [0.6, -0.4, -1.4, 0.5, 1.0, -0.5],
            [-0.6, -0.4, -1.4, -0.5, 1.0, 0.5],
        ];
        for start in starts {
            let s = dls_from(model, &goal, &start, opts);
            if converged(&s) {
                return Ok(s);
            }
            let cost =
                |s: &IkSolution| s.position_error + opts.orientation_weight * s.orientation_error;
            if cost(&s) < cost(&best) {
                best = s;
            }
        }
    }
    Err(IkError::Unreachable {
        position_error: best.position_error,
        orientation_error: best.orientation_error,
        best: best.joints,
    })
}

/// True when some configuration within the joint limits puts the tool at `pose` (base frame) within
/// the default IK tolerances.
pub fn is_reachable(model: &ArmModel, pose: &Pose) -> bool {
    solve_ik(model, pose, &model.ready, &IkOptions::default()).is_ok()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_joints(model: &ArmModel, rng: &mut ChaCha8Rng) -> Joints {
        std::array::from_fn(|i| {
            let j = &model.joints[i];
            // Stay a little inside the limits so the sample is not on a boundary.
            let m = 0.1 * (j.max - j.min);
            rng.random_range(j.min + m..j.max - m)
        })
    }

    #[test]
    fn home_pose_is_straight_forward_with_the_full_reach() {
        let m = ArmModel::work_class();
        let t = m.forward(&[0.0; 6]);
        assert!((t.translation.vector - Vector3::new(1.6, 0.0, 0.0)).norm() < 1e-12);
        assert!(t.rotation.angle() < 1e-12);
        assert!((m.reach() - 1.6).abs() < 1e-12);
        // Shoulder pitch by +90 deg about +y turns the stretched arm from +x to -z (up, in NED).
        let up = m
            .forward(&[0.0, std::f64::consts::FRAC_PI_2, 0.0, 0.0, 0.0, 0.0])
            .translation
            .vector;
        assert!((up - Vector3::new(0.15, 0.0, -1.45)).norm() < 1e-12, "{up}");
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let m = ArmModel::work_class();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..20 {
            let q = random_joints(&m, &mut rng);
            let jac = m.jacobian(&q);
            let t0 = m.forward(&q);
            let h = 1e-6;
            for i in 0..6 {
                let mut q1 = q;
                q1[i] += h;
                let t1 = m.forward(&q1);
                let v = (t1.translation.vector - t0.translation.vector) / h;
                let w = (t1.rotation * t0.rotation.inverse()).scaled_axis() / h;
                for r in 0..3 {
                    assert!((jac[(r, i)] - v[r]).abs() < 1e-5, "lin {i} {r}");
                    assert!((jac[(r + 3, i)] - w[r]).abs() < 1e-5, "ang {i} {r}");
                }
            }
        }
    }

    #[test]
    fn ik_reaches_poses_made_by_forward_kinematics_within_a_millimetre() {
        let m = ArmModel::work_class();
        let mut rng = ChaCha8Rng::seed_from_u64(12345);
        let opts = IkOptions::default();
        let mut solved = 0;
        for _ in 0..300 {
            let q = random_joints(&m, &mut rng);
            let target = Pose::from_isometry(&m.forward(&q));
            let sol = match solve_ik(&m, &target, &m.ready, &opts) {
                Ok(s) => s,
                Err(e) => {
                    eprintln!("{q:?}: {e}");
                    continue;
                }
            };
            let reached = m.forward(&sol.joints);
            let err = (reached.translation.vector - target.translation()).norm();
            assert!(err <= 1e-3, "position error {err}");
            assert!((reached.rotation * target.rotation().inverse()).angle() <= 2e-3);
            assert!(m.within_limits(&sol.joints));
            solved += 1;
        }
        assert_eq!(solved, 300);
    }

    #[test]
    fn ik_reports_unreachable_targets() {
        let m = ArmModel::work_class();
        let far = Pose::new([2.5, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]);
        match solve_ik(&m, &far, &m.ready, &IkOptions::default()) {
            Err(IkError::Unreachable { position_error, .. }) => {
                assert!(position_error > 0.5, "{position_error}")
            }
            other => panic!("expected unreachable, got {other:?}"),
        }
        assert!(!is_reachable(&m, &far));
        // Behind the vehicle: beyond the azimuth limit of +-100 deg.
        let behind = Pose::new([-0.8, 0.0, 0.3], [1.0, 0.0, 0.0, 0.0]);
        assert!(!is_reachable(&m, &behind));
        // In front at the valve distance: reachable.
        let valve = Pose::new([1.1, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]);
        assert!(is_reachable(&m, &valve));
        assert!(matches!(
            solve_ik(
                &m,
                &Pose::new([f64::NAN, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]),
                &m.ready,
                &IkOptions::default()
            ),
            Err(IkError::InvalidTarget)
        ));
    }

    #[test]
    fn scaled_arm_keeps_its_shape() {
        let m = ArmModel::with_reach(0.4);
        assert!((m.reach() - 0.4).abs() < 1e-12);
        let t = m.forward(&m.ready);
        let t_big = ArmModel::work_class().forward(&m.ready);
        assert!((t.translation.vector * 4.0 - t_big.translation.vector).norm() < 1e-12);
    }
}
