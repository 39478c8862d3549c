//! One direction of the link: the prioritised queue, the transmitter, propagation and loss.

use super::{
    ClassCounters, DelayHistogram, Delivered, DirectionConfig, DirectionStats, DropCause, Drops,
    Lost, MsgMeta, Offer, TrafficClass,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::cmp::{Ordering, Reverse};
use std::collections::{BinaryHeap, VecDeque};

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

    /// Whether a message of `bytes` on the wire is lost: it is lost when any of its packets is
    /// (`packet_bytes`; a message is one packet when that is 0).
    fn lose_at_random(&mut self, bytes: usize) -> bool {
        let packets = self.config.packets(bytes);
        match self.config.gilbert_elliott {
            // The chain steps once per packet; the message is lost if any packet is.
            Some(_) => (0..packets).fold(false, |lost, _| self.lose_packet() || lost),
            None => {
                let p = 1.0 - (1.0 - self.config.loss).powi(packets as i32);
                self.config.loss > 0.0 && self.rng.random::<f64>() < p
            }
        }
    }

    /// One packet through the Gilbert-Elliott chain.
    fn lose_packet(&mut self) -> bool {
        match self.config.gilbert_elliott {
            Some(ge) => {
                // Step the chain, then draw the loss of this packet in the new state.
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
            None => false,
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
            } else if !item.meta.reliable && self.lose_at_random(item.meta.bytes) {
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
