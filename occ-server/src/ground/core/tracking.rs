//! The commands the ground sent and their states: ids, signing with the next sequence number,
//! the journal record of each change, retransmission and its give-up, and the upload an execution
//! waits for. Part of [`GroundCore`]; no I/O, time an argument.

use super::recovery::{CommandRecord, JOURNAL_VERSION};
use super::{GroundCore, Sent, UploadState};
use crate::ground::fleet::AlertLevel;
use crate::ground::GroundEvent;
use shared::wire::keys;
use shared::wire::protocol::{
    Command, CommandState, CompactSkill, Message, SignedCommand, TrackedCommand,
};
use std::sync::Arc;

/// A vehicle not heard for this long, beyond the longest a message may wait behind another on
/// the downlink, was cut off (an outage), s. Not a status late on a narrow link: on the acoustic
/// modem's downlink, statuses queued behind replies came up to 5.6 s apart with the link up
/// (`ground::tests::uplink`), and at 10 kbit/s a status waits out a whole video frame.
pub(super) const HEARD_AGAIN_AFTER_S: f64 = 10.0;

impl GroundCore {
    /// Assigns an id, tracks it (tracked kinds), and transmits it. `after` is the upload it was
    /// sent behind: if that upload fails, so does this command.
    pub(super) fn send(
        &mut self,
        now: f64,
        vehicle: &str,
        command: Command,
        skill: Option<&str>,
        after: Option<&str>,
    ) -> String {
        let id = self.new_command_id();
        self.send_as(now, &id, vehicle, command, skill, after);
        id
    }

    /// A fresh command id of this run.
    pub(super) fn new_command_id(&mut self) -> String {
        let id = format!("c{:x}-{}", self.run_id, self.next_command);
        self.next_command += 1;
        id
    }

    /// [`send`](Self::send) under an id taken before (an upload's chunks are made with it).
    pub(super) fn send_as(
        &mut self,
        now: f64,
        id: &str,
        vehicle: &str,
        command: Command,
        skill: Option<&str>,
        after: Option<&str>,
    ) {
        let id = id.to_string();
        let command = Arc::new(command);
        if command.is_tracked() {
            self.tracker
                .track(now, &id, vehicle, command.kind(), skill, true);
            let sent = Sent {
                vehicle: vehicle.to_string(),
                command: command.clone(),
                boot: self.boots.get(vehicle).copied(),
                after: after.map(str::to_string),
            };
            self.commands.insert(id.clone(), sent);
            if let Some(c) = self.tracker.get(&id).cloned() {
                self.changed(c);
            }
        }
        if let Command::Teleop(sample) = command.as_ref() {
            self.predict_sent(now, vehicle, sample);
        }
        self.transmit(now, vehicle, &id, &command);
    }

    /// A command's state or progress changed: report it, journal a new state (the first record
    /// of a command carries what it takes to send it again), and forget the body of a finished one.
    pub(super) fn changed(&mut self, c: TrackedCommand) {
        let id = c.command_id.clone();
        let first = !self.journaled.contains_key(&id);
        if self.journaled.get(&id) != Some(&c.state) {
            self.journaled.insert(id.clone(), c.state);
            let sent = self.commands.get(&id);
            self.out.journal.push(CommandRecord {
                v: JOURNAL_VERSION,
                command: c.clone(),
                body: sent.filter(|_| first).map(|s| (*s.command).clone()),
                upload: self
                    .chunks
                    .get(&id)
                    .filter(|_| first)
                    .map(|s| CompactSkill(s.bytes())),
                after: sent.and_then(|s| s.after.clone()),
                boot: sent.and_then(|s| s.boot),
            });
        }
        if c.state.is_terminal() {
            self.commands.remove(&id);
            self.chunks.remove(&id);
        }
        self.out.events.push(GroundEvent::Command(c));
    }

    /// Signs with the next sequence number (a retransmission is signed anew) and queues it; its
    /// retransmission timer runs from when the uplink will have carried it.
    pub(super) fn transmit(
        &mut self,
        now: f64,
        vehicle: &str,
        command_id: &str,
        command: &Command,
    ) {
        let Some(key) = self.config.keys.key_for(vehicle) else {
            return;
        };
        // A standby sends nothing (its requests are refused before they get here).
        if self.check_active().is_err() {
            return;
        }
        let msg = SignedCommand::sign_fenced(
            &key,
            vehicle,
            command_id,
            self.next_seq,
            self.fence(),
            command.clone(),
        );
        self.next_seq += 1;
        let message = Message::new(keys::cmd(vehicle, command.kind()), msg.to_bytes());
        self.tracker
            .transmitted(now, command_id, message.wire_bytes());
        self.out.messages.push(message);
        // An upload's chunks follow its header the first time it goes (after a restart of the
        // ground too); a header sent again alone asks the vehicle which chunks it holds.
        if let Some(chunks) = self.chunks.get(command_id) {
            if chunks.transmissions() == 0 {
                let all = chunks.not_held();
                self.transmit_chunks(now, vehicle, command_id, &all);
            }
        }
    }

