//! The pure core of the system. Everything here is a plain function of its inputs, a time step and a
//! seeded RNG: no async runtime, no network, no clock reads, no global state. That is what makes the
//! hard parts (learning, kinematics, the link model) fast and deterministic to test.

pub mod learning;
pub mod math;
pub mod models;
pub mod pose;
pub mod wire;
