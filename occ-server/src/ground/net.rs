//! [`Ground`]: the zenoh adapter around [`GroundCore`] on the ground-side network.
//!
//! Subscriber callbacks hand each sample to the core under a short mutex; requests from the HTTP
//! layer do the same; a timer task steps the core at its next wake-up. Whatever a step returns is
//! queued, still under the mutex, to one sender task (so the order on the wire is the order of the
//! core's decisions) and to the event channel the HTTP/WebSocket layer reads. Nothing here decides
//! anything about a command.

use super::core::{ExecuteRequest, GroundConfig, GroundCore, GroundError, GroundOutput, Incoming};
use super::fleet::VehicleInfo;
use super::keystore::KeyStore;
use super::teleop::{Admit, ClientId};
use super::GroundEvent;
use crate::journal::{CommandJournal, Opened};
use shared::wire::keys::{self, KeyKind};
use shared::wire::protocol::{
    Command, LinkHint, Message, Mode, SkillUpload, TeleopSample, TrackedCommand,
};
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};
use tokio::sync::{broadcast, mpsc, Notify};
use zenoh::pubsub::Subscriber;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::{Sample, SampleKind};
use zenoh::Session;

/// The ground's time base: the wall clock since start, or a clock the caller sets (tests that
/// drive the real core through the HTTP layer without sockets).
#[derive(Clone)]
pub enum GroundClock {
    Wall(Instant),
    Manual(Arc<Mutex<f64>>),
}

impl GroundClock {
    pub fn manual() -> Self {
        GroundClock::Manual(Arc::new(Mutex::new(0.0)))
    }

    pub fn now(&self) -> f64 {
        match self {
            GroundClock::Wall(epoch) => epoch.elapsed().as_secs_f64(),
            GroundClock::Manual(t) => *t.lock().unwrap_or_else(|p| p.into_inner()),
        }
    }

    /// Moves a manual clock on (a wall clock moves by itself).
    pub fn advance(&self, by_s: f64) {
        if let GroundClock::Manual(t) = self {
            *t.lock().unwrap_or_else(|p| p.into_inner()) += by_s;
        }
    }
}

struct Inner {
    core: Mutex<GroundCore>,
    events: broadcast::Sender<GroundEvent>,
    outbox: mpsc::UnboundedSender<Message>,
    timer: Notify,
    clock: GroundClock,
    next_client: AtomicU64,
    /// Where accepted commands and their states are written before anything goes on the wire.
    journal: Mutex<Option<CommandJournal>>,
    /// The last journal write failed (alerted once, until a write succeeds again).
    journal_failing: AtomicBool,
    /// The batch of command records the standby of a pair acknowledged (0: none).
    replicated: tokio::sync::watch::Sender<u64>,
}

impl Inner {
    fn lock(&self) -> MutexGuard<'_, GroundCore> {
        self.core.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn now(&self) -> f64 {
        self.clock.now()
    }

    /// Runs `f` on the core at the current time, then one step with `inbox`, and dispatches what
    /// the step produced before the lock is released.
    fn with_core<T>(&self, inbox: Vec<Incoming>, f: impl FnOnce(&mut GroundCore, f64) -> T) -> T {
        let now = self.now();
        let mut core = self.lock();
        let result = f(&mut core, now);
        let out = core.step(now, inbox);
        self.replicated.send_if_modified(|seen| {
            let upto = core.replicated_upto();
            let moved = upto != *seen;
            *seen = upto;
            moved
        });
        self.dispatch(out);
        result
    }

    fn dispatch(&self, out: GroundOutput) {
        self.write_journal(&out.journal);
        let sent = !out.messages.is_empty();
        for m in out.messages {
            // The sender task lives as long as the ground; a closed channel means shutdown.
            let _ = self.outbox.send(m);
        }
        for e in out.events {
            match &e {
                GroundEvent::Alert {
                    vehicle, message, ..
                } => tracing::warn!(vehicle, %message, "ground alert"),
                GroundEvent::Held { vehicle, reason } => {
                    tracing::info!(vehicle, reason, "vehicle told to hold")
                }
                _ => {}
            }
            // No receiver is fine: nobody watches.
            let _ = self.events.send(e);
        }
        if sent {
            // A new command may have moved the next retransmission earlier.
            self.timer.notify_one();
        }
    }
}

