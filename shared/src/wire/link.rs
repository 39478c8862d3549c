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

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::cmp::{Ordering, Reverse};
use std::collections::{BinaryHeap, VecDeque};
use thiserror::Error;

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

/// Gilbert-Elliott burst loss: a two-state Markov chain stepped once per transmitted message.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GilbertElliott {
    /// Probability of moving from the good to the bad state, per message.
    pub p_good_to_bad: f64,
    /// Probability of moving from the bad to the good state, per message (mean burst = 1/p).
    pub p_bad_to_good: f64,
    /// Loss probability in the good state.
    #[serde(default)]
    pub loss_good: f64,
    /// Loss probability in the bad state.
    #[serde(default = "one")]
    pub loss_bad: f64,
}

fn one() -> f64 {
    1.0
}

impl GilbertElliott {
    /// Long-run loss rate: pi_bad * loss_bad + pi_good * loss_good.
    pub fn mean_loss(&self) -> f64 {
        let denom = self.p_good_to_bad + self.p_bad_to_good;
        if denom <= 0.0 {
            return self.loss_good;
        }
        let pi_bad = self.p_good_to_bad / denom;
        pi_bad * self.loss_bad + (1.0 - pi_bad) * self.loss_good
    }
}

/// A period during which the link carries nothing, in model seconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Outage {
    pub start_s: f64,
    pub duration_s: f64,
}

impl Outage {
    fn end(&self) -> f64 {
        self.start_s + self.duration_s
    }

    fn contains(&self, t: f64) -> bool {
        t >= self.start_s && t < self.end()
    }
}

/// One direction's configuration; the JSON of `GET|PUT /api/v1/link` per direction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DirectionConfig {
    /// One-way propagation delay, milliseconds.
    pub delay_ms: f64,
    /// Jitter amplitude, milliseconds: each message's propagation delay is `delay_ms` plus a value
    /// drawn uniformly from `[-jitter_ms, +jitter_ms]`.
    #[serde(default)]
    pub jitter_ms: f64,
    /// Link rate in bit/s; 0 means unlimited (no serialisation delay).
    pub bandwidth_bps: f64,
    /// Bernoulli loss probability per message (ignored when `gilbert_elliott` is set).
    #[serde(default)]
    pub loss: f64,
    /// Burst loss model; replaces `loss` when present.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gilbert_elliott: Option<GilbertElliott>,
    /// Queue capacity in bytes (messages waiting for the transmitter); 0 means unbounded.
    #[serde(default = "default_queue_bytes")]
    pub queue_bytes: usize,
    /// Queue capacity in messages; 0 means unbounded.
    #[serde(default)]
    pub queue_messages: usize,
    /// Let jitter reorder messages (off by default: the link is FIFO).
    #[serde(default)]
    pub reorder: bool,
    /// False takes the link down until it is set true again.
    #[serde(default = "yes")]
    pub up: bool,
    /// Scheduled outages in model time.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub outages: Vec<Outage>,
}

fn default_queue_bytes() -> usize {
    1 << 20
}

fn yes() -> bool {
    true
}

#[derive(Debug, Error, PartialEq)]
pub enum LinkConfigError {
    #[error("{field} must be a finite number >= 0, got {value}")]
    Negative { field: &'static str, value: f64 },
    #[error("{field} is a probability and must be within [0, 1], got {value}")]
    Probability { field: &'static str, value: f64 },
    #[error("unknown link profile `{0}` (known: direct, leo, geo, acoustic)")]
    UnknownProfile(String),
}

impl DirectionConfig {
    /// A perfect link: no delay, no rate limit, no loss.
    pub fn direct() -> Self {
        Self {
            delay_ms: 0.0,
            jitter_ms: 0.0,
            bandwidth_bps: 0.0,
            loss: 0.0,
            gilbert_elliott: None,
            queue_bytes: default_queue_bytes(),
            queue_messages: 0,
            reorder: false,
            up: true,
            outages: Vec::new(),
        }
    }

    /// Checks every number; the model never sees a NaN, a negative delay or a probability > 1.
    pub fn validate(&self) -> Result<(), LinkConfigError> {
        for (field, value) in [
            ("delay_ms", self.delay_ms),
            ("jitter_ms", self.jitter_ms),
            ("bandwidth_bps", self.bandwidth_bps),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(LinkConfigError::Negative { field, value });
            }
        }
        let mut probabilities = vec![("loss", self.loss)];
        if let Some(ge) = &self.gilbert_elliott {
            probabilities.extend([
                ("gilbert_elliott.p_good_to_bad", ge.p_good_to_bad),
                ("gilbert_elliott.p_bad_to_good", ge.p_bad_to_good),
                ("gilbert_elliott.loss_good", ge.loss_good),
                ("gilbert_elliott.loss_bad", ge.loss_bad),
            ]);
        }
        for (field, value) in probabilities {
            if !(value.is_finite() && (0.0..=1.0).contains(&value)) {
                return Err(LinkConfigError::Probability { field, value });
            }
        }
        for o in &self.outages {
            for (field, value) in [
                ("outages.start_s", o.start_s),
                ("outages.duration_s", o.duration_s),
            ] {
                if !(value.is_finite() && value >= 0.0) {
                    return Err(LinkConfigError::Negative { field, value });
                }
            }
        }
        Ok(())
    }

    /// Serialisation time of `bytes` on this link, seconds.
    pub fn serialisation_s(&self, bytes: usize) -> f64 {
        if self.bandwidth_bps > 0.0 {
            bytes as f64 * 8.0 / self.bandwidth_bps
        } else {
            0.0
        }
    }

    /// The configured long-run random loss rate.
    pub fn mean_loss(&self) -> f64 {
        self.gilbert_elliott.map_or(self.loss, |ge| ge.mean_loss())
    }
}

/// Named presets (`PUT /api/v1/link {"profile": ...}`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Profile {
    /// No delay, no limit: for debugging and as a baseline.
    Direct,
    /// Low Earth orbit: ~25 ms one way (40-60 ms RTT), a few Mbit/s.
    Leo,
    /// Geostationary satellite (the default): 260 ms +- 10 ms one way, 512 kbit/s up, 2 Mbit/s down.
    #[default]
    Geo,
    /// Acoustic modem at ~1.5 km: 1 s one way, 9.6 kbit/s each way, 1 % loss.
    Acoustic,
}

