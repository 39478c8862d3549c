//! What the two OCCs of a standby pair say to each other on `occ/<occ_id>/peer` (ground network):
//! heartbeats, the active OCC's command records, and a standby's request for all of them.
//!
//! Every message is `{"v", "from", "seq", "sent_unix_s", "body", "tag"}`, `tag` the hex
//! HMAC-SHA256 with the pair's shared secret (`DATA/occ-peer.key`) over the canonical JSON of the
//! rest, as the vehicles' commands are signed. A message is believed only when its tag verifies,
//! its `seq` is new for its sender (the sliding window of the vehicles' downlink, the first number
//! of a run being microseconds since the Unix epoch) and it was sent within
//! [`MAX_AGE_S`] of the receiver's clock (a capture of an earlier run replayed to a receiver that
//! just started). Anything else is dropped and counted: nothing unauthenticated moves a lease.

use super::lease::Role;
use super::CommandRecord;
use serde::{Deserialize, Serialize};
use shared::wire::protocol::{canonical_json, AuthKey, Fence, ReplayWindow};
use std::collections::HashMap;

/// Version of [`PeerMessage`].
pub const PEER_VERSION: u32 = 1;

/// A peer message older (or newer) than this by the receiver's clock is refused, s.
pub const MAX_AGE_S: f64 = 30.0;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PeerMessage {
    pub v: u32,
    pub from: String,
    pub seq: u64,
    pub sent_unix_s: f64,
    pub body: PeerBody,
    #[serde(default)]
    pub tag: String,
}

/// A control lease of an operator (`POST /vehicles/{id}/control`), carried so that the console
/// holding it keeps it at the OCC that takes over.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ControlLease {
    pub vehicle: String,
    pub lease: String,
    pub operator: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum PeerBody {
    Heartbeat {
        role: Role,
        fence: Option<Fence>,
        /// Record batches this run has published (a standby that holds fewer asks for all).
        batches: u64,
        /// This run of the sender (its first `seq`): batch numbers count within it.
        run: u64,
        /// The standby's acknowledgement: it holds every batch of `acked_run` up to `acked`.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        acked: Option<(u64, u64)>,
        /// The active OCC's operators' control leases.
        #[serde(default, skip_serializing_if = "Vec::is_empty")]
        leases: Vec<ControlLease>,
    },
    /// Command records, in the order the active OCC's journal got them; times in the sender's
    /// ground time, whose 0 is `epoch_unix_s`.
    Records {
        run: u64,
        batch: u64,
        epoch_unix_s: f64,
        records: Vec<CommandRecord>,
    },
    /// The standby holds every batch of `run` up to `upto` (sent as soon as a batch is applied:
    /// the active OCC answers a commanding request once its records are there).
    Ack { run: u64, upto: u64 },
    /// A standby missing batches asks for every record.
    Resync,
    /// Every command record the active OCC holds (the latest of each), up to batch `upto`.
    Snapshot {
        run: u64,
        upto: u64,
        epoch_unix_s: f64,
        records: Vec<CommandRecord>,
    },
}

impl PeerMessage {
    pub fn sign(key: &AuthKey, from: &str, seq: u64, sent_unix_s: f64, body: PeerBody) -> Self {
        let mut m = PeerMessage {
            v: PEER_VERSION,
            from: from.to_string(),
            seq,
            sent_unix_s,
            body,
            tag: String::new(),
        };
        m.tag = key.tag_message(&m.unsigned());
        m
    }

    fn unsigned(&self) -> serde_json::Value {
        let mut v = serde_json::to_value(self).unwrap_or(serde_json::Value::Null);
        if let Some(o) = v.as_object_mut() {
            o.remove("tag");
        }
        v
    }

    pub fn to_bytes(&self) -> Vec<u8> {
        serde_json::to_vec(self).unwrap_or_default()
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PeerReject {
    #[error("malformed peer message: {0}")]
    Malformed(String),
    #[error("peer message from {0} does not verify with the pair's secret")]
    BadTag(String),
    #[error("peer message from {from} replayed (seq {seq})")]
    Replay { from: String, seq: u64 },
    #[error("peer message from {from} sent {age_s:.0} s from now by this OCC's clock")]
    Stale { from: String, age_s: f64 },
}

/// Peer messages refused, by cause (`GET /api/v1/occ`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct PeerCounters {
    pub accepted: u64,
    pub rejected_auth: u64,
    pub rejected_replay: u64,
    pub rejected_stale: u64,
    pub rejected_malformed: u64,
}

/// Checks peer messages: tag, replay window per sender, age.
#[derive(Debug, Clone)]
pub struct PeerVerifier {
    key: AuthKey,
    windows: HashMap<String, ReplayWindow>,
    pub counters: PeerCounters,
}

impl PeerVerifier {
    pub fn new(key: AuthKey) -> Self {
        Self {
            key,
            windows: HashMap::new(),
            counters: PeerCounters::default(),
        }
    }

