//! Authentication of what a vehicle sends (status and replies): the vehicle's own key, a sequence
//! number of its own, and a replay window on the ground.
//!
//! The tag travels as the message's attachment, `{"v": 1, "seq": N, "tag": "<hex>"}`, and the payload
//! stays exactly the JSON of the contract, so a reader that does not check tags still reads it. The
//! tag is HMAC-SHA256 with the vehicle's key over
//! `"udmp-rov downlink\0" || key expression || "\0" || seq (8 bytes, big endian) || payload bytes`:
//! the exact bytes that crossed the link (no canonical form needed, the payload is not re-encoded on
//! the way), bound to the key it was published on (a status cannot pass for a reply, nor rov-1's for
//! rov-2's), and separated from command tags by its prefix (a command tag is over JSON, which never
//! starts with that prefix).
//!
//! Sequence numbers start at the vehicle's clock in microseconds since the Unix epoch when it
//! starts and grow by one per message, so a restarted vehicle numbers above what it sent before and
//! a message captured before the restart is still refused.

use super::{AuthKey, Message, PROTOCOL_VERSION};
use serde::{Deserialize, Serialize};
use thiserror::Error;

const DOMAIN: &[u8] = b"udmp-rov downlink\0";

/// The attachment of an authenticated vehicle-to-ground message.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct DownlinkAuth {
    pub v: u32,
    pub seq: u64,
    pub tag: String,
}

/// A vehicle key's HMAC state after the domain prefix: keyed once, cloned per message (keying
/// HMAC anew would hash two more SHA-256 blocks for every status).
#[derive(Clone)]
struct DownlinkKey(super::auth::HmacSha256);

impl std::fmt::Debug for DownlinkKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("DownlinkKey(<secret>)")
    }
}

impl DownlinkKey {
    fn new(key: &AuthKey) -> Self {
        use hmac::Mac;
        let mut mac = key.mac();
        mac.update(DOMAIN);
        Self(mac)
    }

    fn mac(&self, key_expr: &str, seq: u64, payload: &[u8]) -> super::auth::HmacSha256 {
        use hmac::Mac;
        let mut mac = self.0.clone();
        mac.update(key_expr.as_bytes());
        mac.update(b"\0");
        mac.update(&seq.to_be_bytes());
        mac.update(payload);
        mac
    }

    fn tag(&self, key_expr: &str, seq: u64, payload: &[u8]) -> String {
        use hmac::Mac;
        hex::encode(self.mac(key_expr, seq, payload).finalize().into_bytes())
    }

    /// Checks a hex tag in constant time.
    fn verify(&self, key_expr: &str, seq: u64, payload: &[u8], tag_hex: &str) -> bool {
        use hmac::Mac;
        let Ok(tag) = hex::decode(tag_hex) else {
            return false;
        };
        self.mac(key_expr, seq, payload).verify_slice(&tag).is_ok()
    }
}

impl AuthKey {
    /// Hex tag of one downlink message.
    pub fn tag_downlink(&self, key_expr: &str, seq: u64, payload: &[u8]) -> String {
        DownlinkKey::new(self).tag(key_expr, seq, payload)
    }

    /// Checks a downlink tag in constant time.
    pub fn verify_downlink(&self, key_expr: &str, seq: u64, payload: &[u8], tag_hex: &str) -> bool {
        DownlinkKey::new(self).verify(key_expr, seq, payload, tag_hex)
    }
}

/// The vehicle's side: tags every status and reply it publishes.
#[derive(Debug, Clone)]
pub struct DownlinkSigner {
    key: DownlinkKey,
    next_seq: u64,
}

impl DownlinkSigner {
    /// `first_seq`: the vehicle's clock in microseconds since the Unix epoch at start (see the
    /// module documentation).
    pub fn new(key: AuthKey, first_seq: u64) -> Self {
        Self {
            key: DownlinkKey::new(&key),
            next_seq: first_seq,
        }
    }

    /// Sets the message's attachment to its authentication.
    pub fn sign(&mut self, mut message: Message) -> Message {
        let seq = self.next_seq;
        self.next_seq += 1;
        let auth = DownlinkAuth {
            v: PROTOCOL_VERSION,
            seq,
            tag: self.key.tag(&message.key, seq, &message.payload),
        };
        message.attachment = serde_json::to_vec(&auth).ok();
        message
    }
}

/// Why a downlink message was not believed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Error, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DownlinkReject {
    #[error("it carries no authentication")]
    Unsigned,
    #[error("its tag does not verify with the vehicle's key")]
    BadTag,
    #[error("its sequence number was already seen or is too old (a replay)")]
    Replayed,
}

/// The ground's side, one per vehicle: the key and the replay window.
#[derive(Debug, Clone)]
pub struct DownlinkVerifier {
    key: DownlinkKey,
    window: ReplayWindow,
}

impl DownlinkVerifier {
    pub fn new(key: AuthKey) -> Self {
        Self {
            key: DownlinkKey::new(&key),
            window: ReplayWindow::default(),
        }
    }

    /// Believes the message or says why not. Only an authentic message moves the window.
    pub fn check(&mut self, message: &Message) -> Result<(), DownlinkReject> {
        let auth: DownlinkAuth = message
            .attachment
            .as_deref()
            .and_then(|a| serde_json::from_slice(a).ok())
            .ok_or(DownlinkReject::Unsigned)?;
        if !self
            .key
            .verify(&message.key, auth.seq, &message.payload, &auth.tag)
        {
            return Err(DownlinkReject::BadTag);
        }
        if self.window.accept(auth.seq) {
            Ok(())
        } else {
            Err(DownlinkReject::Replayed)
        }
    }
}

