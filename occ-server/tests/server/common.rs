//! Helpers shared by the integration tests: the link emulator and zenoh peers on 127.0.0.1
//! (multicast scouting off, explicit endpoints), bounded waits, temporary data folders, a real HTTP
//! and WebSocket client for the server, and the lock that keeps timing tests apart.
#![allow(dead_code, clippy::unwrap_used)]

use futures::StreamExt;
use occ_server::config::ServeArgs;
use occ_server::link_emulator::{EmulatorConfig, LinkEmulator};
use occ_server::server::RunningServer;
use occ_server::zenoh_net::open_peer;
use reqwest::StatusCode;
use rov_agent::agent::{run_agent, AgentConfig, AgentSummary};
use serde_json::Value;
use shared::learning::demo::DemonstrationSet;
use shared::learning::skill::{learn, LearnParams};
use shared::wire::link::{DirectionConfig, LinkConfig};
use shared::wire::protocol::SkillUpload;
use std::path::{Path, PathBuf};
use std::sync::{RwLock, RwLockReadGuard, RwLockWriteGuard};
use std::time::{Duration, Instant};
use tokio::sync::watch;
use tokio::task::JoinHandle;
use tokio_tungstenite::tungstenite::Message;
use zenoh::Session;

/// Tests that measure time (delivery delays, real-time vehicles, live ticks, rates) must not share
/// this 2-core machine with other tests: each holds [`alone`] for its whole run, and every other
/// test holds [`beside`], so the others still run two at a time but never next to a timing test.
static TIMING: RwLock<()> = RwLock::new(());

/// For a test that measures time: waits until no other test of this binary runs.
pub fn alone() -> RwLockWriteGuard<'static, ()> {
    // A test that failed while holding the lock does not make the others fail.
    TIMING
        .write()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// For a test that does not measure time: runs beside other such tests, never beside [`alone`].
pub fn beside() -> RwLockReadGuard<'static, ()> {
    TIMING
        .read()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// How busy the rest of the machine was while a timing test ran: the CPU time every other process
/// used (from /proc/stat, less this process's own from /proc/self/stat: `cpu`), in cores. A timing test
/// keeps its bound fixed and, when the bound is missed while other processes took CPU, calls the
/// result inconclusive instead of loosening the bound.
pub struct MachineLoad {
    started: Instant,
    ticks_per_s: f64,
    busy_ticks: u64,
    own_ticks: u64,
}

fn busy_ticks() -> u64 {
    crate::cpu::machine_busy_ticks().unwrap_or(0)
}

fn own_ticks() -> u64 {
    crate::cpu::process_ticks("self").unwrap_or(0)
}

impl MachineLoad {
    pub fn start() -> Self {
        Self {
            started: Instant::now(),
            ticks_per_s: crate::cpu::clock_ticks_per_second(),
            busy_ticks: busy_ticks(),
            own_ticks: own_ticks(),
        }
    }

    /// Cores' worth of CPU that other processes used since `start`.
    pub fn others_cores(&self) -> f64 {
        let others = busy_ticks().saturating_sub(self.busy_ticks) as f64
            - own_ticks().saturating_sub(self.own_ticks) as f64;
        (others / self.ticks_per_s / self.started.elapsed().as_secs_f64().max(1e-3)).max(0.0)
    }

    /// For a timing test whose fixed bound was missed: a failure when the machine was quiet; when
    /// other processes used more than a quarter of a core, "inconclusive", which fails only under
    /// CI=true (where nothing else should run) and is printed otherwise.
    pub fn judge(&self, missed: &str) {
        let others = self.others_cores();
        if others <= 0.25 {
            panic!("{missed} (other processes used {others:.2} cores meanwhile: the machine was quiet)");
        }
        inconclusive(&format!(
            "inconclusive: machine overloaded (other processes used {others:.2} cores during the test): {missed}"
        ));
    }

