//! A link direction's configuration (`GET|PUT /api/v1/link`), its loss models and the named profiles.

use serde::{Deserialize, Serialize};
use thiserror::Error;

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
    pub(super) fn end(&self) -> f64 {
        self.start_s + self.duration_s
    }

    pub(super) fn contains(&self, t: f64) -> bool {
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
    /// Bernoulli loss probability per packet (ignored when `gilbert_elliott` is set).
    #[serde(default)]
    pub loss: f64,
    /// Packet size on the wire, bytes: a message of n bytes crosses as ceil(n / packet_bytes)
    /// packets and is lost when any of them is (an acoustic modem's frames). 0: every message is
    /// one packet, whatever its size.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub packet_bytes: usize,
    /// Burst loss model (stepped once per packet); replaces `loss` when present.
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

fn is_zero(n: &usize) -> bool {
    *n == 0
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
    #[error("{field} must be at most {max} (one hour; the slowest link to anywhere is Mars at conjunction, 22 min), got {value}")]
    TooLong {
        field: &'static str,
        value: f64,
        max: f64,
    },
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
            packet_bytes: 0,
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
        // Bounded so every time the model computes stays finite (a jitter band of +-1e308 ms has
        // no uniform distribution).
        for (field, value) in [("delay_ms", self.delay_ms), ("jitter_ms", self.jitter_ms)] {
            if value > MAX_DELAY_MS {
                return Err(LinkConfigError::TooLong {
                    field,
                    value,
                    max: MAX_DELAY_MS,
                });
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

    /// Packets a message of `bytes` on the wire crosses as (at least one).
    pub fn packets(&self, bytes: usize) -> usize {
        match self.packet_bytes {
            0 => 1,
            p => bytes.div_ceil(p).max(1),
        }
    }

    /// The configured long-run random loss rate, per packet.
    pub fn mean_loss(&self) -> f64 {
        self.gilbert_elliott.map_or(self.loss, |ge| ge.mean_loss())
    }
}

/// The longest one-way delay and jitter amplitude a link may be given, milliseconds (one hour).
pub const MAX_DELAY_MS: f64 = 3_600_000.0;

/// The acoustic profile's packet (modem frame) size, bytes.
pub const ACOUSTIC_PACKET_BYTES: usize = 256;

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
    /// Acoustic modem at ~1.5 km: 1 s one way, 9.6 kbit/s each way, frames of 256 bytes, 1 % of
    /// them lost (a message is lost with any of its frames).
    Acoustic,
}

impl Profile {
    pub const ALL: [Profile; 4] = [
        Profile::Direct,
        Profile::Leo,
        Profile::Geo,
        Profile::Acoustic,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Profile::Direct => "direct",
            Profile::Leo => "leo",
            Profile::Geo => "geo",
            Profile::Acoustic => "acoustic",
        }
    }

    pub fn parse(name: &str) -> Result<Self, LinkConfigError> {
        Self::ALL
            .into_iter()
            .find(|p| p.name() == name)
            .ok_or_else(|| LinkConfigError::UnknownProfile(name.to_string()))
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
            // Modems frame their data in packets of tens to a few hundred bytes, each lost on its
            // own: 256-byte frames.
            Profile::Acoustic => (
                DirectionConfig {
                    packet_bytes: ACOUSTIC_PACKET_BYTES,
                    ..dir(1000.0, 50.0, 9600.0, 0.01, 65_536)
                },
                DirectionConfig {
                    packet_bytes: ACOUSTIC_PACKET_BYTES,
                    ..dir(1000.0, 50.0, 9600.0, 0.01, 8_192)
                },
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
#[serde(deny_unknown_fields)]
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
