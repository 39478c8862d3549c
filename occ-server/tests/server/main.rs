//! The occ-server integration tests, one test binary with one module per subject (each module
//! was a binary of its own, and each linked zenoh, axum and rapier again). Tests that measure time
//! run alone (`common::alone`), the rest beside each other (`common::beside`): see `common`.
//!
//! Run one module with a filter, e.g. `./test.sh --test server link::`.

// Each test holds the timing lock (`common::alone` / `common::beside`, a std `RwLock`) across its
// awaits on purpose, for its whole run. It cannot deadlock: every test runs on its own harness
// thread with its own runtime, takes the lock before it starts any task, and waits only for other
// tests to finish.
#![allow(clippy::await_holding_lock)]

mod common;
mod cpu;

mod acoustic;
mod agent_e2e;
mod all_in_one;
mod api_experiment;
mod api_live;
mod api_store;
mod experiment_latency;
mod experiment_live;
mod experiment_map;
mod link;
mod offline_cli;
mod replay;
mod router;
mod ws_watch;
