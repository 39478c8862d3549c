//! The vehicle. Only this crate knows rapier3d.
//!
//! - [`sim::Simulation`]: one vehicle with its arm in its scene, a fixed-step `tick`.
//! - [`config`]: simulation settings and vehicle profiles (data files, two built in).
//! - [`camera`]: the video stand-in (ray-cast image, PNG).
//! - [`demonstrator`]: a simulated operator that records valve-grip demonstrations through the
//!   teleop mapping.
//! - [`agent`]: the process that joins the vehicle zenoh network (`run_agent`).
//! - [`gate_state`], [`vehicle_state`]: what the vehicle keeps on disk across a restart of its
//!   computer (the replay floor; where it is and what it was doing).

pub mod agent;
pub mod camera;
pub mod config;
pub mod control;
pub mod convert;
pub mod core;
pub mod demonstrator;
mod durable;
pub mod gate_state;
pub mod sim;
pub mod vehicle_state;
pub mod world;

pub use config::SimConfig;
pub use sim::{ArmCommand, ControlInput, IkStatus, SimError, Simulation, VehicleCommand};
