//! Starting and stopping the whole server: data folder, token, HTTP listener.

use crate::auth::{generate_token, write_token_file, Leases, OperatorToken};
use crate::config::ServerConfig;
use crate::state::AppState;
use crate::store::Store;
use anyhow::Context;
use std::net::SocketAddr;
use std::sync::Arc;
use tokio::sync::watch;
use tokio::task::JoinHandle;

/// A running server. Dropping it does not stop it; call [`RunningServer::shutdown`].
pub struct RunningServer {
    pub addr: SocketAddr,
    pub token: String,
    /// True when the token was generated (and written to the data folder).
    pub token_generated: bool,
    pub state: Arc<AppState>,
    stop: watch::Sender<bool>,
    http: JoinHandle<std::io::Result<()>>,
}

impl RunningServer {
    /// The console's URL as a person types it.
    pub fn console_url(&self) -> String {
        let host = if self.addr.ip().is_unspecified() { "127.0.0.1".to_string() } else { self.addr.ip().to_string() };
        let host = if self.addr.is_ipv6() && !self.addr.ip().is_unspecified() { format!("[{host}]") } else { host };
        format!("http://{host}:{}/", self.addr.port())
    }

    /// Stops accepting requests, lets running ones finish, and waits for everything to end.
    pub async fn shutdown(self) -> anyhow::Result<()> {
        let _ = self.stop.send(true);
        self.http.await.context("HTTP task panicked")?.context("HTTP server failed")?;
        Ok(())
    }
}

/// Starts everything the configuration asks for and returns once the HTTP listener is bound.
pub async fn start(config: ServerConfig) -> anyhow::Result<RunningServer> {
    std::fs::create_dir_all(&config.data)
        .with_context(|| format!("cannot create the data folder {}", config.data.display()))?;
    let (store, warnings) = Store::open(&config.data).context("cannot open the data folder")?;
    for w in warnings {
        tracing::warn!("{w}");
    }
    let (token, token_generated) = match &config.token {
        Some(t) => (t.clone(), false),
        None => {
            let t = generate_token();
            write_token_file(&config.data, &t).context("cannot write the operator token to the data folder")?;
            (t, true)
        }
    };
    let listener = tokio::net::TcpListener::bind(config.http)
        .await
        .with_context(|| format!("cannot listen on {}", config.http))?;
    let addr = listener.local_addr()?;
    let state = Arc::new(AppState {
        config,
        store,
        token: OperatorToken::new(&token),
        leases: Leases::default(),
        started: std::time::Instant::now(),
    });
    let app = crate::api::router(state.clone());
    let (stop, mut stopped) = watch::channel(false);
    let http = tokio::spawn(async move {
        axum::serve(listener, app)
            .with_graceful_shutdown(async move {
                let _ = stopped.wait_for(|s| *s).await;
            })
            .await
    });
    Ok(RunningServer { addr, token, token_generated, state, stop, http })
}