impl Profile {
    pub fn name(self) -> &'static str {
        match self {
            Profile::Direct => "direct",
            Profile::Leo => "leo",
            Profile::Geo => "geo",
            Profile::Acoustic => "acoustic",
        }
    }

    pub fn parse(name: &str) -> Result<Self, LinkConfigError> {
        match name {
            "direct" => Ok(Profile::Direct),
            "leo" => Ok(Profile::Leo),
            "geo" => Ok(Profile::Geo),
            "acoustic" => Ok(Profile::Acoustic),
            other => Err(LinkConfigError::UnknownProfile(other.to_string())),
        }
    }

    /// The preset: (uplink, downlink).
    pub fn config(self) -> LinkConfig {
        let dir = |delay_ms, jitter_ms, bandwidth_bps, loss, queue_bytes| DirectionConfig {
            delay_ms,
            jitter_ms,
            bandwidth_bps,
            loss,
            queue_bytes,
            ..DirectionConfig::direct()
        };
        let (uplink, downlink) = match self {
            Profile::Direct => (DirectionConfig::direct(), DirectionConfig::direct()),
            // Queues hold about one second of traffic at the link rate (a typical modem buffer).
            Profile::Leo => (
                dir(25.0, 5.0, 5e6, 0.0, 625_000),
                dir(25.0, 5.0, 20e6, 0.0, 2_500_000),
            ),
            // 250-270 ms one way: inside the 240-280 ms of geostationary hops (~600 ms RTT with
            // ground processing). The uplink queue must hold a whole skill upload.
            Profile::Geo => (
                dir(260.0, 10.0, 512e3, 0.0, 256_000),
                dir(260.0, 10.0, 2e6, 0.0, 250_000),
            ),
            // 0.67 s/km one way at ~1.5 km range; 9.6 kbit/s; a few seconds of buffer.
            Profile::Acoustic => (
                dir(1000.0, 50.0, 9600.0, 0.01, 65_536),
                dir(1000.0, 50.0, 9600.0, 0.01, 8_192),
            ),
        };
        LinkConfig {
            uplink,
            downlink,
            profile: Some(self.name().to_string()),
        }
    }
}

/// Both directions. Uplink = ground to vehicle (commands), downlink = vehicle to ground.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LinkConfig {
    pub uplink: DirectionConfig,
    pub downlink: DirectionConfig,
    /// The preset this came from, if it was not edited since.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub profile: Option<String>,
}

impl Default for LinkConfig {
    fn default() -> Self {
        Profile::default().config()
    }
}

impl LinkConfig {
    pub fn validate(&self) -> Result<(), LinkConfigError> {
        self.uplink.validate()?;
        self.downlink.validate()
    }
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

/// A distribution of delays with a fixed relative resolution: log-spaced buckets 5 % wide from
/// 1 microsecond up, so the same histogram serves a loopback link and an acoustic one.
#[derive(Debug, Clone, PartialEq)]
pub struct DelayHistogram {
    counts: Vec<u64>,
    count: u64,
    sum_s: f64,
    max_s: f64,
}

const HIST_MIN_S: f64 = 1e-6;
const HIST_RATIO: f64 = 1.05;
/// 1 us * 1.05^400 ~ 3e2 s: anything slower lands in the last bucket.
const HIST_BUCKETS: usize = 400;

impl Default for DelayHistogram {
    fn default() -> Self {
        Self {
            counts: vec![0; HIST_BUCKETS],
            count: 0,
            sum_s: 0.0,
            max_s: 0.0,
        }
    }
}

/// A summary of a delay distribution in milliseconds.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct DelaySummary {
    pub p50: f64,
    pub p90: f64,
    pub p99: f64,
    pub max: f64,
    pub mean: f64,
}

/// One histogram bucket in milliseconds: `count` delays were below `upper_ms` (and at or above the
/// previous bucket's bound).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HistogramBucket {
    pub upper_ms: f64,
    pub count: u64,
}

impl DelayHistogram {
    fn bucket_of(delay_s: f64) -> usize {
        if delay_s <= HIST_MIN_S {
            return 0;
        }
        let i = ((delay_s / HIST_MIN_S).ln() / HIST_RATIO.ln()).ceil() as usize;
        i.min(HIST_BUCKETS - 1)
    }

