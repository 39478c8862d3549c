//! The link model: what a satellite (or acoustic) hop does to the messages that cross it, per
//! direction, as a pure function of explicit time and a seeded RNG.
//!
//! One [`LinkDirection`] is a transmitter with a bounded, strictly prioritised queue in front of it:
//!
//! 1. `offer(now, meta)` puts a message in the queue of its [`TrafficClass`]. When the queue is full
//!    (bytes or messages), queued messages of a *lower* class are evicted, lowest class and newest
//!    first (so video goes first); when that is not enough the offered message itself is dropped.
//! 2. The transmitter sends one message at a time, highest class first, FIFO within a class. A
//!    message's serialisation takes `bytes * 8 / bandwidth_bps` seconds and starts when the
//!    transmitter is free; queueing delay therefore appears as backlog, exactly as on a real modem.
//! 3. After serialisation the message propagates for `delay_ms` plus a jitter drawn uniformly from
//!    `[-jitter_ms, +jitter_ms]` (never negative in total). Unless reordering is enabled a message
//!    never arrives before the one sent ahead of it (a FIFO link: jitter then stretches the delay).
//! 4. Random loss (Bernoulli or Gilbert-Elliott) and scheduled outages lose a message after it has
//!    used the transmitter, as on a real link. Messages marked `reliable` (liveliness, which zenoh
//!    carries over a reliable transport) are never lost at random and wait out an outage instead.
//!
//! `poll(now)` hands out the messages whose arrival time has come, in arrival order, and
//! `next_event_time()` says when to call it next, so a real-time forwarder (sleep until that time) and
//! a simulated clock (jump to that time) drive the same code. Time is in seconds from any origin;
//! calls must not go back in time (an earlier `now` is treated as the latest one seen).

use serde::{Deserialize, Serialize};

mod config;
mod direction;
mod stats;
#[cfg(test)]
mod tests;

pub use config::{
    DirectionConfig, GilbertElliott, LinkConfig, LinkConfigError, Outage, Profile, MAX_DELAY_MS,
};
pub use direction::LinkDirection;
pub use stats::{
    ClassCounters, DelayHistogram, DelaySummary, DirectionStats, Drops, HistogramBucket, LinkStats,
};

/// Traffic classes in priority order: a lower value is sent first and dropped last.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TrafficClass {
    /// Liveliness and other network control.
    Control = 0,
    /// Commands, teleoperation input, acknowledgements, progress and results.
    Command = 1,
    /// Vehicle status.
    Telemetry = 2,
    /// Video frames: first to go when the link is congested.
    Video = 3,
}

impl TrafficClass {
    /// The class of a message by its key: liveliness is control; commands, teleop input and the
    /// vehicle's replies are commands; status is telemetry; video is video. Unknown keys travel as
    /// telemetry.
    pub fn for_key(key: &str) -> TrafficClass {
        use crate::wire::keys::KeyKind;
        match crate::wire::keys::parse(key).map(|(_, k)| k) {
            Some(KeyKind::Alive) => TrafficClass::Control,
            Some(KeyKind::Command(_)) | Some(KeyKind::Reply) => TrafficClass::Command,
            Some(KeyKind::Video) => TrafficClass::Video,
            _ => TrafficClass::Telemetry,
        }
    }

    pub const ALL: [TrafficClass; 4] = [
        TrafficClass::Control,
        TrafficClass::Command,
        TrafficClass::Telemetry,
        TrafficClass::Video,
    ];

    fn index(self) -> usize {
        self as usize
    }
}

/// What the model needs to know about a message: an id chosen by the caller (to find its payload
/// again on delivery), its size on the wire and its class.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MsgMeta {
    pub id: u64,
    pub bytes: usize,
    pub class: TrafficClass,
    /// Carried by a reliable transport: never lost at random, held through outages.
    pub reliable: bool,
}

impl MsgMeta {
    pub fn new(id: u64, bytes: usize, class: TrafficClass) -> Self {
        Self {
            id,
            bytes,
            class,
            reliable: false,
        }
    }

    pub fn reliable(mut self) -> Self {
        self.reliable = true;
        self
    }
}

/// Why a message did not arrive.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DropCause {
    /// The queue was full and nothing of lower class could make room.
    QueueFull,
    /// Evicted from the queue to make room for a message of a higher class.
    Preempted,
    /// Lost at random on the link (Bernoulli or Gilbert-Elliott).
    Loss,
    /// Transmitted while the link was down.
    Outage,
}

/// The answer to [`LinkDirection::offer`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Offer {
    /// Queued. `evicted` lists the ids of lower-class messages dropped to make room (cause
    /// [`DropCause::Preempted`]); their payloads can be forgotten.
    Accepted { evicted: Vec<u64> },
    /// Not queued; the message will never be delivered.
    Dropped(DropCause),
}

impl Offer {
    pub fn is_accepted(&self) -> bool {
        matches!(self, Offer::Accepted { .. })
    }
}

/// A message that crossed the link.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Delivered {
    pub meta: MsgMeta,
    /// When it was offered.
    pub offered_at: f64,
    /// When it arrived at the far end (the model's delivery time; `poll` returns it at or after this).
    pub deliver_at: f64,
}

/// A message the model decided to lose after transmission, reported by `poll` so the caller can
/// forget its payload.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lost {
    pub meta: MsgMeta,
    pub cause: DropCause,
}

/// Bytes every message costs on the wire on top of key, payload and attachment: a nominal
/// IP + UDP + zenoh framing overhead, so that many tiny messages are not free.
pub const OVERHEAD_BYTES: usize = 40;

/// A message's size as the link model counts it: the emulator charges the link this, and the
/// ground's retransmission timer waits for this many bytes to cross the uplink.
pub fn wire_bytes(key: &str, payload: usize, attachment: usize) -> usize {
    key.len() + payload + attachment + OVERHEAD_BYTES
}

/// Which way a message goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Direction {
    /// Ground to vehicle.
    Uplink,
    /// Vehicle to ground.
    Downlink,
}

/// Both directions of the link, each with its own RNG stream.
#[derive(Debug, Clone)]
pub struct Link {
    pub uplink: LinkDirection,
    pub downlink: LinkDirection,
    profile: Option<String>,
}

impl Link {
    pub fn new(config: LinkConfig, seed: u64) -> Self {
        Self {
            uplink: LinkDirection::new(config.uplink, seed),
            downlink: LinkDirection::new(config.downlink, seed ^ 0x9E37_79B9_7F4A_7C15),
            profile: config.profile,
        }
    }

    pub fn direction(&mut self, d: Direction) -> &mut LinkDirection {
        match d {
            Direction::Uplink => &mut self.uplink,
            Direction::Downlink => &mut self.downlink,
        }
    }

    pub fn config(&self) -> LinkConfig {
        LinkConfig {
            uplink: self.uplink.config().clone(),
            downlink: self.downlink.config().clone(),
            profile: self.profile.clone(),
        }
    }

    /// Reconfigures both directions at `now`; returns the ids evicted by smaller queues.
    pub fn set_config(&mut self, now: f64, config: LinkConfig) -> Vec<u64> {
        self.profile = config.profile;
        let mut evicted = self.uplink.set_config(now, config.uplink);
        evicted.extend(self.downlink.set_config(now, config.downlink));
        evicted
    }

    pub fn next_event_time(&self) -> Option<f64> {
        match (
            self.uplink.next_event_time(),
            self.downlink.next_event_time(),
        ) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }

    pub fn stats(&self) -> LinkStats {
        LinkStats {
            uplink: self.uplink.stats(),
            downlink: self.downlink.stats(),
        }
    }
}
