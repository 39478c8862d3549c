//! The vehicle-side gate every command passes before it may act.
//!
//! In order: the message must parse and speak our version; its HMAC tag must verify with this
//! vehicle's key (so no other node on the vehicle network can command it); it must be addressed to
//! this vehicle; its sequence number must be new (a 64-wide sliding window as in IPsec: newer than
//! anything seen, or inside the window and not seen yet, so an old message cannot be replayed but a
//! link that reorders a little is still fine); and its command id must not have been accepted before.
//! A retransmission of an accepted command (same id, fresh sequence number, valid tag) is answered
//! with the latest reply of that command again, and never executed twice.
//!
//! Between the address and the sequence number, the fence ([`Fence`], standby OCC pairs): a
//! command whose fence is lower than the highest one accepted comes from an OCC that has been
//! replaced, and is refused (`rejected_fenced`); an accepted command with a higher fence raises it.

use super::{decode_value, CommandReport, ProtocolError, Reply, SignedCommand};
use super::{AuthKey, Chunk, ChunkError, Command, Fence, ReplayWindow};
use serde::{Deserialize, Serialize};
use std::collections::{HashMap, VecDeque};

/// Command ids remembered for deduplication (teleop samples are not remembered).
pub const REMEMBERED_COMMANDS: usize = 1024;

/// Counters reported in the vehicle's status (`command_gate`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct GateCounters {
    pub accepted: u64,
    /// Retransmissions acknowledged again without executing.
    pub duplicates: u64,
    /// Bad or missing tag.
    pub rejected_auth: u64,
    /// Sequence number already seen or too old.
    pub rejected_replay: u64,
    /// Not JSON, wrong shape, or unknown version.
    pub rejected_malformed: u64,
    /// Signed correctly but for another vehicle.
    pub rejected_wrong_vehicle: u64,
    /// Authentic, but from an OCC older than the one the vehicle obeys (a lower fence).
    #[serde(default)]
    pub rejected_fenced: u64,
}

impl GateCounters {
    pub fn rejected(&self) -> u64 {
        self.rejected_auth
            + self.rejected_replay
            + self.rejected_malformed
            + self.rejected_wrong_vehicle
            + self.rejected_fenced
    }
}

#[derive(Debug, Clone, PartialEq)]
pub enum RejectReason {
    Malformed(String),
    BadTag,
    WrongVehicle(String),
    Replay {
        seq: u64,
    },
    /// From an OCC the vehicle no longer obeys: `got` is lower than `obeys`.
    Fenced {
        got: Option<Fence>,
        obeys: Fence,
    },
}

impl std::fmt::Display for RejectReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RejectReason::Malformed(e) => write!(f, "malformed command: {e}"),
            RejectReason::BadTag => {
                write!(f, "command tag does not verify with this vehicle's key")
            }
            RejectReason::WrongVehicle(v) => write!(f, "command addressed to vehicle {v}"),
            RejectReason::Replay { seq } => {
                write!(f, "command sequence number {seq} already seen or too old")
            }
            RejectReason::Fenced { got, obeys } => {
                let got = got
                    .as_ref()
                    .map_or("no fence".to_string(), Fence::to_string);
                write!(
                    f,
                    "command from {got}: this vehicle obeys {obeys}, a newer OCC"
                )
            }
        }
    }
}

/// What to do with a message.
#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    /// New and authentic: acknowledge and execute.
    Execute(SignedCommand),
    /// A retransmission of a command already accepted: send `last_reply` again (an ack when the
    /// vehicle has not replied anything else yet), do not execute.
    Duplicate {
        command_id: String,
        last_reply: Option<Reply>,
    },
    /// Drop it, and count it. No reply: a forger learns nothing.
    Rejected(RejectReason),
}

/// The vehicle-side gate. Pure: give it bytes, it says what to do.
#[derive(Debug, Clone)]
pub struct CommandGate {
    vehicle: String,
    key: AuthKey,
    window: ReplayWindow,
    /// The highest fence accepted (None: only unfenced commands so far).
    fence: Option<Fence>,
    /// Latest reply per remembered command id (None until the vehicle replied).
    replies: HashMap<String, Option<Reply>>,
    order: VecDeque<String>,
    counters: GateCounters,
}

impl CommandGate {
    pub fn new(vehicle: &str, key: AuthKey) -> Self {
        Self {
            vehicle: vehicle.to_string(),
            key,
            window: ReplayWindow::default(),
            fence: None,
            replies: HashMap::new(),
            order: VecDeque::new(),
            counters: GateCounters::default(),
        }
    }

    /// A gate that refuses every sequence number at or below `floor`: the highest one this vehicle
    /// accepted before it restarted (kept durably by the agent), so a command captured before the
    /// restart is refused after it.
    pub fn with_floor(mut self, floor: Option<u64>) -> Self {
        if let Some(f) = floor {
            self.window = ReplayWindow::above(f);
        }
        self
    }

