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

use crate::common;

use common::{headless_server_args, next_matching, temp_dir, wait_for, ws, Http};
use occ_server::config::ServeArgs;
use occ_server::server::{start, RunningServer};
use reqwest::StatusCode;
use rov_agent::agent::{open_session, run_agent, AgentConfig};
use serde_json::{json, Value};
use shared::wire::keys;
use shared::wire::protocol::{AuthKey, DownlinkSigner, Message};
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::watch;

const TOKEN: &str = "router-test-token";
/// 32 bytes of site secret, hex, given to the OCC and (as bytes) to the vehicle.
const SECRET_HEX: &str = "7365637265742073686172656420627920746865206f636320616e6420726f76";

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

/// Waits up to 5 s for the server to list rov-1 as no longer alive; whether it did.
async fn rov1_gone(s: &RunningServer) -> bool {
    wait_for(Duration::from_secs(5), || {
        s.state
            .gateway
            .ground
            .vehicle("rov-1")
            .is_some_and(|v| !v.alive)
    })
    .await
}

/// Takes rov-1's control lease as `operator` and commands mode hold; returns the command once it
/// succeeded.
async fn hold_rov1(h: &Http, operator: &str) -> Value {
    let (code, lease) = h
        .post("/vehicles/rov-1/control", json!({"operator": operator}))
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
        h,
        r["command_id"].as_str().unwrap(),
        Duration::from_secs(10),
    )
    .await;
    assert_eq!(c["state"], "succeeded", "{c}");
    c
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
        assert!(
            common::listed_alive(&s, "rov-1").await,
            "rov-1's liveliness token never crossed the router"
        );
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
        let c = hold_rov1(&h, "router-test").await;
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
    let gone = rov1_gone(&s).await;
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
    let _alone = common::alone();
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
    let _alone = common::alone();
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

