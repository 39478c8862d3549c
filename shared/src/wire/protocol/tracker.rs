//! The ground-side command tracker: each command's state from the vehicle's replies, and when to
//! retransmit a command that has not been acknowledged yet.
//!
//! Retransmission follows TCP's timer (RFC 6298): the retransmission timeout (RTO) starts at
//! `initial_rto_s`, then is `srtt + 4 * rttvar` from round trips measured on commands acknowledged
//! at their first transmission (Karn's rule: an ack of a retransmitted command is ambiguous), and
//! doubles at each retransmission of the same command up to `max_rto_s`. A command still
//! unacknowledged `give_up_after_s` after it was first sent fails with a reason.
//!
//! When the ground knows its link ([`LinkHint`]: the rates of both directions and the round trip of
//! its propagation), a timer starts only once the uplink has carried the transmission: after the
//! bytes queued before it and its own serialisation at that rate. The answer's way back is known
//! too: on the downlink a reply goes before telemetry, but waits for the message being sent when it
//! comes (the link does not cut a message), so it may wait for the largest message the downlink has
//! carried, then take its own serialisation ([`downlink_carried`](CommandTracker::downlink_carried)
//! learns both sizes from what arrives). The known round trip is the propagation plus that wait.
//! The timeout is never below twice the propagation plus that wait before a round trip was
//! measured, nor below the known round trip after; and a measured round trip leaves out the time
//! the transmission spent in the uplink's queue and transmitter. So nothing is retransmitted
//! before it could have been acknowledged, however large it is on however narrow a link.

use super::{CommandReport, CommandState, FinalError, Outcome, Reply, ReplyBody};
use crate::wire::link::{DirectionConfig, LinkConfig};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RetransmitPolicy {
    /// Timeout before the first round trip is measured, seconds.
    pub initial_rto_s: f64,
    pub min_rto_s: f64,
    pub max_rto_s: f64,
    /// Multiplier of the timeout at each retransmission of one command.
    pub backoff: f64,
    /// Stop retransmitting and fail the command after this long without an acknowledgement.
    pub give_up_after_s: f64,
}

impl Default for RetransmitPolicy {
    /// RFC 6298's 1 s initial timeout is below a GEO round trip with a queue; 2 s avoids a
    /// needless duplicate of every first command on the default link.
    fn default() -> Self {
        Self {
            initial_rto_s: 2.0,
            min_rto_s: 0.2,
            max_rto_s: 30.0,
            backoff: 2.0,
            give_up_after_s: 300.0,
        }
    }
}

/// What the ground knows about one command (the body of `GET /api/v1/commands/{id}`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrackedCommand {
    pub command_id: String,
    pub vehicle: String,
    /// The command kind (`execute`, `upload_skill`, ...).
    pub kind: String,
    /// The skill, for skill commands.
    pub skill: Option<String>,
    pub state: CommandState,
    pub progress: f64,
    pub final_error: Option<FinalError>,
    pub reason: Option<String>,
    /// Ground time of the first transmission, seconds.
    pub sent_at_s: f64,
    pub updated_at_s: f64,
    /// Transmissions so far (1 = never retransmitted).
    pub attempts: u32,
    pub acknowledged_at_s: Option<f64>,
    /// A running skill the operator paused (the vehicle's latest word on it).
    #[serde(default)]
    pub paused: bool,
    /// What a running execute is doing (transit, settle, skill, grasp), the vehicle's latest word.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub phase: Option<super::ExecutePhase>,
    /// A skill upload on its way (the upload itself, and an execute sent behind it): how much of
    /// it the vehicle holds. Absent once the upload is over.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub upload: Option<UploadProgress>,
}

/// How far a skill upload has come, from the chunks the vehicle says it holds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct UploadProgress {
    /// The compact skill's size, bytes.
    pub bytes: usize,
    /// Bytes of it the vehicle holds.
    pub held_bytes: usize,
    pub chunks: u16,
    pub held_chunks: u16,
    /// Chunk transmissions so far (each chunk once on a link that lost nothing).
    pub chunk_transmissions: u32,
    /// Estimated time until the vehicle holds it all, s: the bytes it lacks at the uplink's rate
    /// (when known), behind what the uplink still carries, plus a round trip for the answer.
    pub eta_s: f64,
}