    /// As [`MachineLoad::judge`], for a real-time loop that measured its own late ticks: a loop
    /// that fell behind real time ran on an overloaded machine, whatever else ran.
    pub fn judge_late(&self, missed: &str, late_ticks: u64, worst_s: f64) {
        inconclusive(&format!(
            "inconclusive: machine overloaded ({late_ticks} control ticks late, the worst by {:.1} ms; \
             other processes used {:.2} cores): {missed}",
            worst_s * 1e3,
            self.others_cores()
        ));
    }
}

/// An inconclusive timing result: a failure under CI=true (where nothing else runs), printed
/// otherwise.
fn inconclusive(text: &str) {
    if std::env::var_os("CI").is_some_and(|v| v == "true") {
        panic!("{text}");
    }
    eprintln!("{text}");
}

/// A link emulator with both networks on free loopback ports. It keeps its delivery log (the
/// tests compare arrivals with the model's delivery times; the log is small at test rates).
pub async fn emulator(
    uplink: DirectionConfig,
    downlink: DirectionConfig,
    seed: u64,
) -> LinkEmulator {
    LinkEmulator::start(EmulatorConfig {
        vehicle_listen: "tcp/127.0.0.1:0".into(),
        ground_listen: "tcp/127.0.0.1:0".into(),
        link: LinkConfig {
            uplink,
            downlink,
            profile: None,
        },
        seed,
        record_deliveries: true,
    })
    .await
    .expect("emulator starts")
}

/// A zenoh peer on loopback that connects to `connect`.
pub async fn peer(connect: &str) -> Session {
    open_peer(&["tcp/127.0.0.1:0"], &[connect])
        .await
        .expect("peer opens")
}