impl Inner {
    /// Makes a step's records durable. A failure does not stop the ground (the vehicles are still
    /// commanded), but the operator is told that what is accepted now may not survive a restart.
    fn write_journal(&self, records: &[super::CommandRecord]) {
        if records.is_empty() {
            return;
        }
        let mut journal = self.journal.lock().unwrap_or_else(|p| p.into_inner());
        let Some(journal) = journal.as_mut() else {
            return;
        };
        let message = match journal.append(records) {
            Ok(()) if self.journal_failing.swap(false, Ordering::Relaxed) => {
                format!(
                    "the command journal {} is written again",
                    journal.path().display()
                )
            }
            Ok(()) => return,
            Err(e) => {
                tracing::error!("{e}");
                if self.journal_failing.swap(true, Ordering::Relaxed) {
                    return;
                }
                format!("{e}: commands accepted from now on may be lost if the OCC restarts")
            }
        };
        let _ = self.events.send(GroundEvent::Alert {
            vehicle: None,
            level: super::AlertLevel::Error,
            message,
        });
    }
}

/// The ground side. Cheap to clone; every clone is the same ground.
#[derive(Clone)]
pub struct Ground {
    inner: Arc<Inner>,
    _subscribers: Arc<Vec<Subscriber<()>>>,
}

