//! The split deployment through a standard zenoh router, on loopback. `zenohd` is a zenoh session in
//! `mode: "router"` (plus plugins this system does not use), so the router here is exactly that,
//! opened in the test process with multicast scouting off and explicit endpoints:
//!
//! ```text
//! rov-agent (client) ──> router (listens R, connects to the OCC) ──> occ-server --no-agent --vehicle-listen V
//! ```
//!
//! The real server (HTTP, WebSocket, link emulator, ground side) and the real vehicle
//! (`rov_agent::agent::run_agent`, the `rov-agent` binary's code path, as a zenoh client) never see
//! each other directly; everything crosses the router. Run twice: all `tcp/`, and with TLS locators
//! (`quic/` between router and OCC, `tls/` between vehicle and router; certificates made here with
//! rcgen, names verified).
#![allow(clippy::unwrap_used)]

mod common;

use common::{headless_server_args, next_matching, temp_dir, wait_for, ws, Http};
use occ_server::config::ServeArgs;
use occ_server::server::{start, RunningServer};
use reqwest::StatusCode;
use rov_agent::agent::{open_session, run_agent, AgentConfig};
use serde_json::{json, Value};
use shared::wire::protocol::AuthKey;
use std::path::Path;
use std::time::{Duration, Instant};
use tokio::sync::watch;

const TOKEN: &str = "router-test-token";
/// 32 bytes of site secret, hex, given to the OCC and (as bytes) to the vehicle.
const SECRET_HEX: &str = "7365637265742073686172656420627920746865206f636320616e6420726f76";

/// Real-time vehicles on a 2-core machine: one deployment at a time.
static SERIAL: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

fn free_tcp_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn free_udp_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// What `zenohd --listen L --connect C` runs, without multicast scouting.
async fn router(listen: &str, connect: &str) -> zenoh::Session {
    let list = |e: &str| serde_json::to_string(&[e]).unwrap();
    let text = format!(
        r#"{{ mode: "router", listen: {{ endpoints: {} }}, connect: {{ endpoints: {} }},
             scouting: {{ multicast: {{ enabled: false }} }} }}"#,
        list(listen),
        list(connect)
    );
    zenoh::open(zenoh::Config::from_json5(&text).unwrap())
        .await
        .expect("router opens")
}

/// A test CA and a certificate for 127.0.0.1 signed by it, as PEM files: (ca, cert, key).
fn certificates(dir: &Path) -> (String, String, String) {
    use rcgen::{BasicConstraints, CertificateParams, CertifiedIssuer, DnType, IsCa, KeyPair};
    let mut ca_params = CertificateParams::new(Vec::<String>::new()).unwrap();
    ca_params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    ca_params
        .distinguished_name
        .push(DnType::CommonName, "udmp-rov test CA");
    let ca = CertifiedIssuer::self_signed(ca_params, KeyPair::generate().unwrap()).unwrap();
    let key = KeyPair::generate().unwrap();
    let cert = CertificateParams::new(vec!["127.0.0.1".to_string(), "localhost".to_string()])
        .unwrap()
        .signed_by(&key, &*ca)
        .unwrap();
    let write = |name: &str, text: String| {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p.to_str().unwrap().to_string()
    };
    (
        write("ca.pem", ca.pem()),
        write("cert.pem", cert.pem()),
        write("key.pem", key.serialize_pem()),
    )
}

struct Deployment {
    /// `--vehicle-listen` of the OCC.
    occ_listen: String,
    /// What the router connects to (the OCC's vehicle endpoint, with what a client needs to know).
    router_connect: String,
    /// Where the router listens.
    router_listen: String,
    /// What the vehicle connects to.
    vehicle_connect: String,
}

async fn server(data: &Path, vehicle_listen: &str) -> RunningServer {
    let args = ServeArgs {
        vehicle_listen: Some(vehicle_listen.into()),
        link_profile: Some("direct".into()),
        site_secret: Some(SECRET_HEX.into()),
        ..headless_server_args(data, TOKEN)
    };
    start(args.resolve().unwrap()).await.unwrap()
}

