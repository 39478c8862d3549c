//! Starting and stopping the whole server: data folder, token, link emulator and ground side,
//! event pump, HTTP listener, and (all-in-one) the simulated vehicles.

use crate::active_skill::ActiveSkills;
use crate::auth::{generate_token, write_token_file, Leases, OperatorToken};
use crate::config::{Foxglove, ServerConfig};
use crate::credentials::Credentials;
use crate::foxglove_live::FoxgloveLive;
use crate::gateway::{spawn_event_pump, spawn_link_ticker, Gateway};
use crate::recording::Recordings;
use crate::ros2_live::Ros2Live;
use crate::state::AppState;
use crate::store::Store;
use crate::telemetry::TelemetryRecorder;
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
    /// Where vehicles join (the vehicle side of the link emulator).
    pub vehicle_endpoint: String,
    /// Where Foxglove connects (ws://ADDR), or why it cannot (the default port was taken).
    pub foxglove: Result<Option<SocketAddr>, String>,
    foxglove_live: Option<FoxgloveLive>,
    /// Where ROS 2 through rmw_zenoh sees the vehicles (the ground network's endpoint), or why not.
    pub ros2: Result<String, String>,
    ros2_live: Option<Ros2Live>,
    pub state: Arc<AppState>,
    stop: watch::Sender<bool>,
    http: JoinHandle<std::io::Result<()>>,
    tasks: Vec<JoinHandle<()>>,
    agents: crate::allinone::Agents,
}

impl RunningServer {
    /// The console's URL as a person types it.
    pub fn console_url(&self) -> String {
        let ip = self.addr.ip();
        let host = if ip.is_unspecified() {
            "127.0.0.1".to_string()
        } else if ip.is_ipv6() {
            format!("[{ip}]")
        } else {
            ip.to_string()
        };
        format!("http://{host}:{}/", self.addr.port())
    }

    /// Stops accepting requests, lets running ones finish, stops the vehicles, the link and the
    /// recorders, and completes every recording file.
    pub async fn shutdown(self) -> anyhow::Result<()> {
        let _ = self.stop.send(true);
        let http = self.http.await;
        self.agents.stop().await;
        if let Some(f) = self.foxglove_live {
            f.stop().await;
        }
        if let Some(r) = self.ros2_live {
            r.stop();
        }
        for t in &self.tasks {
            t.abort();
        }
        self.state.gateway.stop().await;
        if let Some(t) = self.state.telemetry.clone() {
            tokio::task::spawn_blocking(move || t.finish()).await.ok();
        }
        http.context("HTTP task panicked")?
            .context("HTTP server failed")?;
        Ok(())
    }
}

/// Where `occ-server vehicles add` finds the endpoint the running server's vehicles join.
pub const VEHICLE_NETWORK_FILE: &str = "vehicle-network";

/// Looks at the credentials folder every second and hands the ground new keys when it changed
/// (`occ-server vehicles add` / `revoke` while the server runs).
fn spawn_credentials_watch(
    credentials: Credentials,
    site_secret: Option<Vec<u8>>,
    gateway: Arc<Gateway>,
) -> JoinHandle<()> {
    tokio::spawn(async move {
        let mut seen = credentials.fingerprint();
        let mut tick = tokio::time::interval(std::time::Duration::from_secs(1));
        loop {
            tick.tick().await;
            let now = credentials.fingerprint();
            if now == seen {
                continue;
            }
            match credentials.key_store(site_secret.clone()) {
                Ok(keys) => {
                    tracing::info!(
                        provisioned = keys.vehicles.len(),
                        revoked = keys.revoked.len(),
                        "vehicle credentials reloaded from {}",
                        credentials.dir().display()
                    );
                    gateway.ground.set_keys(keys);
                    seen = now;
                }
                // Half-written by hand, say: keep the keys in use and look again next second.
                Err(e) => tracing::warn!("vehicle credentials not reloaded: {e}"),
            }
        }
    })
}