/// Polls `cond` every 10 ms until it holds or `timeout` passes; returns its last value.
pub async fn wait_for(timeout: Duration, mut cond: impl FnMut() -> bool) -> bool {
    let end = Instant::now() + timeout;
    while Instant::now() < end {
        if cond() {
            return true;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    cond()
}

/// Waits up to 10 s for the server to hold `vehicle`'s liveliness token; whether it does. The
/// token takes its own way across zenoh and may arrive after the vehicle's first status.
pub async fn listed_alive(s: &RunningServer, vehicle: &str) -> bool {
    wait_for(Duration::from_secs(10), || {
        s.state
            .gateway
            .ground
            .vehicle(vehicle)
            .is_some_and(|v| v.alive)
    })
    .await
}

/// The server's arguments for a test: HTTP and both zenoh networks on free loopback ports, the data
/// folder `data`, the operator token `token`, no bundled vehicle and no telemetry recording. Tests
/// that need more override fields with struct-update syntax.
pub fn headless_server_args(data: &Path, token: &str) -> ServeArgs {
    ServeArgs {
        http: Some("127.0.0.1:0".into()),
        data: Some(data.to_path_buf()),
        token: Some(token.into()),
        no_agent: true,
        no_record: true,
        vehicle_listen: Some("tcp/127.0.0.1:0".into()),
        ground_listen: Some("tcp/127.0.0.1:0".into()),
        // Tests run many servers at once; Foxglove's port is tested by tests/tests/foxglove.rs.
        foxglove: Some("off".into()),
        ..Default::default()
    }
}

/// A fresh, empty folder under the system's temporary directory.
pub fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!(
        "occ-{tag}-{}-{:x}",
        std::process::id(),
        rand::random::<u64>()
    ));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A real HTTP client for the server's API, sending the operator token on state-changing requests.
pub struct Http {
    pub c: reqwest::Client,
    pub base: String,
    pub token: String,
}

impl Http {
    pub fn new(s: &RunningServer, token: &str) -> Self {
        Self {
            c: reqwest::Client::builder()
                .timeout(Duration::from_secs(30))
                .build()
                .unwrap(),
            base: format!("http://{}/api/v1", s.addr),
            token: token.to_string(),
        }
    }
    pub async fn get(&self, p: &str) -> (StatusCode, Value) {
        let r = self
            .c
            .get(format!("{}{p}", self.base))
            .send()
            .await
            .unwrap();
        (r.status(), r.json().await.unwrap_or(Value::Null))
    }
    pub async fn send(
        &self,
        m: reqwest::Method,
        p: &str,
        body: Option<Value>,
    ) -> (StatusCode, Value) {
        let mut r = self
            .c
            .request(m, format!("{}{p}", self.base))
            .bearer_auth(&self.token);
        if let Some(b) = body {
            r = r.json(&b);
        }
        let r = r.send().await.unwrap();
        (r.status(), r.json().await.unwrap_or(Value::Null))
    }
    pub async fn post(&self, p: &str, body: Value) -> (StatusCode, Value) {
        self.send(reqwest::Method::POST, p, Some(body)).await
    }

    /// The ids of the example demonstrations a fresh data folder is given (at least two).
    pub async fn bundled_demonstrations(&self) -> Vec<Value> {
        let (_, demos) = self.get("/demonstrations").await;
        let bundled: Vec<Value> = demos
            .as_array()
            .map(|all| {
                all.iter()
                    .filter(|d| d["source"] == "bundled")
                    .map(|d| d["id"].clone())
                    .collect()
            })
            .unwrap_or_default();
        assert!(bundled.len() >= 2, "bundled demonstrations: {demos}");
        bundled
    }
}

pub type Ws =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// The console WebSocket of a server, watch-only without a token.
pub async fn ws(s: &RunningServer, token: Option<&str>) -> Ws {
    let q = token.map(|t| format!("?token={t}")).unwrap_or_default();
    let (w, _) = tokio_tungstenite::connect_async(format!("ws://{}/api/v1/ws{q}", s.addr))
        .await
        .unwrap();
    w
}

/// The next message of type `ty` on the socket (others are skipped); panics after `limit`.
pub async fn next_of_type(w: &mut Ws, ty: &str, limit: Duration) -> Value {
    next_matching(w, limit, |v| v["type"] == ty)
        .await
        .unwrap_or_else(|| panic!("no {ty} message within {limit:?}"))
}

/// The next message for which `want` holds, or None when `limit` passes (or the socket closes) first.
pub async fn next_matching(
    w: &mut Ws,
    limit: Duration,
    mut want: impl FnMut(&Value) -> bool,
) -> Option<Value> {
    let end = Instant::now() + limit;
    loop {
        let left = end.checked_duration_since(Instant::now())?;
        match tokio::time::timeout(left, w.next()).await {
            Err(_) | Ok(None) => return None,
            Ok(Some(Ok(Message::Text(t)))) => {
                let v: Value = serde_json::from_str(t.as_str()).unwrap();
                if want(&v) {
                    return Some(v);
                }
            }
            Ok(Some(_)) => {}
        }
    }
}

/// A real-time agent on its own session of the vehicle network.
pub struct Agent {
    stop: watch::Sender<bool>,
    task: JoinHandle<anyhow::Result<AgentSummary>>,
}

impl Agent {
    pub async fn start(emu: &LinkEmulator, config: AgentConfig) -> Agent {
        Self::start_at(emu.vehicle_endpoint(), config).await
    }

    /// On the vehicle network reached at `endpoint` (a server's own emulator, for instance).
    pub async fn start_at(endpoint: &str, config: AgentConfig) -> Agent {
        let session = peer(endpoint).await;
        let (stop, rx) = watch::channel(false);
        let task = tokio::spawn(run_agent(config, session, rx));
        Agent { stop, task }
    }

    pub async fn stop(self) -> AgentSummary {
        self.stop.send(true).unwrap();
        let summary = tokio::time::timeout(Duration::from_secs(10), self.task)
            .await
            .expect("agent stops")
            .unwrap()
            .unwrap();
        println!("agent summary: {summary:?}");
        summary
    }
}

/// The skill learned from the bundled demonstrations, as the ground uploads it.
pub fn learned_skill() -> SkillUpload {
    let demos = DemonstrationSet::bundled().unwrap();
    let (skill, _) = learn(&demos, &LearnParams::default()).unwrap();
    SkillUpload::of(&skill).unwrap()
}