impl Ground {
    /// Starts the ground side on `session` (a session of the ground-side network), with the
    /// command journal at `journal` (recovered first, then written as commands go; None: commands
    /// live in memory only).
    pub async fn start(
        session: Session,
        mut config: GroundConfig,
        journal: Option<&Path>,
    ) -> Result<Ground, GroundError> {
        let epoch = Instant::now();
        let epoch_unix_s = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0.0, |d| d.as_secs_f64());
        if let Some(pair) = &mut config.pair {
            pair.epoch_unix_s = epoch_unix_s;
        }
        let paired = config.pair.is_some();
        let opened = match journal {
            Some(path) => {
                let opened = CommandJournal::open(path, epoch_unix_s)
                    .map_err(|e| GroundError::Journal(e.to_string()))?;
                for w in &opened.warnings {
                    tracing::warn!("{w}");
                }
                let open = opened
                    .recovered
                    .iter()
                    .filter(|r| !r.command.state.is_terminal())
                    .count();
                tracing::info!(
                    "command journal {}: {} commands recovered, {open} of them unfinished",
                    path.display(),
                    opened.recovered.len()
                );
                Some(opened)
            }
            None => None,
        };
        let (ground, outbox_rx) = Self::new(config, GroundClock::Wall(epoch), opened);
        let inner = &ground.inner;
        let zerr = |e: zenoh::Error| GroundError::Zenoh(e.to_string());
        let mut subscribers = Vec::new();
        let routes = crate::zenoh_net::RouteWarmer::start(session.clone());
        let peer_keys: &[&str] = if paired { &[keys::ALL_OCC_PEER] } else { &[] };
        for key in [
            keys::ALL_STATUS,
            keys::ALL_REPLY,
            keys::ALL_VIDEO,
            keys::ros2::ALL_GROUND_POSES,
        ]
        .iter()
        .chain(peer_keys)
        {
            let key = *key;
            let peer = key == keys::ALL_OCC_PEER;
            let weak = Arc::downgrade(inner);
            let routes = routes.clone();
            let sub = session
                .declare_subscriber(key)
                .callback(move |sample: Sample| {
                    if sample.kind() != SampleKind::Put {
                        return;
                    }
                    routes.saw(sample.key_expr().as_str());
                    if let Some(inner) = weak.upgrade() {
                        let message = Message {
                            key: sample.key_expr().as_str().to_string(),
                            payload: sample.payload().to_bytes().into_owned(),
                            attachment: sample.attachment().map(|a| a.to_bytes().into_owned()),
                        };
                        let incoming = if peer {
                            Incoming::Peer(message)
                        } else {
                            Incoming::Sample(message)
                        };
                        inner.with_core(vec![incoming], |_, _| ());
                    }
                })
                .await
                .map_err(zerr)?;
            subscribers.push(sub);
        }
        for key in [keys::ALL_ALIVE, keys::ros2::ALL_GROUND_ALIVE] {
            let weak = Arc::downgrade(inner);
            let alive = session
                .liveliness()
                .declare_subscriber(key)
                .history(true)
                .callback(move |sample: Sample| {
                    let up = sample.kind() == SampleKind::Put;
                    let incoming = match keys::parse(sample.key_expr().as_str()) {
                        Some((vehicle, KeyKind::Alive)) => Incoming::Liveliness {
                            vehicle: vehicle.to_string(),
                            alive: up,
                        },
                        Some((vehicle, KeyKind::Ros2Alive)) => Incoming::Ros2Liveliness {
                            vehicle: vehicle.to_string(),
                            alive: up,
                        },
                        _ => return,
                    };
                    if let Some(inner) = weak.upgrade() {
                        inner.with_core(vec![incoming], |_, _| ());
                    }
                })
                .await
                .map_err(zerr)?;
            subscribers.push(alive);
        }
        tokio::spawn(sender_task(Arc::downgrade(inner), session, outbox_rx));
        Ok(Ground {
            _subscribers: Arc::new(subscribers),
            ..ground
        })
    }

    /// The ground without a network: what it publishes comes out of the returned receiver, what
    /// arrives goes in through [`deliver`](Self::deliver), on `clock`. The HTTP layer's tests run
    /// the real core this way.
    pub fn detached(
        config: GroundConfig,
        clock: GroundClock,
    ) -> (Ground, mpsc::UnboundedReceiver<Message>) {
        Self::new(config, clock, None)
    }

    fn new(
        config: GroundConfig,
        clock: GroundClock,
        journal: Option<Opened>,
    ) -> (Ground, mpsc::UnboundedReceiver<Message>) {
        let first_seq = config.first_seq.unwrap_or_else(|| {
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_micros() as u64)
                .unwrap_or(1)
        });
        let (events, _) = broadcast::channel(config.event_capacity.max(16));
        let (outbox, outbox_rx) = mpsc::unbounded_channel();
        let mut core = GroundCore::new(config, first_seq);
        let journal = journal.map(|o| {
            core.restore_journal(clock.now(), o.recovered);
            o.journal
        });
        let inner = Arc::new(Inner {
            core: Mutex::new(core),
            events,
            outbox,
            timer: Notify::new(),
            clock,
            next_client: AtomicU64::new(1),
            journal: Mutex::new(journal),
            journal_failing: AtomicBool::new(false),
            replicated: tokio::sync::watch::channel(0).0,
        });
        tokio::spawn(timer_task(Arc::downgrade(&inner)));
        (
            Ground {
                inner,
                _subscribers: Arc::new(Vec::new()),
            },
            outbox_rx,
        )
    }

    /// Hands what arrived from the vehicle network to the core (what the subscriptions do).
    pub fn deliver(&self, incoming: Vec<Incoming>) {
        self.inner.with_core(incoming, |_, _| ());
    }

    /// Receives every event from now on.
    pub fn subscribe(&self) -> broadcast::Receiver<GroundEvent> {
        self.inner.events.subscribe()
    }

    /// Ground time, seconds since start (the time base of every `*_s` field).
    pub fn now_s(&self) -> f64 {
        self.inner.now()
    }

    /// See [`GroundCore::register_skill`].
    pub fn register_skill(&self, skill_id: &str, skill: SkillUpload) -> String {
        self.inner.lock().register_skill(skill_id, skill)
    }

    /// See [`GroundCore::upload_skill`].
    pub fn upload_skill(
        &self,
        vehicle: &str,
        skill_id: &str,
        skill: SkillUpload,
    ) -> Result<String, GroundError> {
        self.inner.with_core(Vec::new(), |c, now| {
            c.upload_skill(now, vehicle, skill_id, skill)
        })
    }

    /// See [`GroundCore::execute`].
    pub fn execute(&self, vehicle: &str, request: ExecuteRequest) -> Result<String, GroundError> {
        self.inner
            .with_core(Vec::new(), |c, now| c.execute(now, vehicle, request))
    }

    /// See [`GroundCore::abort`].
    pub fn abort(&self, vehicle: &str, command_id: Option<&str>) -> Result<String, GroundError> {
        self.inner
            .with_core(Vec::new(), |c, now| c.abort(now, vehicle, command_id))
    }

    /// See [`GroundCore::supervise`].
    pub fn supervise(&self, vehicle: &str, command: Command) -> Result<String, GroundError> {
        self.inner
            .with_core(Vec::new(), |c, now| c.supervise(now, vehicle, command))
    }

    pub fn set_mode(&self, vehicle: &str, mode: Mode) -> Result<String, GroundError> {
        self.inner
            .with_core(Vec::new(), |c, now| c.set_mode(now, vehicle, mode))
    }

    /// The work site as the ground knows it.
    pub fn scene(&self) -> shared::models::scene::Scene {
        self.inner.lock().scene().clone()
    }

    /// See [`GroundCore::move_valve`].
    pub fn move_valve(
        &self,
        id: &str,
        pose: shared::pose::Pose,
    ) -> Result<super::ValveMoved, GroundError> {
        self.inner
            .with_core(Vec::new(), |c, now| c.move_valve(now, id, pose))
    }

    /// A new teleoperation source (one per console connection).
    pub fn new_client(&self) -> ClientId {
        ClientId(self.inner.next_client.fetch_add(1, Ordering::Relaxed))
    }

    /// See [`GroundCore::teleop`].
    pub fn teleop(
        &self,
        client: ClientId,
        vehicle: &str,
        sample: TeleopSample,
    ) -> Result<Admit, GroundError> {
        self.inner
            .with_core(Vec::new(), |c, now| c.teleop(now, client, vehicle, sample))
    }

    /// See [`GroundCore::client_gone`].
    pub fn client_gone(&self, client: ClientId) {
        self.inner
            .with_core(Vec::new(), |c, now| c.client_gone(now, client));
    }

    pub fn command(&self, command_id: &str) -> Option<TrackedCommand> {
        self.inner.lock().command(command_id).cloned()
    }

    /// Every command, newest first.
    pub fn commands(&self) -> Vec<TrackedCommand> {
        self.inner.lock().commands()
    }

    /// Every vehicle seen (liveliness or status), by id.
    pub fn vehicles(&self) -> Vec<VehicleInfo> {
        self.inner.lock().vehicles()
    }

    pub fn vehicle(&self, id: &str) -> Option<VehicleInfo> {
        self.inner.lock().vehicle(id)
    }

    /// See [`GroundCore::set_link`].
    pub fn set_link(&self, link: LinkHint) {
        self.inner.lock().set_link(link);
    }

    /// See [`GroundCore::set_keys`].
    pub fn set_keys(&self, keys: KeyStore) {
        self.inner.lock().set_keys(keys);
    }

    /// The smoothed command round trip measured so far, seconds.
    pub fn round_trip_s(&self) -> Option<f64> {
        self.inner.lock().round_trip_s()
    }

    /// See [`GroundCore::check_active`].
    pub fn check_active(&self) -> Result<(), GroundError> {
        self.inner.lock().check_active()
    }

    /// Waits (at most `limit`) until the standby of a pair holds the records of every command
    /// accepted so far, so that an answered request survives the active OCC's death. Returns false
    /// when the standby did not acknowledge in time (it is said in the log; the request stands).
    pub async fn replicated(&self, limit: Duration) -> bool {
        let mark = {
            let now = self.inner.now();
            self.inner.lock().replication_mark(now)
        };
        let Some(mark) = mark else { return true };
        let mut rx = self.inner.replicated.subscribe();
        let ok = tokio::time::timeout(limit, rx.wait_for(|upto| *upto >= mark))
            .await
            .is_ok_and(|r| r.is_ok());
        if !ok {
            tracing::warn!(
                "the standby OCC did not acknowledge command records (batch {mark}) within {limit:?}"
            );
        }
        ok
    }

    /// See [`GroundCore::pair_view`].
    pub fn pair_view(&self) -> Option<super::PairView> {
        let now = self.inner.now();
        self.inner.lock().pair_view(now)
    }

    /// See [`GroundCore::set_control_leases`].
    pub fn set_control_leases(&self, leases: Vec<super::peer::ControlLease>) {
        self.inner.lock().set_control_leases(leases);
    }

    /// See [`GroundCore::peer_control_leases`].
    pub fn peer_control_leases(&self) -> Vec<super::peer::ControlLease> {
        self.inner.lock().peer_control_leases()
    }
}