    fn upper_s(i: usize) -> f64 {
        HIST_MIN_S * HIST_RATIO.powi(i as i32)
    }

    pub fn record(&mut self, delay_s: f64) {
        let d = delay_s.max(0.0);
        self.counts[Self::bucket_of(d)] += 1;
        self.count += 1;
        self.sum_s += d;
        self.max_s = self.max_s.max(d);
    }

    pub fn count(&self) -> u64 {
        self.count
    }

    /// The `q`-quantile (0..=1) in seconds: the upper bound of the bucket holding it, capped by the
    /// exact maximum (so it overestimates by at most one bucket, 5 %).
    pub fn quantile_s(&self, q: f64) -> f64 {
        if self.count == 0 {
            return 0.0;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (i, c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= rank {
                return Self::upper_s(i).min(self.max_s);
            }
        }
        self.max_s
    }

    pub fn summary_ms(&self) -> DelaySummary {
        let mean = if self.count == 0 {
            0.0
        } else {
            self.sum_s / self.count as f64
        };
        DelaySummary {
            p50: self.quantile_s(0.5) * 1e3,
            p90: self.quantile_s(0.9) * 1e3,
            p99: self.quantile_s(0.99) * 1e3,
            max: self.max_s * 1e3,
            mean: mean * 1e3,
        }
    }

    /// The non-empty buckets, in milliseconds.
    pub fn buckets_ms(&self) -> Vec<HistogramBucket> {
        self.counts
            .iter()
            .enumerate()
            .filter(|(_, c)| **c > 0)
            .map(|(i, c)| HistogramBucket {
                upper_ms: Self::upper_s(i) * 1e3,
                count: *c,
            })
            .collect()
    }
}

/// Drops per cause.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Drops {
    pub queue_full: u64,
    pub preempted: u64,
    pub loss: u64,
    pub outage: u64,
}

impl Drops {
    pub fn total(&self) -> u64 {
        self.queue_full + self.preempted + self.loss + self.outage
    }

    fn add(&mut self, cause: DropCause) {
        match cause {
            DropCause::QueueFull => self.queue_full += 1,
            DropCause::Preempted => self.preempted += 1,
            DropCause::Loss => self.loss += 1,
            DropCause::Outage => self.outage += 1,
        }
    }
}

/// Counters of one traffic class.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct ClassCounters {
    pub offered: u64,
    pub delivered: u64,
    pub delivered_bytes: u64,
    pub dropped: Drops,
}

/// Measurements of one direction (`GET /api/v1/link/stats`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DirectionStats {
    /// Bytes delivered.
    pub bytes: u64,
    /// Messages delivered.
    pub messages: u64,
    /// Messages dropped, all causes.
    pub dropped: u64,
    pub drops: Drops,
    pub offered_messages: u64,
    pub offered_bytes: u64,
    /// Messages waiting for the transmitter now.
    pub queue_depth: usize,
    pub queue_bytes: usize,
    /// Messages transmitted and still propagating.
    pub in_flight: usize,
    /// Delay each delivered message saw, offer to arrival (queueing + serialisation + propagation).
    pub delay_ms: DelaySummary,
    pub histogram_ms: Vec<HistogramBucket>,
    /// Bits per second put on the wire over the last second.
    pub bandwidth_in_use_bps: f64,
    pub by_class: Vec<(TrafficClass, ClassCounters)>,
}

#[derive(Debug, Clone, Copy)]
struct Queued {
    meta: MsgMeta,
    offered_at: f64,
}

/// A message on its way, ordered by arrival time then by transmission order.
#[derive(Debug, Clone, Copy)]
struct InFlight {
    arrive_at: f64,
    order: u64,
    item: Queued,
    lost: Option<DropCause>,
}

impl PartialEq for InFlight {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}
impl Eq for InFlight {}
impl PartialOrd for InFlight {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for InFlight {
    fn cmp(&self, other: &Self) -> Ordering {
        self.arrive_at
            .total_cmp(&other.arrive_at)
            .then(self.order.cmp(&other.order))
    }
}

/// One direction of the link. See the module documentation for the model.
#[derive(Debug, Clone)]
pub struct LinkDirection {
    config: DirectionConfig,
    rng: ChaCha8Rng,
    queues: [VecDeque<Queued>; 4],
    class_bytes: [usize; 4],
    queue_bytes: usize,
    queue_len: usize,
    /// The transmitter is busy until this time.
    tx_free_at: f64,
    /// Arrival time of the last message sent (FIFO links never deliver before it).
    last_arrival: f64,
    in_flight: BinaryHeap<Reverse<InFlight>>,
    lost: VecDeque<Lost>,
    order: u64,
    now: f64,
    ge_bad: bool,
    // Measurements.
    offered_messages: u64,
    offered_bytes: u64,
    delivered_messages: u64,
    delivered_bytes: u64,
    drops: Drops,
    classes: [ClassCounters; 4],
    delays: DelayHistogram,
    /// (transmission end, bytes) over the last second, for the rate in use.
    recent_tx: VecDeque<(f64, usize)>,
}

impl LinkDirection {
    pub fn new(config: DirectionConfig, seed: u64) -> Self {
        Self {
            config,
            rng: ChaCha8Rng::seed_from_u64(seed),
            queues: Default::default(),
            class_bytes: [0; 4],
            queue_bytes: 0,
            queue_len: 0,
            tx_free_at: f64::NEG_INFINITY,
            last_arrival: f64::NEG_INFINITY,
            in_flight: BinaryHeap::new(),
            lost: VecDeque::new(),
            order: 0,
            now: f64::NEG_INFINITY,
            ge_bad: false,
            offered_messages: 0,
            offered_bytes: 0,
            delivered_messages: 0,
            delivered_bytes: 0,
            drops: Drops::default(),
            classes: Default::default(),
            delays: DelayHistogram::default(),
            recent_tx: VecDeque::new(),
        }
    }