/// One of a standby pair: the operators' control leases held by the active OCC move over at a
/// takeover (a console holding one keeps it at the new active OCC).
fn spawn_lease_handover(state: Arc<AppState>) -> JoinHandle<()> {
    let mut rx = state.gateway.ground.subscribe();
    tokio::spawn(async move {
        while let Some(ev) = crate::ground::next_event(&mut rx, "lease handover").await {
            if let crate::ground::GroundEvent::Role {
                role: crate::ground::lease::Role::Active,
                ..
            } = ev
            {
                let leases = state.gateway.ground.peer_control_leases();
                tracing::info!("{} control lease(s) taken over", leases.len());
                state.leases.install(&leases);
                state.gateway.ground.set_control_leases(state.leases.list());
            }
        }
    })
}

/// Starts everything the configuration asks for and returns once the HTTP listener is bound.
pub async fn start(config: ServerConfig) -> anyhow::Result<RunningServer> {
    std::fs::create_dir_all(&config.data)
        .with_context(|| format!("cannot create the data folder {}", config.data.display()))?;
    let (store, warnings) = Store::open(&config.data).context("cannot open the data folder")?;
    for w in warnings {
        tracing::warn!("{w}");
    }
    crate::bundled::ensure_bundled_demos(&store);
    let (token, token_generated) = match &config.token {
        Some(t) => (t.clone(), false),
        None => {
            let t = generate_token();
            write_token_file(&config.data, &t)
                .context("cannot write the operator token to the data folder")?;
            (t, true)
        }
    };
    let credentials = Credentials::new(&config.data);
    if config.agent {
        // The all-in-one server's own vehicles are provisioned like any other.
        for i in 1..=config.vehicles {
            credentials
                .ensure(&format!("rov-{i}"))
                .context("cannot provision the simulated vehicles")?;
        }
    }
    let keys = credentials
        .key_store(config.site_secret.clone())
        .context("cannot read the vehicle credentials")?;
    // The site: a scenario file given at start replaces the data folder's (and is kept there);
    // otherwise the data folder's, with the valves moved since, or the default one.
    let scene = match &config.scene {
        Some(s) => {
            store
                .save_scene(s)
                .context("cannot keep the site in the data folder")?;
            s.clone()
        }
        None => store
            .load_scene()
            .context("the data folder's site does not load (fix or remove it, or give --scene)")?
            .unwrap_or_default(),
    };
    let link = shared::wire::link::Profile::parse(&config.link_profile)
        .map_err(|e| anyhow::anyhow!("{e}"))?
        .config();
    let journal = config.data.join(crate::journal::FILE_NAME);
    let gateway = Arc::new(match &config.ground_connect {
        None => {
            Gateway::start(
                &config.vehicle_listen,
                &config.ground_listen,
                link,
                keys.clone(),
                Some(&journal),
                scene.clone(),
            )
            .await?
        }
        Some(ground) => {
            let pair = match &config.pair {
                Some(p) => Some(crate::ground::PairConfig {
                    lease: crate::ground::lease::LeaseConfig::new(
                        &p.occ_id,
                        if p.standby {
                            crate::ground::lease::Role::Standby
                        } else {
                            crate::ground::lease::Role::Active
                        },
                    ),
                    key: crate::pair_cli::read_peer_key(&config.data)?,
                    epoch_unix_s: 0.0,
                }),
                None => None,
            };
            let ground_config = crate::ground::GroundConfig {
                keys: keys.clone(),
                link: shared::wire::protocol::LinkHint::of(&link),
                scene: scene.clone(),
                pair,
                ..Default::default()
            };
            Gateway::join(
                ground,
                &config.vehicle_listen,
                ground_config,
                Some(&journal),
            )
            .await?
        }
    });
    let vehicle_endpoint = gateway.vehicle_endpoint()?;
    crate::store::atomic_write(
        &config.data.join(VEHICLE_NETWORK_FILE),
        format!("{vehicle_endpoint}\n").as_bytes(),
    )
    .context("cannot write the vehicle network's endpoint to the data folder")?;
    let listener = tokio::net::TcpListener::bind(config.http)
        .await
        .with_context(|| format!("cannot listen on {}", config.http))?;
    let addr = listener.local_addr()?;
    let live = Arc::new(crate::live::LiveHub::new(1024));
    let recordings = Arc::new(Recordings::default());
    for said in crate::telemetry::repair_cut_recordings(&store.recordings_dir()) {
        tracing::warn!("{said}");
    }
    let recordings_dir = store.recordings_dir();
    let telemetry = config
        .record_telemetry
        .then(|| Arc::new(TelemetryRecorder::new(&recordings_dir)));
    let mut tasks = vec![
        spawn_event_pump(
            &gateway.ground,
            live.clone(),
            telemetry.clone(),
            recordings.clone(),
        ),
        spawn_link_ticker(gateway.clone(), live.clone()),
        spawn_credentials_watch(
            credentials.clone(),
            config.site_secret.clone(),
            gateway.clone(),
        ),
    ];
    let active_skills = ActiveSkills::default();
    let (foxglove_live, foxglove) = match config.foxglove {
        Foxglove::Off => (None, Ok(None)),
        Foxglove::Listen { addr, required } => {
            match FoxgloveLive::start(
                addr,
                gateway.clone(),
                scene.clone(),
                active_skills.subscribe(),
            )
            .await
            {
                Ok(f) => {
                    let bound = f.addr;
                    (Some(f), Ok(Some(bound)))
                }
                // Before the vehicles start: an error leaves nothing running.
                Err(e) if required => return Err(e.into()),
                // The default port: the OCC's work does not wait on a viewer; say it loudly.
                Err(e) => {
                    let said = format!(
                        "{e}; Foxglove live is off (--foxglove ADDR:PORT to choose another port)"
                    );
                    tracing::warn!("{said}");
                    (None, Err(said))
                }
            }
        }
    };
    // ROS 2 is a view like Foxglove: the OCC works without it, and says why it is missing.
    let ground_endpoint = gateway.ground_endpoint()?;
    let (ros2_live, ros2) = match Ros2Live::start(&ground_endpoint, &gateway.ground).await {
        Ok(r) => (Some(r), Ok(ground_endpoint)),
        Err(e) => {
            tracing::warn!("{e}");
            (None, Err(e.to_string()))
        }
    };
    let agents = if config.agent {
        match crate::allinone::Agents::start(config.vehicles, &vehicle_endpoint, &keys, &scene)
            .await
        {
            Ok(a) => a,
            // The server is still useful without its own vehicle (split deployment); say so loudly.
            Err(e) => {
                tracing::error!("no simulated vehicle: {e:#}");
                crate::allinone::Agents::none()
            }
        }
    } else {
        crate::allinone::Agents::none()
    };
    let (stop, mut stopped) = watch::channel(false);
    // Two worker threads: the machine the server shares with its vehicles is small.
    let experiments = Arc::new(crate::experiment::job::LatencyJobs::new(
        config.data.join("experiments").join("latency"),
        2,
    ));
    let state = Arc::new(AppState {
        stopping: stop.subscribe(),
        config,
        store,
        token: OperatorToken::new(&token),
        leases: Leases::default(),
        gateway,
        live,
        recordings,
        experiments,
        telemetry,
        replay: Arc::new(crate::replay::Catalog::new(&recordings_dir)),
        started: std::time::Instant::now(),
        site_writes: tokio::sync::Mutex::new(()),
        active_skills,
    });
    if state.gateway.ground.pair_view().is_some() {
        tasks.push(spawn_lease_handover(state.clone()));
    }
    let app = crate::api::router(state.clone());
    // TCP_NODELAY: WebSocket events are small writes pushed as they arrive. With Nagle's algorithm
    // a write waits for the ACK of the previous one, which the client delays by up to 40 ms
    // (delayed ACK), and status would reach the console tens of ms late whenever two events follow
    // each other closely (measured by benches/server_load.rs: p99 45 ms -> a few ms).
    let listener = axum::serve::ListenerExt::tap_io(listener, |tcp: &mut tokio::net::TcpStream| {
        if let Err(e) = tcp.set_nodelay(true) {
            tracing::debug!("cannot set TCP_NODELAY on an HTTP connection: {e}");
        }
    });
    let http = tokio::spawn(async move {
        axum::serve(listener, app)
            .with_graceful_shutdown(async move {
                let _ = stopped.wait_for(|s| *s).await;
            })
            .await
    });
    Ok(RunningServer {
        addr,
        token,
        token_generated,
        vehicle_endpoint,
        foxglove,
        foxglove_live,
        ros2,
        ros2_live,
        state,
        stop,
        http,
        tasks,
        agents,
    })
}