/// What the ground knows of its link in advance (from its configuration): the retransmission
/// timer waits for what the link cannot do faster.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LinkHint {
    /// The uplink's rate, bit/s; None = unknown or unlimited (no serialisation time).
    pub uplink_bps: Option<f64>,
    /// The downlink's rate, bit/s; None = unknown or unlimited (replies wait for nothing).
    pub downlink_bps: Option<f64>,
    /// Round trip of the propagation alone (both one-way delays), s; 0 = unknown.
    pub round_trip_s: f64,
}

impl LinkHint {
    /// What the ground may assume of a configured (or emulated) link: both rates (0 = unlimited)
    /// and the shortest round trip its delays allow (jitter taken off both ways).
    pub fn of(link: &LinkConfig) -> Self {
        let shortest = |d: &DirectionConfig| (d.delay_ms - d.jitter_ms).max(0.0);
        let rate = |d: &DirectionConfig| (d.bandwidth_bps > 0.0).then_some(d.bandwidth_bps);
        Self {
            uplink_bps: rate(&link.uplink),
            downlink_bps: rate(&link.downlink),
            round_trip_s: (shortest(&link.uplink) + shortest(&link.downlink)) / 1e3,
        }
    }
}

#[derive(Debug, Clone)]
struct Entry {
    info: TrackedCommand,
    /// When to retransmit; None when acknowledged, over, or waiting for a prerequisite.
    next_retransmit: Option<f64>,
    rto: f64,
    last_sent: f64,
    /// How long the last transmission waited for and occupied the uplink, s.
    wire_s: f64,
}

/// Tracks commands and drives their retransmission by explicit time.
#[derive(Debug, Clone)]
pub struct CommandTracker {
    policy: RetransmitPolicy,
    link: LinkHint,
    /// When the uplink's transmitter is free of what the ground has given it.
    uplink_free_at: f64,
    /// The largest message, and the largest reply, the downlink has carried (bytes on the wire).
    largest_downlink: usize,
    largest_reply: usize,
    srtt: Option<f64>,
    rttvar: f64,
    commands: HashMap<String, Entry>,
    order: Vec<String>,
}

impl CommandTracker {
    pub fn new(policy: RetransmitPolicy) -> Self {
        Self {
            policy,
            link: LinkHint::default(),
            uplink_free_at: f64::NEG_INFINITY,
            largest_downlink: 0,
            largest_reply: 0,
            srtt: None,
            rttvar: 0.0,
            commands: HashMap::new(),
            order: Vec::new(),
        }
    }

    /// What the ground knows of its link now (it may change while commands are in flight; the
    /// next timers use it).
    pub fn set_link(&mut self, link: LinkHint) {
        let rate = |bps: Option<f64>| bps.filter(|b| b.is_finite() && *b > 0.0);
        self.link = LinkHint {
            uplink_bps: rate(link.uplink_bps),
            downlink_bps: rate(link.downlink_bps),
            round_trip_s: if link.round_trip_s.is_finite() {
                link.round_trip_s.max(0.0)
            } else {
                0.0
            },
        };
    }

    /// A message of `bytes` on the wire arrived over the downlink (`reply`: a command's reply).
    pub fn downlink_carried(&mut self, bytes: usize, reply: bool) {
        self.largest_downlink = self.largest_downlink.max(bytes);
        if reply {
            self.largest_reply = self.largest_reply.max(bytes);
        }
    }

    /// The longest a reply can wait on the downlink and take to cross it, s: the largest message
    /// in transmission when it comes, then its own serialisation. At most `max_rto_s`, so no
    /// message (a forged video frame, say) can stretch the timer past the policy's bound.
    pub fn reply_wait_s(&self) -> f64 {
        self.link.downlink_bps.map_or(0.0, |bps| {
            ((self.largest_downlink + self.largest_reply) as f64 * 8.0 / bps)
                .min(self.policy.max_rto_s)
        })
    }

    /// The current retransmission timeout for a first transmission.
    pub fn rto(&self) -> f64 {
        let propagation = self.link.round_trip_s;
        let wait = self.reply_wait_s();
        match self.srtt {
            None => self.policy.initial_rto_s.max(2.0 * propagation + wait),
            Some(srtt) => (srtt + (4.0 * self.rttvar).max(0.01))
                .clamp(self.policy.min_rto_s, self.policy.max_rto_s)
                .max(propagation + wait),
        }
    }

    /// `bytes` were given to the uplink at `now`: when their last bit will have left, by the
    /// link's rate and what was queued before them (`now` when the rate is unknown).
    fn occupy_uplink(&mut self, now: f64, bytes: usize) -> f64 {
        match self.link.uplink_bps {
            Some(bps) => {
                let end = self.uplink_free_at.max(now) + bytes as f64 * 8.0 / bps;
                self.uplink_free_at = end;
                end
            }
            None => now,
        }
    }

