//! What the ground believes from the vehicle network. A status or reply under `rov/<id>/` counts
//! only when it authenticates with vehicle `<id>`'s key ([`DownlinkVerifier`]: its tag and its
//! replay window); anything else under a provisioned or revoked vehicle's keys is dropped, counted
//! per cause and raised as an alert naming the vehicle and the key expression. A vehicle the OCC
//! has no credentials for is shown (watch only) but moves no command. Part of
//! [`super::GroundCore`]; no I/O, time an argument.

use super::keystore::KeyStore;
use shared::wire::protocol::{DownlinkReject, DownlinkVerifier, Message};
use std::collections::HashMap;

/// Seconds between two alerts about the same vehicle and cause (each says how many were dropped).
const ALERT_INTERVAL_S: f64 = 10.0;

/// Downlink messages believed and dropped, per cause (`GET /api/v1/vehicles`, `"auth"`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct AuthCounters {
    pub accepted: u64,
    pub unsigned: u64,
    pub bad_tag: u64,
    pub replayed: u64,
    /// Anything from a vehicle whose credentials were revoked.
    pub revoked: u64,
}

/// Why a message was dropped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Drop {
    Refused(DownlinkReject),
    Revoked,
}

impl std::fmt::Display for Drop {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Drop::Refused(r) => r.fmt(f),
            Drop::Revoked => f.write_str("the vehicle's credentials are revoked"),
        }
    }
}

/// What to make of one status or reply.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Belief {
    /// Authentic: it may move command states.
    Believed,
    /// From a vehicle the OCC has no credentials for: shown as `verified: false`, moves nothing.
    Unverified,
    /// Dropped; `alert` is the text to raise now (None while the cause was alerted recently).
    Dropped { cause: Drop, alert: Option<String> },
}

#[derive(Debug, Default)]
struct VehicleTrust {
    verifier: Option<DownlinkVerifier>,
    counters: AuthCounters,
    last_believed_s: Option<f64>,
    /// Last time something under this vehicle's keys failed its tag (or carried none).
    last_unauthentic_s: Option<f64>,
    /// Per cause: when it was last alerted, and drops since.
    alerted: HashMap<Drop, (f64, u64)>,
}

#[derive(Debug, Default)]
pub struct Trust {
    vehicles: HashMap<String, VehicleTrust>,
}

impl Trust {
    /// Judges one message on `rov/<vehicle>/status` or `rov/<vehicle>/reply`.
    pub fn check(&mut self, now: f64, keys: &KeyStore, vehicle: &str, m: &Message) -> Belief {
        if keys.is_revoked(vehicle) {
            return self.dropped(now, vehicle, &m.key, Drop::Revoked);
        }
        if !keys.has_key(vehicle) {
            return Belief::Unverified;
        }
        let provisioned = keys.vehicles.contains_key(vehicle);
        if !self.vehicles.contains_key(vehicle) {
            self.vehicles
                .insert(vehicle.to_string(), VehicleTrust::default());
        }
        let Some(v) = self.vehicles.get_mut(vehicle) else {
            return Belief::Unverified;
        };
        // The key (derived from the site secret for an unprovisioned id) is made once per key.
        if v.verifier.is_none() {
            v.verifier = keys.key_for(vehicle).map(DownlinkVerifier::new);
        }
        let Some(verifier) = v.verifier.as_mut() else {
            return Belief::Unverified;
        };
        match verifier.check(m) {
            Ok(()) => {
                v.counters.accepted += 1;
                v.last_believed_s = Some(now);
                Belief::Believed
            }
            // A key derived from the site secret exists for every id, so an unsigned status from a
            // vehicle that never authenticated is another vendor's vehicle: shown, watch only. Once
            // an id has authenticated, or when it was provisioned with its own key, unsigned
            // messages under its keys are forgeries.
            Err(DownlinkReject::Unsigned) if !provisioned && v.last_believed_s.is_none() => {
                v.counters.unsigned += 1;
                v.last_unauthentic_s = Some(now);
                Belief::Unverified
            }
            Err(reason) => {
                if reason != DownlinkReject::Replayed {
                    v.last_unauthentic_s = Some(now);
                }
                self.dropped(now, vehicle, &m.key, Drop::Refused(reason))
            }
        }
    }

    fn dropped(&mut self, now: f64, vehicle: &str, key_expr: &str, cause: Drop) -> Belief {
        let v = self.vehicles.entry(vehicle.to_string()).or_default();
        match cause {
            Drop::Refused(DownlinkReject::Unsigned) => v.counters.unsigned += 1,
            Drop::Refused(DownlinkReject::BadTag) => v.counters.bad_tag += 1,
            Drop::Refused(DownlinkReject::Replayed) => v.counters.replayed += 1,
            Drop::Revoked => v.counters.revoked += 1,
        }
        let slot = v.alerted.entry(cause).or_insert((f64::NEG_INFINITY, 0));
        slot.1 += 1;
        let alert = (now - slot.0 >= ALERT_INTERVAL_S).then(|| {
            let text = format!(
                "dropped {} message{} on {key_expr} claiming to be {vehicle}: {cause}",
                slot.1,
                if slot.1 == 1 { "" } else { "s" }
            );
            *slot = (now, 0);
            text
        });
        Belief::Dropped { cause, alert }
    }

    pub fn counters(&self, vehicle: &str) -> AuthCounters {
        self.vehicles
            .get(vehicle)
            .map(|v| v.counters)
            .unwrap_or_default()
    }

    /// What did not authenticate, in words, e.g. "40 with a tag that does not verify, 2 unsigned".
    pub fn summary(&self, vehicle: &str) -> String {
        let c = self.counters(vehicle);
        let parts: Vec<String> = [
            (c.bad_tag, "with a tag that does not verify"),
            (c.unsigned, "unsigned"),
            (c.replayed, "replayed"),
        ]
        .into_iter()
        .filter(|(n, _)| *n > 0)
        .map(|(n, what)| format!("{n} {what}"))
        .collect();
        if parts.is_empty() {
            "nothing refused".into()
        } else {
            format!("messages that did not authenticate: {}", parts.join(", "))
        }
    }

    /// True when, since `since`, messages under the vehicle's keys failed authentication and none
    /// passed: the vehicle is there but holds other credentials than this OCC's for it.
    pub fn speaks_with_another_key(&self, vehicle: &str, since: f64) -> bool {
        self.vehicles.get(vehicle).is_some_and(|v| {
            v.last_unauthentic_s.is_some_and(|t| t >= since)
                && v.last_believed_s.is_none_or(|t| t < since)
        })
    }

    /// The vehicle's key changed (provisioned anew, revoked): its window starts over.
    pub fn forget_key(&mut self, vehicle: &str) {
        if let Some(v) = self.vehicles.get_mut(vehicle) {
            v.verifier = None;
        }
    }
}
