//! The operation control centre as a library, so the binary stays thin and the end-to-end tests can
//! start every part of it in-process.

pub mod active_skill;
pub mod allinone;
pub mod api;
pub mod auth;
pub mod bundled;
pub mod config;
pub mod credentials;
pub mod error;
pub mod experiment;
pub mod foxglove_live;
pub mod gateway;
pub mod ground;
pub mod journal;
pub mod link_emulator;
pub mod live;
pub mod mcap_io;
pub mod offline;
pub mod pair_cli;
pub mod reach;
pub mod recording;
pub mod replay;
pub mod ros2_live;
pub mod server;
pub mod state;
pub mod store;
pub mod telemetry;
pub mod vehicle_tls;
pub mod vehicles_cli;
pub mod zenoh_net;