    /// `bytes` that are not a tracked command (an upload's chunk) were given to the uplink at
    /// `now`: when they will have crossed it.
    pub fn carry(&mut self, now: f64, bytes: usize) -> f64 {
        self.occupy_uplink(now, bytes)
    }

    /// The time the uplink still needs for what it was given, s (0 when its rate is unknown).
    pub fn uplink_busy_s(&self, now: f64) -> f64 {
        (self.uplink_free_at - now).max(0.0)
    }

    /// What the ground knows of its link.
    pub fn link(&self) -> LinkHint {
        self.link
    }

    pub fn policy(&self) -> &RetransmitPolicy {
        &self.policy
    }

    /// The round trip to expect: measured, else the link's propagation, s.
    pub fn expected_round_trip_s(&self) -> f64 {
        self.srtt.unwrap_or(self.link.round_trip_s)
    }

    /// Sets (or, with None, clears) an unfinished command's upload progress; returns the command
    /// when that changed it.
    pub fn set_upload(
        &mut self,
        now: f64,
        command_id: &str,
        upload: Option<UploadProgress>,
    ) -> Option<TrackedCommand> {
        let e = self.commands.get_mut(command_id)?;
        if e.info.upload == upload || (upload.is_some() && e.info.state.is_terminal()) {
            return None;
        }
        e.info.upload = upload;
        e.info.updated_at_s = now;
        Some(e.info.clone())
    }

    /// A transmission of `command_id`, `bytes` long on the wire, was given to the uplink at `now`
    /// (after [`track`](Self::track), [`release`](Self::release), [`resume`](Self::resume) or
    /// [`due`](Self::due) decided to send it): its timer runs from when the uplink has carried it.
    /// An id that is not tracked (a teleoperation sample) only takes its share of the uplink.
    pub fn transmitted(&mut self, now: f64, command_id: &str, bytes: usize) {
        let end = self.occupy_uplink(now, bytes);
        if let Some(e) = self.commands.get_mut(command_id) {
            e.wire_s = end - now;
            if e.next_retransmit.is_some() {
                e.next_retransmit = Some(end + e.rto);
            }
        }
    }

    /// Smoothed round-trip time measured so far.
    pub fn srtt(&self) -> Option<f64> {
        self.srtt
    }

    /// Starts tracking a command. `sent` = it was transmitted at `now`; false = it waits for a
    /// prerequisite (e.g. its skill's upload) and [`release`](Self::release) transmits it later.
    pub fn track(
        &mut self,
        now: f64,
        command_id: &str,
        vehicle: &str,
        kind: &str,
        skill: Option<&str>,
        sent: bool,
    ) {
        let rto = self.rto();
        let info = TrackedCommand {
            command_id: command_id.to_string(),
            vehicle: vehicle.to_string(),
            kind: kind.to_string(),
            skill: skill.map(str::to_string),
            state: CommandState::Sent,
            progress: 0.0,
            final_error: None,
            reason: None,
            sent_at_s: now,
            updated_at_s: now,
            attempts: u32::from(sent),
            acknowledged_at_s: None,
            paused: false,
            phase: None,
            upload: None,
        };
        let next_retransmit = sent.then_some(now + rto);
        self.commands.insert(
            command_id.to_string(),
            Entry {
                info,
                next_retransmit,
                rto,
                last_sent: now,
                wire_s: 0.0,
            },
        );
        self.order.push(command_id.to_string());
    }

    /// A deferred command is transmitted now for the first time.
    pub fn release(&mut self, now: f64, command_id: &str) {
        let rto = self.rto();
        if let Some(e) = self.commands.get_mut(command_id) {
            if e.info.state == CommandState::Sent && e.info.attempts == 0 {
                e.info.attempts = 1;
                e.info.sent_at_s = now;
                e.info.updated_at_s = now;
                e.rto = rto;
                e.last_sent = now;
                e.next_retransmit = Some(now + rto);
            }
        }
    }

    /// Tracks a command known from before a restart of the ground, as it was then, without a
    /// retransmission timer: [`resume`](Self::resume) transmits it again once the ground knows
    /// that is safe.
    pub fn restore(&mut self, info: TrackedCommand) {
        let id = info.command_id.clone();
        let entry = Entry {
            last_sent: info.sent_at_s,
            info,
            next_retransmit: None,
            rto: self.rto(),
            wire_s: 0.0,
        };
        if self.commands.insert(id.clone(), entry).is_none() {
            self.order.push(id);
        }
    }

