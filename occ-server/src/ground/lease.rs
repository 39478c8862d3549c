//! The lease of a standby OCC pair: which of two OCCs on one ground network commands the vehicles.
//! Pure: heartbeats and vehicle reports in (already authenticated), role changes out, time an
//! argument.
//!
//! - The active OCC holds a [`Fence`] and sends a heartbeat every `heartbeat_period_s`; so does
//!   the standby (its acknowledgement of the command records rides on it).
//! - The standby takes over when it has heard no heartbeat of an active OCC, at a fence at least as
//!   high as any it has seen, for `missed_heartbeats` periods: it claims the term one above the
//!   highest it has seen, under its own id.
//! - An active OCC steps down to standby at once when it learns of a higher fence: an active peer's
//!   heartbeat, or a vehicle's status saying it obeys one (`Status::obeys`).
//!
//! The rule that keeps two OCCs from commanding one vehicle is not this timer but the vehicle's
//! gate (`shared::wire::protocol::Fence`): a partition that hides a live active OCC from the
//! standby makes the standby take over, and from the first command of the new fence on, the
//! vehicle refuses the old one's. The timer only decides when that happens (docs/protocol.md,
//! "Standby OCC").

use serde::{Deserialize, Serialize};
use shared::wire::protocol::Fence;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    Active,
    Standby,
}

#[derive(Debug, Clone, PartialEq)]
pub struct LeaseConfig {
    /// This OCC's id (`--occ-id`): part of its fence, and its key on the ground network.
    pub occ_id: String,
    pub heartbeat_period_s: f64,
    /// A standby takes over after this many heartbeat periods without hearing the active OCC.
    pub missed_heartbeats: u32,
    /// The role at start: active claims a term at once; standby watches first.
    pub start: Role,
}

impl LeaseConfig {
    pub fn new(occ_id: &str, start: Role) -> Self {
        Self {
            occ_id: occ_id.to_string(),
            heartbeat_period_s: HEARTBEAT_PERIOD_S,
            missed_heartbeats: MISSED_HEARTBEATS,
            start,
        }
    }

    /// How long a standby waits without hearing the active OCC before it takes over, s.
    pub fn takeover_after_s(&self) -> f64 {
        self.heartbeat_period_s * f64::from(self.missed_heartbeats)
    }
}

/// Heartbeats every 0.2 s.
pub const HEARTBEAT_PERIOD_S: f64 = 0.2;
/// Five missed heartbeats (1 s) make a standby take over.
pub const MISSED_HEARTBEATS: u32 = 5;

/// What the lease knows of the other OCC, from its latest authentic heartbeat.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PeerView {
    pub occ: String,
    pub role: Role,
    pub fence: Option<Fence>,
    /// Ground time of its latest heartbeat, s.
    pub last_heard_s: f64,
}

/// A change of role, with the words the operator is shown.
#[derive(Debug, Clone, PartialEq)]
pub enum Change {
    TookOver { fence: Fence, why: String },
    SteppedDown { to: Fence, why: String },
}

#[derive(Debug, Clone)]
pub struct Lease {
    config: LeaseConfig,
    role: Role,
    /// Our own fence while active.
    fence: Option<Fence>,
    /// The highest fence seen anywhere: ours, a peer's heartbeat, a vehicle's status.
    highest: Option<Fence>,
    peer: Option<PeerView>,
    /// Since when a standby has not heard an active OCC (start, or its latest heartbeat).
    silent_since: f64,
    next_heartbeat: f64,
}

impl Lease {
    /// A lease starting at `now`. An OCC starting active claims its first term at once (the
    /// returned change); a standby waits.
    pub fn new(config: LeaseConfig, now: f64) -> (Self, Option<Change>) {
        let mut lease = Self {
            role: Role::Standby,
            fence: None,
            highest: None,
            peer: None,
            silent_since: now,
            next_heartbeat: now,
            config,
        };
        let change = (lease.config.start == Role::Active)
            .then(|| lease.take_over("started as the active OCC".to_string()));
        (lease, change)
    }