    pub fn config(&self) -> &DirectionConfig {
        &self.config
    }

    /// Replaces the configuration from `now` on. Messages already propagating keep their arrival
    /// times (they are in the air); queued messages are sent under the new rate, and a smaller queue
    /// evicts its lowest classes first. Returns the ids evicted.
    pub fn set_config(&mut self, now: f64, config: DirectionConfig) -> Vec<u64> {
        self.advance(now);
        self.config = config;
        let mut evicted = Vec::new();
        while self.over_capacity(0, 0) {
            match self.evict_lowest(TrafficClass::Control, true) {
                Some(id) => evicted.push(id),
                None => break,
            }
        }
        // A faster link frees the transmitter sooner only for the next message; the current one
        // keeps the time it was given.
        self.advance(now);
        evicted
    }

    /// Offers a message at time `now`.
    pub fn offer(&mut self, now: f64, meta: MsgMeta) -> Offer {
        self.advance(now);
        self.offered_messages += 1;
        self.offered_bytes += meta.bytes as u64;
        self.classes[meta.class.index()].offered += 1;
        // Room can only be made at the expense of strictly lower classes: check that it would be
        // enough before evicting anything.
        let (lower_bytes, lower_msgs) = TrafficClass::ALL.iter().filter(|c| **c > meta.class).fold(
            (0usize, 0usize),
            |(b, n), c| {
                (
                    b + self.class_bytes[c.index()],
                    n + self.queues[c.index()].len(),
                )
            },
        );
        let fits_bytes = self.config.queue_bytes == 0
            || self.queue_bytes - lower_bytes + meta.bytes <= self.config.queue_bytes;
        let fits_msgs = self.config.queue_messages == 0
            || self.queue_len - lower_msgs < self.config.queue_messages;
        if !(fits_bytes && fits_msgs) {
            self.record_drop(meta.class, DropCause::QueueFull);
            return Offer::Dropped(DropCause::QueueFull);
        }
        let mut evicted = Vec::new();
        while self.over_capacity(meta.bytes, 1) {
            match self.evict_lowest(meta.class, false) {
                Some(id) => evicted.push(id),
                None => break,
            }
        }
        self.queues[meta.class.index()].push_back(Queued {
            meta,
            offered_at: self.now,
        });
        self.class_bytes[meta.class.index()] += meta.bytes;
        self.queue_bytes += meta.bytes;
        self.queue_len += 1;
        self.advance(self.now);
        Offer::Accepted { evicted }
    }

    /// The next delivered message whose arrival time is at or before `now`, in arrival order.
    pub fn poll(&mut self, now: f64) -> Option<Delivered> {
        self.advance(now);
        while let Some(Reverse(top)) = self.in_flight.peek() {
            if top.arrive_at > self.now {
                return None;
            }
            let Reverse(f) = self.in_flight.pop()?;
            if let Some(cause) = f.lost {
                self.record_drop(f.item.meta.class, cause);
                self.lost.push_back(Lost {
                    meta: f.item.meta,
                    cause,
                });
                continue;
            }
            let delay = f.arrive_at - f.item.offered_at;
            self.delivered_messages += 1;
            self.delivered_bytes += f.item.meta.bytes as u64;
            let c = &mut self.classes[f.item.meta.class.index()];
            c.delivered += 1;
            c.delivered_bytes += f.item.meta.bytes as u64;
            self.delays.record(delay);
            return Some(Delivered {
                meta: f.item.meta,
                offered_at: f.item.offered_at,
                deliver_at: f.arrive_at,
            });
        }
        None
    }

    /// Brings the model to `now` without delivering anything (starts the transmissions due), so
    /// that queue depth and the rate in use are current when read.
    pub fn advance_to(&mut self, now: f64) {
        self.advance(now);
    }

    /// Messages lost on the link since the last call (payloads to forget).
    pub fn take_lost(&mut self) -> Vec<Lost> {
        self.lost.drain(..).collect()
    }

    /// When something next happens: an arrival, a loss, or the transmitter taking the next queued
    /// message. `None` when the link is idle.
    pub fn next_event_time(&self) -> Option<f64> {
        let arrival = self.in_flight.peek().map(|Reverse(f)| f.arrive_at);
        let tx = (self.queue_len > 0).then_some(self.tx_free_at);
        match (arrival, tx) {
            (Some(a), Some(t)) => Some(a.min(t)),
            (a, t) => a.or(t),
        }
    }

