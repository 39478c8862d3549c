//! The vehicle. Only this crate knows rapier3d.
