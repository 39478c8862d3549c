//! The operation control centre as a library, so the binary stays thin and the end-to-end tests can
//! start every part of it in-process.

pub mod experiment;
pub mod ground;
pub mod link_emulator;
pub mod offline;
pub mod zenoh_net;