    /// Transmits an unfinished command again now, with a fresh timer (a restored command, or one
    /// never transmitted yet). Returns false for an unknown or finished command.
    pub fn resume(&mut self, now: f64, command_id: &str) -> bool {
        let rto = self.rto();
        let Some(e) = self.commands.get_mut(command_id) else {
            return false;
        };
        if e.info.state.is_terminal() {
            return false;
        }
        if e.info.attempts == 0 {
            e.info.sent_at_s = now;
        }
        e.info.attempts += 1;
        e.info.updated_at_s = now;
        e.rto = rto;
        e.last_sent = now;
        e.next_retransmit = Some(now + rto);
        true
    }

    /// How many tracked commands to `vehicle` came after `command_id` (all of them when it is
    /// unknown): whether the vehicle may still remember it.
    pub fn later_commands(&self, vehicle: &str, command_id: &str) -> usize {
        self.order
            .iter()
            .rev()
            .take_while(|id| id.as_str() != command_id)
            .filter(|id| {
                self.commands
                    .get(*id)
                    .is_some_and(|e| e.info.vehicle == vehicle)
            })
            .count()
    }

    /// Ends a command on the ground's own decision (e.g. its prerequisite failed).
    pub fn fail(&mut self, now: f64, command_id: &str, reason: &str) -> Option<TrackedCommand> {
        let e = self.commands.get_mut(command_id)?;
        if e.info.state.is_terminal() {
            return None;
        }
        e.info.state = CommandState::Failed;
        e.info.reason = Some(reason.to_string());
        e.info.updated_at_s = now;
        e.next_retransmit = None;
        Some(e.info.clone())
    }

    /// Commands to transmit again now (their timers expired; each timer backs off), and commands
    /// that gave up (now failed). Call at or after [`next_deadline`](Self::next_deadline).
    pub fn due(&mut self, now: f64) -> (Vec<String>, Vec<TrackedCommand>) {
        let mut resend = Vec::new();
        let mut gave_up = Vec::new();
        for id in &self.order {
            let Some(e) = self.commands.get_mut(id) else {
                continue;
            };
            let Some(at) = e.next_retransmit else {
                continue;
            };
            if at > now {
                continue;
            }
            if now - e.info.sent_at_s >= self.policy.give_up_after_s {
                e.next_retransmit = None;
                e.info.state = CommandState::Failed;
                e.info.reason = Some(format!(
                    "not acknowledged by {} after {} transmissions in {:.0} s",
                    e.info.vehicle,
                    e.info.attempts,
                    now - e.info.sent_at_s
                ));
                e.info.updated_at_s = now;
                gave_up.push(e.info.clone());
                continue;
            }
            e.rto = (e.rto * self.policy.backoff).min(self.policy.max_rto_s);
            e.info.attempts += 1;
            e.last_sent = now;
            e.next_retransmit = Some(now + e.rto);
            resend.push(id.clone());
        }
        (resend, gave_up)
    }

    /// `vehicle` is heard again after a silence (an outage): every command of it still waiting
    /// for its acknowledgement is due now, instead of when its timer, doubled at each repeat sent
    /// into the silence (up to `max_rto_s`), would have fired. Returns how many.
    pub fn due_now(&mut self, now: f64, vehicle: &str) -> usize {
        let mut n = 0;
        for e in self.commands.values_mut() {
            if e.info.vehicle == vehicle && e.next_retransmit.is_some_and(|at| at > now) {
                e.next_retransmit = Some(now);
                n += 1;
            }
        }
        n
    }

    /// The earliest retransmission time, if any command waits for an acknowledgement.
    pub fn next_deadline(&self) -> Option<f64> {
        self.commands
            .values()
            .filter_map(|e| e.next_retransmit)
            .min_by(f64::total_cmp)
    }

    /// Applies a reply; returns the command's new state when it changed.
    pub fn on_reply(&mut self, now: f64, reply: &Reply) -> Option<TrackedCommand> {
        let sample_rtt = {
            let e = self.commands.get(&reply.command_id)?;
            if e.info.vehicle != reply.vehicle {
                return None;
            }
            // The vehicle answers every command in the tick it receives it, with exactly one
            // reply: an ack, the start of a skill (progress 0: an execute's ack) or a refusal.
            // A later progress or a success only comes first when that answer was lost, and
            // would time the skill, not the link.
            let answers_receipt = !matches!(
                reply.body,
                ReplyBody::Progress { progress, .. } if progress > 0.0
            ) && !matches!(
                reply.body,
                ReplyBody::Result {
                    outcome: Outcome::Succeeded,
                    ..
                }
            );
            let first_ack = e.info.acknowledged_at_s.is_none() && answers_receipt;
            // The time in the uplink's queue and transmitter is not part of the round trip.
            (first_ack && e.info.attempts == 1).then_some((now - e.last_sent - e.wire_s).max(0.0))
        };
        if let Some(r) = sample_rtt {
            self.add_rtt_sample(r);
        }
        let report = reply.report();
        self.apply(now, &report)
    }

