//! Hardening the vehicle network with zenoh's own access control: certificates for mutual TLS and
//! the configuration of the router that vehicles join (`occ-server vehicles add ID --tls`).
//!
//! ```text
//! rov-agent --mode client ──tls (its certificate, CN = its id)──> zenohd -c DATA/tls/vehicle-router.json5
//!                                                                   │ unixsock-stream (this host only)
//!                                                                   └──> occ-server --vehicle-listen unixsock-stream/DATA/vehicle-router.sock
//! ```
//!
//! The router accepts only TLS clients whose certificate this data folder's CA signed (mutual TLS),
//! and its access control (default deny) lets the vehicle whose certificate names `rov-1` publish
//! only under `rov/rov-1/**` and receive only `rov/rov-1/cmd/**`. The OCC reaches the router over a
//! Unix socket in the data folder, so no vehicle can reach the OCC around the router; that face is
//! the only one allowed everything. Commands and downlink stay authenticated by the vehicles' keys
//! as well (docs/protocol.md): the router keeps a vehicle from even publishing as another one, the
//! keys keep the OCC from believing anything the router let through by mistake.
//!
//! Files, in `DATA/tls/`: `ca.pem`, `ca.key` (the CA; its key never leaves this folder),
//! `router.pem`, `router.key`, `router.names` (the names the router's certificate is valid for),
//! `vehicles/<id>.pem`, `vehicles/<id>.key`, and `vehicle-router.json5`. Every file is written with
//! temp, fsync, rename; keys with mode 0600. The router reads its configuration when it starts, so
//! it is restarted after a vehicle is added or revoked (the OCC is not).

use crate::credentials::{write_private, CredentialsError};
use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair,
    KeyUsagePurpose,
};
use serde_json::json;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// The common name of the data folder's CA (its issuer name in every certificate it signs).
const CA_NAME: &str = "udmp-rov vehicle network CA";
/// The common name of the router's certificate.
const ROUTER_NAME: &str = "udmp-rov vehicle router";
/// Where the OCC listens for the router, relative to the data folder.
pub const ROUTER_SOCKET: &str = "vehicle-router.sock";
/// The router's configuration, relative to `DATA/tls`.
pub const ROUTER_CONFIG: &str = "vehicle-router.json5";
/// Years a certificate made here is valid.
const VALID_YEARS: i32 = 5;

#[derive(Debug, thiserror::Error)]
pub enum TlsError {
    #[error("cannot make a certificate: {0}")]
    Certificate(#[from] rcgen::Error),
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error(transparent)]
    Write(#[from] CredentialsError),
    #[error("`{0}` is not a tls/HOST:PORT endpoint")]
    NotTls(String),
}

/// A certificate and its private key, as PEM files.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Pair {
    pub cert: PathBuf,
    pub key: PathBuf,
}

/// The `DATA/tls` folder.
#[derive(Debug, Clone)]
pub struct VehicleTls {
    dir: PathBuf,
}

impl VehicleTls {
    pub fn new(data: &Path) -> Self {
        Self {
            dir: data.join("tls"),
        }
    }

    pub fn ca_cert(&self) -> PathBuf {
        self.dir.join("ca.pem")
    }

    pub fn router_config(&self) -> PathBuf {
        self.dir.join(ROUTER_CONFIG)
    }

    fn pair(&self, stem: &str) -> Pair {
        Pair {
            cert: self.dir.join(format!("{stem}.pem")),
            key: self.dir.join(format!("{stem}.key")),
        }
    }

    /// The vehicle's certificate files (they exist once it was added with `--tls`).
    pub fn vehicle(&self, id: &str) -> Pair {
        self.pair(&format!("vehicles/{id}"))
    }