/// Publishes the core's messages in the order it made them.
async fn sender_task(
    weak: std::sync::Weak<Inner>,
    session: Session,
    mut rx: mpsc::UnboundedReceiver<Message>,
) {
    while let Some(m) = rx.recv().await {
        let Some(inner) = weak.upgrade() else { return };
        let teleop = matches!(keys::parse(&m.key), Some((_, KeyKind::Command("teleop"))));
        // Commands block rather than vanish in a local queue; teleop samples may drop (the next
        // one replaces them). Both go ahead of bulk traffic.
        let put = session
            .put(m.key.as_str(), m.payload)
            .encoding(zenoh::bytes::Encoding::APPLICATION_JSON)
            .priority(if teleop {
                Priority::RealTime
            } else {
                Priority::InteractiveHigh
            })
            .congestion_control(if teleop {
                CongestionControl::Drop
            } else {
                CongestionControl::Block
            })
            .express(true);
        if let Err(e) = put.await {
            let vehicle = keys::vehicle_of(&m.key).map(str::to_string);
            tracing::warn!(key = m.key, "could not send: {e}");
            let _ = inner.events.send(GroundEvent::Alert {
                vehicle,
                level: super::AlertLevel::Error,
                message: format!("could not send on {}: {e}", m.key),
            });
        }
    }
}

