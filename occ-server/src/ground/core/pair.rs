//! The ground core as one of a standby OCC pair ([`crate::ground::lease`]): heartbeats out and in,
//! the active OCC's command records replicated to the standby (the command view), the takeover
//! (the replicated records taken back by [`GroundCore::recover`], as after a restart, and a fence
//! command to every vehicle alive) and the step-down (every retransmission stopped).
//!
//! A single OCC (no `GroundConfig::pair`) runs none of this and sends no fence.

use super::recovery::CommandRecord;
use super::{GroundCore, GroundError};
use crate::ground::fleet::AlertLevel;
use crate::ground::lease::{Change, Lease, LeaseConfig, PeerView, Role};
use crate::ground::peer::{ControlLease, PeerBody, PeerCounters, PeerMessage, PeerVerifier};
use crate::ground::GroundEvent;
use crate::journal::latest_per_command;
use serde::Serialize;
use shared::wire::keys;
use shared::wire::protocol::{AuthKey, Command, Fence, Message};
use std::collections::HashMap;

/// How an OCC joins a standby pair.
#[derive(Debug, Clone)]
pub struct PairConfig {
    pub lease: LeaseConfig,
    /// The pair's shared secret (`DATA/occ-peer.key`).
    pub key: AuthKey,
    /// Unix time of ground time 0 (the adapter reads the clock): record times cross between the
    /// two OCCs' ground times through it, and peer messages are dated by it.
    pub epoch_unix_s: f64,
}

/// What `GET /api/v1/occ` shows.
#[derive(Debug, Clone, Serialize)]
pub struct PairView {
    pub occ: String,
    pub role: Role,
    pub fence: Option<Fence>,
    /// The highest fence this OCC has seen (its own, its peer's, a vehicle's).
    pub highest_fence: Option<Fence>,
    /// The active OCC as this one knows it.
    pub active: Option<String>,
    pub peer: Option<PeerView>,
    pub peer_last_heard_ago_s: Option<f64>,
    pub heartbeat_period_s: f64,
    pub takeover_after_s: f64,
    /// Record batches this OCC published as active (this run), and how many its standby holds.
    pub batches_published: u64,
    pub batches_acked: Option<u64>,
    /// Commands known from the active OCC's records.
    pub replicated_commands: usize,
    pub peer_messages: PeerCounters,
    /// The latest change of role, in words, and when (ground time).
    pub last_change: Option<(f64, String)>,
}

pub(super) struct Pair {
    lease: Lease,
    key: AuthKey,
    verifier: PeerVerifier,
    epoch_unix_s: f64,
    /// Sequence number of the next peer message; the first names this run.
    next_seq: u64,
    run: u64,
    /// Record batches published while active.
    batches: u64,
    /// What the standby last said it holds of our batches: (run, batch).
    acked: Option<(u64, u64)>,
    /// What this OCC holds of the active OCC's batches: (occ, run, batch).
    held: Option<(String, u64, u64)>,
    /// Heartbeats in a row that showed batches this OCC does not hold.
    behind: u32,
    /// The command view in record form, latest per command (ours and the active OCC's).
    replica: HashMap<String, CommandRecord>,
    order: Vec<String>,
    /// The operators' control leases: ours (set by the HTTP layer), and the active peer's.
    leases: Vec<ControlLease>,
    peer_leases: Vec<ControlLease>,
    pending: Option<Change>,
    /// A heartbeat goes at the end of this step, whatever the period says (the leases changed).
    beat_now: bool,
    last_change: Option<(f64, String)>,
    forged_alerted: bool,
}

impl Pair {
    pub(super) fn new(config: PairConfig) -> Self {
        let (lease, pending) = Lease::new(config.lease, 0.0);
        let run = (config.epoch_unix_s * 1e6) as u64;
        Self {
            lease,
            key: config.key.clone(),
            verifier: PeerVerifier::new(config.key.clone()),
            epoch_unix_s: config.epoch_unix_s,
            next_seq: run.max(1),
            run,
            batches: 0,
            acked: None,
            held: None,
            behind: 0,
            replica: HashMap::new(),
            order: Vec::new(),
            leases: Vec::new(),
            peer_leases: Vec::new(),
            pending,
            beat_now: false,
            last_change: None,
            forged_alerted: false,
        }
    }

    fn merge(&mut self, record: CommandRecord) {
        let id = record.command.command_id.clone();
        match self.replica.remove(&id) {
            Some(known) => {
                let merged = latest_per_command([known, record]);
                if let Some(r) = merged.into_iter().next() {
                    self.replica.insert(id, r);
                }
            }
            None => {
                self.order.push(id.clone());
                self.replica.insert(id, record);
            }
        }
    }