    fn io(path: &Path) -> impl FnOnce(std::io::Error) -> TlsError + '_ {
        move |source| TlsError::Io {
            path: path.to_path_buf(),
            source,
        }
    }

    fn read(path: &Path) -> Result<String, TlsError> {
        std::fs::read_to_string(path).map_err(Self::io(path))
    }

    /// The CA, made on first use.
    fn issuer(&self) -> Result<Issuer<'static, KeyPair>, TlsError> {
        let ca = self.pair("ca");
        let key = if ca.key.exists() {
            KeyPair::from_pem(&Self::read(&ca.key)?)?
        } else {
            std::fs::create_dir_all(self.dir.join("vehicles")).map_err(Self::io(&self.dir))?;
            let key = KeyPair::generate()?;
            let cert = ca_params()?.self_signed(&key)?;
            write_private(&ca.key, &key.serialize_pem())?;
            write_private(&ca.cert, &cert.pem())?;
            key
        };
        // The issuer is the CA's name and key; the certificate itself is only for verifiers.
        Ok(Issuer::new(ca_params()?, key))
    }

    /// The router's certificate, valid for `host` (and loopback): made on first use, made again
    /// with the union of the names when `host` is new.
    pub fn ensure_router(&self, host: &str) -> Result<(Pair, bool), TlsError> {
        let names_path = self.dir.join("router.names");
        let mut names: BTreeSet<String> = std::fs::read_to_string(&names_path)
            .unwrap_or_default()
            .lines()
            .map(str::to_string)
            .filter(|s| !s.is_empty())
            .collect();
        let pair = self.pair("router");
        let before = names.len();
        names.extend(["127.0.0.1", "localhost", host].map(str::to_string));
        if pair.cert.exists() && names.len() == before {
            return Ok((pair, false));
        }
        let issuer = self.issuer()?;
        let names: Vec<String> = names.into_iter().collect();
        self.sign(
            &issuer,
            &pair,
            ROUTER_NAME,
            names.clone(),
            &[
                ExtendedKeyUsagePurpose::ServerAuth,
                ExtendedKeyUsagePurpose::ClientAuth,
            ],
        )?;
        write_private(&names_path, &(names.join("\n") + "\n"))?;
        Ok((pair, true))
    }

    /// Issues vehicle `id` a certificate whose common name is its id (a new one replaces the old).
    pub fn issue_vehicle(&self, id: &str) -> Result<Pair, TlsError> {
        let issuer = self.issuer()?;
        let pair = self.vehicle(id);
        self.sign(
            &issuer,
            &pair,
            id,
            vec![id.to_string()],
            &[ExtendedKeyUsagePurpose::ClientAuth],
        )?;
        Ok(pair)
    }

    /// Deletes vehicle `id`'s certificate (revocation; the router's next configuration leaves it
    /// out, and default deny refuses everything it sends).
    pub fn forget_vehicle(&self, id: &str) -> Result<bool, TlsError> {
        let pair = self.vehicle(id);
        let mut had = false;
        for path in [&pair.cert, &pair.key] {
            match std::fs::remove_file(path) {
                Ok(()) => had = true,
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => return Err(Self::io(path)(e)),
            }
        }
        Ok(had)
    }

    fn sign(
        &self,
        issuer: &Issuer<'static, KeyPair>,
        pair: &Pair,
        common_name: &str,
        names: Vec<String>,
        usages: &[ExtendedKeyUsagePurpose],
    ) -> Result<(), TlsError> {
        let mut params = CertificateParams::new(names)?;
        params
            .distinguished_name
            .push(DnType::CommonName, common_name);
        params.extended_key_usages = usages.to_vec();
        params.key_usages = vec![KeyUsagePurpose::DigitalSignature];
        set_validity(&mut params);
        let key = KeyPair::generate()?;
        let cert = params.signed_by(&key, issuer)?;
        write_private(&pair.key, &key.serialize_pem())?;
        write_private(&pair.cert, &cert.pem())?;
        Ok(())
    }

    /// Writes the router's configuration for these vehicles (those with a certificate here).
    pub fn write_router_config(
        &self,
        data: &Path,
        vehicles: &[String],
    ) -> Result<(PathBuf, Vec<String>), TlsError> {
        let with_cert: Vec<String> = vehicles
            .iter()
            .filter(|id| self.vehicle(id).cert.exists())
            .cloned()
            .collect();
        let router = self.pair("router");
        let text = router_config_json5(&RouterFiles {
            ca: abs(&self.ca_cert()),
            cert: abs(&router.cert),
            key: abs(&router.key),
            occ_socket: abs(&data.join(ROUTER_SOCKET)),
            vehicles: with_cert.clone(),
        });
        let path = self.router_config();
        write_private(&path, &text)?;
        Ok((path, with_cert))
    }
}