    pub fn stats(&self) -> DirectionStats {
        let window_start = self.now - 1.0;
        let recent: usize = self
            .recent_tx
            .iter()
            .filter(|(t, _)| *t > window_start && *t <= self.now)
            .map(|(_, b)| *b)
            .sum();
        DirectionStats {
            bytes: self.delivered_bytes,
            messages: self.delivered_messages,
            dropped: self.drops.total(),
            drops: self.drops,
            offered_messages: self.offered_messages,
            offered_bytes: self.offered_bytes,
            queue_depth: self.queue_len,
            queue_bytes: self.queue_bytes,
            in_flight: self.in_flight.len(),
            delay_ms: self.delays.summary_ms(),
            histogram_ms: self.delays.buckets_ms(),
            bandwidth_in_use_bps: recent as f64 * 8.0,
            by_class: TrafficClass::ALL
                .iter()
                .map(|c| (*c, self.classes[c.index()]))
                .collect(),
        }
    }

    /// The delay distribution itself (for experiments that want more than the summary).
    pub fn delays(&self) -> &DelayHistogram {
        &self.delays
    }

    fn over_capacity(&self, extra_bytes: usize, extra_msgs: usize) -> bool {
        let bytes_full =
            self.config.queue_bytes > 0 && self.queue_bytes + extra_bytes > self.config.queue_bytes;
        let msgs_full = self.config.queue_messages > 0
            && self.queue_len + extra_msgs > self.config.queue_messages;
        bytes_full || msgs_full
    }

    /// Evicts the newest message of the lowest non-empty class strictly below `above` (or at or
    /// below it when `inclusive`).
    fn evict_lowest(&mut self, above: TrafficClass, inclusive: bool) -> Option<u64> {
        for class in TrafficClass::ALL.iter().rev() {
            if *class < above || (*class == above && !inclusive) {
                break;
            }
            if let Some(q) = self.queues[class.index()].pop_back() {
                self.class_bytes[class.index()] -= q.meta.bytes;
                self.queue_bytes -= q.meta.bytes;
                self.queue_len -= 1;
                self.record_drop(q.meta.class, DropCause::Preempted);
                return Some(q.meta.id);
            }
        }
        None
    }

    fn record_drop(&mut self, class: TrafficClass, cause: DropCause) {
        self.drops.add(cause);
        self.classes[class.index()].dropped.add(cause);
    }

    fn link_down_at(&self, t: f64) -> Option<f64> {
        if !self.config.up {
            return Some(f64::INFINITY);
        }
        self.config
            .outages
            .iter()
            .find(|o| o.contains(t))
            .map(|o| o.end())
    }

    fn lose_at_random(&mut self) -> bool {
        match self.config.gilbert_elliott {
            Some(ge) => {
                // Step the chain, then draw the loss of this message in the new state.
                let flip = if self.ge_bad {
                    ge.p_bad_to_good
                } else {
                    ge.p_good_to_bad
                };
                if self.rng.random::<f64>() < flip {
                    self.ge_bad = !self.ge_bad;
                }
                let p = if self.ge_bad {
                    ge.loss_bad
                } else {
                    ge.loss_good
                };
                self.rng.random::<f64>() < p
            }
            None => self.config.loss > 0.0 && self.rng.random::<f64>() < self.config.loss,
        }
    }

    /// Starts every transmission that begins at or before `now`. Invariant afterwards: the queue
    /// is empty or the transmitter is busy past `now`, so a message offered at `now` competes
    /// only with messages that were really waiting at that time.
    fn advance(&mut self, now: f64) {
        if now > self.now {
            self.now = now;
        }
        while self.queue_len > 0 && self.tx_free_at <= self.now {
            let Some(class) = TrafficClass::ALL
                .iter()
                .find(|c| !self.queues[c.index()].is_empty())
            else {
                break;
            };
            let Some(item) = self.queues[class.index()].pop_front() else {
                break;
            };
            self.class_bytes[class.index()] -= item.meta.bytes;
            self.queue_bytes -= item.meta.bytes;
            self.queue_len -= 1;
            let start = self.tx_free_at.max(item.offered_at);
            let tx_end = start + self.config.serialisation_s(item.meta.bytes);
            self.tx_free_at = tx_end;
            self.recent_tx.push_back((tx_end, item.meta.bytes));
            while self
                .recent_tx
                .front()
                .is_some_and(|(t, _)| *t < self.now - 1.0)
            {
                self.recent_tx.pop_front();
            }
            let jitter = if self.config.jitter_ms > 0.0 {
                self.rng
                    .random_range(-self.config.jitter_ms..=self.config.jitter_ms)
                    * 1e-3
            } else {
                0.0
            };
            let propagation = (self.config.delay_ms * 1e-3 + jitter).max(0.0);
            let mut arrive_at = tx_end + propagation;
            let mut lost = None;
            if let Some(up_again) = self.link_down_at(tx_end) {
                if item.meta.reliable && up_again.is_finite() {
                    // A reliable transport resends it once the link is back.
                    arrive_at =
                        up_again + self.config.serialisation_s(item.meta.bytes) + propagation;
                } else {
                    lost = Some(DropCause::Outage);
                }
            } else if !item.meta.reliable && self.lose_at_random() {
                lost = Some(DropCause::Loss);
            }
            if !self.config.reorder {
                arrive_at = arrive_at.max(self.last_arrival);
            }
            if lost.is_none() {
                self.last_arrival = self.last_arrival.max(arrive_at);
            }
            self.order += 1;
            self.in_flight.push(Reverse(InFlight {
                arrive_at,
                order: self.order,
                item,
                lost,
            }));
        }
    }
}

/// Both directions of the link, each with its own RNG stream.
#[derive(Debug, Clone)]
pub struct Link {
    pub uplink: LinkDirection,
    pub downlink: LinkDirection,
    profile: Option<String>,
}

/// Measurements of both directions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LinkStats {
    pub uplink: DirectionStats,
    pub downlink: DirectionStats,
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

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(delay_ms: f64, bandwidth_bps: f64) -> DirectionConfig {
        DirectionConfig {
            delay_ms,
            bandwidth_bps,
            ..DirectionConfig::direct()
        }
    }

