//! What arrives from the vehicle network, judged and applied: status, replies, video and
//! liveliness. Part of [`GroundCore`]'s step; no I/O, time an argument.

use super::tracking::HEARD_AGAIN_AFTER_S;
use super::{GroundCore, UploadState};
use crate::ground::fleet::AlertLevel;
use crate::ground::trust::Belief;
use crate::ground::GroundEvent;
use serde_json::value::RawValue;
use shared::wire::keys::{self, KeyKind};
use shared::wire::protocol::{decode, Message, Reply, ReplyBody, Status, VideoFrameMeta};
use std::sync::Arc;

impl GroundCore {
    /// Judges a status or reply; false when it is to be dropped (counted, alerted).
    fn believe(&mut self, now: f64, vehicle: &str, m: &Message) -> Option<bool> {
        match self.trust.check(now, &self.config.keys, vehicle, m) {
            Belief::Believed => Some(true),
            Belief::Unverified => Some(false),
            Belief::Dropped { alert, .. } => {
                if let Some(text) = alert {
                    self.alert(Some(vehicle), AlertLevel::Warning, text);
                }
                None
            }
        }
    }

    pub(super) fn on_sample(&mut self, now: f64, m: Message) {
        let Some((vehicle, kind)) = keys::parse(&m.key) else {
            return;
        };
        let vehicle = vehicle.to_string();
        // Everything that crossed the downlink tells how long a reply may wait behind it.
        self.tracker
            .downlink_carried(m.wire_bytes(), matches!(kind, KeyKind::Reply));
        match kind {
            KeyKind::Status => {
                if let Some(verified) = self.believe(now, &vehicle, &m) {
                    self.on_status(now, &vehicle, &m.payload, verified);
                }
            }
            // Replies move command states, so only authentic ones count.
            KeyKind::Reply if self.believe(now, &vehicle, &m) != Some(true) => {}
            KeyKind::Reply => match decode::<Reply>(&m.payload) {
                Ok(reply) if reply.vehicle == vehicle => {
                    if let ReplyBody::Chunks {
                        held,
                        header_missing,
                    } = &reply.body
                    {
                        self.chunks_held(now, &reply.command_id, held);
                        if *header_missing {
                            // Not an acknowledgement: the header goes again on its timer.
                            return;
                        }
                    }
                    let update = self.tracker.on_reply(now, &reply);
                    self.apply_update(now, update);
                }
                Ok(_) => tracing::debug!(key = m.key, "reply names another vehicle than its key"),
                Err(e) => tracing::debug!(key = m.key, error = %e, "undecodable reply"),
            },
            KeyKind::Video => {
                let meta = m
                    .attachment
                    .as_deref()
                    .and_then(|a| serde_json::from_slice::<VideoFrameMeta>(a).ok());
                let format = meta
                    .as_ref()
                    .map_or_else(|| "png".to_string(), |m| m.format.clone());
                self.out.events.push(GroundEvent::Video {
                    vehicle,
                    format,
                    meta,
                    data: Arc::new(m.payload),
                    received_s: now,
                });
            }
            KeyKind::Ros2Pose => self.on_ros2_pose(now, &vehicle, &m.payload),
            _ => {}
        }
    }

    fn on_status(&mut self, now: f64, vehicle: &str, bytes: &[u8], verified: bool) {
        // The text as received is kept for the console and the recording (checked to be one JSON
        // value, not parsed into a tree); the status is read from it.
        let raw: Arc<RawValue> = match serde_json::from_slice::<Box<RawValue>>(bytes) {
            Ok(v) => Arc::from(v),
            Err(e) => {
                tracing::debug!(vehicle, error = %e, "status is not JSON");
                return;
            }
        };
        let status: Status = match decode(raw.get().as_bytes()) {
            Ok(s) => s,
            Err(e) => {
                tracing::debug!(vehicle, error = %e, "status does not decode");
                return;
            }
        };
        if status.vehicle != vehicle {
            return;
        }
        let status = Arc::new(status);
        let silent_s = self
            .fleet
            .get(vehicle)
            .and_then(|v| v.status_received_s)
            .map(|t| now - t);
        let alerts = self.fleet.on_status(now, vehicle, &status, &raw, verified);
        // A vehicle without our credentials has no commands of ours, and says nothing about them.
        if verified {
            for report in &status.commands {
                let update = self.tracker.on_report(now, vehicle, report);
                self.apply_update(now, update);
            }
            let boot = (status.boot != 0).then_some(status.boot);
            self.on_run(now, vehicle, boot, &status.commands);
            if let Some(fence) = &status.obeys {
                self.on_obeys(now, vehicle, fence);
            }
            // Longer than a status may wait behind the largest message on the downlink's wire
            // (a video frame takes 16 s at 10 kbit/s), and than a late status on a narrow link.
            let outage_s = HEARD_AGAIN_AFTER_S + self.tracker.reply_wait_s();
            if silent_s.is_some_and(|s| s >= outage_s) {
                self.heard_again(now, vehicle);
            }
        }
        self.raise(alerts);
        // Only our own vehicles are flown, so only their status anchors a prediction.
        let prediction = verified
            .then(|| self.predict_status(now, vehicle, &status))
            .flatten();
        self.out.events.push(GroundEvent::Status {
            vehicle: vehicle.to_string(),
            status,
            raw,
            received_s: now,
        });
        self.out.events.extend(prediction);
    }

    pub(super) fn on_alive(&mut self, now: f64, vehicle: &str, alive: bool) {
        self.fleet.on_alive(now, vehicle, alive);
        if !alive {
            // A vehicle that went away may come back without its skill cache.
            self.uploads
                .retain(|(v, _, _), u| v != vehicle || matches!(u, UploadState::InFlight(_)));
        }
        self.out.events.push(GroundEvent::Vehicle {
            vehicle: vehicle.to_string(),
            alive,
        });
        if !alive {
            self.alert(
                Some(vehicle),
                AlertLevel::Error,
                format!("vehicle {vehicle} lost (liveliness token gone)"),
            );
        }
    }
}