    pub fn role(&self) -> Role {
        self.role
    }

    pub fn fence(&self) -> Option<&Fence> {
        self.fence.as_ref()
    }

    pub fn highest(&self) -> Option<&Fence> {
        self.highest.as_ref()
    }

    pub fn peer(&self) -> Option<&PeerView> {
        self.peer.as_ref()
    }

    pub fn config(&self) -> &LeaseConfig {
        &self.config
    }

    /// The active OCC as this one knows it: itself; the peer it last heard active; or else the
    /// OCC whose fence the vehicles obey. The last is what an active OCC that was frozen knows
    /// when it steps down on a vehicle's word before it hears its peer again (its peer view still
    /// says standby): a refusal then names the OCC to send commands to.
    pub fn active_occ(&self) -> Option<&str> {
        match self.role {
            Role::Active => Some(&self.config.occ_id),
            Role::Standby => self
                .peer
                .as_ref()
                .filter(|p| p.role == Role::Active)
                .map(|p| p.occ.as_str())
                .or_else(|| {
                    self.highest
                        .as_ref()
                        .filter(|f| f.occ != self.config.occ_id)
                        .map(|f| f.occ.as_str())
                }),
        }
    }

    fn see(&mut self, fence: Option<&Fence>) {
        if fence > self.highest.as_ref() {
            self.highest = fence.cloned();
        }
    }

    fn take_over(&mut self, why: String) -> Change {
        let term = self.highest.as_ref().map_or(1, |f| f.term + 1);
        let fence = Fence::new(term, &self.config.occ_id);
        self.role = Role::Active;
        self.fence = Some(fence.clone());
        self.see(Some(&fence));
        Change::TookOver { fence, why }
    }

    fn step_down(&mut self, now: f64, to: &Fence, why: String) -> Option<Change> {
        if self.role != Role::Active || self.fence.as_ref() >= Some(to) {
            return None;
        }
        self.role = Role::Standby;
        self.fence = None;
        // The OCC that replaced us gets a whole takeover time to be heard.
        self.silent_since = now;
        Some(Change::SteppedDown {
            to: to.clone(),
            why,
        })
    }

    /// An authentic heartbeat of the other OCC.
    pub fn on_heartbeat(
        &mut self,
        now: f64,
        occ: &str,
        role: Role,
        fence: Option<Fence>,
    ) -> Option<Change> {
        if occ == self.config.occ_id {
            return None;
        }
        self.see(fence.as_ref());
        self.peer = Some(PeerView {
            occ: occ.to_string(),
            role,
            fence: fence.clone(),
            last_heard_s: now,
        });
        let fence = fence.filter(|_| role == Role::Active)?;
        match self.role {
            Role::Active => self.step_down(
                now,
                &fence,
                format!("{occ} is active at {fence}, newer than this OCC's fence"),
            ),
            Role::Standby => {
                // An active peer at an older fence than one seen is itself being replaced: it
                // does not hold the vehicles, so it does not keep this standby waiting.
                if Some(&fence) >= self.highest.as_ref() {
                    self.silent_since = now;
                }
                None
            }
        }
    }

    /// An authenticated vehicle status saying which fence the vehicle obeys.
    pub fn on_vehicle_obeys(&mut self, now: f64, vehicle: &str, fence: &Fence) -> Option<Change> {
        self.see(Some(fence));
        self.step_down(
            now,
            fence,
            format!("{vehicle} obeys {fence}, newer than this OCC's fence"),
        )
    }

    /// Runs the timers: a standby that has not heard the active OCC for long enough takes over.
    /// Returns the change, if any, and whether a heartbeat is due now.
    pub fn tick(&mut self, now: f64) -> (Option<Change>, bool) {
        let mut change = None;
        let silent = now - self.silent_since;
        if self.role == Role::Standby && silent >= self.config.takeover_after_s() {
            let why = match &self.peer {
                Some(p) => format!(
                    "no heartbeat of an active OCC for {silent:.1} s ({} missed; {} was last \
                     heard {:.1} s ago)",
                    self.config.missed_heartbeats,
                    p.occ,
                    now - p.last_heard_s
                ),
                None => format!("no heartbeat of any active OCC for {silent:.1} s"),
            };
            change = Some(self.take_over(why));
        }
        let due = now >= self.next_heartbeat;
        if due {
            self.next_heartbeat = now + self.config.heartbeat_period_s;
        }
        (change, due)
    }