    fn drain(link: &mut LinkDirection, until: f64) -> Vec<Delivered> {
        let mut out = Vec::new();
        while let Some(t) = link.next_event_time() {
            if t > until {
                break;
            }
            while let Some(d) = link.poll(t) {
                out.push(d);
            }
        }
        out
    }

    #[test]
    fn delay_and_serialisation_add_up_exactly() {
        // 1000 bytes at 80 kbit/s = 0.1 s on the wire, then 0.25 s of propagation.
        let mut link = LinkDirection::new(cfg(250.0, 80_000.0), 1);
        assert!(link
            .offer(1.0, MsgMeta::new(7, 1000, TrafficClass::Command))
            .is_accepted());
        assert_eq!(link.next_event_time(), Some(1.35));
        assert!(link.poll(1.349).is_none());
        let d = link.poll(1.35).expect("delivered at 1.35 s");
        assert_eq!(d.meta.id, 7);
        assert!((d.deliver_at - 1.35).abs() < 1e-12);
        assert!(link.poll(10.0).is_none());
        assert_eq!(link.stats().messages, 1);
        assert_eq!(link.stats().bytes, 1000);
    }

    #[test]
    fn backlog_queues_behind_the_busy_transmitter() {
        // Ten 1000-byte messages at once on 80 kbit/s: the k-th arrives at (k+1)*0.1 s + delay.
        let mut link = LinkDirection::new(cfg(100.0, 80_000.0), 1);
        for i in 0..10 {
            assert!(link
                .offer(0.0, MsgMeta::new(i, 1000, TrafficClass::Telemetry))
                .is_accepted());
        }
        assert_eq!(
            link.stats().queue_depth,
            9,
            "one message is on the wire, nine wait"
        );
        let out = drain(&mut link, 100.0);
        assert_eq!(out.len(), 10);
        for (k, d) in out.iter().enumerate() {
            assert_eq!(d.meta.id, k as u64);
            let expected = (k as f64 + 1.0) * 0.1 + 0.1;
            assert!(
                (d.deliver_at - expected).abs() < 1e-9,
                "{k}: {} vs {expected}",
                d.deliver_at
            );
        }
        // Delays are 0.2 .. 1.1 s; the histogram's median must sit near 0.6 s (5 % buckets).
        let s = link.stats().delay_ms;
        assert!((s.max - 1100.0).abs() < 1e-6);
        assert!((s.mean - 650.0).abs() < 1e-6);
        assert!(s.p50 >= 600.0 && s.p50 <= 600.0 * 1.05 + 1e-9, "{}", s.p50);
    }

    #[test]
    fn commands_overtake_queued_telemetry_but_not_the_message_on_the_wire() {
        let mut link = LinkDirection::new(cfg(0.0, 8_000.0), 1); // 1 byte per ms
        for i in 0..5 {
            link.offer(0.0, MsgMeta::new(i, 100, TrafficClass::Video));
        }
        link.offer(0.01, MsgMeta::new(99, 10, TrafficClass::Command));
        let out = drain(&mut link, 10.0);
        let ids: Vec<u64> = out.iter().map(|d| d.meta.id).collect();
        assert_eq!(ids, vec![0, 99, 1, 2, 3, 4]);
        assert!((out[1].deliver_at - 0.11).abs() < 1e-9);
    }

    #[test]
    fn a_full_queue_evicts_video_first_then_drops_what_cannot_fit() {
        let mut c = cfg(0.0, 8_000.0);
        c.queue_bytes = 300;
        let mut link = LinkDirection::new(c, 1);
        link.offer(0.0, MsgMeta::new(0, 100, TrafficClass::Video)); // on the wire at once
        for i in 1..=3 {
            assert!(link
                .offer(0.0, MsgMeta::new(i, 100, TrafficClass::Video))
                .is_accepted());
        }
        // Queue holds 300 bytes of video; telemetry evicts the newest video.
        assert_eq!(
            link.offer(0.0, MsgMeta::new(10, 100, TrafficClass::Telemetry)),
            Offer::Accepted { evicted: vec![3] }
        );
        assert_eq!(
            link.offer(0.0, MsgMeta::new(11, 200, TrafficClass::Command)),
            Offer::Accepted {
                evicted: vec![2, 1]
            }
        );
        // Only telemetry and a command are queued; more video has nothing lower to evict.
        assert_eq!(
            link.offer(0.0, MsgMeta::new(4, 10, TrafficClass::Video)),
            Offer::Dropped(DropCause::QueueFull)
        );
        let st = link.stats();
        assert_eq!(st.drops.preempted, 3);
        assert_eq!(st.drops.queue_full, 1);
        let ids: Vec<u64> = drain(&mut link, 10.0).iter().map(|d| d.meta.id).collect();
        assert_eq!(ids, vec![0, 11, 10]);
    }