    /// Applies a command report repeated in a vehicle's status.
    pub fn on_report(
        &mut self,
        now: f64,
        vehicle: &str,
        report: &CommandReport,
    ) -> Option<TrackedCommand> {
        if self.commands.get(&report.command_id)?.info.vehicle != vehicle {
            return None;
        }
        self.apply(now, report)
    }

    fn apply(&mut self, now: f64, report: &CommandReport) -> Option<TrackedCommand> {
        let e = self.commands.get_mut(&report.command_id)?;
        // Any reply proves the command arrived: stop retransmitting.
        e.next_retransmit = None;
        if e.info.acknowledged_at_s.is_none() {
            e.info.acknowledged_at_s = Some(now);
        }
        let before = (e.info.state, e.info.progress, e.info.paused, e.info.phase);
        if e.info.state.can_become(report.state) {
            e.info.state = report.state;
            e.info.paused = report.paused && report.state == CommandState::Running;
            // Phases only move forward too (a late progress message says an older one).
            if report.state == CommandState::Running && report.phase > e.info.phase {
                e.info.phase = report.phase;
            } else if report.state.is_terminal() {
                e.info.phase = None;
            }
            let reported = report.progress.clamp(0.0, 1.0);
            // Progress never goes back (an older progress message may arrive late).
            e.info.progress = if report.state == CommandState::Succeeded {
                1.0
            } else {
                e.info.progress.max(reported)
            };
            if report.final_error.is_some() {
                e.info.final_error = report.final_error;
            }
            if report.reason.is_some() {
                e.info.reason = report.reason.clone();
            }
        }
        if (e.info.state, e.info.progress, e.info.paused, e.info.phase) == before {
            return None;
        }
        e.info.updated_at_s = now;
        Some(e.info.clone())
    }

    fn add_rtt_sample(&mut self, r: f64) {
        match self.srtt {
            None => {
                self.srtt = Some(r);
                self.rttvar = r / 2.0;
            }
            Some(s) => {
                self.rttvar = 0.75 * self.rttvar + 0.25 * (s - r).abs();
                self.srtt = Some(0.875 * s + 0.125 * r);
            }
        }
    }

    pub fn get(&self, command_id: &str) -> Option<&TrackedCommand> {
        self.commands.get(command_id).map(|e| &e.info)
    }

