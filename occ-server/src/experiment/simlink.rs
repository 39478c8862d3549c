//! The link of one simulated run: the same `shared::wire::link` model the emulator runs over real zenoh,
//! here driven by the run's simulated clock, carrying the cores' [`Message`]s (key, payload,
//! attachment) exactly as the zenoh adapters publish them. Every byte a run sends crosses it and is
//! counted (payload and attachment).

use shared::wire::link::{Direction, Link, LinkConfig, MsgMeta, Offer, TrafficClass};
use shared::wire::protocol::Message;
use std::collections::HashMap;

/// Bytes and messages offered to one direction (what the sender paid for, delivered or not).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Sent {
    pub bytes: u64,
    pub messages: u64,
}

pub struct SimLink {
    link: Link,
    payloads: HashMap<u64, Message>,
    next_id: u64,
    pub uplink: Sent,
    pub downlink: Sent,
}

impl SimLink {
    pub fn new(config: LinkConfig, seed: u64) -> Self {
        Self {
            link: Link::new(config, seed),
            payloads: HashMap::new(),
            next_id: 0,
            uplink: Sent::default(),
            downlink: Sent::default(),
        }
    }

    /// Offers a message to one direction at `now`; false when the link dropped it at once.
    pub fn send(&mut self, now: f64, direction: Direction, message: Message) -> bool {
        let id = self.next_id;
        self.next_id += 1;
        let class = TrafficClass::for_key(&message.key);
        let bytes = message.len();
        let meta = MsgMeta::new(id, bytes, class);
        let sent = match direction {
            Direction::Uplink => &mut self.uplink,
            Direction::Downlink => &mut self.downlink,
        };
        sent.bytes += bytes as u64;
        sent.messages += 1;
        match self.link.direction(direction).offer(now, meta) {
            Offer::Accepted { evicted } => {
                for e in evicted {
                    self.payloads.remove(&e);
                }
                self.payloads.insert(id, message);
                true
            }
            Offer::Dropped(_) => false,
        }
    }

    /// Everything that has arrived at the far end of `direction` by `now`, in arrival order.
    pub fn receive(&mut self, now: f64, direction: Direction) -> Vec<Message> {
        let dir = self.link.direction(direction);
        let mut out = Vec::new();
        while let Some(d) = dir.poll(now) {
            if let Some(w) = self.payloads.remove(&d.meta.id) {
                out.push(w);
            }
        }
        for lost in dir.take_lost() {
            self.payloads.remove(&lost.meta.id);
        }
        out
    }

    pub fn link(&self) -> &Link {
        &self.link
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::wire::link::DirectionConfig;

    #[test]
    fn messages_arrive_after_serialisation_plus_delay_and_are_counted() {
        let dir = DirectionConfig {
            delay_ms: 500.0,
            bandwidth_bps: 8000.0,
            ..DirectionConfig::direct()
        };
        let mut link = SimLink::new(
            LinkConfig {
                uplink: dir.clone(),
                downlink: dir,
                profile: None,
            },
            1,
        );
        // 100 bytes (payload and attachment) at 8 kbit/s = 0.1 s serialisation, then 0.5 s propagation.
        let m = Message {
            key: "rov/rov-1/video".into(),
            payload: vec![1; 90],
            attachment: Some(vec![2; 10]),
        };
        assert!(link.send(0.0, Direction::Uplink, m.clone()));
        assert!(link.receive(0.59, Direction::Uplink).is_empty());
        let got = link.receive(0.61, Direction::Uplink);
        assert_eq!(got, vec![m]);
        assert_eq!(
            link.uplink,
            Sent {
                bytes: 100,
                messages: 1
            }
        );
        assert_eq!(link.downlink, Sent::default());
        assert!(link.receive(10.0, Direction::Downlink).is_empty());
    }
}