/// Steps the core at its next wake-up (retransmissions, status freshness, the dead-man), or when a
/// request may have moved that time earlier.
async fn timer_task(weak: std::sync::Weak<Inner>) {
    loop {
        let Some(inner) = weak.upgrade() else { return };
        inner.with_core(Vec::new(), |_, _| ());
        let now = inner.now();
        // At least a millisecond (never spin), at most half a second (a safety net: every request
        // that moves the wake-up earlier notifies).
        let wait = inner
            .lock()
            .next_wakeup()
            .map_or(0.5, |t| (t - now).clamp(0.001, 0.5));
        let notified = inner.timer.notified();
        tokio::select! {
            _ = tokio::time::sleep(Duration::from_secs_f64(wait)) => {}
            _ = notified => {}
        }
    }
}

/// The next ground event for `reader` (named in the warning when it fell behind and events were
/// skipped); None once the ground has stopped. Cancel-safe, as `broadcast::Receiver::recv` is.
pub async fn next_event(
    rx: &mut broadcast::Receiver<GroundEvent>,
    reader: &str,
) -> Option<GroundEvent> {
    loop {
        match rx.recv().await {
            Ok(ev) => return Some(ev),
            Err(broadcast::error::RecvError::Lagged(n)) => {
                tracing::warn!("{reader} lagged: {n} ground events skipped");
            }
            Err(broadcast::error::RecvError::Closed) => return None,
        }
    }
}