    pub(super) fn run_timers(&mut self, now: f64) {
        self.run_chunk_timers(now);
        let (resend, gave_up) = self.tracker.due(now);
        for id in resend {
            let Some(Sent {
                vehicle, command, ..
            }) = self.commands.get(&id).cloned()
            else {
                continue;
            };
            // A vehicle that answers, but never with our key, is not going to accept this command
            // either: fail it at its first retransmission with the cause, not after the whole
            // retransmission budget.
            let sent_at = self.tracker.get(&id).map_or(now, |c| c.sent_at_s);
            if self.trust.speaks_with_another_key(&vehicle, sent_at) {
                let reason = format!(
                    "{vehicle} answers, but nothing it sent since the command authenticates with \
                     the key this OCC holds for it ({}): it holds other credentials. Provision it \
                     with `occ-server vehicles add {vehicle}` and start it with the printed command",
                    self.trust.summary(&vehicle)
                );
                if let Some(c) = self.tracker.fail(now, &id, &reason) {
                    self.fail_waiting(now, &c);
                    self.alert(Some(&vehicle), AlertLevel::Error, reason);
                    self.changed(c);
                }
                continue;
            }
            self.transmit(now, &vehicle, &id, &command);
        }
        for c in gave_up {
            self.fail_waiting(now, &c);
            self.alert(
                Some(&c.vehicle),
                AlertLevel::Warning,
                c.reason.clone().unwrap_or_default(),
            );
            self.changed(c);
        }
        self.reconcile_timeout(now);
        let stale = self.fleet.stale(now, self.config.status_timeout_s);
        self.raise(stale.alerts);
        for vehicle in stale.gone {
            self.out.events.push(GroundEvent::Vehicle {
                vehicle,
                alive: false,
            });
        }
        for vehicle in self.teleop.timed_out(now) {
            self.hold(now, &vehicle, "teleop input stopped");
        }
    }

    /// Executions waiting for an upload that failed fail too.
    pub(super) fn fail_waiting(&mut self, now: f64, upload: &TrackedCommand) {
        self.uploads
            .retain(|_, u| *u != UploadState::InFlight(upload.command_id.clone()));
        for id in self.waiting.remove(&upload.command_id).unwrap_or_default() {
            let reason = format!(
                "skill upload failed: {}",
                upload
                    .reason
                    .clone()
                    .unwrap_or_else(|| "no reason given".into())
            );
            if let Some(c) = self.tracker.fail(now, &id, &reason) {
                self.changed(c);
            }
        }
    }

    /// An upload's state changed: release or fail the executions waiting for it.
    fn on_upload_update(&mut self, now: f64, c: &TrackedCommand) {
        match c.state {
            CommandState::Succeeded => {
                for u in self.uploads.values_mut() {
                    if *u == UploadState::InFlight(c.command_id.clone()) {
                        *u = UploadState::Cached;
                    }
                }
                for id in self.waiting.remove(&c.command_id).unwrap_or_default() {
                    // Sent already, behind the upload; only one a journal of an older build
                    // recorded as waiting has never left.
                    if self.tracker.get(&id).is_some_and(|e| e.attempts > 0) {
                        continue;
                    }
                    self.tracker.release(now, &id);
                    if let Some(Sent {
                        vehicle, command, ..
                    }) = self.commands.get(&id).cloned()
                    {
                        self.transmit(now, &vehicle, &id, &command);
                    }
                }
            }
            CommandState::Failed | CommandState::Aborted => self.fail_waiting(now, c),
            _ => {}
        }
    }

    pub(super) fn apply_update(&mut self, now: f64, update: Option<TrackedCommand>) {
        if let Some(mut c) = update {
            if c.kind == "upload_skill" {
                if c.state.is_terminal() {
                    // Over: neither it nor the executes behind it report its progress any more.
                    self.tracker.set_upload(now, &c.command_id, None);
                    c.upload = None;
                    for id in self.waiting.get(&c.command_id).cloned().unwrap_or_default() {
                        if let Some(e) = self.tracker.set_upload(now, &id, None) {
                            self.changed(e);
                        }
                    }
                }
                self.on_upload_update(now, &c);
            }
            self.changed(c);
        }
    }

    /// `vehicle` is heard again after a silence of at least [`HEARD_AGAIN_AFTER_S`] and the
    /// downlink's longest wait: whatever of ours it has not acknowledged (commands, chunks) goes
    /// again now. Repeats sent into an outage were lost and doubled their timers, up to 30 s;
    /// without this the first one after the link came back could wait that long. (After a silence
    /// of the downlink alone, what went again may already have arrived: the vehicle answers it as
    /// a duplicate.)
    pub(super) fn heard_again(&mut self, now: f64, vehicle: &str) {
        let commands = self.tracker.due_now(now, vehicle);
        let mut uploads = 0;
        for (id, sender) in &mut self.chunks {
            if self.tracker.get(id).is_some_and(|c| c.vehicle == vehicle) {
                sender.due_now(now);
                uploads += 1;
            }
        }
        if commands + uploads > 0 {
            tracing::info!(
                vehicle,
                commands,
                uploads,
                "heard again after a silence: unacknowledged commands and chunks go again now"
            );
        }
    }
}