/// Width of an anti-replay window.
pub const REPLAY_WINDOW: u64 = 64;

/// A sliding anti-replay window as in IPsec (RFC 4303, 3.4.3): a number is new when it is above
/// the highest seen, or inside the 64 below it and not seen yet. A link that reorders a little
/// still delivers; nothing is accepted twice.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReplayWindow {
    highest: Option<u64>,
    /// Bit i set = `highest - i` was seen.
    seen: u64,
}

impl ReplayWindow {
    /// A window that refuses everything at or below `floor` (e.g. the highest number accepted
    /// before a restart).
    pub fn above(floor: u64) -> Self {
        Self {
            highest: Some(floor),
            seen: u64::MAX,
        }
    }

    /// The highest number accepted so far.
    pub fn highest(&self) -> Option<u64> {
        self.highest
    }

    /// True (and remembered) when `seq` is new.
    pub fn accept(&mut self, seq: u64) -> bool {
        match self.highest {
            None => {
                self.highest = Some(seq);
                self.seen = 1;
            }
            Some(h) if seq > h => {
                let shift = seq - h;
                self.seen = if shift >= REPLAY_WINDOW {
                    1
                } else {
                    (self.seen << shift) | 1
                };
                self.highest = Some(seq);
            }
            Some(h) => {
                let age = h - seq;
                if age >= REPLAY_WINDOW || self.seen & (1 << age) != 0 {
                    return false;
                }
                self.seen |= 1 << age;
            }
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn key(vehicle: &str) -> AuthKey {
        AuthKey::derive(b"site secret for the tests", vehicle).unwrap()
    }

    fn status(payload: &str) -> Message {
        Message::new("rov/rov-1/status".into(), payload.as_bytes().to_vec())
    }

    #[test]
    fn signed_messages_pass_once_and_every_change_is_refused() {
        let mut signer = DownlinkSigner::new(key("rov-1"), 1_000);
        let mut ground = DownlinkVerifier::new(key("rov-1"));
        let m = signer.sign(status(r#"{"v":1}"#));
        let auth: DownlinkAuth = serde_json::from_slice(m.attachment.as_ref().unwrap()).unwrap();
        assert_eq!((auth.v, auth.seq, auth.tag.len()), (1, 1_000, 64));
        assert_eq!(ground.check(&m), Ok(()));
        assert_eq!(ground.check(&m), Err(DownlinkReject::Replayed));

        let fresh = signer.sign(status(r#"{"v":1}"#));
        let mut changed = fresh.clone();
        changed.payload = br#"{"v":2}"#.to_vec();
        assert_eq!(ground.check(&changed), Err(DownlinkReject::BadTag));
        let mut moved = fresh.clone();
        moved.key = "rov/rov-1/reply".into();
        assert_eq!(ground.check(&moved), Err(DownlinkReject::BadTag));
        let mut renumbered = fresh.clone();
        let mut a: DownlinkAuth =
            serde_json::from_slice(renumbered.attachment.as_ref().unwrap()).unwrap();
        a.seq += 5;
        renumbered.attachment = serde_json::to_vec(&a).ok();
        assert_eq!(ground.check(&renumbered), Err(DownlinkReject::BadTag));
        let mut bare = fresh.clone();
        bare.attachment = None;
        assert_eq!(ground.check(&bare), Err(DownlinkReject::Unsigned));
        // Signed by another vehicle's key: refused.
        let forged = DownlinkSigner::new(key("rov-2"), 5_000).sign(status(r#"{"v":1}"#));
        assert_eq!(ground.check(&forged), Err(DownlinkReject::BadTag));
        // The refusals did not move the window: the genuine message still passes.
        assert_eq!(ground.check(&fresh), Ok(()));
    }

    #[test]
    fn a_restarted_vehicle_numbers_above_and_old_captures_stay_refused() {
        let mut ground = DownlinkVerifier::new(key("rov-1"));
        let mut before = DownlinkSigner::new(key("rov-1"), 1_000);
        let captured = before.sign(status("a"));
        assert_eq!(ground.check(&captured), Ok(()));
        for _ in 0..100 {
            assert_eq!(ground.check(&before.sign(status("b"))), Ok(()));
        }
        // Restart: the clock moved on, so the first number is higher.
        let mut after = DownlinkSigner::new(key("rov-1"), 2_000_000);
        assert_eq!(ground.check(&after.sign(status("c"))), Ok(()));
        assert_eq!(ground.check(&captured), Err(DownlinkReject::Replayed));
    }

    #[test]
    fn the_window_takes_late_new_numbers_and_refuses_old_ones() {
        let mut w = ReplayWindow::default();
        assert!(w.accept(100));
        assert!(w.accept(103));
        assert!(w.accept(101), "late but new");
        assert!(!w.accept(101), "seen");
        assert!(!w.accept(103 - REPLAY_WINDOW), "older than the window");
        assert!(
            w.accept(103 - REPLAY_WINDOW + 1),
            "the oldest number inside the window"
        );
        assert_eq!(w.highest(), Some(103));
        let mut floor = ReplayWindow::above(500);
        assert!(!floor.accept(500) && !floor.accept(480) && !floor.accept(10));
        assert!(floor.accept(501));
    }
}
