//! What a link direction measures (`GET /api/v1/link/stats`): delays, drops per cause, counters per class.

use super::{DropCause, TrafficClass};
use serde::{Deserialize, Serialize};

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

    pub(super) fn add(&mut self, cause: DropCause) {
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

/// Measurements of both directions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LinkStats {
    pub uplink: DirectionStats,
    pub downlink: DirectionStats,
}