    #[test]
    fn message_limit_bounds_the_queue_too() {
        let mut c = cfg(0.0, 8_000.0);
        c.queue_bytes = 0;
        c.queue_messages = 2;
        let mut link = LinkDirection::new(c, 1);
        let accepted = (0..5)
            .filter(|i| {
                link.offer(0.0, MsgMeta::new(*i, 10, TrafficClass::Telemetry))
                    .is_accepted()
            })
            .count();
        assert_eq!(accepted, 3, "one on the wire plus two queued");
    }

    #[test]
    fn jitter_stays_in_its_band_and_does_not_reorder_unless_asked() {
        let mut c = cfg(100.0, 0.0);
        c.jitter_ms = 20.0;
        let mut link = LinkDirection::new(c.clone(), 3);
        for i in 0..2000 {
            link.offer(
                i as f64 * 0.001,
                MsgMeta::new(i, 10, TrafficClass::Telemetry),
            );
        }
        let out = drain(&mut link, 100.0);
        assert_eq!(out.len(), 2000);
        let mut last = 0.0;
        for d in &out {
            assert!(d.deliver_at >= last, "FIFO link reordered");
            last = d.deliver_at;
            let delay = d.deliver_at - d.offered_at;
            // FIFO only ever stretches a delay, never below delay - jitter.
            assert!(delay >= 0.08 - 1e-12, "{delay}");
        }
        // With reordering the delays are exactly the uniform band, and some arrive out of order.
        c.reorder = true;
        let mut link = LinkDirection::new(c, 3);
        for i in 0..2000 {
            link.offer(
                i as f64 * 0.001,
                MsgMeta::new(i, 10, TrafficClass::Telemetry),
            );
        }
        let out = drain(&mut link, 100.0);
        let mut inversions = 0;
        let mut sum = 0.0;
        for w in out.windows(2) {
            if w[1].meta.id < w[0].meta.id {
                inversions += 1;
            }
        }
        for d in &out {
            let delay = d.deliver_at - d.offered_at;
            assert!((0.08 - 1e-12..=0.12 + 1e-12).contains(&delay), "{delay}");
            sum += delay;
        }
        assert!(inversions > 100, "{inversions}");
        // Mean of U(80, 120) ms over 2000 draws: sd of the mean = 40/sqrt(12)/sqrt(2000) ~ 0.26 ms.
        assert!((sum / 2000.0 - 0.1).abs() < 0.0013, "{}", sum / 2000.0);
    }

    #[test]
    fn bernoulli_loss_matches_its_rate() {
        let mut c = cfg(10.0, 0.0);
        c.loss = 0.2;
        let mut link = LinkDirection::new(c, 42);
        let n = 20_000;
        for i in 0..n {
            link.offer(
                i as f64 * 1e-4,
                MsgMeta::new(i, 10, TrafficClass::Telemetry),
            );
        }
        let delivered = drain(&mut link, 100.0).len() as f64;
        let lost = n as f64 - delivered;
        let sd = (n as f64 * 0.2 * 0.8).sqrt();
        assert!((lost - 0.2 * n as f64).abs() < 4.0 * sd, "lost {lost}");
        assert_eq!(link.stats().drops.loss, lost as u64);
        assert_eq!(link.take_lost().len(), lost as usize);
    }

    #[test]
    fn gilbert_elliott_has_its_stationary_rate_and_bursts() {
        // pi_bad = 0.02 / (0.02 + 0.25) = 0.074; loss only in the bad state; mean burst 4 messages.
        let ge = GilbertElliott {
            p_good_to_bad: 0.02,
            p_bad_to_good: 0.25,
            loss_good: 0.0,
            loss_bad: 1.0,
        };
        let mut c = cfg(0.0, 0.0);
        c.gilbert_elliott = Some(ge);
        let mut link = LinkDirection::new(c, 9);
        let n = 200_000u64;
        for i in 0..n {
            link.offer(
                i as f64 * 1e-5,
                MsgMeta::new(i, 10, TrafficClass::Telemetry),
            );
        }
        let got: Vec<u64> = drain(&mut link, 100.0).iter().map(|d| d.meta.id).collect();
        let rate = 1.0 - got.len() as f64 / n as f64;
        assert!(
            (rate - ge.mean_loss()).abs() < 0.01,
            "{rate} vs {}",
            ge.mean_loss()
        );
        // Mean length of a run of consecutive losses = 1 / p_bad_to_good = 4.
        let mut runs = 0u64;
        let mut lost_total = 0u64;
        let mut prev = None::<u64>;
        for id in got.iter().copied() {
            let gap = id - prev.map_or(0, |p| p + 1);
            if gap > 0 {
                runs += 1;
                lost_total += gap;
            }
            prev = Some(id);
        }
        let mean_burst = lost_total as f64 / runs as f64;
        assert!((mean_burst - 4.0).abs() < 0.3, "{mean_burst}");
    }

