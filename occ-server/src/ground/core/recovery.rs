//! What survives a restart of the OCC, and what the ground does about a vehicle that restarted.
//!
//! Every accepted command and each change of its state leaves the core as a [`CommandRecord`]
//! (`GroundOutput::journal`), which the adapter writes durably before anything of that step goes
//! on the wire. After a restart [`GroundCore::recover`] takes the latest record of each command back
//! and the vehicles' authenticated status settles the unfinished ones:
//! - a command the status lists takes the state the vehicle reports;
//! - one it does not list is transmitted again, with the same command id, which the vehicle's gate
//!   answers with its latest reply and never executes twice, as long as the vehicle has run
//!   without a restart since the command was sent and fewer than `REMEMBERED_COMMANDS` commands
//!   came after it; otherwise the command fails with the reason, and is not sent again;
//! - a vehicle that does not report within the retransmission budget fails its commands.
//!
//! The vehicle's run is `Status::boot`: when it changes while the OCC runs, every unfinished
//! command sent before fails ("the vehicle restarted"), because a restarted vehicle does not resume
//! what it was doing, and sending an old command again could start it twice.

use super::{GroundCore, Sent, UploadState};
use crate::ground::fleet::AlertLevel;
use serde::{Deserialize, Serialize};
use shared::wire::protocol::{
    ChunkSender, Command, CommandReport, CommandState, CompactSkill, TrackedCommand,
    REMEMBERED_COMMANDS,
};
use std::sync::Arc;

/// Version of [`CommandRecord`] as written to the journal.
pub const JOURNAL_VERSION: u32 = 1;

/// One line of the command journal: a command's state as the ground knew it at that moment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CommandRecord {
    pub v: u32,
    pub command: TrackedCommand,
    /// The command as sent, in the command's first record only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub body: Option<Command>,
    /// An upload's skill bytes (its chunks'), with its body.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub upload: Option<CompactSkill>,
    /// The upload this execution was sent behind (it fails if that upload does).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub after: Option<String>,
    /// The vehicle's run (`Status::boot`) the command was sent to, once known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub boot: Option<u64>,
}

impl GroundCore {
    /// Takes back the commands of an earlier run of the OCC (the latest record of each, oldest
    /// first, times in this run's ground time). Finished ones are listed as they ended; unfinished
    /// ones wait for their vehicle's next authenticated status (see the module documentation).
    /// Call before the first step.
    pub fn recover(&mut self, now: f64, records: Vec<CommandRecord>) {
        for r in records {
            let c = r.command;
            let id = c.command_id.clone();
            let vehicle = c.vehicle.clone();
            self.journaled.insert(id.clone(), c.state);
            let open = !c.state.is_terminal();
            self.tracker.restore(c);
            if !open {
                continue;
            }
            let Some(body) = r.body else {
                self.fail_recovered(now, &id, "the journal holds no body for it to send again");
                continue;
            };
            if let Command::UploadSkill {
                skill_id, sha256, ..
            } = &body
            {
                let Some(bytes) = &r.upload else {
                    self.fail_recovered(now, &id, "the journal holds no skill bytes to send again");
                    continue;
                };
                self.chunks
                    .insert(id.clone(), ChunkSender::new(&id, &bytes.0));
                self.uploads.insert(
                    (vehicle.clone(), skill_id.clone(), sha256.clone()),
                    UploadState::InFlight(id.clone()),
                );
            }
            self.commands.insert(
                id.clone(),
                Sent {
                    vehicle: vehicle.clone(),
                    command: Arc::new(body),
                    boot: r.boot,
                    after: r.after.clone(),
                },
            );
            if let Some(upload) = &r.after {
                match self
                    .tracker
                    .get(upload)
                    .map(|u| (u.state, u.reason.clone()))
                {
                    Some((state, _)) if !state.is_terminal() => {
                        self.waiting
                            .entry(upload.clone())
                            .or_default()
                            .push(id.clone());
                    }
                    Some((state, reason)) if state != CommandState::Succeeded => {
                        let why = format!(
                            "skill upload failed: {}",
                            reason.unwrap_or_else(|| "no reason given".into())
                        );
                        self.fail_recovered(now, &id, &why);
                        continue;
                    }
                    _ => {}
                }
            }
            self.unreconciled.entry(vehicle).or_default().push(id);
        }
        if !self.unreconciled.is_empty() {
            self.reconcile_deadline = Some(now + self.config.retransmit.give_up_after_s);
        }
    }

    fn fail_recovered(&mut self, now: f64, id: &str, why: &str) {
        if let Some(c) = self
            .tracker
            .fail(now, id, &format!("after the OCC restarted: {why}"))
        {
            self.fail_waiting(now, &c);
            self.changed(c);
        }
    }

