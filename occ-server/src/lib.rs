//! The operation control centre as a library, so the binary stays thin and the end-to-end tests can
//! start every part of it in-process.

pub mod api;
pub mod auth;
pub mod config;
pub mod error;
pub mod mcap_io;
pub mod reach;
pub mod server;
pub mod state;
pub mod store;