    /// The last batch this OCC holds of `occ`'s run `run` in order (0: none of that run).
    fn held_of(&self, occ: &str, run: u64) -> u64 {
        match &self.held {
            Some((o, r, b)) if o == occ && *r == run => *b,
            _ => 0,
        }
    }

    fn records(&self) -> Vec<CommandRecord> {
        self.order
            .iter()
            .filter_map(|id| self.replica.get(id).cloned())
            .collect()
    }
}

impl GroundCore {
    /// The fence every command carries now (None: a single OCC, or a standby).
    pub(super) fn fence(&self) -> Option<Fence> {
        self.pair.as_ref().and_then(|p| p.lease.fence().cloned())
    }

    /// A standby commands nothing: the request goes to the active OCC.
    pub fn check_active(&self) -> Result<(), GroundError> {
        match &self.pair {
            Some(p) if p.lease.role() == Role::Standby => Err(GroundError::Standby {
                occ: p.lease.config().occ_id.clone(),
                active: p.lease.active_occ().map(str::to_string),
            }),
            _ => Ok(()),
        }
    }

    /// The pair as `GET /api/v1/occ` shows it (None: a single OCC).
    pub fn pair_view(&self, now: f64) -> Option<PairView> {
        let p = self.pair.as_ref()?;
        Some(PairView {
            occ: p.lease.config().occ_id.clone(),
            role: p.lease.role(),
            fence: p.lease.fence().cloned(),
            highest_fence: p.lease.highest().cloned(),
            active: p.lease.active_occ().map(str::to_string),
            peer: p.lease.peer().cloned(),
            peer_last_heard_ago_s: p.lease.peer().map(|v| now - v.last_heard_s),
            heartbeat_period_s: p.lease.config().heartbeat_period_s,
            takeover_after_s: p.lease.config().takeover_after_s(),
            batches_published: p.batches,
            batches_acked: p.acked.filter(|(run, _)| *run == p.run).map(|(_, b)| b),
            replicated_commands: p.replica.len(),
            peer_messages: p.verifier.counters,
            last_change: p.last_change.clone(),
        })
    }

    /// What a commanding request waits for before it is answered: the batch that carried its
    /// records, while a standby is heard (None: no standby to wait for, or a single OCC).
    pub fn replication_mark(&self, now: f64) -> Option<u64> {
        let p = self.pair.as_ref()?;
        let standby_heard = p.lease.peer().is_some_and(|v| {
            v.role == Role::Standby && now - v.last_heard_s < p.lease.config().takeover_after_s()
        });
        (p.lease.role() == Role::Active && standby_heard && p.batches > 0).then_some(p.batches)
    }

    /// The batch up to which the standby holds this run's records.
    pub fn replicated_upto(&self) -> u64 {
        self.pair
            .as_ref()
            .and_then(|p| p.acked.filter(|(run, _)| *run == p.run))
            .map_or(0, |(_, b)| b)
    }

    /// The operators' control leases held here, carried to the peer in every heartbeat.
    pub fn set_control_leases(&mut self, leases: Vec<ControlLease>) {
        if let Some(p) = &mut self.pair {
            // At once, not at the next period: a console that takes control and commands at once
            // must find its lease at the standby if this OCC dies right after.
            p.beat_now = p.leases != leases;
            p.leases = leases;
        }
    }

    /// The control leases the active peer last said it held (installed at a takeover).
    pub fn peer_control_leases(&self) -> Vec<ControlLease> {
        self.pair
            .as_ref()
            .map(|p| p.peer_leases.clone())
            .unwrap_or_default()
    }

    /// Commands of the data folder's journal at start: a standby holds them as its view (they are
    /// its records, or records it had replicated), anyone else recovers them.
    pub fn restore_journal(&mut self, now: f64, records: Vec<CommandRecord>) {
        let standby = self
            .pair
            .as_ref()
            .is_some_and(|p| p.lease.role() == Role::Standby);
        if !standby {
            if let Some(p) = &mut self.pair {
                for r in &records {
                    p.merge(r.clone());
                }
            }
            self.recover(now, records);
            return;
        }
        for r in records {
            self.view(r);
        }
    }

    /// A record of the active OCC (or an old one of ours) shown in the command view, not acted on.
    fn view(&mut self, record: CommandRecord) {
        let id = record.command.command_id.clone();
        let newer = self
            .tracker
            .get(&id)
            .is_none_or(|c| !c.state.is_terminal() && c.state != record.command.state);
        if newer {
            self.tracker.restore(record.command.clone());
            self.journaled.insert(id, record.command.state);
            self.out
                .events
                .push(GroundEvent::Command(record.command.clone()));
        }
        // Kept in our own journal too: a restart of this OCC still knows it.
        self.out.journal.push(record.clone());
        if let Some(p) = &mut self.pair {
            p.merge(record);
        }
    }

