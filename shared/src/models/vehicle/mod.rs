//! Vehicle models, pure and deterministic: the profile data type (loaded from a data file by the
//! agent), the Fossen 6-DOF hydrodynamic terms, thrusters with thrust allocation, and the ocean
//! current. Body frame: x forward, y starboard, z down, origin at the centre of gravity. World frame:
//! NED. Velocities `nu = [u, v, w, p, q, r]` are body-frame.

pub mod current;
pub mod hydro;
pub mod profile;
pub mod thrusters;

pub use current::{CurrentConfig, OceanCurrent};
pub use hydro::{Hydrodynamics, IntegratorWrench};
pub use profile::{ArmProfile, ProfileError, VehicleProfile};
pub use thrusters::{Allocation, ThrustAllocator, ThrusterBank, ThrusterSpec};

/// Standard gravity, m/s^2.
pub const G: f64 = 9.81;
/// Seawater density of the seed's experiment, kg/m^3.
pub const SEAWATER_DENSITY: f64 = 1028.0;