    /// An authenticated status of `vehicle` from its run `boot` (None: it does not say), after its
    /// command reports were applied: settles the commands recovered for it and fails what a
    /// restart of the vehicle interrupted.
    pub(super) fn on_run(
        &mut self,
        now: f64,
        vehicle: &str,
        boot: Option<u64>,
        reports: &[CommandReport],
    ) {
        // The common case, every status of a vehicle whose run is known: nothing to do.
        let same_run = boot.is_none() || self.boots.get(vehicle) == boot.as_ref();
        if same_run && !self.unreconciled.contains_key(vehicle) {
            return;
        }
        let previous = match boot {
            Some(b) => self.boots.insert(vehicle.to_string(), b),
            None => None,
        };
        let recovered = self.unreconciled.remove(vehicle).unwrap_or_default();
        if self.unreconciled.is_empty() {
            self.reconcile_deadline = None;
        }
        // Oldest first, so that an upload goes out again before the execution that needs it.
        let mut open: Vec<(f64, String)> = self
            .commands
            .iter()
            .filter(|(_, s)| s.vehicle == vehicle)
            .filter_map(|(id, _)| self.tracker.get(id).map(|c| (c.sent_at_s, id.clone())))
            .collect();
        open.sort_by(|a, b| a.0.total_cmp(&b.0).then_with(|| a.1.cmp(&b.1)));
        let mut interrupted = 0;
        for (_, id) in open {
            let Some(sent) = self.commands.get(&id).cloned() else {
                continue;
            };
            match (sent.boot, boot) {
                (Some(then), Some(now_run)) if then != now_run => {
                    let reason = format!(
                        "{vehicle} restarted (run {then} -> {now_run}) after this command was \
                         sent: a restarted vehicle does not resume commands, so it is not sent again"
                    );
                    if let Some(c) = self.tracker.fail(now, &id, &reason) {
                        self.fail_waiting(now, &c);
                        self.changed(c);
                        interrupted += 1;
                    }
                    continue;
                }
                (None, Some(b)) => self.learn_boot(&id, b),
                _ => {}
            }
            // An upload the vehicle lists unfinished is sent again too: which of its chunks the
            // vehicle holds is in the answer to its header, and only the others follow again.
            let listed = reports.iter().any(|r| r.command_id == id);
            if recovered.contains(&id) && (!listed || self.chunks.contains_key(&id)) {
                self.send_recovered(now, &id, &sent);
            }
        }
        let restarted = previous.is_some() && previous != boot;
        if restarted {
            // A restarted vehicle has lost the skills it was sent.
            self.uploads
                .retain(|(v, _, _), u| v != vehicle || matches!(u, UploadState::InFlight(_)));
        }
        if restarted || interrupted > 0 {
            self.alert(
                Some(vehicle),
                AlertLevel::Warning,
                format!(
                    "{vehicle} restarted: {interrupted} unfinished command(s) it held failed; \
                     it holds station until commanded"
                ),
            );
        }
    }

    /// The command was sent before the vehicle's first status: it went to this run.
    fn learn_boot(&mut self, id: &str, boot: u64) {
        let Some(sent) = self.commands.get_mut(id) else {
            return;
        };
        sent.boot = Some(boot);
        if let Some(c) = self.tracker.get(id).cloned() {
            self.out.journal.push(CommandRecord {
                v: JOURNAL_VERSION,
                command: c,
                body: None,
                upload: None,
                after: sent.after.clone(),
                boot: Some(boot),
            });
        }
    }

    /// A recovered command the vehicle's status does not list: ask again with the same id, if the
    /// vehicle can still tell that it had it.
    fn send_recovered(&mut self, now: f64, id: &str, sent: &Sent) {
        let upload_pending = sent
            .after
            .as_deref()
            .is_some_and(|u| self.tracker.get(u).is_some_and(|c| !c.state.is_terminal()));
        if upload_pending {
            return;
        }
        let later = self.tracker.later_commands(&sent.vehicle, id);
        if later >= REMEMBERED_COMMANDS {
            let why = format!(
                "{later} commands went to {} after it, more than its gate remembers, so whether it \
                 ran cannot be asked without risking running it twice",
                sent.vehicle
            );
            self.fail_recovered(now, id, &why);
            return;
        }
        if self.tracker.resume(now, id) {
            self.transmit(now, &sent.vehicle, id, &sent.command);
        }
    }

    /// Recovered commands whose vehicle did not report within the retransmission budget fail.
    pub(super) fn reconcile_timeout(&mut self, now: f64) {
        if self.reconcile_deadline.is_none_or(|d| now < d) {
            return;
        }
        self.reconcile_deadline = None;
        let waited = self.config.retransmit.give_up_after_s;
        for (vehicle, ids) in std::mem::take(&mut self.unreconciled) {
            let why = format!("{vehicle} sent no authenticated status within {waited:.0} s");
            for id in ids {
                self.fail_recovered(now, &id, &why);
            }
        }
    }
}
