//! Models of the physical system that both sides use: arm kinematics and IK, the vehicle's
//! hydrodynamics, thrusters and current, the teleoperation mapping, and the scene.

pub mod kinematics;
pub mod scene;
pub mod teleop;
pub mod vehicle;
