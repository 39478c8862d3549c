//! The live events the WebSocket clients receive, and what each client asked to see of them.
//!
//! Every event is serialised once for all clients ([`LiveEvent::text`]) and carries what a client's
//! [`Watch`] needs to pass it on or not without parsing it: the vehicle it is about and its kind. A
//! console that shows one vehicle says so (`{"type": "watch", "vehicles": ["rov-1"]}`) and is then
//! sent that vehicle's status and video at full rate, every other vehicle's status at most once a
//! second (enough for a complete vehicle list) and no other vehicle's video; commands, alerts,
//! liveliness changes and link statistics always. A client that never says is sent everything.
//!
//! The [`LiveHub`] applies each client's watch as it publishes, so a client's task wakes only for
//! what it sends: at a hundred vehicles a console watching one is sent ~120 events a second (its
//! vehicle's 20 statuses and 2 frames, 99 others' one status each), and was woken for all ~2,200
//! (every wake also looked at its socket for input).

use serde_json::Value;
use std::collections::{BTreeSet, HashMap};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Instant;
use tokio::sync::mpsc;

/// Interval between two statuses of a vehicle a client does not watch (s).
pub const UNWATCHED_STATUS_PERIOD_S: f64 = 1.0;
/// Most vehicles one watch names.
pub const MAX_WATCHED: usize = 256;

/// What an event is, as far as a client's watch cares.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LiveKind {
    Status,
    Video,
    /// The predictive display's ghost (`GroundEvent::Prediction`): like video, only for clients
    /// that watch its vehicle (or everything).
    Prediction,
    /// Commands, alerts, liveliness, link statistics: small, rare, always sent.
    Other,
}

/// One event for every WebSocket client.
#[derive(Debug, Clone)]
pub struct LiveEvent {
    pub kind: LiveKind,
    /// The vehicle it is about (status and video always have one).
    pub vehicle: Option<Arc<str>>,
    /// The JSON text frame.
    pub text: Arc<str>,
}

impl LiveEvent {
    /// An event of `kind` about `vehicle`.
    pub fn about(kind: LiveKind, vehicle: &str, value: &Value) -> Self {
        Self::about_text(kind, vehicle, value.to_string())
    }

    /// [`LiveEvent::about`] for JSON text already written.
    pub fn about_text(kind: LiveKind, vehicle: &str, text: String) -> Self {
        Self {
            kind,
            vehicle: Some(Arc::from(vehicle)),
            text: Arc::from(text),
        }
    }

    /// An event every client receives whatever it watches.
    pub fn general(value: &Value) -> Self {
        Self {
            kind: LiveKind::Other,
            vehicle: None,
            text: Arc::from(value.to_string()),
        }
    }
}

/// Every WebSocket client's queue and watch.
pub struct LiveHub {
    clients: Mutex<Vec<Arc<Slot>>>,
    /// Events one client may have queued before further ones are skipped (and it is told).
    capacity: usize,
    epoch: Instant,
}

struct Slot {
    watch: Mutex<Watch>,
    tx: mpsc::Sender<LiveEvent>,
    skipped: AtomicU64,
}

impl Slot {
    fn watch(&self) -> MutexGuard<'_, Watch> {
        self.watch.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// One client's end of the hub; leaving is dropping it.
pub struct LiveClient {
    slot: Arc<Slot>,
    rx: mpsc::Receiver<LiveEvent>,
}

impl LiveHub {
    pub fn new(capacity: usize) -> Self {
        Self {
            clients: Mutex::new(Vec::new()),
            capacity: capacity.max(1),
            epoch: Instant::now(),
        }
    }

    fn clients(&self) -> MutexGuard<'_, Vec<Arc<Slot>>> {
        self.clients.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// A new client, watching everything.
    pub fn join(&self) -> LiveClient {
        let (tx, rx) = mpsc::channel(self.capacity);
        let slot = Arc::new(Slot {
            watch: Mutex::new(Watch::default()),
            tx,
            skipped: AtomicU64::new(0),
        });
        self.clients().push(slot.clone());
        LiveClient { slot, rx }
    }

