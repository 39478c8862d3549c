//! Local control laws: dynamic positioning on six degrees of freedom and the joint servo.

use nalgebra::{Isometry3, Vector3, Vector6};
use shared::models::vehicle::Hydrodynamics;

/// Six-DOF PID station keeping in the body frame, with the model's restoring forces fed forward.
///
/// Gains come from the vehicle's own mass matrix (rigid body plus added mass) so one tuning fits
/// every profile: each axis behaves like a critically damped second-order system of natural
/// frequency `omega`, with a slow integral (a sixth of the bandwidth) that takes up the current's
/// drag and the arm's load.
#[derive(Debug, Clone)]
pub struct DpController {
    kp: Vector6<f64>,
    ki: Vector6<f64>,
    kd: Vector6<f64>,
    /// Velocity-loop gain (1/s) for velocity commands.
    kv: f64,
    mass: Vector6<f64>,
    integral: Vector6<f64>,
    /// Largest wrench the integral may ask for, per axis.
    integral_limit: Vector6<f64>,
}

/// Natural frequency of the translational and rotational loops (rad/s). Below the thrusters' lag
/// (1/0.25 s) and far below the 50 Hz control rate.
const OMEGA_LIN: f64 = 0.8;
const OMEGA_ROT: f64 = 1.6;
/// Integral time of the velocity loop (s): with its gain `kv` of 1.5 /s the loop is damped at
/// sqrt(kv T) / 2 = 0.87.
const VELOCITY_INTEGRAL_TIME_S: f64 = 2.0;

impl DpController {
    /// `extra_mass` is carried by the body but not in `hydro` (the arm); `wrench_limit` is what the
    /// thrusters can give per axis.
    pub fn new(hydro: &Hydrodynamics, extra_mass: f64, wrench_limit: Vector6<f64>) -> Self {
        let mut mass = hydro.total_mass_diagonal();
        for i in 0..3 {
            mass[i] += extra_mass;
        }
        let omega = Vector6::from_fn(|i, _| if i < 3 { OMEGA_LIN } else { OMEGA_ROT });
        let kp = Vector6::from_fn(|i, _| mass[i] * omega[i] * omega[i]);
        let kd =
            Vector6::from_fn(|i, _| (2.0 * mass[i] * omega[i] - hydro.linear_damping[i]).max(0.0));
        let ki = Vector6::from_fn(|i, _| kp[i] * omega[i] / 6.0);
        Self {
            kp,
            ki,
            kd,
            kv: 1.5,
            mass,
            integral: Vector6::zeros(),
            integral_limit: wrench_limit * 0.5,
        }
    }

    pub fn reset_integral(&mut self) {
        self.integral = Vector6::zeros();
    }

    /// Pose error in the body frame: [position; rotation vector], target relative to the vehicle.
    pub fn pose_error(pose: &Isometry3<f64>, target: &Isometry3<f64>) -> Vector6<f64> {
        let dp = pose.rotation.inverse() * (target.translation.vector - pose.translation.vector);
        let dr = (pose.rotation.inverse() * target.rotation).scaled_axis();
        Vector6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z)
    }

    /// Station keeping: the body wrench that drives the vehicle to `target`.
    pub fn hold(
        &mut self,
        hydro: &Hydrodynamics,
        pose: &Isometry3<f64>,
        nu: &Vector6<f64>,
        target: &Isometry3<f64>,
        dt: f64,
    ) -> Vector6<f64> {
        let e = Self::pose_error(pose, target);
        for i in 0..6 {
            let lim = self.integral_limit[i] / self.ki[i].max(1e-9);
            self.integral[i] = (self.integral[i] + e[i] * dt).clamp(-lim, lim);
        }
        let feedforward = -hydro.restoring(&pose.rotation.to_rotation_matrix());
        Vector6::from_fn(|i, _| {
            self.kp[i] * e[i] + self.ki[i] * self.integral[i] - self.kd[i] * nu[i]
        }) + feedforward
    }

    /// Velocity control: surge, sway, heave and yaw rate follow the command (damping fed forward);
    /// roll and pitch are held level by the pose loop.
    pub fn velocity(
        &mut self,
        hydro: &Hydrodynamics,
        pose: &Isometry3<f64>,
        nu: &Vector6<f64>,
        linear: &Vector3<f64>,
        yaw_rate: f64,
        dt: f64,
    ) -> Vector6<f64> {
        let (_, _, yaw) = pose.rotation.euler_angles();
        let level = Isometry3::from_parts(
            pose.translation,
            nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
        );
        let attitude = self.hold(hydro, pose, nu, &level, dt);
        let desired = Vector6::new(linear.x, linear.y, linear.z, 0.0, 0.0, yaw_rate);
        let damping_ff = -hydro.damping(&desired);
        // Proportional-integral on surge, sway, heave and yaw rate. The integral takes up what the
        // model does not know (the current's drag, the arm's load) so that a commanded surge does
        // not crab sideways in a cross current (a P loop alone let the strong current push the
        // vehicle sideways at 6 cm/s). It is kept in the station-keeping integrators, in the
        // units of the pose loop (ki * integral is the force), which makes the transfer to the
        // next hold bumpless: station keeping starts with the force that was already holding the
        // vehicle against the current, where starting from zero let it drift 131 mm in a 0.5 m/s
        // current before the slow pose integral caught up (the physics test's flight).
        let mut tau = Vector6::zeros();
        for i in [0, 1, 2, 5] {
            let error = desired[i] - nu[i];
            let ki = self.ki[i].max(1e-9);
            let lim = self.integral_limit[i] / ki;
            let rate = self.mass[i] * self.kv / (VELOCITY_INTEGRAL_TIME_S * ki);
            self.integral[i] = (self.integral[i] + rate * error * dt).clamp(-lim, lim);
            tau[i] = self.mass[i] * self.kv * error + self.ki[i] * self.integral[i] + damping_ff[i];
        }
        tau[3] = attitude[3];
        tau[4] = attitude[4];
        // Keep the heave/pitch/roll restoring feed-forward of the attitude loop.
        let ff = -hydro.restoring(&pose.rotation.to_rotation_matrix());
        for i in 0..3 {
            tau[i] += ff[i];
        }
        tau
    }
}

/// Position PI loop of one joint around a velocity servo (the hydraulic valve): the commanded joint
/// rate is `v_ff + kp e + ki int(e)`, limited to the joint's speed; the physics motor then tracks
/// that rate with limited torque.
#[derive(Debug, Clone, Copy)]
pub struct JointPid {
    pub kp: f64,
    pub ki: f64,
    pub max_speed: f64,
    integral: f64,
}

impl JointPid {
    /// kp = 8 /s and ki = 16 /s^2 put both closed-loop poles at -4 rad/s (critically damped,
    /// 0.25 s) for an ideal velocity servo.
    pub fn new(max_speed: f64) -> Self {
        Self {
            kp: 8.0,
            ki: 16.0,
            max_speed,
            integral: 0.0,
        }
    }

    pub fn reset(&mut self) {
        self.integral = 0.0;
    }

    pub fn rate(&mut self, target: f64, angle: f64, feedforward: f64, dt: f64) -> f64 {
        let e = target - angle;
        // Anti-windup: the integral alone may ask for at most half the speed limit.
        let lim = 0.5 * self.max_speed / self.ki;
        self.integral = (self.integral + e * dt).clamp(-lim, lim);
        (feedforward + self.kp * e + self.ki * self.integral).clamp(-self.max_speed, self.max_speed)
    }
}