    #[test]
    fn outages_lose_unreliable_messages_and_delay_reliable_ones() {
        let mut c = cfg(100.0, 0.0);
        c.outages = vec![Outage {
            start_s: 1.0,
            duration_s: 2.0,
        }];
        let mut link = LinkDirection::new(c, 1);
        link.offer(0.5, MsgMeta::new(1, 10, TrafficClass::Telemetry));
        link.offer(1.5, MsgMeta::new(2, 10, TrafficClass::Telemetry));
        link.offer(1.6, MsgMeta::new(3, 10, TrafficClass::Control).reliable());
        link.offer(3.5, MsgMeta::new(4, 10, TrafficClass::Telemetry));
        let out = drain(&mut link, 100.0);
        let ids: Vec<u64> = out.iter().map(|d| d.meta.id).collect();
        assert_eq!(ids, vec![1, 3, 4]);
        assert!(
            (out[1].deliver_at - 3.1).abs() < 1e-9,
            "{}",
            out[1].deliver_at
        );
        assert_eq!(link.stats().drops.outage, 1);
        // A link set down loses everything until it is up again.
        let mut down = cfg(0.0, 0.0);
        down.up = false;
        link.set_config(10.0, down);
        link.offer(10.0, MsgMeta::new(5, 10, TrafficClass::Command));
        assert!(drain(&mut link, 100.0).is_empty());
        link.set_config(11.0, cfg(0.0, 0.0));
        link.offer(11.0, MsgMeta::new(6, 10, TrafficClass::Command));
        assert_eq!(drain(&mut link, 100.0)[0].meta.id, 6);
    }

    #[test]
    fn reconfiguring_changes_the_rate_of_what_is_still_queued() {
        let mut link = LinkDirection::new(cfg(0.0, 8_000.0), 1);
        for i in 0..3 {
            link.offer(0.0, MsgMeta::new(i, 1000, TrafficClass::Telemetry));
        }
        // At t = 0.5 message 0 is on the wire until 1.0; then the link becomes 10x faster.
        link.set_config(0.5, cfg(0.0, 80_000.0));
        let out = drain(&mut link, 100.0);
        let t: Vec<f64> = out.iter().map(|d| d.deliver_at).collect();
        assert!(
            (t[0] - 1.0).abs() < 1e-9 && (t[1] - 1.1).abs() < 1e-9 && (t[2] - 1.2).abs() < 1e-9,
            "{t:?}"
        );
    }

    #[test]
    fn sustained_throughput_equals_the_bandwidth() {
        let mut c = cfg(5.0, 100_000.0);
        c.queue_bytes = 10_000;
        let mut link = LinkDirection::new(c, 1);
        // Offer twice the capacity for 10 s in 200-byte messages; the queue caps the backlog.
        let mut id = 0;
        let mut t = 0.0;
        let mut delivered = Vec::new();
        while t < 10.0 {
            link.offer(t, MsgMeta::new(id, 200, TrafficClass::Telemetry));
            id += 1;
            t += 200.0 * 8.0 / 200_000.0;
            while let Some(d) = link.poll(t) {
                delivered.push(d);
            }
        }
        let bytes: usize = delivered
            .iter()
            .filter(|d| d.deliver_at > 2.0 && d.deliver_at <= 9.0)
            .map(|d| d.meta.bytes)
            .sum();
        let rate = bytes as f64 * 8.0 / 7.0;
        assert!((rate - 100_000.0).abs() / 100_000.0 < 0.01, "{rate}");
        assert!(link.stats().drops.queue_full > 0);
        assert!((link.stats().bandwidth_in_use_bps - 100_000.0).abs() < 2_000.0);
    }

    #[test]
    fn bad_configuration_is_named() {
        let mut c = DirectionConfig::direct();
        c.loss = 1.5;
        assert_eq!(
            c.validate(),
            Err(LinkConfigError::Probability {
                field: "loss",
                value: 1.5
            })
        );
        c.loss = 0.0;
        c.delay_ms = f64::NAN;
        assert!(c.validate().unwrap_err().to_string().contains("delay_ms"));
        assert!(Profile::parse("moon").is_err());
        for p in [
            Profile::Direct,
            Profile::Leo,
            Profile::Geo,
            Profile::Acoustic,
        ] {
            p.config().validate().unwrap();
            assert_eq!(Profile::parse(p.name()).unwrap(), p);
        }
        let geo = LinkConfig::default();
        assert!((250.0..=280.0).contains(&(geo.uplink.delay_ms + geo.uplink.jitter_ms)));
        // The contract's minimal JSON parses.
        let l: DirectionConfig = serde_json::from_str(
            r#"{"delay_ms": 300, "jitter_ms": 5, "bandwidth_bps": 9600, "loss": 0.01}"#,
        )
        .unwrap();
        assert_eq!(l.bandwidth_bps, 9600.0);
        let v = serde_json::to_value(&l).unwrap();
        for k in ["delay_ms", "jitter_ms", "bandwidth_bps", "loss"] {
            assert!(v.get(k).is_some(), "{k}");
        }
    }
}