fn abs(path: &Path) -> PathBuf {
    std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf())
}

fn ca_params() -> Result<CertificateParams, TlsError> {
    let mut params = CertificateParams::new(Vec::<String>::new())?;
    params.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    params.distinguished_name.push(DnType::CommonName, CA_NAME);
    params.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
    set_validity(&mut params);
    Ok(params)
}

/// From yesterday (clock skew between machines) for [`VALID_YEARS`].
fn set_validity(params: &mut CertificateParams) {
    let days = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs() / 86_400) as i64;
    let (y, m, d) = crate::store::civil_from_days(days - 1);
    let (y, m, d) = (y as i32, m as u8, d as u8);
    params.not_before = rcgen::date_time_ymd(y, m, d);
    params.not_after = rcgen::date_time_ymd(y + VALID_YEARS, m, d.min(28));
}

/// The files and vehicles a router configuration names.
#[derive(Debug, Clone)]
pub struct RouterFiles {
    pub ca: PathBuf,
    pub cert: PathBuf,
    pub key: PathBuf,
    pub occ_socket: PathBuf,
    pub vehicles: Vec<String>,
}

/// The zenoh router configuration (JSON, which is JSON5): mutual TLS with this CA, the OCC over its
/// Unix socket, and access control that denies what no rule allows.
pub fn router_config_json5(files: &RouterFiles) -> String {
    const ALL: [&str; 9] = [
        "put",
        "delete",
        "declare_subscriber",
        "query",
        "reply",
        "declare_queryable",
        "liveliness_token",
        "liveliness_query",
        "declare_liveliness_subscriber",
    ];
    let path = |p: &PathBuf| p.display().to_string();
    let mut rules = vec![json!({
        "id": "occ-everything",
        "messages": ALL,
        "flows": ["ingress", "egress"],
        "permission": "allow",
        "key_exprs": ["**"],
    })];
    let mut subjects = vec![json!({
        "id": "occ",
        // The Unix socket is the OCC's only way in: the router listens on TLS alone, so no vehicle
        // arrives over this protocol.
        "link_protocols": ["unixsock-stream"],
    })];
    let mut policies = vec![json!({"rules": ["occ-everything"], "subjects": ["occ"]})];
    for id in &files.vehicles {
        let own = format!("rov/{id}/**");
        rules.push(json!({
            "id": format!("{id}-publishes-its-own"),
            "messages": ["put", "delete", "declare_subscriber", "liveliness_token"],
            "flows": ["ingress"],
            "permission": "allow",
            "key_exprs": [own],
        }));
        rules.push(json!({
            "id": format!("{id}-receives-its-commands"),
            "messages": ["put", "delete"],
            "flows": ["egress"],
            "permission": "allow",
            "key_exprs": [format!("rov/{id}/cmd/**")],
        }));
        // Who subscribes to what (the OCC to `rov/*/status`, ...) must reach a client, or it
        // would not publish at all; declarations carry no data.
        rules.push(json!({
            "id": format!("{id}-learns-interest"),
            "messages": ["declare_subscriber", "declare_liveliness_subscriber"],
            "flows": ["egress"],
            "permission": "allow",
            "key_exprs": ["**"],
        }));
        subjects.push(json!({"id": id, "cert_common_names": [id], "link_protocols": ["tls"]}));
        policies.push(json!({
            "rules": [
                format!("{id}-publishes-its-own"),
                format!("{id}-receives-its-commands"),
                format!("{id}-learns-interest"),
            ],
            "subjects": [id],
        }));
    }
    let config = json!({
        "mode": "router",
        "connect": {"endpoints": [format!("unixsock-stream/{}", path(&files.occ_socket))]},
        "scouting": {"multicast": {"enabled": false}},
        "transport": {"link": {"tls": {
            "root_ca_certificate": path(&files.ca),
            "listen_certificate": path(&files.cert),
            "listen_private_key": path(&files.key),
            "connect_certificate": path(&files.cert),
            "connect_private_key": path(&files.key),
            "enable_mtls": true,
            "close_link_on_expiration": true,
        }}},
        "access_control": {
            "enabled": true,
            "default_permission": "deny",
            "rules": rules,
            "subjects": subjects,
            "policies": policies,
        },
    });
    let header = "// zenoh router configuration for the vehicle network, written by `occ-server \
                  vehicles add --tls` (rewritten on every add and revoke; restart the router to \
                  apply it).\n// Start: zenohd -c THIS_FILE -l tls/HOST:PORT\n";
    format!(
        "{header}{}\n",
        serde_json::to_string_pretty(&config).unwrap_or_default()
    )
}