    pub fn check(&mut self, bytes: &[u8], now_unix_s: f64) -> Result<PeerMessage, PeerReject> {
        let r = self.check_inner(bytes, now_unix_s);
        let c = &mut self.counters;
        match &r {
            Ok(_) => c.accepted += 1,
            Err(PeerReject::Malformed(_)) => c.rejected_malformed += 1,
            Err(PeerReject::BadTag(_)) => c.rejected_auth += 1,
            Err(PeerReject::Replay { .. }) => c.rejected_replay += 1,
            Err(PeerReject::Stale { .. }) => c.rejected_stale += 1,
        }
        r
    }

    fn check_inner(&mut self, bytes: &[u8], now_unix_s: f64) -> Result<PeerMessage, PeerReject> {
        let malformed = |e: String| PeerReject::Malformed(e);
        let mut value: serde_json::Value =
            serde_json::from_slice(bytes).map_err(|e| malformed(e.to_string()))?;
        match value.get("v").and_then(serde_json::Value::as_u64) {
            Some(v) if v == u64::from(PEER_VERSION) => {}
            other => {
                return Err(malformed(format!(
                    "version {other:?}, this OCC reads {PEER_VERSION}"
                )))
            }
        }
        let from = value
            .get("from")
            .and_then(serde_json::Value::as_str)
            .unwrap_or("?")
            .to_string();
        let tag = match value.as_object_mut().and_then(|o| o.remove("tag")) {
            Some(serde_json::Value::String(t)) => t,
            _ => return Err(PeerReject::BadTag(from)),
        };
        if !self.key.verify_message(&value, &tag) {
            return Err(PeerReject::BadTag(from));
        }
        let mut m: PeerMessage =
            serde_json::from_value(value).map_err(|e| malformed(e.to_string()))?;
        m.tag = tag;
        let age_s = now_unix_s - m.sent_unix_s;
        if age_s.abs() > MAX_AGE_S {
            return Err(PeerReject::Stale { from, age_s });
        }
        if !self.windows.entry(from.clone()).or_default().accept(m.seq) {
            return Err(PeerReject::Replay { from, seq: m.seq });
        }
        Ok(m)
    }
}

/// The canonical text the tag covers (for tests that forge on purpose).
pub fn signed_text(m: &PeerMessage) -> String {
    canonical_json(&m.unsigned())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn key(s: &[u8]) -> AuthKey {
        AuthKey::from_bytes(s).unwrap()
    }

    fn beat(role: Role) -> PeerBody {
        PeerBody::Heartbeat {
            role,
            fence: Some(Fence::new(7, "occ-a")),
            batches: 0,
            run: 1,
            acked: None,
            leases: vec![],
        }
    }

    #[test]
    fn only_fresh_authentic_peer_messages_are_believed() {
        let pair = key(b"the pair's secret, 32 bytes long!");
        let mut v = PeerVerifier::new(pair.clone());
        let good = PeerMessage::sign(&pair, "occ-a", 100, 1000.0, beat(Role::Active));
        assert_eq!(v.check(&good.to_bytes(), 1000.5).unwrap(), good);
        // The same bytes again.
        assert!(matches!(
            v.check(&good.to_bytes(), 1000.6),
            Err(PeerReject::Replay { .. })
        ));
        // Another secret: a forged heartbeat.
        let forger = key(b"not the pair's secret, but long..");
        let forged = PeerMessage::sign(&forger, "occ-a", 101, 1000.0, beat(Role::Active));
        assert!(
            matches!(v.check(&forged.to_bytes(), 1000.6), Err(PeerReject::BadTag(f)) if f == "occ-a")
        );
        // An authentic message with its fence raised in transit.
        let mut edited: serde_json::Value = serde_json::from_slice(&good.to_bytes()).unwrap();
        edited["seq"] = 102.into();
        edited["body"]["fence"]["term"] = 99.into();
        assert!(matches!(
            v.check(&serde_json::to_vec(&edited).unwrap(), 1000.6),
            Err(PeerReject::BadTag(_))
        ));
        // A capture from long ago, new to this receiver.
        let old = PeerMessage::sign(&pair, "occ-a", 103, 100.0, beat(Role::Active));
        assert!(matches!(
            v.check(&old.to_bytes(), 1000.6),
            Err(PeerReject::Stale { .. })
        ));
        assert!(matches!(
            v.check(b"{\"v\":2}", 1000.6),
            Err(PeerReject::Malformed(_))
        ));
        assert_eq!(
            v.counters,
            PeerCounters {
                accepted: 1,
                rejected_auth: 2,
                rejected_replay: 1,
                rejected_stale: 1,
                rejected_malformed: 1,
            }
        );
        assert!(signed_text(&good).contains("\"from\":\"occ-a\""));
    }
}
