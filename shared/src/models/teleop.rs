//! The heteromorphic master-slave mapping of the seed (section 3.2): a small six-degree-of-freedom
//! master (CLAF_mini, workspace 0.2 x 0.2 x 0.13 m) drives a vehicle and a 1.6 m arm of a different
//! shape and size.
//!
//! - Vehicle (eq. 1): velocity mapping, `v = k_rov (p_now - p_init)`, where `p_init` is the master
//!   position when the operator engaged the vehicle mode (the joystick's neutral point). A dead band
//!   around it keeps hand tremor from making the vehicle creep.
//! - Arm (eq. 2): incremental position mapping, `p_cmd = p_arm + k_arm (p_master_now - p_master_init)`,
//!   where `p_master_init` is the master position at the start of the current control cycle, so each
//!   cycle adds the scaled master increment. `p_arm` is the arm target of the previous cycle (not the
//!   measured tool position: that would drop whatever the arm has not yet tracked in every cycle and
//!   make the gain depend on speed).
//! - Orientation 1:1: the master's rotation increment of the cycle is applied unchanged to the arm
//!   target (arm mode) or its yaw to the vehicle heading (vehicle mode).
//!
//! The master position is clamped into its workspace box before any of this. Everything is in the
//! manipulator base frame for the arm, and the vehicle body frame for the vehicle.

use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::pose::Pose;

/// What the master currently drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TeleopTarget {
    Arm,
    Vehicle,
}

/// One sample of the master device: its handle pose in the master's own frame (origin at the centre
/// of its workspace, axes aligned with the vehicle body frame so "push forward" means forward).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MasterSample {
    pub position: [f64; 3],
    /// Unit quaternion, scalar first.
    pub orientation: [f64; 4],
    pub target: TeleopTarget,
    /// The operator's clutch/deadman: when false the master moves freely and nothing is commanded.
    pub engaged: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TeleopConfig {
    /// Full extent of the master workspace (m): the seed's CLAF_mini, 0.2 x 0.2 x 0.13.
    pub workspace: [f64; 3],
    /// Vehicle velocity per metre of master displacement (1/s), eq. 1.
    pub k_rov: f64,
    /// Arm displacement per metre of master displacement, eq. 2.
    pub k_arm: f64,
    /// Radius of the dead band around the vehicle-mode neutral point (m).
    pub dead_band: f64,
    /// Largest vehicle speed the mapping commands (m/s).
    pub max_vehicle_speed: f64,
}

impl Default for TeleopConfig {
    fn default() -> Self {
        // k_arm = 4 maps the master's 0.2 m across to 0.8 m of arm travel, about half the arm's
        // workspace, in one stroke; k_rov = 5 gives 0.5 m/s at full master deflection (0.1 m).
        Self {
            workspace: [0.2, 0.2, 0.13],
            k_rov: 5.0,
            k_arm: 4.0,
            dead_band: 0.005,
            max_vehicle_speed: 0.5,
        }
    }
}

impl TeleopConfig {
    /// The master position clamped into its workspace box (centred on the origin).
    pub fn clamp_master(&self, p: [f64; 3]) -> Vector3<f64> {
        Vector3::from_fn(|i, _| {
            let h = 0.5 * self.workspace[i];
            if p[i].is_finite() {
                p[i].clamp(-h, h)
            } else {
                0.0
            }
        })
    }
}

/// Output of one cycle of the mapping.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TeleopOutput {
    /// Nothing commanded (clutch released or first sample after a change of target).
    Idle,
    /// New arm tool target in the base frame.
    Arm(Pose),
    /// Vehicle velocity in the body frame (m/s) and heading change to apply (rad).
    Vehicle {
        velocity: [f64; 3],
        heading_change: f64,
    },
}

/// The mapping's state across control cycles.
#[derive(Debug, Clone, Default)]
pub struct Teleop {
    config: TeleopConfig,
    /// Master sample of the previous cycle (eq. 2's `p_master_init`), when engaged on the arm.
    last: Option<(Vector3<f64>, UnitQuaternion<f64>, TeleopTarget)>,
    /// Master position and orientation when the vehicle mode was engaged (eq. 1's `p_init`).
    neutral: Option<(Vector3<f64>, UnitQuaternion<f64>)>,
}

fn quat(q: [f64; 4]) -> UnitQuaternion<f64> {
    Pose::new([0.0; 3], q).rotation()
}

impl Teleop {
    pub fn new(config: TeleopConfig) -> Self {
        Self {
            config,
            last: None,
            neutral: None,
        }
    }

    pub fn config(&self) -> &TeleopConfig {
        &self.config
    }

    /// Forgets the reference samples (e.g. when another command takes over).
    pub fn reset(&mut self) {
        self.last = None;
        self.neutral = None;
    }