    /// The highest sequence number accepted so far (what the agent keeps across restarts).
    pub fn highest_seq(&self) -> Option<u64> {
        self.window.highest()
    }

    pub fn counters(&self) -> GateCounters {
        self.counters
    }

    /// The fence of the OCC this vehicle obeys now (None: no fenced command accepted yet).
    pub fn obeys(&self) -> Option<&Fence> {
        self.fence.as_ref()
    }

    /// Checks one received command message.
    pub fn check(&mut self, bytes: &[u8]) -> Verdict {
        match self.check_inner(bytes) {
            Ok(v) => v,
            Err(reason) => {
                match &reason {
                    RejectReason::Malformed(_) => self.counters.rejected_malformed += 1,
                    RejectReason::BadTag => self.counters.rejected_auth += 1,
                    RejectReason::WrongVehicle(_) => self.counters.rejected_wrong_vehicle += 1,
                    RejectReason::Replay { .. } => self.counters.rejected_replay += 1,
                    RejectReason::Fenced { .. } => self.counters.rejected_fenced += 1,
                }
                Verdict::Rejected(reason)
            }
        }
    }

    /// Checks one received upload chunk frame ([`Chunk`]): its tag with this vehicle's key. A
    /// refusal is counted like a command's (bad tag, or malformed).
    pub fn check_chunk(&mut self, frame: &[u8]) -> Result<Chunk, ChunkError> {
        Chunk::decode(frame, &self.key, &self.vehicle).inspect_err(|e| match e {
            ChunkError::BadTag => self.counters.rejected_auth += 1,
            _ => self.counters.rejected_malformed += 1,
        })
    }

    /// The reply last recorded for a remembered command.
    pub fn last_reply(&self, command_id: &str) -> Option<&Reply> {
        self.replies.get(command_id).and_then(Option::as_ref)
    }

    fn check_inner(&mut self, bytes: &[u8]) -> Result<Verdict, RejectReason> {
        let malformed = |e: ProtocolError| RejectReason::Malformed(e.to_string());
        let mut value: serde_json::Value =
            serde_json::from_slice(bytes).map_err(|e| RejectReason::Malformed(e.to_string()))?;
        super::check_version(&value).map_err(malformed)?;
        let tag = match value.as_object_mut().and_then(|o| o.remove("tag")) {
            Some(serde_json::Value::String(t)) => t,
            _ => return Err(RejectReason::BadTag),
        };
        if !self.key.verify_message(&value, &tag) {
            return Err(RejectReason::BadTag);
        }
        if let Some(obj) = value.as_object_mut() {
            obj.insert("tag".into(), serde_json::Value::String(tag));
        }
        let msg: SignedCommand = decode_value(value).map_err(malformed)?;
        if msg.vehicle != self.vehicle {
            return Err(RejectReason::WrongVehicle(msg.vehicle));
        }
        if let Some(obeys) = &self.fence {
            if msg.fence.as_ref() < Some(obeys) {
                return Err(RejectReason::Fenced {
                    got: msg.fence,
                    obeys: obeys.clone(),
                });
            }
        }
        self.accept_seq(msg.seq)?;
        if msg.fence > self.fence {
            self.fence = msg.fence.clone();
        }
        if !msg.command.is_tracked() {
            self.counters.accepted += 1;
            return Ok(Verdict::Execute(msg));
        }
        if let Some(last) = self.replies.get(&msg.command_id) {
            self.counters.duplicates += 1;
            return Ok(Verdict::Duplicate {
                command_id: msg.command_id,
                last_reply: last.clone(),
            });
        }
        self.remember(&msg.command_id);
        self.counters.accepted += 1;
        Ok(Verdict::Execute(msg))
    }

    fn accept_seq(&mut self, seq: u64) -> Result<(), RejectReason> {
        if self.window.accept(seq) {
            Ok(())
        } else {
            Err(RejectReason::Replay { seq })
        }
    }

    fn remember(&mut self, command_id: &str) {
        self.replies.insert(command_id.to_string(), None);
        self.order.push_back(command_id.to_string());
        while self.order.len() > REMEMBERED_COMMANDS {
            if let Some(old) = self.order.pop_front() {
                self.replies.remove(&old);
            }
        }
    }

    /// Remembers a command of the vehicle's earlier run with its final reply (the command a
    /// restart interrupted): the status lists it, and a retransmission that got past the replay
    /// floor would be answered with it, never executed.
    pub fn restore(&mut self, reply: Reply) {
        if !self.replies.contains_key(&reply.command_id) {
            self.remember(&reply.command_id);
        }
        self.record_reply(&reply);
    }

