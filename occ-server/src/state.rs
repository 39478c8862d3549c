//! What every request handler shares.

use crate::auth::{Leases, OperatorToken};
use crate::config::ServerConfig;
use crate::gateway::Gateway;
use crate::recording::Recordings;
use crate::store::Store;
use crate::telemetry::TelemetryRecorder;
use std::sync::Arc;

pub struct AppState {
    pub config: ServerConfig,
    pub store: Store,
    pub token: OperatorToken,
    pub leases: Leases,
    pub gateway: Arc<Gateway>,
    /// Every live event as WebSocket JSON text, serialised once and queued for each client that
    /// watches it.
    pub live: Arc<crate::live::LiveHub>,
    pub recordings: Arc<Recordings>,
    pub telemetry: Option<Arc<TelemetryRecorder>>,
    /// The telemetry recordings, read for replay (`GET /recordings...`).
    pub replay: Arc<crate::replay::Catalog>,
    /// Becomes true when the server shuts down (long-lived connections end then).
    pub stopping: tokio::sync::watch::Receiver<bool>,
    /// Server start, for `server_time_s`.
    pub started: std::time::Instant,
    /// The latency experiment started from the API (one at a time), writing into
    /// `DATA/experiments/latency/`.
    pub experiments: Arc<crate::experiment::job::LatencyJobs>,
    /// Held while a change of the site is kept in the data folder and applied, so that what is
    /// on disk is always what the ground holds.
    pub site_writes: tokio::sync::Mutex<()>,
    /// Each accepted execute's drawing (its skill and path in the world), for Foxglove's live
    /// connection.
    pub active_skills: crate::active_skill::ActiveSkills,
}

impl AppState {
    /// Seconds since the server started.
    pub fn now_s(&self) -> f64 {
        self.started.elapsed().as_secs_f64()
    }
}