async fn wait_command(h: &Http, id: &str, limit: Duration) -> Value {
    let end = Instant::now() + limit;
    loop {
        let (_, c) = h.get(&format!("/commands/{id}")).await;
        if ["succeeded", "failed", "aborted"].contains(&c["state"].as_str().unwrap_or(""))
            || Instant::now() > end
        {
            return c;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// Brings up OCC, router and vehicle as `d` says; checks status and vehicle list through the router,
/// a mode command's round trip, and (with `execute`) a learned skill executed to success.
async fn run(d: Deployment, data: &Path, execute: bool) {
    let s = server(data, &d.occ_listen).await;
    assert_eq!(s.vehicle_endpoint, d.occ_listen);
    let router = router(&d.router_listen, &d.router_connect).await;
    let session = open_session("client", &d.vehicle_connect).await.unwrap();
    let key = AuthKey::derive(&hex::decode(SECRET_HEX).unwrap(), "rov-1").unwrap();
    let mut config = AgentConfig::new("rov-1", key);
    if !execute {
        config.camera = None;
    }
    let (stop, stop_rx) = watch::channel(false);
    let agent = tokio::spawn(run_agent(config, session, stop_rx));
    let h = Http::new(&s, TOKEN);
    let t0 = Instant::now();

    let body = async {
        // Status crosses the router and is pushed to a console client.
        let mut watcher = ws(&s, None).await;
        let st = next_matching(&mut watcher, Duration::from_secs(15), |v| {
            v["type"] == "status" && v["vehicle"] == "rov-1"
        })
        .await;
        assert!(st.is_some(), "no status of rov-1 through the router");
        let (_, list) = h.get("/vehicles").await;
        assert!(
            list.as_array()
                .unwrap()
                .iter()
                .any(|v| v["id"] == "rov-1" && v["alive"] == true),
            "{list}"
        );
        println!(
            "rov-1 listed through the router after {:.1} s",
            t0.elapsed().as_secs_f64()
        );

        // A command and its acknowledgement and result cross it too.
        let (code, lease) = h
            .post(
                "/vehicles/rov-1/control",
                json!({"operator": "router-test"}),
            )
            .await;
        assert_eq!(code, StatusCode::OK, "{lease}");
        let (code, r) = h
            .send(
                reqwest::Method::PUT,
                "/vehicles/rov-1/mode",
                Some(json!({"mode": "hold"})),
            )
            .await;
        assert_eq!(code, StatusCode::ACCEPTED, "{r}");
        let c = wait_command(
            &h,
            r["command_id"].as_str().unwrap(),
            Duration::from_secs(10),
        )
        .await;
        assert_eq!(c["state"], "succeeded", "{c}");
        assert!(c["acknowledged_at_s"].is_number(), "{c}");
        let held = next_matching(&mut watcher, Duration::from_secs(5), |v| {
            v["type"] == "status" && v["vehicle"] == "rov-1" && v["status"]["mode"] == "hold"
        })
        .await;
        assert!(held.is_some(), "rov-1 never reported mode hold");

        if execute {
            // The whole point of the system: learn, upload, execute at the valve, succeed.
            let (code, _) = h
                .send(
                    reqwest::Method::PUT,
                    "/vehicles/rov-1/mode",
                    Some(json!({"mode": "station_keeping"})),
                )
                .await;
            assert_eq!(code, StatusCode::ACCEPTED);
            let (_, demos) = h.get("/demonstrations").await;
            let ids: Vec<Value> = demos
                .as_array()
                .unwrap()
                .iter()
                .map(|d| d["id"].clone())
                .collect();
            let (code, r) = h
                .post(
                    "/skills",
                    json!({"name": "valve grip", "demonstrations": ids, "method": "udmp"}),
                )
                .await;
            assert_eq!(code, StatusCode::CREATED, "{r}");
            let (_, scene) = h.get("/scene").await;
            // The default tolerance (1 cm): the grip ends about 2 mm off (docs/vehicle.md).
            let (code, r) = h
                .post(
                    "/vehicles/rov-1/execute",
                    json!({"skill": r["id"], "target": scene["valve"]}),
                )
                .await;
            assert_eq!(code, StatusCode::ACCEPTED, "{r}");
            let c = wait_command(
                &h,
                r["command_id"].as_str().unwrap(),
                Duration::from_secs(45),
            )
            .await;
            println!("execute through the router: {c}");
            assert_eq!(c["state"], "succeeded", "{c}");
        }
    };
    let outcome = tokio::time::timeout(Duration::from_secs(75), body).await;
    stop.send(true).unwrap();
    let summary = tokio::time::timeout(Duration::from_secs(10), agent)
        .await
        .expect("vehicle stops")
        .unwrap()
        .unwrap();
    println!(
        "vehicle: {} status sent, {} commands received",
        summary.status_sent, summary.commands_received
    );
    // With the vehicle gone its liveliness token leaves through the router too.
    let gone = wait_for(Duration::from_secs(5), || {
        s.state
            .gateway
            .ground
            .vehicle("rov-1")
            .is_some_and(|v| !v.alive)
    })
    .await;
    tokio::time::timeout(Duration::from_secs(20), s.shutdown())
        .await
        .expect("server stops")
        .unwrap();
    // Teardown only: zenoh's close of a router whose QUIC/TLS peers have just gone can time out
    // ("close operation timed out"); the session is dropped either way and nothing is asserted on it.
    if let Err(e) = router.close().await {
        eprintln!("router close: {e}");
    }
    outcome.expect("the deployment test ran out of time");
    assert!(gone, "rov-1 still alive after it stopped");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn split_deployment_through_a_router_over_tcp() {
    let _serial = SERIAL.lock().await;
    let data = temp_dir("router-tcp");
    let occ = format!("tcp/127.0.0.1:{}", free_tcp_port());
    let r = format!("tcp/127.0.0.1:{}", free_tcp_port());
    let d = Deployment {
        occ_listen: occ.clone(),
        router_connect: occ,
        router_listen: r.clone(),
        vehicle_connect: r,
    };
    run(d, &data, false).await;
    std::fs::remove_dir_all(&data).unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn split_deployment_through_a_router_over_quic_and_tls_executes_a_skill() {
    let _serial = SERIAL.lock().await;
    let data = temp_dir("router-tls");
    let (ca, cert, key) = certificates(&data);
    let listen_tls = format!("#listen_certificate_file={cert};listen_private_key_file={key}");
    let connect_tls = format!("#root_ca_certificate_file={ca}");
    let occ_port = free_udp_port();
    let router_port = free_tcp_port();
    let d = Deployment {
        occ_listen: format!("quic/127.0.0.1:{occ_port}{listen_tls}"),
        router_connect: format!("quic/127.0.0.1:{occ_port}{connect_tls}"),
        router_listen: format!("tls/127.0.0.1:{router_port}{listen_tls}"),
        vehicle_connect: format!("tls/127.0.0.1:{router_port}{connect_tls}"),
    };
    run(d, &data, true).await;
    std::fs::remove_dir_all(&data).unwrap();
}
