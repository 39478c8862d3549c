//! Zenoh configuration for this system, as the JSON5 text zenoh reads (`zenoh::Config::from_json5`).
//! Lives here so the server, the agent and the tests build the same configuration, while `shared`
//! stays free of zenoh itself.
//!
//! Every node is a peer with multicast scouting off and explicit endpoints: the ground and vehicle
//! networks must never find each other by themselves (the only path between them is the link
//! emulator), and tests must never leave loopback.

use thiserror::Error;

/// The default endpoint of the vehicle-side network (contracts: `--vehicle-listen`).
pub const DEFAULT_VEHICLE_ENDPOINT: &str = "tcp/127.0.0.1:7448";
/// The default endpoint of the ground-side network (where the OCC's own session connects).
pub const DEFAULT_GROUND_ENDPOINT: &str = "tcp/127.0.0.1:7449";

/// A peer that listens on `listen` and connects to `connect`, multicast scouting off.
pub fn peer_config_json5(listen: &[&str], connect: &[&str]) -> String {
    session_config_json5(SessionMode::Peer, listen, connect)
}

/// Why a zenoh mode or endpoint was refused.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum NetcfgError {
    #[error("zenoh mode must be `peer` or `client`, got `{0}`")]
    Mode(String),
    #[error("zenoh endpoint `{0}` has no protocol (e.g. tcp/127.0.0.1:7448)")]
    NoProtocol(String),
    #[error("zenoh endpoint `{endpoint}`: unknown protocol `{protocol}`")]
    UnknownProtocol { endpoint: String, protocol: String },
    #[error("zenoh endpoint `{0}` has no valid port")]
    NoPort(String),
}

/// How a node joins its zenoh network: as a peer (the default everywhere here) or as a client of
/// a router (a vehicle behind `zenohd`). `Router` is the ground network's listening face (the
/// link emulator's ground side), which routes between everything connected to it as
/// rmw_zenoh's `rmw_zenohd` does; it is not a mode a vehicle can ask for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SessionMode {
    Peer,
    Client,
    Router,
}

impl SessionMode {
    pub fn parse(mode: &str) -> Result<Self, NetcfgError> {
        match mode {
            "peer" => Ok(Self::Peer),
            "client" => Ok(Self::Client),
            other => Err(NetcfgError::Mode(other.to_string())),
        }
    }

    fn as_str(self) -> &'static str {
        match self {
            Self::Peer => "peer",
            Self::Client => "client",
            Self::Router => "router",
        }
    }
}

/// A session in `mode` that listens on `listen` and connects to `connect`, multicast scouting off.
pub fn session_config_json5(mode: SessionMode, listen: &[&str], connect: &[&str]) -> String {
    let list = |eps: &[&str]| serde_json::to_string(eps).unwrap_or_else(|_| "[]".into());
    format!(
        r#"{{
  mode: "{mode}",
  listen: {{ endpoints: {listen} }},
  connect: {{ endpoints: {connect} }},
  scouting: {{ multicast: {{ enabled: false }}, gossip: {{ enabled: true }} }},
}}"#,
        mode = mode.as_str(),
        listen = list(listen),
        connect = list(connect),
    )
}

/// Checks that an endpoint looks like `tcp/HOST:PORT` (or another zenoh protocol) and names a port.
/// Zenoh's optional suffixes are allowed: `?metadata` and `#config` (e.g. the TLS files of a
/// `quic/` or `tls/` endpoint: `quic/0.0.0.0:7448#listen_certificate_file=c.pem;listen_private_key_file=k.pem`).
pub fn validate_endpoint(endpoint: &str) -> Result<(), NetcfgError> {
    let (proto, rest) = endpoint
        .split_once('/')
        .ok_or_else(|| NetcfgError::NoProtocol(endpoint.to_string()))?;
    let addr = rest.split(['?', '#']).next().unwrap_or("");
    if !["tcp", "udp", "tls", "quic", "unixsock-stream"].contains(&proto) {
        return Err(NetcfgError::UnknownProtocol {
            endpoint: endpoint.to_string(),
            protocol: proto.to_string(),
        });
    }
    if proto != "unixsock-stream" {
        let port = addr.rsplit_once(':').map(|(_, p)| p).unwrap_or("");
        if port.parse::<u16>().is_err() {
            return Err(NetcfgError::NoPort(endpoint.to_string()));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn config_names_the_endpoints_and_turns_multicast_off() {
        let c = peer_config_json5(&["tcp/127.0.0.1:0"], &[DEFAULT_VEHICLE_ENDPOINT]);
        assert!(
            c.contains(r#"listen: { endpoints: ["tcp/127.0.0.1:0"] }"#),
            "{c}"
        );
        assert!(
            c.contains(r#"connect: { endpoints: ["tcp/127.0.0.1:7448"] }"#),
            "{c}"
        );
        assert!(c.contains("multicast: { enabled: false }"));
        assert!(validate_endpoint("tcp/127.0.0.1:7448").is_ok());
        assert!(validate_endpoint("127.0.0.1:7448").is_err());
        assert!(validate_endpoint("tcp/127.0.0.1").is_err());
        assert!(validate_endpoint("carrier-pigeon/x:1").is_err());
        assert_eq!(SessionMode::parse("client"), Ok(SessionMode::Client));
        assert!(SessionMode::parse("router").is_err_and(|e| e.to_string().contains("`router`")));
        assert!(
            session_config_json5(SessionMode::Client, &[], &["tcp/127.0.0.1:7447"])
                .contains(r#"mode: "client""#)
        );
        assert!(
            validate_endpoint("quic/127.0.0.1:7448#root_ca_certificate_file=/etc/occ/ca.pem")
                .is_ok()
        );
        assert!(validate_endpoint(
            "tls/127.0.0.1:7448?prio=1#listen_certificate_file=c.pem;listen_private_key_file=k.pem"
        )
        .is_ok());
        assert!(validate_endpoint("tls/127.0.0.1#root_ca_certificate_file=c:7448").is_err());
    }

    #[test]
    fn errors_say_what_is_wrong() {
        let msg = |r: Result<(), NetcfgError>| r.map_err(|e| e.to_string()).err();
        assert_eq!(
            msg(validate_endpoint("127.0.0.1:7448")).as_deref(),
            Some("zenoh endpoint `127.0.0.1:7448` has no protocol (e.g. tcp/127.0.0.1:7448)")
        );
        assert_eq!(
            msg(validate_endpoint("carrier-pigeon/x:1")).as_deref(),
            Some("zenoh endpoint `carrier-pigeon/x:1`: unknown protocol `carrier-pigeon`")
        );
        assert_eq!(
            msg(validate_endpoint("tcp/127.0.0.1")).as_deref(),
            Some("zenoh endpoint `tcp/127.0.0.1` has no valid port")
        );
        assert_eq!(
            SessionMode::parse("router"),
            Err(NetcfgError::Mode("router".into()))
        );
        assert_eq!(
            NetcfgError::Mode("router".into()).to_string(),
            "zenoh mode must be `peer` or `client`, got `router`"
        );
    }
}
