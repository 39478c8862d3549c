//! Dynamic positioning: the vehicle command of a tick to the body wrench asked of the thrusters, with
//! the arm's static load fed forward.

use nalgebra::{Vector3, Vector6};

use super::{Simulation, VehicleCommand};
use crate::convert::vec_na;

impl Simulation {
    pub(super) fn vehicle_wrench(&mut self, cmd: &VehicleCommand, dt: f64) -> Vector6<f64> {
        let pose = self.vehicle_isometry();
        let nu = self.body_velocity();
        // The DP modes feed the arm's net weight and its moment about the vehicle forward (from the
        // links' poses and the arm's mass model), so the vehicle does not sink and pitch with every
        // change of the arm's pose until the integrators catch up (without it the vehicle sank 22 cm
        // and pitched 8.6 degrees in its first 5 s).
        let (station, wrench) = match cmd {
            VehicleCommand::Hold(target) => {
                self.latched_hold = None;
                let target = target.to_isometry();
                (
                    Some(target),
                    self.dp.hold(&self.hydro, &pose, &nu, &target, dt),
                )
            }
            VehicleCommand::HoldHere => {
                let target = *self.latched_hold.get_or_insert(pose);
                (
                    Some(target),
                    self.dp.hold(&self.hydro, &pose, &nu, &target, dt),
                )
            }
            VehicleCommand::Velocity { linear, yaw_rate } => {
                // When the vehicle next holds "here", here is where it stops.
                self.latched_hold = None;
                let w = self.dp.velocity(
                    &self.hydro,
                    &pose,
                    &nu,
                    &Vector3::from(*linear),
                    *yaw_rate,
                    dt,
                );
                (None, w)
            }
            VehicleCommand::Wrench(w) => {
                self.latched_hold = None;
                self.station = None;
                return Vector6::from_column_slice(w);
            }
            VehicleCommand::ThrustersOff => {
                self.latched_hold = None;
                self.station = None;
                return Vector6::zeros();
            }
        };
        self.station = station;
        wrench - self.arm_static_wrench_body()
    }

    /// Where dynamic positioning holds the vehicle (world NED, m), while it holds station.
    pub fn hold_position(&self) -> Option<[f64; 3]> {
        self.station
            .map(|s| [s.translation.x, s.translation.y, s.translation.z])
    }

    /// The static wrench the arm puts on the vehicle (body frame, about the vehicle's centre of mass):
    /// every link's weight less its buoyancy at the link's centre of mass. Zero without an arm.
    pub fn arm_static_wrench_body(&self) -> Vector6<f64> {
        if !self.config.arm_enabled {
            return Vector6::zeros();
        }
        let Some(vehicle) = self.world.bodies.get(self.h.vehicle) else {
            return Vector6::zeros();
        };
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
}
