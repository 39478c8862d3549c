//! Models of the physical system that both sides use: arm kinematics and IK, the vehicle's
//! hydrodynamics, thrusters and current, the teleoperation mapping, the scene, the standoff a skill
//! needs at a target out of reach, whether a skill's path stays off the panel (`clearance`) and
//! the coupling term that bends it off (`avoidance`), and the predictive display's model of where
//! the teleoperation input already sent will put the arm (`predict`).

pub mod avoidance;
pub mod clearance;
pub mod kinematics;
pub mod predict;
pub mod scene;
pub mod standoff;
pub mod teleop;
pub mod vehicle;