/// Runs `occ-server ARGS` (the binary under test) and returns its standard output.
fn occ_server(args: &[&str]) -> String {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_occ-server"))
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "occ-server {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

/// The `--connect '...'` endpoint of the rov-agent line `vehicles add --tls` printed last.
fn printed_endpoint(stdout: &str) -> String {
    let last = stdout.lines().last().unwrap();
    assert!(last.contains("--mode client --connect 'tls/"), "{last}");
    let rest = last.split("--connect '").nth(1).unwrap();
    rest.split('\'').next().unwrap().to_string()
}

/// What `zenohd -c FILE -l LISTEN` runs: the configuration file as written, plus the listen
/// endpoint of the command line.
async fn router_from_file(file: &Path, listen: &str) -> zenoh::Session {
    let mut config = zenoh::Config::from_file(file).unwrap();
    config
        .insert_json5(
            "listen/endpoints",
            &serde_json::to_string(&[listen]).unwrap(),
        )
        .unwrap();
    zenoh::open(config).await.expect("router opens")
}

/// A zenoh client that connects to `endpoint` only (errors at once when it cannot).
async fn client(endpoint: &str) -> zenoh::Result<zenoh::Session> {
    let text = shared::wire::netcfg::session_config_json5(
        shared::wire::netcfg::SessionMode::Client,
        &[],
        &[endpoint],
    );
    zenoh::open(zenoh::Config::from_json5(&text).unwrap()).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_router_of_vehicles_add_tls_keeps_each_vehicle_to_its_own_keys() {
    let _alone = common::alone();
    let data = temp_dir("router-acl");
    let d = data.to_str().unwrap();
    let router_listen = format!("tls/127.0.0.1:{}", free_tcp_port());
    let rov1 = printed_endpoint(&occ_server(&[
        "vehicles",
        "add",
        "rov-1",
        "--tls",
        "--data",
        d,
        "--connect",
        &router_listen,
    ]));
    let rov2 = printed_endpoint(&occ_server(&[
        "vehicles",
        "add",
        "rov-2",
        "--tls",
        "--data",
        d,
        "--connect",
        &router_listen,
    ]));
    let key = |id: &str| {
        AuthKey::from_hex(
            &std::fs::read_to_string(data.join(format!("vehicles/{id}.key"))).unwrap(),
        )
        .unwrap()
    };

    // The OCC behind the router, on the Unix socket `vehicles add --tls` named.
    let socket = format!("unixsock-stream/{}/vehicle-router.sock", d);
    let args = ServeArgs {
        vehicle_listen: Some(socket),
        link_profile: Some("direct".into()),
        ..headless_server_args(&data, TOKEN)
    };
    let s = start(args.resolve().unwrap()).await.unwrap();
    let router = router_from_file(&data.join("tls/vehicle-router.json5"), &router_listen).await;

    // rov-1: the real vehicle, with the endpoint exactly as printed.
    let session = open_session("client", &rov1).await.unwrap();
    let mut config = AgentConfig::new("rov-1", key("rov-1"));
    config.camera = None;
    let (stop, stop_rx) = watch::channel(false);
    let agent = tokio::spawn(run_agent(config, session, stop_rx));

    // rov-2: provisioned, holding a valid certificate, and forging rov-1's traffic.
    let forger = client(&rov2)
        .await
        .expect("rov-2 joins with its certificate");
    let _alive = forger
        .liveliness()
        .declare_token(keys::alive("rov-2"))
        .await
        .unwrap();
    // ... and rov-1's liveliness token, which would keep rov-1 listed as alive after it stopped.
    let _forged_alive = forger
        .liveliness()
        .declare_token(keys::alive("rov-1"))
        .await
        .unwrap();
    // What reaches rov-2 from elsewhere (its own puts are delivered to its own subscribers).
    let overheard: Arc<std::sync::Mutex<Vec<String>>> = Arc::default();
    let mut listeners = Vec::new();
    for k in [
        keys::cmd_all("rov-1"),
        keys::status("rov-1"),
        keys::reply("rov-1"),
    ] {
        let heard = overheard.clone();
        listeners.push(
            forger
                .declare_subscriber(k)
                .allowed_origin(zenoh::sample::Locality::Remote)
                .callback(move |sample| {
                    heard.lock().unwrap().push(sample.key_expr().to_string());
                })
                .await
                .unwrap(),
        );
    }
    let h = Http::new(&s, TOKEN);
    let body = async {
        let mut signer = DownlinkSigner::new(key("rov-2"), 1);
        let status = |vehicle: &str, x: f64| {
            serde_json::to_vec(
                &json!({"v": 1, "vehicle": vehicle, "t": 1.0, "mode": "hold",
                "pose": {"position": [x, 0.0, 95.0], "orientation": [1.0, 0.0, 0.0, 0.0]},
                "ee": {"position": [x, 0.0, 96.0], "orientation": [1.0, 0.0, 0.0, 0.0]}}),
            )
            .unwrap()
        };
        let mut watcher = ws(&s, None).await;
        let end = Instant::now() + Duration::from_secs(20);
        let (mut rov1_listed, mut rov2_listed) = (false, false);
        // Ten rounds of forgeries at least, then until both vehicles are listed.
        let mut rounds = 0;
        while Instant::now() < end && (rounds < 10 || !(rov1_listed && rov2_listed)) {
            rounds += 1;
            for m in [
                Message::new(keys::status("rov-2"), status("rov-2", 10.0)),
                Message::new(keys::status("rov-1"), status("rov-1", 500.0)),
                Message::new(keys::alive("rov-1"), b"forged".to_vec()),
            ] {
                let m = signer.sign(m);
                forger
                    .put(m.key, m.payload)
                    .attachment(m.attachment.unwrap())
                    .await
                    .unwrap();
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
            let (_, list) = h.get("/vehicles").await;
            let listed = |id: &str| {
                list.as_array()
                    .unwrap()
                    .iter()
                    .any(|v| v["id"] == id && v["alive"] == true && v["verified"] == true)
            };
            (rov1_listed, rov2_listed) = (listed("rov-1"), listed("rov-2"));
        }
        let (_, list) = h.get("/vehicles").await;
        let brief: Vec<String> = list
            .as_array()
            .unwrap()
            .iter()
            .map(|v| {
                format!(
                    "{} alive {} verified {} auth {}",
                    v["id"], v["alive"], v["verified"], v["auth"]
                )
            })
            .collect();
        assert!(
            rov1_listed && rov2_listed,
            "both vehicles listed through the router: {brief:?}"
        );

        // A command to rov-1 crosses the router and succeeds; rov-2 hears none of it.
        hold_rov1(&h, "acl-test").await;

        // Nothing rov-2 published under rov-1's keys reached the OCC: not one message of rov-1's
        // was even refused by its key, and no status 500 m away was shown.
        let (_, list) = h.get("/vehicles").await;
        let v1 = list
            .as_array()
            .unwrap()
            .iter()
            .find(|v| v["id"] == "rov-1")
            .unwrap()
            .clone();
        assert_eq!(v1["auth"]["bad_tag"], 0, "{v1}");
        assert_eq!(v1["auth"]["unsigned"], 0, "{v1}");
        assert!(v1["auth"]["accepted"].as_u64().unwrap() > 0, "{v1}");
        let far = next_matching(&mut watcher, Duration::from_secs(1), |v| {
            v["type"] == "status"
                && v["vehicle"] == "rov-1"
                && v["status"]["pose"]["position"][0].as_f64().unwrap_or(0.0) > 400.0
        })
        .await;
        assert!(far.is_none(), "a forged status was shown: {far:?}");
        let heard = overheard.lock().unwrap().clone();
        assert!(
            heard.is_empty(),
            "rov-2 received rov-1's traffic: {heard:?}"
        );
    };
    let outcome = tokio::time::timeout(Duration::from_secs(60), body).await;

    // Without a certificate of this CA nobody joins: no certificate, or one of another CA.
    let (_, cert, key_pem) = certificates(&data);
    let plain = router_listen.clone()
        + &format!(
            "#root_ca_certificate_file={}",
            data.join("tls/ca.pem").display()
        );
    let foreign = format!(
        "{router_listen}#root_ca_certificate_file={};connect_certificate_file={cert};\
         connect_private_key_file={key_pem};enable_mtls=true",
        data.join("tls/ca.pem").display()
    );
    for (what, endpoint) in [
        ("no certificate", plain),
        ("another CA's certificate", foreign),
    ] {
        let joined = tokio::time::timeout(Duration::from_secs(15), client(&endpoint))
            .await
            .expect("a refused client gives up");
        assert!(joined.is_err(), "a client with {what} joined the router");
    }

    stop.send(true).unwrap();
    let _ = tokio::time::timeout(Duration::from_secs(10), agent).await;
    let gone = rov1_gone(&s).await;
    drop(listeners);
    let _ = forger.close().await;
    tokio::time::timeout(Duration::from_secs(20), s.shutdown())
        .await
        .expect("server stops")
        .unwrap();
    if let Err(e) = router.close().await {
        eprintln!("router close: {e}");
    }
    outcome.expect("the ACL test ran out of time");
    assert!(
        gone,
        "rov-1 still alive after it stopped: rov-2's forged token got through"
    );
    std::fs::remove_dir_all(&data).unwrap();
}