    /// The peer's records, their times moved from its clock (started at `peer_epoch_unix_s`) to
    /// ours, into the command view.
    fn view_peer_records(&mut self, peer_epoch_unix_s: f64, records: Vec<CommandRecord>) {
        let Some(own_epoch_unix_s) = self.pair.as_ref().map(|p| p.epoch_unix_s) else {
            return;
        };
        let d = peer_epoch_unix_s - own_epoch_unix_s;
        for mut r in records {
            let c = &mut r.command;
            c.sent_at_s += d;
            c.updated_at_s += d;
            c.acknowledged_at_s = c.acknowledged_at_s.map(|t| t + d);
            self.view(r);
        }
    }

    /// A peer message (`occ/<id>/peer`).
    pub(super) fn on_peer(&mut self, now: f64, m: &Message) {
        let Some(p) = &mut self.pair else { return };
        let msg = match p.verifier.check(&m.payload, p.epoch_unix_s + now) {
            Ok(msg) => msg,
            Err(e) => {
                tracing::debug!("{e}");
                if !p.forged_alerted {
                    p.forged_alerted = true;
                    self.alert(
                        None,
                        AlertLevel::Warning,
                        format!(
                            "{e}: dropped (peer messages refused are counted in GET /api/v1/occ)"
                        ),
                    );
                }
                return;
            }
        };
        let me = p.lease.config().occ_id.clone();
        if msg.from == me || keys::occ_peer(&msg.from) != m.key {
            return;
        }
        match msg.body {
            PeerBody::Heartbeat {
                role,
                fence,
                batches,
                run,
                acked,
                leases,
            } => {
                if let Some(c) = p.lease.on_heartbeat(now, &msg.from, role, fence) {
                    p.pending = Some(c);
                }
                if role == Role::Active {
                    p.peer_leases = leases;
                    let held = p.held_of(&msg.from, run);
                    p.behind = if held < batches { p.behind + 1 } else { 0 };
                    // Two heartbeats in a row ahead of us: a batch was lost, ask for everything.
                    if p.behind >= 2 && p.lease.role() == Role::Standby {
                        p.behind = 0;
                        self.send_peer(now, PeerBody::Resync);
                    }
                } else if let Some(a) = acked {
                    p.acked = Some(a);
                }
            }
            PeerBody::Records {
                run,
                batch,
                epoch_unix_s,
                records,
            } => {
                if p.lease.role() == Role::Active {
                    return;
                }
                let held = p.held_of(&msg.from, run);
                let in_order = batch == held + 1;
                if in_order {
                    p.held = Some((msg.from.clone(), run, batch));
                }
                self.view_peer_records(epoch_unix_s, records);
                if in_order {
                    self.send_peer(now, PeerBody::Ack { run, upto: batch });
                }
            }
            PeerBody::Snapshot {
                run,
                upto,
                epoch_unix_s,
                records,
            } => {
                if p.lease.role() == Role::Active {
                    return;
                }
                p.held = Some((msg.from.clone(), run, upto));
                p.behind = 0;
                self.view_peer_records(epoch_unix_s, records);
                self.send_peer(now, PeerBody::Ack { run, upto });
            }
            PeerBody::Ack { run, upto } => {
                if p.lease.role() == Role::Active && run == p.run {
                    p.acked = Some((run, upto.max(p.acked.map_or(0, |a| a.1))));
                }
            }
            PeerBody::Resync => {
                if p.lease.role() != Role::Active {
                    return;
                }
                let body = PeerBody::Snapshot {
                    run: p.run,
                    upto: p.batches,
                    epoch_unix_s: p.epoch_unix_s,
                    records: p.records(),
                };
                self.send_peer(now, body);
            }
        }
    }

    /// An authenticated status says which fence its vehicle obeys.
    pub(super) fn on_obeys(&mut self, now: f64, vehicle: &str, fence: &Fence) {
        if let Some(p) = &mut self.pair {
            if let Some(c) = p.lease.on_vehicle_obeys(now, vehicle, fence) {
                p.pending = Some(c);
            }
        }
    }

    fn send_peer(&mut self, now: f64, body: PeerBody) {
        let Some(p) = &mut self.pair else { return };
        let me = p.lease.config().occ_id.clone();
        let m = PeerMessage::sign(&p.key, &me, p.next_seq, p.epoch_unix_s + now, body);
        p.next_seq += 1;
        self.out
            .messages
            .push(Message::new(keys::occ_peer(&me), m.to_bytes()));
    }