    /// When [`tick`](Self::tick) next has something to do.
    pub fn next_wakeup(&self) -> f64 {
        match self.role {
            Role::Active => self.next_heartbeat,
            Role::Standby => self
                .next_heartbeat
                .min(self.silent_since + self.config.takeover_after_s()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pair() -> (Lease, Lease) {
        let (a, took) = Lease::new(LeaseConfig::new("occ-a", Role::Active), 0.0);
        assert!(
            matches!(took, Some(Change::TookOver { ref fence, .. }) if *fence == Fence::new(1, "occ-a"))
        );
        let (b, none) = Lease::new(LeaseConfig::new("occ-b", Role::Standby), 0.0);
        assert!(none.is_none());
        (a, b)
    }

    /// Runs both leases for `until` seconds in 50 ms steps, `a` heard by `b` only while
    /// `a_heard(t)`, and `b` heard by `a` likewise.
    fn run(
        a: &mut Lease,
        b: &mut Lease,
        from: f64,
        until: f64,
        a_heard: impl Fn(f64) -> bool,
    ) -> Vec<(f64, &'static str, Change)> {
        let mut changes = Vec::new();
        let mut t = from;
        while t < until {
            let (ca, hb_a) = a.tick(t);
            let (cb, hb_b) = b.tick(t);
            changes.extend(ca.map(|c| (t, "a", c)));
            changes.extend(cb.map(|c| (t, "b", c)));
            if hb_a && a_heard(t) {
                let (role, fence) = (a.role(), a.fence().cloned());
                changes.extend(b.on_heartbeat(t, "occ-a", role, fence).map(|c| (t, "b", c)));
            }
            if hb_b && a_heard(t) {
                let (role, fence) = (b.role(), b.fence().cloned());
                changes.extend(a.on_heartbeat(t, "occ-b", role, fence).map(|c| (t, "a", c)));
            }
            t += 0.05;
        }
        changes
    }

    #[test]
    fn a_standby_that_hears_the_active_never_takes_over() {
        let (mut a, mut b) = pair();
        assert!(run(&mut a, &mut b, 0.0, 30.0, |_| true).is_empty());
        assert_eq!((a.role(), b.role()), (Role::Active, Role::Standby));
        assert_eq!(b.active_occ(), Some("occ-a"));
        assert_eq!(b.peer().map(|p| p.role), Some(Role::Active));
    }

    #[test]
    fn the_standby_takes_over_after_the_missed_heartbeats_at_the_next_term() {
        let (mut a, mut b) = pair();
        run(&mut a, &mut b, 0.0, 5.0, |_| true);
        // The active OCC dies at 5 s: its last heartbeat went at or before 5.0.
        let changes = run(&mut a, &mut b, 5.0, 10.0, |_| false);
        let (t, who, change) = &changes[0];
        assert_eq!(*who, "b");
        let Change::TookOver { fence, why } = change else {
            panic!("{change:?}")
        };
        assert_eq!(*fence, Fence::new(2, "occ-b"));
        assert!(
            why.contains("no heartbeat") && why.contains("occ-a"),
            "{why}"
        );
        let limit = 5.0 + b.config().takeover_after_s() + b.config().heartbeat_period_s;
        assert!(*t <= limit + 1e-9 && *t >= 5.0 + 0.8, "took over at {t}");
        assert_eq!(b.role(), Role::Active);
        assert_eq!(b.active_occ(), Some("occ-b"));
    }

    #[test]
    fn a_frozen_active_steps_down_when_it_hears_the_newer_fence_and_only_one_stays_active() {
        let (mut a, mut b) = pair();
        run(&mut a, &mut b, 0.0, 2.0, |_| true);
        // a frozen from 2 s to 6 s (hears nothing, sends nothing), then resumed.
        let changes = run(&mut a, &mut b, 2.0, 6.0, |_| false);
        assert!(changes
            .iter()
            .any(|(_, w, c)| *w == "b" && matches!(c, Change::TookOver { .. })));
        // a's own clock did not see the pause as time: it resumes still active at term 1.
        assert_eq!(a.role(), Role::Active);
        let changes = run(&mut a, &mut b, 6.0, 8.0, |_| true);
        let (_, who, change) = &changes[0];
        assert_eq!(*who, "a");
        assert!(
            matches!(change, Change::SteppedDown { to, why } if *to == Fence::new(2, "occ-b") && why.contains("occ-b")),
            "{change:?}"
        );
        assert_eq!((a.role(), b.role()), (Role::Standby, Role::Active));
        // And it stays so: a standby hearing the active does not take over again.
        assert!(run(&mut a, &mut b, 8.0, 20.0, |_| true).is_empty());
    }

    #[test]
    fn a_vehicle_obeying_a_newer_fence_makes_the_active_step_down_even_unheard_by_its_peer() {
        let (mut a, _) = pair();
        assert!(a
            .on_vehicle_obeys(0.0, "rov-1", &Fence::new(1, "occ-a"))
            .is_none());
        let c = a.on_vehicle_obeys(10.0, "rov-1", &Fence::new(2, "occ-b"));
        assert!(
            matches!(c, Some(Change::SteppedDown { ref why, .. }) if why.contains("rov-1 obeys occ-b term 2")),
            "{c:?}"
        );
        assert_eq!(a.role(), Role::Standby);
        // Unheard, the newer OCC is still the one to send commands to: the vehicles obey it.
        assert_eq!(a.active_occ(), Some("occ-b"));
        // The newer OCC gets a whole takeover time to be heard.
        assert!(a.tick(10.5).0.is_none());
        // A later takeover claims above everything it has seen.
        let (c, _) = a.tick(100.0);
        assert!(
            matches!(c, Some(Change::TookOver { fence, .. }) if fence == Fence::new(3, "occ-a"))
        );
    }

    #[test]
    fn two_standbys_starting_together_end_with_one_active_by_the_occ_id() {
        let (mut a, _) = Lease::new(LeaseConfig::new("occ-a", Role::Standby), 0.0);
        let (mut b, _) = Lease::new(LeaseConfig::new("occ-b", Role::Standby), 0.0);
        // They do not hear each other at first: both take over at term 1.
        let changes = run(&mut a, &mut b, 0.0, 1.5, |_| false);
        assert_eq!(changes.len(), 2);
        assert_eq!((a.role(), b.role()), (Role::Active, Role::Active));
        // Heard: occ-b term 1 is above occ-a term 1, so a steps down, and only a.
        let changes = run(&mut a, &mut b, 1.5, 3.0, |_| true);
        assert_eq!(changes.len(), 1, "{changes:?}");
        assert_eq!((a.role(), b.role()), (Role::Standby, Role::Active));
    }

    #[test]
    fn a_stale_active_heartbeat_does_not_keep_the_standby_waiting() {
        let (mut b, _) = Lease::new(LeaseConfig::new("occ-b", Role::Standby), 0.0);
        assert!(b
            .on_vehicle_obeys(0.0, "rov-1", &Fence::new(4, "occ-c"))
            .is_none());
        for i in 0..10 {
            let t = f64::from(i) * 0.2;
            b.on_heartbeat(t, "occ-a", Role::Active, Some(Fence::new(1, "occ-a")));
            let (c, _) = b.tick(t);
            if let Some(Change::TookOver { fence, .. }) = c {
                assert_eq!(fence, Fence::new(5, "occ-b"));
                return;
            }
        }
        panic!("the standby waited on an active OCC older than the vehicle's fence");
    }
}
