//! Opening zenoh sessions the way this system needs them: peers on explicit endpoints, multicast
//! scouting off (the configuration text comes from `shared::wire::netcfg`, shared with the agent).

use shared::wire::netcfg::SessionMode;
use thiserror::Error;
use zenoh::Session;

#[derive(Debug, Error)]
pub enum ZenohError {
    #[error("zenoh configuration: {0}")]
    Config(String),
    #[error("cannot open zenoh session (listen {listen:?}, connect {connect:?}): {reason}")]
    Open {
        listen: Vec<String>,
        connect: Vec<String>,
        reason: String,
    },
    #[error("zenoh: {0}")]
    Other(String),
}

/// Opens a peer session listening on `listen` and connecting to `connect`.
pub async fn open_peer(listen: &[&str], connect: &[&str]) -> Result<Session, ZenohError> {
    open(SessionMode::Peer, listen, connect).await
}

/// Opens a session in `mode` listening on `listen` and connecting to `connect`.
pub async fn open(
    mode: SessionMode,
    listen: &[&str],
    connect: &[&str],
) -> Result<Session, ZenohError> {
    for ep in listen.iter().chain(connect) {
        shared::wire::netcfg::validate_endpoint(ep)
            .map_err(|e| ZenohError::Config(e.to_string()))?;
    }
    let text = shared::wire::netcfg::session_config_json5(mode, listen, connect);
    let config = zenoh::Config::from_json5(&text).map_err(|e| ZenohError::Config(e.to_string()))?;
    zenoh::open(config).await.map_err(|e| ZenohError::Open {
        listen: listen.iter().map(|s| s.to_string()).collect(),
        connect: connect.iter().map(|s| s.to_string()).collect(),
        reason: e.to_string(),
    })
}

/// A TCP endpoint on 127.0.0.1 with a port the OS just reported free. Zenoh can listen on port 0,
/// but reading the chosen port back needs its unstable API; asking the OS first is the stable way.
/// (Another process could take the port in between; on a test machine that is vanishingly rare.)
pub fn free_loopback_endpoint() -> Result<String, ZenohError> {
    let listener =
        std::net::TcpListener::bind("127.0.0.1:0").map_err(|e| ZenohError::Other(e.to_string()))?;
    let port = listener
        .local_addr()
        .map_err(|e| ZenohError::Other(e.to_string()))?
        .port();
    Ok(format!("tcp/127.0.0.1:{port}"))
}

/// Replaces a port 0 in a loopback endpoint by a free port (so the caller knows where it listens).
pub fn resolve_port_zero(endpoint: &str) -> Result<String, ZenohError> {
    if endpoint == "tcp/127.0.0.1:0" {
        free_loopback_endpoint()
    } else {
        Ok(endpoint.to_string())
    }
}

/// The keys a session carries data on, declared to it once each, so that zenoh keeps their routes.
/// Data on a key with no declared resource has its route worked out again for every message, by
/// matching the key against every subscription: at a hundred vehicles that was the largest share of
/// the server's CPU (15-17 % of its samples in two profiles, `Resource::get_matches` and key
/// intersection).
/// A declared key is a node of the session's routing tree that caches its route.
pub struct RouteCache {
    session: Session,
    declared: std::collections::HashMap<String, zenoh::key_expr::KeyExpr<'static>>,
}

impl RouteCache {
    /// Keys declared at most (a vehicle has a few; this bounds what a flood of keys can cost).
    pub const MAX_KEYS: usize = 4096;

    pub fn new(session: Session) -> Self {
        Self {
            session,
            declared: std::collections::HashMap::new(),
        }
    }

    /// `key` declared (once); `None` when it cannot be (the cache is full, or zenoh refused it).
    pub fn declared(&mut self, key: &str) -> Option<&zenoh::key_expr::KeyExpr<'static>> {
        use zenoh::Wait;
        if !self.declared.contains_key(key) {
            if self.declared.len() >= Self::MAX_KEYS {
                return None;
            }
            match self.session.declare_keyexpr(key.to_string()).wait() {
                Ok(k) => {
                    self.declared.insert(key.to_string(), k);
                }
                Err(e) => {
                    tracing::debug!(key, error = %e, "key not declared");
                    return None;
                }
            }
        }
        self.declared.get(key)
    }
}

/// A [`RouteCache`] fed from subscriber callbacks, which must not declare anything themselves
/// (zenoh may call them while it holds its routing tables): each new key is handed to a thread
/// that declares it. The thread ends when the last clone of this is dropped.
#[derive(Clone)]
pub struct RouteWarmer {
    seen: std::sync::Arc<std::sync::Mutex<std::collections::HashSet<String>>>,
    tx: std::sync::mpsc::Sender<String>,
}

impl RouteWarmer {
    pub fn start(session: Session) -> Self {
        let (tx, rx) = std::sync::mpsc::channel::<String>();
        std::thread::spawn(move || {
            let mut cache = RouteCache::new(session);
            for key in rx {
                cache.declared(&key);
            }
        });
        Self {
            seen: Default::default(),
            tx,
        }
    }

    /// Data arrived on `key`: declare it, the first time.
    pub fn saw(&self, key: &str) {
        let mut seen = self.seen.lock().unwrap_or_else(|p| p.into_inner());
        if seen.len() >= RouteCache::MAX_KEYS || seen.contains(key) {
            return;
        }
        seen.insert(key.to_string());
        let _ = self.tx.send(key.to_string());
    }
}