    /// At the end of every step: the lease's timers and changes, this step's records to the
    /// standby, a heartbeat when due.
    pub(super) fn run_pair(&mut self, now: f64) {
        let Some(p) = &mut self.pair else { return };
        let (timed, heartbeat) = p.lease.tick(now);
        if let Some(c) = timed.or(p.pending.take()) {
            self.on_change(now, c);
        }
        let Some(p) = &mut self.pair else { return };
        if p.lease.role() == Role::Active && !self.out.journal.is_empty() {
            let records = self.out.journal.clone();
            for r in &records {
                p.merge(r.clone());
            }
            p.batches += 1;
            let body = PeerBody::Records {
                run: p.run,
                batch: p.batches,
                epoch_unix_s: p.epoch_unix_s,
                records,
            };
            self.send_peer(now, body);
        }
        let beat_now = self
            .pair
            .as_mut()
            .is_some_and(|p| std::mem::take(&mut p.beat_now));
        if heartbeat || beat_now {
            let Some(p) = &self.pair else { return };
            let body = PeerBody::Heartbeat {
                role: p.lease.role(),
                fence: p.lease.fence().cloned(),
                batches: p.batches,
                run: p.run,
                acked: p.held.as_ref().map(|(_, r, b)| (*r, *b)),
                leases: if p.lease.role() == Role::Active {
                    p.leases.clone()
                } else {
                    Vec::new()
                },
            };
            self.send_peer(now, body);
        }
    }

    pub(super) fn pair_wakeup(&self) -> Option<f64> {
        self.pair.as_ref().map(|p| p.lease.next_wakeup())
    }

    fn on_change(&mut self, now: f64, change: Change) {
        match change {
            Change::TookOver { fence, why } => {
                let said = format!("this OCC is active at {fence}: {why}");
                tracing::warn!("{said}");
                self.take_over(now, &fence);
                self.alert(None, AlertLevel::Warning, said.clone());
                self.out.events.push(GroundEvent::Role {
                    role: Role::Active,
                    said: said.clone(),
                });
                if let Some(p) = &mut self.pair {
                    p.last_change = Some((now, said));
                }
            }
            Change::SteppedDown { to, why } => {
                let said = format!("this OCC stepped down to standby: {why} ({to})");
                tracing::warn!("{said}");
                self.step_down();
                self.alert(None, AlertLevel::Warning, said.clone());
                self.out.events.push(GroundEvent::Role {
                    role: Role::Standby,
                    said: said.clone(),
                });
                if let Some(p) = &mut self.pair {
                    p.last_change = Some((now, said));
                }
            }
        }
    }

    /// Takes the command view back as a restarted OCC takes its journal back, then fences every
    /// vehicle alive.
    fn take_over(&mut self, now: f64, fence: &Fence) {
        // Numbered above anything the vehicles accepted from the OCC before (its numbers started
        // at its own start, in microseconds, and grew by one per message).
        let clock_seq = self
            .pair
            .as_ref()
            .map_or(0, |p| ((p.epoch_unix_s + now) * 1e6) as u64);
        self.next_seq = self.next_seq.max(clock_seq);
        let mut records = self.pair.as_ref().map(Pair::records).unwrap_or_default();
        // The view may know more than the records (a vehicle's status since).
        for r in &mut records {
            if let Some(c) = self.tracker.get(&r.command.command_id) {
                r.command = c.clone();
            }
        }
        let open: Vec<CommandRecord> = records
            .into_iter()
            .filter(|r| {
                !r.command.state.is_terminal() && !self.commands.contains_key(&r.command.command_id)
            })
            .collect();
        self.recover(now, open);
        let vehicles: Vec<String> = self
            .fleet
            .list()
            .into_iter()
            .filter(|v| v.alive && v.verified && self.config.keys.has_key(&v.id))
            .map(|v| v.id)
            .collect();
        for v in vehicles {
            self.send(now, &v, Command::Fence, None, None);
        }
        tracing::info!("fence {fence} sent to every vehicle alive");
    }

    /// Stops every retransmission: the OCC that replaced this one carries its commands on.
    fn step_down(&mut self) {
        let open: Vec<String> = self.commands.keys().cloned().collect();
        for id in open {
            if let Some(c) = self.tracker.get(&id).cloned() {
                self.tracker.restore(c);
            }
        }
        self.commands.clear();
        self.waiting.clear();
        self.unreconciled.clear();
        self.reconcile_deadline = None;
    }
}
