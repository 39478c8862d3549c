//! Teleoperation forwarding: at most one sample per vehicle and console every `min_interval_s`
//! (25 Hz), never dropping the release of the dead-man switch, and the dead-man itself: when a
//! console that is flying a vehicle stops sending for `deadman_timeout_s`, or goes away, the vehicle
//! is told to hold. Part of [`super::GroundCore`]; no I/O, time an argument.

use std::collections::HashMap;

/// Identifies one source of teleoperation input (a console's WebSocket, the experiment's operator).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ClientId(pub u64);

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TeleopTiming {
    /// Minimum spacing of forwarded samples per vehicle and client, seconds (25 Hz: MAVLink
    /// MANUAL_CONTROL's rate).
    pub min_interval_s: f64,
    /// No input for this long while the switch is held: the vehicle is told to hold, seconds.
    pub deadman_timeout_s: f64,
}

impl Default for TeleopTiming {
    fn default() -> Self {
        Self {
            min_interval_s: 0.040,
            deadman_timeout_s: 0.5,
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Flying {
    last_input: f64,
    last_forward: Option<f64>,
    deadman: bool,
}

/// What to do with one sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Admit {
    Forward,
    /// Within the rate limit of the previous forwarded sample; the next one replaces it.
    RateLimited,
}

/// Per (client, vehicle): when input last came and was forwarded, and whether the switch is held.
#[derive(Debug, Default)]
pub struct Forwarder {
    timing: TeleopTiming,
    flying: HashMap<(ClientId, String), Flying>,
}

/// Clock readings that differ by less than this are the same instant (a simulated clock's sum of
/// ticks is not exactly a multiple of the sample period).
const SAME_INSTANT_S: f64 = 1e-6;

impl Forwarder {
    pub fn new(timing: TeleopTiming) -> Self {
        Self {
            timing,
            flying: HashMap::new(),
        }
    }

    /// A valid sample from `client` for `vehicle` with its switch state `deadman`.
    pub fn admit(&mut self, now: f64, client: ClientId, vehicle: &str, deadman: bool) -> Admit {
        let f = self
            .flying
            .entry((client, vehicle.to_string()))
            .or_insert(Flying {
                last_input: now,
                last_forward: None,
                deadman: false,
            });
        f.last_input = now;
        let releasing = f.deadman && !deadman;
        if !releasing
            && f.last_forward
                .is_some_and(|t| now - t + SAME_INSTANT_S < self.timing.min_interval_s)
        {
            return Admit::RateLimited;
        }
        f.last_forward = Some(now);
        f.deadman = deadman;
        Admit::Forward
    }

    /// Vehicles whose input stopped while the switch was held: each is returned once.
    pub fn timed_out(&mut self, now: f64) -> Vec<String> {
        let mut out = Vec::new();
        for ((_, vehicle), f) in self.flying.iter_mut() {
            if f.deadman && now - f.last_input > self.timing.deadman_timeout_s {
                f.deadman = false;
                out.push(vehicle.clone());
            }
        }
        out.sort();
        out.dedup();
        out
    }

    /// The client went away: the vehicles it was flying with the switch held.
    pub fn client_gone(&mut self, client: ClientId) -> Vec<String> {
        let mut out: Vec<String> = self
            .flying
            .iter()
            .filter(|((c, _), f)| *c == client && f.deadman)
            .map(|((_, v), _)| v.clone())
            .collect();
        self.flying.retain(|(c, _), _| *c != client);
        out.sort();
        out
    }

    /// When the next dead-man timeout would fire.
    pub fn next_deadline(&self) -> Option<f64> {
        self.flying
            .values()
            .filter(|f| f.deadman)
            // A millisecond past the limit: the check is strictly "longer than".
            .map(|f| f.last_input + self.timing.deadman_timeout_s + 1e-3)
            .min_by(f64::total_cmp)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const C: ClientId = ClientId(1);

    #[test]
    fn samples_closer_than_the_interval_are_dropped_but_a_release_never_is() {
        let mut f = Forwarder::new(TeleopTiming::default());
        assert_eq!(f.admit(0.0, C, "rov-1", true), Admit::Forward);
        assert_eq!(f.admit(0.01, C, "rov-1", true), Admit::RateLimited);
        assert_eq!(
            f.admit(0.02, C, "rov-1", false),
            Admit::Forward,
            "the release goes through at once"
        );
        // A 25 Hz stream on a clock that sums 0.01 s ticks is forwarded whole.
        let mut t = 1.0;
        let mut forwarded = 0;
        for _ in 0..100 {
            for _ in 0..4 {
                t += 0.01;
            }
            forwarded += usize::from(f.admit(t, C, "rov-1", true) == Admit::Forward);
        }
        assert_eq!(forwarded, 100);
        // Another vehicle has its own limit.
        assert_eq!(f.admit(t, C, "rov-2", true), Admit::Forward);
    }

    #[test]
    fn the_deadman_fires_once_after_the_timeout_and_when_the_client_goes() {
        let mut f = Forwarder::new(TeleopTiming::default());
        f.admit(0.0, C, "rov-1", true);
        f.admit(0.0, ClientId(2), "rov-2", true);
        assert_eq!(f.next_deadline(), Some(0.501));
        assert!(
            f.timed_out(0.5).is_empty(),
            "exactly the timeout is not longer than it"
        );
        f.admit(0.4, ClientId(2), "rov-2", true);
        assert_eq!(f.timed_out(0.501), vec!["rov-1".to_string()]);
        assert!(
            f.timed_out(0.6).is_empty(),
            "rov-1 is told once; rov-2 had input at 0.4 s"
        );
        assert_eq!(f.client_gone(ClientId(2)), vec!["rov-2".to_string()]);
        assert!(f.client_gone(C).is_empty(), "rov-1 was already released");
        assert_eq!(f.next_deadline(), None);
    }
}
