//! The all-in-one deployment, kept apart from the server proper: the simulated vehicles that
//! `occ-server` starts in its own process (`--vehicles N`), through the same function the
//! `rov-agent` binary runs (`rov_agent::agent::run_agent`), each on its own zenoh session that
//! joins the vehicle network like any separately started vehicle would. The server knows them only
//! as vehicles on that network.

use crate::ground::KeyStore;
use anyhow::Context;
use rov_agent::agent::{open_session, run_agent, AgentConfig};
use shared::models::scene::Scene;
use tokio::sync::watch;
use tokio::task::JoinHandle;

pub struct Agents {
    stop: Option<watch::Sender<bool>>,
    handles: Vec<JoinHandle<()>>,
}

impl Agents {
    pub fn none() -> Self {
        Self {
            stop: None,
            handles: Vec::new(),
        }
    }

    /// Starts `n` vehicles `rov-1` ... `rov-n` joining the vehicle network at `endpoint`, each with
    /// its key from `keys` (provisioned in the data folder like any other vehicle), each
    /// simulating the work site `scene`.
    pub async fn start(
        n: u32,
        endpoint: &str,
        keys: &KeyStore,
        scene: &Scene,
    ) -> anyhow::Result<Self> {
        let (stop, stop_rx) = watch::channel(false);
        let mut handles = Vec::new();
        for i in 1..=n {
            let id = format!("rov-{i}");
            let key = keys
                .key_for(&id)
                .with_context(|| format!("vehicle {id} has no credentials"))?;
            let mut config = AgentConfig::new(&id, key);
            config.seed = u64::from(i);
            config.scene = scene.clone();
            config.validate().with_context(|| format!("vehicle {id}"))?;
            let session = open_session("peer", endpoint).await.with_context(|| {
                format!("vehicle {id} cannot join the vehicle network at {endpoint}")
            })?;
            let shutdown = stop_rx.clone();
            handles.push(tokio::spawn(async move {
                match run_agent(config, session, shutdown).await {
                    Ok(summary) => tracing::info!(vehicle = %id, ticks = summary.ticks, late_ticks = summary.late_ticks, "vehicle stopped"),
                    Err(e) => tracing::error!(vehicle = %id, "vehicle stopped with an error: {e:#}"),
                }
            }));
        }
        Ok(Self {
            stop: Some(stop),
            handles,
        })
    }

    pub async fn stop(self) {
        if let Some(s) = self.stop {
            let _ = s.send(true);
        }
        for h in self.handles {
            let _ = h.await;
        }
    }
}
