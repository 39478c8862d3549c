//! What every request handler shares.

use crate::auth::{Leases, OperatorToken};
use crate::config::ServerConfig;
use crate::store::Store;

pub struct AppState {
    pub config: ServerConfig,
    pub store: Store,
    pub token: OperatorToken,
    pub leases: Leases,
    /// Server start, for `server_time_s`.
    pub started: std::time::Instant,
}

impl AppState {
    /// Seconds since the server started.
    pub fn now_s(&self) -> f64 {
        self.started.elapsed().as_secs_f64()
    }
}
