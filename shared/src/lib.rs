//! The pure core of the system. Everything here is a plain function of its inputs, a time step and a
//! seeded RNG: no async runtime, no network, no clock reads, no global state. That is what makes the
//! hard parts (learning, kinematics, the link model) fast and deterministic to test.

pub mod align;
pub mod demo;
pub mod dmp;
pub mod gmm;
pub mod gmr;
pub mod keys;
pub mod kinematics;
pub mod link;
pub mod math;
pub mod netcfg;
pub mod pose;
pub mod protocol;
pub mod qdmp;
pub mod sample;
pub mod scene;
pub mod skill;
pub mod teleop;
pub mod vehicle;
