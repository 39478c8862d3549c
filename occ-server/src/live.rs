//! The live events the WebSocket clients receive, and what each client asked to see of them.
//!
//! Every event is serialised once for all clients ([`LiveEvent::text`]) and carries what a client's
//! [`Watch`] needs to pass it on or not without parsing it: the vehicle it is about and its kind. A
//! console that shows one vehicle says so (`{"type": "watch", "vehicles": ["rov-1"]}`) and is then
//! sent that vehicle's status and video at full rate, every other vehicle's status at most once a
//! second (enough for a complete vehicle list) and no other vehicle's video; commands, alerts,
//! liveliness changes and link statistics always. A client that never says is sent everything.

use serde_json::Value;
use std::collections::{BTreeSet, HashMap};
use std::sync::Arc;
use tokio::sync::broadcast;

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

/// Sends an event to every WebSocket client (none connected is fine).
pub fn publish(tx: &broadcast::Sender<LiveEvent>, event: LiveEvent) {
    let _ = tx.send(event);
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