/// The host of a `tls/HOST:PORT[?..][#..]` endpoint (brackets of an IPv6 address removed).
pub fn tls_host(endpoint: &str) -> Result<String, TlsError> {
    let rest = endpoint
        .strip_prefix("tls/")
        .ok_or_else(|| TlsError::NotTls(endpoint.to_string()))?;
    let addr = rest.split(['?', '#']).next().unwrap_or("");
    let (host, port) = addr
        .rsplit_once(':')
        .ok_or_else(|| TlsError::NotTls(endpoint.to_string()))?;
    if host.is_empty() || port.parse::<u16>().is_err() {
        return Err(TlsError::NotTls(endpoint.to_string()));
    }
    Ok(host
        .trim_start_matches('[')
        .trim_end_matches(']')
        .to_string())
}

/// The endpoint a vehicle joins the router with: its certificate, its key and the CA (zenoh presents
/// a client certificate only with `enable_mtls=true`).
pub fn vehicle_endpoint(router: &str, ca: &Path, vehicle: &Pair) -> String {
    let base = router.split('#').next().unwrap_or(router);
    format!(
        "{base}#root_ca_certificate_file={};connect_certificate_file={};connect_private_key_file={};\
         enable_mtls=true",
        abs(ca).display(),
        abs(&vehicle.cert).display(),
        abs(&vehicle.key).display()
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn civil_dates_match_known_days() {
        use crate::store::civil_from_days;
        assert_eq!(civil_from_days(0), (1970, 1, 1));
        assert_eq!(civil_from_days(11_016), (2000, 2, 29));
        // 2026-12-16 is day 20,803.
        assert_eq!(civil_from_days(20_803), (2026, 12, 16));
    }

    #[test]
    fn tls_hosts_are_read_and_other_endpoints_refused() {
        assert_eq!(tls_host("tls/10.0.0.2:7447").unwrap(), "10.0.0.2");
        assert_eq!(tls_host("tls/[::1]:7447#x=y").unwrap(), "::1");
        assert_eq!(
            tls_host("tls/rov.example.org:7447?a=b").unwrap(),
            "rov.example.org"
        );
        for bad in ["tcp/127.0.0.1:7447", "tls/127.0.0.1", "tls/:7447"] {
            assert!(tls_host(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn the_router_config_is_zenoh_config_with_a_policy_per_vehicle() {
        let files = RouterFiles {
            ca: "/d/tls/ca.pem".into(),
            cert: "/d/tls/router.pem".into(),
            key: "/d/tls/router.key".into(),
            occ_socket: "/d/vehicle-router.sock".into(),
            vehicles: vec!["rov-1".into(), "rov-2".into()],
        };
        let text = router_config_json5(&files);
        let config = zenoh::Config::from_json5(&text).expect("zenoh reads it");
        let acl: serde_json::Value =
            serde_json::from_str(&config.get_json("access_control").unwrap()).unwrap();
        assert_eq!(acl["enabled"], true);
        assert_eq!(acl["default_permission"], "deny");
        assert_eq!(acl["policies"].as_array().unwrap().len(), 3);
        assert!(text.contains(r#""rov/rov-2/cmd/**""#));
        assert!(text.contains("unixsock-stream//d/vehicle-router.sock"));
    }
}