    /// Every command, newest first.
    pub fn list(&self) -> Vec<TrackedCommand> {
        self.order
            .iter()
            .rev()
            .filter_map(|id| self.get(id).cloned())
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::super::PROTOCOL_VERSION;
    use super::*;

    fn reply(id: &str, body: ReplyBody) -> Reply {
        Reply {
            v: PROTOCOL_VERSION,
            vehicle: "rov-1".into(),
            command_id: id.into(),
            t: 0.0,
            body,
        }
    }

    #[test]
    fn retransmits_with_backoff_until_acknowledged() {
        let policy = RetransmitPolicy {
            initial_rto_s: 1.0,
            ..Default::default()
        };
        let mut t = CommandTracker::new(policy);
        t.track(0.0, "c1", "rov-1", "execute", Some("s"), true);
        assert_eq!(t.next_deadline(), Some(1.0));
        assert!(t.due(0.99).0.is_empty());
        assert_eq!(t.due(1.0).0, vec!["c1".to_string()]); // timeout 1 s, now 2 s
        assert_eq!(t.next_deadline(), Some(3.0));
        assert_eq!(t.due(3.0).0.len(), 1); // now 4 s
        assert_eq!(t.next_deadline(), Some(7.0));
        assert_eq!(t.get("c1").unwrap().attempts, 3);
        let up = t
            .on_reply(7.5, &reply("c1", ReplyBody::Ack { duplicate: true }))
            .unwrap();
        assert_eq!(up.state, CommandState::Acknowledged);
        assert_eq!(t.next_deadline(), None);
        // Karn's rule: no RTT sample from a retransmitted command.
        assert_eq!(t.srtt(), None);
    }

    #[test]
    fn a_vehicle_heard_again_makes_its_waiting_commands_due_and_no_others() {
        let policy = RetransmitPolicy {
            initial_rto_s: 1.0,
            ..Default::default()
        };
        let mut t = CommandTracker::new(policy);
        t.track(0.0, "a", "rov-1", "execute", Some("s"), true);
        t.track(0.0, "b", "rov-2", "execute", Some("s"), true);
        t.track(0.0, "c", "rov-1", "set_mode", None, true);
        t.on_reply(0.5, &reply("c", ReplyBody::Ack { duplicate: false }));
        // Repeats into an outage: the timers of a and b double to 8 s.
        for now in [1.0, 3.0, 7.0] {
            t.due(now);
        }
        assert_eq!(t.next_deadline(), Some(15.0));
        assert_eq!(t.due_now(9.0, "rov-1"), 1, "a only: c was acknowledged");
        assert_eq!(t.next_deadline(), Some(9.0));
        assert_eq!(t.due(9.0).0, vec!["a".to_string()]);
        assert_eq!(t.get("a").unwrap().attempts, 5);
        assert_eq!(t.get("b").unwrap().attempts, 4);
    }

    #[test]
    fn round_trips_set_the_timeout_like_rfc_6298() {
        let mut t = CommandTracker::new(RetransmitPolicy::default());
        t.track(0.0, "a", "rov-1", "set_mode", None, true);
        t.on_reply(0.6, &reply("a", ReplyBody::Ack { duplicate: false }));
        // First sample R: srtt = R, rttvar = R/2, rto = R + 4 R/2 = 3R.
        assert!((t.rto() - 1.8).abs() < 1e-12, "{}", t.rto());
        t.track(1.0, "b", "rov-1", "set_mode", None, true);
        t.on_reply(1.6, &reply("b", ReplyBody::Ack { duplicate: false }));
        // rttvar = 0.75*0.3 + 0.25*0 = 0.225, srtt = 0.6: rto = 0.6 + 0.9 = 1.5.
        assert!((t.rto() - 1.5).abs() < 1e-12, "{}", t.rto());
    }

    /// An execute's answer is the start of its skill (progress 0) or its refusal: both time the
    /// round trip. A later progress or a success arriving first (the answer was lost) do not.
    #[test]
    fn an_executes_first_answer_is_a_round_trip_sample() {
        let mut t = CommandTracker::new(RetransmitPolicy::default());
        t.track(0.0, "ex", "rov-1", "execute", Some("s"), true);
        let started = ReplyBody::Progress {
            progress: 0.0,
            error: None,
            paused: false,
            phase: None,
        };
        t.on_reply(0.5, &reply("ex", started));
        assert_eq!(t.srtt(), Some(0.5));
        t.track(1.0, "refused", "rov-1", "execute", Some("s"), true);
        let refused = ReplyBody::Result {
            outcome: Outcome::Failed,
            final_error: None,
            reason: Some("no such skill".into()),
        };
        t.on_reply(1.5, &reply("refused", refused));
        assert_eq!(t.srtt(), Some(0.5), "a second 0.5 s sample");
        for (id, late) in [
            (
                "late-progress",
                ReplyBody::Progress {
                    progress: 0.4,
                    error: None,
                    paused: false,
                    phase: None,
                },
            ),
            (
                "late-success",
                ReplyBody::Result {
                    outcome: Outcome::Succeeded,
                    final_error: None,
                    reason: None,
                },
            ),
        ] {
            t.track(2.0, id, "rov-1", "execute", Some("s"), true);
            let up = t.on_reply(9.0, &reply(id, late)).unwrap();
            assert!(up.acknowledged_at_s.is_some());
        }
        assert_eq!(t.srtt(), Some(0.5), "no 7 s sample from a skill's own time");
    }

    #[test]
    fn a_timer_starts_when_the_uplink_has_carried_the_command() {
        let policy = RetransmitPolicy {
            initial_rto_s: 1.0,
            ..Default::default()
        };
        let mut t = CommandTracker::new(policy);
        // 8 kbit/s = 1 byte per ms; a round trip of 0.4 s known from the configuration.
        t.set_link(LinkHint {
            uplink_bps: Some(8000.0),
            downlink_bps: None,
            round_trip_s: 0.4,
        });
        t.track(0.0, "up", "rov-1", "upload_skill", Some("s"), true);
        t.transmitted(0.0, "up", 3000);
        // On the wire until 3.0 s, then the initial timeout (1 s; twice the round trip is less).
        assert_eq!(t.next_deadline(), Some(4.0));
        // A teleoperation sample and then a command queue behind the upload.
        t.transmitted(0.5, "teleop-sample", 500);
        t.track(0.5, "ex", "rov-1", "execute", Some("s"), true);
        t.transmitted(0.5, "ex", 500);
        let ex_deadline = t.commands.get("ex").and_then(|e| e.next_retransmit);
        assert_eq!(
            ex_deadline,
            Some(4.0 + 1.0),
            "on the wire 3.0-3.5-4.0 s, then 1 s"
        );
        assert!(
            t.due(3.99).0.is_empty(),
            "nothing before it could be acknowledged"
        );
        // The upload is acknowledged 0.45 s after its last byte left: that is the round trip.
        t.on_reply(3.45, &reply("up", ReplyBody::Ack { duplicate: false }));
        assert_eq!(t.srtt().map(|r| (r * 1e9).round() / 1e9), Some(0.45));
        // RFC 6298 from there (3 x 0.45 s), never below the known round trip.
        assert!((t.rto() - 1.35).abs() < 1e-9, "{}", t.rto());
        t.set_link(LinkHint {
            uplink_bps: None,
            downlink_bps: None,
            round_trip_s: 2.0,
        });
        assert_eq!(t.rto(), 2.0, "at least the known round trip");
    }

    #[test]
    fn a_reply_may_wait_behind_the_largest_downlink_message() {
        let policy = RetransmitPolicy {
            initial_rto_s: 1.0,
            ..Default::default()
        };
        let mut t = CommandTracker::new(policy);
        // 8 kbit/s down = 1 byte per ms; a propagation round trip of 0.4 s.
        t.set_link(LinkHint {
            uplink_bps: None,
            downlink_bps: Some(8000.0),
            round_trip_s: 0.4,
        });
        assert_eq!(t.rto(), 1.0, "nothing seen yet: max(1, 2 x 0.4)");
        t.downlink_carried(5000, false); // a video frame: 5 s on the wire
        t.downlink_carried(300, true); // a reply: 0.3 s
        t.downlink_carried(200, true);
        t.downlink_carried(1000, false);
        assert!(
            (t.reply_wait_s() - 5.3).abs() < 1e-12,
            "{}",
            t.reply_wait_s()
        );
        assert!((t.rto() - (0.8 + 5.3)).abs() < 1e-12, "{}", t.rto());
        // Measured: 0.5 s (the reply came between frames). RFC 6298 gives 1.5 s, but the next
        // reply may meet a frame: never below the propagation and the wait.
        t.track(0.0, "a", "rov-1", "set_mode", None, true);
        t.on_reply(0.5, &reply("a", ReplyBody::Ack { duplicate: false }));
        assert!((t.rto() - (0.4 + 5.3)).abs() < 1e-12, "{}", t.rto());
        // A forged giant frame stretches the timer to the policy's bound, no further.
        t.downlink_carried(10_000_000, false);
        assert_eq!(t.reply_wait_s(), 30.0);
        assert_eq!(t.rto(), 30.4);
        // Unknown downlink rate: replies are assumed to wait for nothing.
        t.set_link(LinkHint::default());
        assert_eq!(t.reply_wait_s(), 0.0);
    }

    #[test]
    fn the_hint_of_a_link_takes_both_rates_and_the_shortest_round_trip() {
        let mut link = crate::wire::link::Profile::Geo.config();
        link.uplink.bandwidth_bps = 0.0;
        let hint = LinkHint::of(&link);
        assert_eq!(hint.uplink_bps, None, "0 = unlimited");
        assert_eq!(hint.downlink_bps, Some(link.downlink.bandwidth_bps));
        let shortest = link.uplink.delay_ms - link.uplink.jitter_ms + link.downlink.delay_ms
            - link.downlink.jitter_ms;
        assert!((hint.round_trip_s - shortest / 1e3).abs() < 1e-12);
    }

    #[test]
    fn states_only_move_forward_and_results_are_final() {
        let mut t = CommandTracker::new(RetransmitPolicy::default());
        t.track(0.0, "c", "rov-1", "execute", Some("s"), true);
        // Progress before the ack (the ack was lost): still counts as arrival.
        let s = t
            .on_reply(
                1.0,
                &reply(
                    "c",
                    ReplyBody::Progress {
                        progress: 0.5,
                        error: None,
                        paused: false,
                        phase: None,
                    },
                ),
            )
            .unwrap();
        assert_eq!((s.state, s.progress), (CommandState::Running, 0.5));
        assert_eq!(t.next_deadline(), None);
        assert!(t
            .on_reply(1.1, &reply("c", ReplyBody::Ack { duplicate: true }))
            .is_none());
        assert!(t
            .on_reply(
                1.2,
                &reply(
                    "c",
                    ReplyBody::Progress {
                        progress: 0.4,
                        error: None,
                        paused: false,
                        phase: None,
                    }
                )
            )
            .is_none());
        let fe = FinalError {
            position_m: 0.004,
            orientation_rad: 0.01,
        };
        let done = t
            .on_reply(
                2.0,
                &reply(
                    "c",
                    ReplyBody::Result {
                        outcome: Outcome::Succeeded,
                        final_error: Some(fe),
                        reason: None,
                    },
                ),
            )
            .unwrap();
        assert_eq!(done.state, CommandState::Succeeded);
        assert_eq!(done.final_error, Some(fe));
        assert_eq!(done.progress, 1.0);
        let late = reply(
            "c",
            ReplyBody::Result {
                outcome: Outcome::Aborted,
                final_error: None,
                reason: None,
            },
        );
        assert!(t.on_reply(3.0, &late).is_none());
        assert_eq!(t.get("c").unwrap().state, CommandState::Succeeded);
        // A reply from another vehicle for the same id is ignored.
        t.track(4.0, "d", "rov-1", "execute", None, true);
        let mut foreign = reply("d", ReplyBody::Ack { duplicate: false });
        foreign.vehicle = "rov-2".into();
        assert!(t.on_reply(4.1, &foreign).is_none());
        // A status report carries the same information.
        let r = CommandReport {
            command_id: "d".into(),
            state: CommandState::Failed,
            progress: 0.0,
            final_error: None,
            reason: Some("target out of reach".into()),
            paused: false,
            phase: None,
        };
        let s = t.on_report(5.0, "rov-1", &r).unwrap();
        assert_eq!(s.reason.as_deref(), Some("target out of reach"));
        assert_eq!(t.list()[0].command_id, "d");
    }

    #[test]
    fn a_restored_command_waits_until_resumed_and_then_backs_off_as_new() {
        let mut t = CommandTracker::new(RetransmitPolicy::default());
        t.track(0.0, "a", "rov-1", "execute", Some("s"), true);
        let mut before = t.get("a").unwrap().clone();
        before.sent_at_s = -40.0;
        let mut after = CommandTracker::new(RetransmitPolicy::default());
        after.restore(before);
        after.track(1.0, "b", "rov-1", "set_mode", None, true);
        after.track(1.0, "c", "rov-2", "set_mode", None, true);
        assert_eq!(after.next_deadline(), Some(3.0), "only b and c have timers");
        assert_eq!(after.later_commands("rov-1", "a"), 1);
        assert_eq!(after.later_commands("rov-2", "a"), 1);
        assert!(after.resume(10.0, "a"));
        let a = after.get("a").unwrap();
        assert_eq!((a.attempts, a.sent_at_s, a.updated_at_s), (2, -40.0, 10.0));
        assert!(!after.resume(10.0, "nope"));
        // It still gives up counted from its first transmission before the restart.
        let (resend, gave_up) = after.due(250.0);
        assert!(resend.contains(&"a".to_string()), "{resend:?} {gave_up:?}");
        let (_, gave_up) = after.due(300.0);
        assert_eq!(
            gave_up
                .iter()
                .map(|c| c.command_id.as_str())
                .collect::<Vec<_>>(),
            ["a"]
        );
    }

    #[test]
    fn gives_up_with_a_reason_and_deferred_commands_wait() {
        let policy = RetransmitPolicy {
            initial_rto_s: 1.0,
            give_up_after_s: 10.0,
            ..Default::default()
        };
        let mut t = CommandTracker::new(policy);
        t.track(0.0, "x", "rov-1", "execute", None, false);
        assert_eq!(t.next_deadline(), None, "deferred: not sent yet");
        t.release(5.0, "x");
        assert_eq!(t.next_deadline(), Some(6.0));
        let mut now = 6.0;
        let mut failed = Vec::new();
        while let Some(d) = t.next_deadline() {
            now = d.max(now);
            failed.extend(t.due(now).1);
        }
        assert_eq!(failed.len(), 1);
        assert!(
            failed[0]
                .reason
                .as_deref()
                .unwrap()
                .contains("not acknowledged"),
            "{:?}",
            failed[0].reason
        );
        assert!(now >= 15.0);
    }
}