    /// One control cycle. `arm_target` is the arm's current tool target in the base frame (eq. 2's
    /// `p_arm`).
    pub fn step(&mut self, sample: &MasterSample, arm_target: &Pose) -> TeleopOutput {
        let ok = sample
            .orientation
            .iter()
            .chain(sample.position.iter())
            .all(|v| v.is_finite());
        if !sample.engaged || !ok {
            self.reset();
            return TeleopOutput::Idle;
        }
        let p = self.config.clamp_master(sample.position);
        let q = quat(sample.orientation);
        match sample.target {
            TeleopTarget::Arm => {
                self.neutral = None;
                let out = match self.last {
                    Some((p0, q0, TeleopTarget::Arm)) => {
                        let dp = (p - p0) * self.config.k_arm;
                        let dq = q * q0.inverse();
                        let next = Pose::from_isometry(&nalgebra::Isometry3::from_parts(
                            nalgebra::Translation3::from(arm_target.translation() + dp),
                            dq * arm_target.rotation(),
                        ));
                        TeleopOutput::Arm(next)
                    }
                    _ => TeleopOutput::Idle,
                };
                self.last = Some((p, q, TeleopTarget::Arm));
                out
            }
            TeleopTarget::Vehicle => {
                self.last = None;
                let (p0, q0) = *self.neutral.get_or_insert((p, q));
                let d = p - p0;
                let n = d.norm();
                // Dead band with a continuous ramp: the command starts from zero at its edge.
                let eff = if n <= self.config.dead_band {
                    Vector3::zeros()
                } else {
                    d * ((n - self.config.dead_band) / n)
                };
                let mut v = eff * self.config.k_rov;
                let speed = v.norm();
                if speed > self.config.max_vehicle_speed {
                    v *= self.config.max_vehicle_speed / speed;
                }
                let (_, _, yaw_now) = q.euler_angles();
                let (_, _, yaw0) = q0.euler_angles();
                let heading_change = wrap_angle(yaw_now - yaw0);
                TeleopOutput::Vehicle {
                    velocity: [v.x, v.y, v.z],
                    heading_change,
                }
            }
        }
    }
}

/// Wraps an angle into (-pi, pi].
pub fn wrap_angle(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let mut r = a.rem_euclid(two_pi);
    if r > std::f64::consts::PI {
        r -= two_pi;
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(p: [f64; 3], target: TeleopTarget) -> MasterSample {
        MasterSample {
            position: p,
            orientation: [1.0, 0.0, 0.0, 0.0],
            target,
            engaged: true,
        }
    }

    #[test]
    fn arm_moves_by_k_arm_times_the_master_increment() {
        let mut t = Teleop::new(TeleopConfig::default());
        let start = Pose::new([1.0, 0.2, 0.1], [1.0, 0.0, 0.0, 0.0]);
        assert_eq!(
            t.step(&sample([0.0; 3], TeleopTarget::Arm), &start),
            TeleopOutput::Idle
        );
        let TeleopOutput::Arm(p) = t.step(&sample([0.01, -0.02, 0.005], TeleopTarget::Arm), &start)
        else {
            panic!("expected an arm target")
        };
        let k = TeleopConfig::default().k_arm;
        for (i, d) in [0.01, -0.02, 0.005].iter().enumerate() {
            assert!((p.position[i] - (start.position[i] + k * d)).abs() < 1e-12);
        }
    }

    #[test]
    fn master_is_clamped_to_its_workspace() {
        let c = TeleopConfig::default();
        let p = c.clamp_master([0.5, -0.5, 0.5]);
        assert_eq!(p, Vector3::new(0.1, -0.1, 0.065));
        // Increments beyond the edge do nothing.
        let mut t = Teleop::new(c);
        let start = Pose::IDENTITY;
        t.step(&sample([0.1, 0.0, 0.0], TeleopTarget::Arm), &start);
        assert_eq!(
            t.step(&sample([0.3, 0.0, 0.0], TeleopTarget::Arm), &start),
            TeleopOutput::Arm(start)
        );
    }

    #[test]
    fn orientation_maps_one_to_one() {
        let mut t = Teleop::new(TeleopConfig::default());
        let start = Pose::new([1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]);
        t.step(&sample([0.0; 3], TeleopTarget::Arm), &start);
        let r = UnitQuaternion::from_euler_angles(0.1, -0.2, 0.3);
        let mut s = sample([0.0; 3], TeleopTarget::Arm);
        s.orientation = [r.w, r.i, r.j, r.k];
        let TeleopOutput::Arm(p) = t.step(&s, &start) else {
            panic!()
        };
        assert!(p.rotation().angle_to(&r) < 1e-12);
    }

    #[test]
    fn vehicle_velocity_has_a_dead_band_and_a_gain() {
        let c = TeleopConfig::default();
        let mut t = Teleop::new(c);
        let start = Pose::IDENTITY;
        let TeleopOutput::Vehicle { velocity, .. } =
            t.step(&sample([0.0; 3], TeleopTarget::Vehicle), &start)
        else {
            panic!()
        };
        assert_eq!(velocity, [0.0; 3]);
        let TeleopOutput::Vehicle { velocity, .. } =
            t.step(&sample([0.004, 0.0, 0.0], TeleopTarget::Vehicle), &start)
        else {
            panic!()
        };
        assert_eq!(velocity, [0.0; 3], "inside the dead band");
        let TeleopOutput::Vehicle { velocity, .. } =
            t.step(&sample([0.05, 0.0, 0.0], TeleopTarget::Vehicle), &start)
        else {
            panic!()
        };
        assert!((velocity[0] - c.k_rov * (0.05 - c.dead_band)).abs() < 1e-12);
        // Released clutch: idle, and the neutral point is taken again on re-engagement.
        let mut off = sample([0.05, 0.0, 0.0], TeleopTarget::Vehicle);
        off.engaged = false;
        assert_eq!(t.step(&off, &start), TeleopOutput::Idle);
        let TeleopOutput::Vehicle { velocity, .. } =
            t.step(&sample([0.05, 0.0, 0.0], TeleopTarget::Vehicle), &start)
        else {
            panic!()
        };
        assert_eq!(velocity, [0.0; 3]);
    }

    #[test]
    fn wrap_angle_stays_in_range() {
        assert!((wrap_angle(3.5) - (3.5 - std::f64::consts::TAU)).abs() < 1e-12);
        assert!((wrap_angle(-0.2) + 0.2).abs() < 1e-12);
    }
}