    /// Records a reply the vehicle sent, so a retransmission gets it again.
    /// True once a reply to this (remembered) command was recorded.
    pub fn has_replied(&self, command_id: &str) -> bool {
        self.replies.get(command_id).is_some_and(Option::is_some)
    }

    pub fn record_reply(&mut self, reply: &Reply) {
        if let Some(slot) = self.replies.get_mut(&reply.command_id) {
            *slot = Some(reply.clone());
        }
    }

    /// The latest state of the `limit` most recent commands, newest first, for the status.
    pub fn reports(&self, limit: usize) -> Vec<CommandReport> {
        self.order
            .iter()
            .rev()
            .filter_map(|id| {
                self.replies
                    .get(id)
                    .and_then(|r| r.as_ref())
                    .map(Reply::report)
            })
            .take(limit)
            .collect()
    }

    /// The key this gate verifies with (to sign test traffic in the same process).
    pub fn vehicle(&self) -> &str {
        &self.vehicle
    }
}

/// Convenience: the command inside an accepted message.
impl Verdict {
    pub fn command(&self) -> Option<&Command> {
        match self {
            Verdict::Execute(m) => Some(&m.command),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::downlink::REPLAY_WINDOW;
    use super::super::{Mode, ReplyBody, PROTOCOL_VERSION};
    use super::*;
    use crate::pose::Pose;

    fn key() -> AuthKey {
        AuthKey::derive(b"site secret for the tests", "rov-1").unwrap()
    }

    fn execute() -> Command {
        Command::Execute {
            skill_id: "s1".into(),
            sha256: "00".into(),
            target: Pose::IDENTITY,
            tolerance: Default::default(),
            deadline_s: 60.0,
            upload: None,
            avoid_panels: false,
        }
    }

    #[test]
    fn authentic_new_commands_pass_once() {
        let mut gate = CommandGate::new("rov-1", key());
        let m = SignedCommand::sign(&key(), "rov-1", "c1", 10, execute());
        assert!(
            matches!(gate.check(&m.to_bytes()), Verdict::Execute(ref x) if x.command_id == "c1")
        );
        // Retransmission: same id, new sequence number -> duplicate, acknowledged again.
        let again = SignedCommand::sign(&key(), "rov-1", "c1", 11, execute());
        assert_eq!(
            gate.check(&again.to_bytes()),
            Verdict::Duplicate {
                command_id: "c1".into(),
                last_reply: None
            }
        );
        let ack = Reply::new("rov-1", "c1", 1.0, ReplyBody::Ack { duplicate: false });
        gate.record_reply(&ack);
        let third = SignedCommand::sign(&key(), "rov-1", "c1", 12, execute());
        assert_eq!(
            gate.check(&third.to_bytes()),
            Verdict::Duplicate {
                command_id: "c1".into(),
                last_reply: Some(ack.clone())
            }
        );
        assert_eq!(gate.counters().accepted, 1);
        assert_eq!(gate.counters().duplicates, 2);
        assert_eq!(gate.reports(5).len(), 1);
    }

    #[test]
    fn forged_replayed_misaddressed_and_malformed_commands_are_refused_and_counted() {
        let mut gate = CommandGate::new("rov-1", key());
        let good = SignedCommand::sign(&key(), "rov-1", "c1", 100, execute());
        assert!(matches!(gate.check(&good.to_bytes()), Verdict::Execute(_)));
        // Exact replay of the same bytes.
        assert_eq!(
            gate.check(&good.to_bytes()),
            Verdict::Rejected(RejectReason::Replay { seq: 100 })
        );
        // Signed with another key (another node on the vehicle network).
        let forger = AuthKey::derive(b"not the site secret at all", "rov-1").unwrap();
        let forged = SignedCommand::sign(&forger, "rov-1", "c2", 101, execute());
        assert_eq!(
            gate.check(&forged.to_bytes()),
            Verdict::Rejected(RejectReason::BadTag)
        );
        // Authentic message edited in transit: the tag no longer covers it.
        let mut edited: serde_json::Value = serde_json::from_slice(&good.to_bytes()).unwrap();
        edited["seq"] = 102.into();
        edited["command"]["deadline_s"] = 1.0.into();
        assert_eq!(
            gate.check(&serde_json::to_vec(&edited).unwrap()),
            Verdict::Rejected(RejectReason::BadTag)
        );
        // Missing tag.
        edited.as_object_mut().unwrap().remove("tag");
        assert_eq!(
            gate.check(&serde_json::to_vec(&edited).unwrap()),
            Verdict::Rejected(RejectReason::BadTag)
        );
        // Correctly signed for another vehicle with our key.
        let other = SignedCommand::sign(&key(), "rov-2", "c3", 103, execute());
        assert!(matches!(
            gate.check(&other.to_bytes()),
            Verdict::Rejected(RejectReason::WrongVehicle(_))
        ));
        assert!(matches!(
            gate.check(b"{\"v\": 9}"),
            Verdict::Rejected(RejectReason::Malformed(_))
        ));
        assert!(matches!(
            gate.check(b"garbage"),
            Verdict::Rejected(RejectReason::Malformed(_))
        ));
        let c = gate.counters();
        assert_eq!(
            (
                c.rejected_replay,
                c.rejected_auth,
                c.rejected_wrong_vehicle,
                c.rejected_malformed
            ),
            (1, 3, 1, 2)
        );
        assert_eq!(c.rejected(), 7);
        assert_eq!(c.accepted, 1);
    }

    #[test]
    fn the_replay_window_accepts_late_new_numbers_and_refuses_old_ones() {
        let mut gate = CommandGate::new("rov-1", key());
        let mode = |seq: u64, id: &str| {
            SignedCommand::sign(
                &key(),
                "rov-1",
                id,
                seq,
                Command::SetMode { mode: Mode::Hold },
            )
            .to_bytes()
        };
        assert!(matches!(gate.check(&mode(1000, "a")), Verdict::Execute(_)));
        // Reordered by the link: 990 arrives after 1000 and is still new.
        assert!(matches!(gate.check(&mode(990, "b")), Verdict::Execute(_)));
        assert!(matches!(
            gate.check(&mode(990, "c")),
            Verdict::Rejected(RejectReason::Replay { seq: 990 })
        ));
        // Outside the window: refused even though never seen.
        assert!(matches!(
            gate.check(&mode(1000 - REPLAY_WINDOW, "d")),
            Verdict::Rejected(_)
        ));
        // A big jump forward clears the window.
        assert!(matches!(gate.check(&mode(5000, "e")), Verdict::Execute(_)));
        assert!(matches!(gate.check(&mode(4999, "f")), Verdict::Execute(_)));
    }

    #[test]
    fn a_newer_fence_shuts_out_the_older_occ_and_is_counted() {
        let mut gate = CommandGate::new("rov-1", key());
        let hold = Command::SetMode { mode: Mode::Hold };
        let from = |fence: Option<Fence>, seq: u64, id: &str| {
            SignedCommand::sign_fenced(&key(), "rov-1", id, seq, fence, hold.clone()).to_bytes()
        };
        // A single OCC (no fence), then the first OCC of a pair, then its successor.
        assert!(matches!(
            gate.check(&from(None, 1, "a")),
            Verdict::Execute(_)
        ));
        let a1 = Fence::new(1, "occ-a");
        let b2 = Fence::new(2, "occ-b");
        assert!(matches!(
            gate.check(&from(Some(a1.clone()), 2, "b")),
            Verdict::Execute(_)
        ));
        assert_eq!(gate.obeys(), Some(&a1));
        assert!(matches!(
            gate.check(&from(Some(b2.clone()), 3, "c")),
            Verdict::Execute(_)
        ));
        assert_eq!(gate.obeys(), Some(&b2));
        // The replaced OCC, and an unfenced one, are refused however new their numbers.
        assert_eq!(
            gate.check(&from(Some(a1.clone()), 100, "d")),
            Verdict::Rejected(RejectReason::Fenced {
                got: Some(a1),
                obeys: b2.clone()
            })
        );
        assert!(matches!(
            gate.check(&from(None, 101, "e")),
            Verdict::Rejected(RejectReason::Fenced { got: None, .. })
        ));
        // Editing the fence upwards breaks the tag.
        let mut edited: serde_json::Value =
            serde_json::from_slice(&from(Some(Fence::new(1, "occ-a")), 102, "f")).unwrap();
        edited["fence"]["term"] = 9.into();
        assert_eq!(
            gate.check(&serde_json::to_vec(&edited).unwrap()),
            Verdict::Rejected(RejectReason::BadTag)
        );
        let c = gate.counters();
        assert_eq!((c.accepted, c.rejected_fenced, c.rejected_auth), (3, 2, 1));
        assert!(RejectReason::Fenced {
            got: None,
            obeys: b2
        }
        .to_string()
        .contains("obeys occ-b term 2"));
    }

    #[test]
    fn teleop_samples_are_not_remembered_as_commands() {
        let mut gate = CommandGate::new("rov-1", key());
        for seq in 1..=3000u64 {
            let t = Command::Teleop(super::super::TeleopSample {
                deadman: true,
                ..super::super::TeleopSample::released()
            });
            let m = SignedCommand::sign(&key(), "rov-1", &format!("t{seq}"), seq, t);
            assert!(matches!(gate.check(&m.to_bytes()), Verdict::Execute(_)));
        }
        assert!(gate.replies.is_empty());
        assert_eq!(PROTOCOL_VERSION, 1);
    }
}
