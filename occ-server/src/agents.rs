//! The simulated vehicles of the all-in-one system, run in-process through the same function the
//! `rov-agent` binary runs.

pub struct Agents {
    stop: Option<tokio::sync::watch::Sender<bool>>,
    handles: Vec<tokio::task::JoinHandle<()>>,
}

impl Agents {
    pub fn none() -> Self {
        Self { stop: None, handles: Vec::new() }
    }

    /// Starts `n` vehicles `rov-1` ... `rov-n` joining the vehicle network at `endpoint`.
    pub async fn start(n: u32, endpoint: &str, _site_secret: &[u8]) -> anyhow::Result<Self> {
        anyhow::bail!(
            "this build has no in-process vehicle yet (rov-agent's run_agent is not merged); start with --no-agent \
             and run `rov-agent --id rov-1 --connect {endpoint}` ({n} vehicle(s) asked for)"
        )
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
