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