    /// Clients connected now.
    pub fn client_count(&self) -> usize {
        let mut clients = self.clients();
        clients.retain(|c| !c.tx.is_closed());
        clients.len()
    }

    /// Queues `event` for every client whose watch admits it (none connected is fine). A client
    /// whose queue is full misses it rather than slowing everyone; it is told how many it missed.
    pub fn publish(&self, event: LiveEvent) {
        let now_s = self.epoch.elapsed().as_secs_f64();
        let mut clients = self.clients();
        clients.retain(|c| !c.tx.is_closed());
        for c in clients.iter() {
            if !c.watch().admits(&event, now_s) {
                continue;
            }
            if let Err(mpsc::error::TrySendError::Full(_)) = c.tx.try_send(event.clone()) {
                c.skipped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

impl LiveClient {
    /// The next event for this client; `None` once the hub is gone.
    pub async fn recv(&mut self) -> Option<LiveEvent> {
        self.rx.recv().await
    }

    /// Events skipped since the last call because this client's queue was full.
    pub fn take_skipped(&self) -> u64 {
        self.slot.skipped.swap(0, Ordering::Relaxed)
    }

    /// What this client watches from now on ([`Watch::set`]); the list now watched.
    pub fn set_watch(
        &self,
        vehicles: Option<Vec<String>>,
    ) -> Result<Option<Vec<String>>, WatchError> {
        let mut watch = self.slot.watch();
        watch.set(vehicles)?;
        Ok(watch
            .vehicles()
            .map(|l| l.into_iter().map(str::to_string).collect()))
    }
}

/// Why a watch request was refused.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum WatchError {
    #[error("watch: {0:?} is not a vehicle id")]
    BadVehicle(String),
    #[error("watch: at most {MAX_WATCHED} vehicles, {0} named")]
    TooMany(usize),
}

/// What one client is sent. Pure: the time of each event is an argument.
#[derive(Debug, Default)]
pub struct Watch {
    /// `None`: everything (the default).
    vehicles: Option<BTreeSet<String>>,
    /// When each unwatched vehicle's status was last passed on (s).
    last_status_s: HashMap<Arc<str>, f64>,
}

impl Watch {
    /// Watch `vehicles` (`None`: everything again).
    pub fn set(&mut self, vehicles: Option<Vec<String>>) -> Result<(), WatchError> {
        if let Some(list) = &vehicles {
            if list.len() > MAX_WATCHED {
                return Err(WatchError::TooMany(list.len()));
            }
            if let Some(bad) = list
                .iter()
                .find(|v| !shared::wire::keys::is_valid_vehicle_id(v))
            {
                return Err(WatchError::BadVehicle(bad.clone()));
            }
        }
        self.vehicles = vehicles.map(|l| l.into_iter().collect());
        self.last_status_s.clear();
        Ok(())
    }

    /// The watched vehicles (`None`: everything).
    pub fn vehicles(&self) -> Option<Vec<&str>> {
        self.vehicles
            .as_ref()
            .map(|s| s.iter().map(String::as_str).collect())
    }

    /// Whether `event`, arriving at `now_s`, goes to this client.
    pub fn admits(&mut self, event: &LiveEvent, now_s: f64) -> bool {
        let (Some(watched), Some(vehicle)) = (&self.vehicles, &event.vehicle) else {
            return true;
        };
        match event.kind {
            LiveKind::Other => true,
            _ if watched.contains(vehicle.as_ref()) => true,
            LiveKind::Video | LiveKind::Prediction => false,
            LiveKind::Status => {
                let last = self.last_status_s.get(vehicle).copied();
                let due = last.is_none_or(|t| now_s - t >= UNWATCHED_STATUS_PERIOD_S);
                if due {
                    self.last_status_s.insert(vehicle.clone(), now_s);
                }
                due
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn status(v: &str) -> LiveEvent {
        LiveEvent::about(
            LiveKind::Status,
            v,
            &json!({"type": "status", "vehicle": v}),
        )
    }
    fn video(v: &str) -> LiveEvent {
        LiveEvent::about(LiveKind::Video, v, &json!({"type": "video", "vehicle": v}))
    }

    #[test]
    fn a_client_that_watches_nothing_in_particular_gets_everything() {
        let mut w = Watch::default();
        for i in 0..100 {
            let t = i as f64 * 0.05;
            assert!(w.admits(&status("rov-2"), t) && w.admits(&video("rov-2"), t));
        }
        assert_eq!(w.vehicles(), None);
    }

    #[test]
    fn a_watched_vehicle_comes_at_full_rate_the_others_status_once_a_second_and_no_video() {
        let mut w = Watch::default();
        w.set(Some(vec!["rov-1".into()])).unwrap();
        assert_eq!(w.vehicles(), Some(vec!["rov-1"]));
        let (mut mine, mut theirs, mut their_video) = (0, 0, 0);
        // 10 s of 20 Hz status and 2 Hz video from two vehicles.
        for i in 0..200 {
            let t = i as f64 * 0.05;
            mine += usize::from(w.admits(&status("rov-1"), t));
            theirs += usize::from(w.admits(&status("rov-2"), t));
            if i % 10 == 0 {
                assert!(w.admits(&video("rov-1"), t));
                their_video += usize::from(w.admits(&video("rov-2"), t));
            }
        }
        assert_eq!((mine, theirs, their_video), (200, 10, 0));
        // Commands, alerts and the like always pass, whichever vehicle they are about.
        let alert = LiveEvent::about(LiveKind::Other, "rov-2", &json!({"type": "alert"}));
        assert!(w.admits(&alert, 10.0));
        assert!(w.admits(&LiveEvent::general(&json!({"type": "link"})), 10.0));
        // Back to everything.
        w.set(None).unwrap();
        assert!(w.admits(&video("rov-2"), 10.0));
    }

    #[tokio::test]
    async fn the_hub_queues_for_each_client_what_its_watch_admits_and_counts_what_a_full_queue_skips(
    ) {
        let hub = LiveHub::new(3);
        let mut all = hub.join();
        let mut one = hub.join();
        assert_eq!(
            one.set_watch(Some(vec!["rov-1".into()])),
            Ok(Some(vec!["rov-1".to_string()]))
        );
        hub.publish(video("rov-2"));
        hub.publish(video("rov-1"));
        assert_eq!(all.recv().await.map(|e| e.text), Some(video("rov-2").text));
        assert_eq!(all.recv().await.map(|e| e.text), Some(video("rov-1").text));
        assert_eq!(one.recv().await.map(|e| e.text), Some(video("rov-1").text));
        assert!(
            one.rx.try_recv().is_err(),
            "rov-2's video is not queued for rov-1's watcher"
        );
        // Five more into a queue of three: two skipped, counted once.
        for _ in 0..5 {
            hub.publish(video("rov-1"));
        }
        assert_eq!((one.take_skipped(), one.take_skipped()), (2, 0));
        assert_eq!(hub.client_count(), 2);
        drop(all);
        assert_eq!(hub.client_count(), 1, "a client that left is forgotten");
    }

    #[test]
    fn a_bad_watch_is_refused_and_changes_nothing() {
        let mut w = Watch::default();
        w.set(Some(vec!["rov-1".into()])).unwrap();
        assert_eq!(
            w.set(Some(vec!["rov/1".into()])),
            Err(WatchError::BadVehicle("rov/1".into()))
        );
        let many = (0..=MAX_WATCHED).map(|i| format!("rov-{i}")).collect();
        assert_eq!(w.set(Some(many)), Err(WatchError::TooMany(MAX_WATCHED + 1)));
        assert_eq!(w.vehicles(), Some(vec!["rov-1"]));
    }
}
