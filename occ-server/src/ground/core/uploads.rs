//! A skill upload on the ground: its signed header goes as a tracked command, its chunks right
//! behind it ([`ChunkSender`]), each on its own retransmission timer (the tracker's timeout, from
//! when the uplink has carried it, doubling at each repeat); the vehicle's answers say which chunks
//! it holds, and only the others go again. The upload, and an execute sent behind it, report how
//! far it has come ([`UploadProgress`]). Part of [`GroundCore`]; no I/O, time an argument.

use super::{GroundCore, UploadState};
use shared::wire::keys;
use shared::wire::protocol::{ChunkSender, Message, SkillUpload, UploadProgress};

impl GroundCore {
    /// Uploads `upload` to `vehicle` as skill `skill_id`: the header, then every chunk.
    pub(super) fn start_upload(
        &mut self,
        now: f64,
        vehicle: &str,
        skill_id: &str,
        upload: &SkillUpload,
    ) -> String {
        let id = self.new_command_id();
        self.chunks
            .insert(id.clone(), ChunkSender::new(&id, &upload.skill.0));
        self.send_as(
            now,
            &id,
            vehicle,
            upload.header(skill_id),
            Some(skill_id),
            None,
        );
        self.uploads.insert(
            (
                vehicle.to_string(),
                skill_id.to_string(),
                upload.sha256.clone(),
            ),
            UploadState::InFlight(id.clone()),
        );
        self.report_upload(now, &id);
        id
    }

    /// Gives chunks `indices` of upload `id` to the uplink.
    pub(super) fn transmit_chunks(&mut self, now: f64, vehicle: &str, id: &str, indices: &[u16]) {
        let Some(key) = self.config.keys.key_for(vehicle) else {
            return;
        };
        let rto = self.tracker.rto();
        let policy = *self.tracker.policy();
        for &i in indices {
            let Some(chunk) = self
                .chunks
                .get(id)
                .and_then(|s| s.chunks().get(usize::from(i)))
            else {
                continue;
            };
            let message = Message::new(keys::upload_chunk(vehicle), chunk.encode(&key, vehicle));
            let carried_at = self.tracker.carry(now, message.wire_bytes());
            if let Some(s) = self.chunks.get_mut(id) {
                s.sent(i, carried_at, rto, policy.backoff, policy.max_rto_s);
            }
            self.out.messages.push(message);
        }
    }

    /// Chunks whose timers expired go again; an upload whose chunks are still not all held when
    /// the retransmission budget is spent fails, with what was missing.
    pub(super) fn run_chunk_timers(&mut self, now: f64) {
        let give_up = self.tracker.policy().give_up_after_s;
        let ids: Vec<String> = self.chunks.keys().cloned().collect();
        for id in ids {
            let Some((due, vehicle, sent_at)) = self.chunks.get(&id).and_then(|s| {
                let c = self.tracker.get(&id)?;
                Some((s.due(now), c.vehicle.clone(), c.sent_at_s))
            }) else {
                continue;
            };
            if due.is_empty() {
                continue;
            }
            if now - sent_at >= give_up {
                let (count, held) = self.chunks.get(&id).map_or((0, 0), ChunkSender::counts);
                let reason = format!(
                    "{vehicle} holds {held} of the upload's {count} chunks after {:.0} s: the \
                     others did not get through",
                    now - sent_at
                );
                if let Some(c) = self.tracker.fail(now, &id, &reason) {
                    self.fail_waiting(now, &c);
                    self.changed(c);
                }
                continue;
            }
            self.transmit_chunks(now, &vehicle, &id, &due);
        }
    }

    /// The vehicle holds chunks `held` of upload `id`.
    pub(super) fn chunks_held(&mut self, now: f64, id: &str, held: &[u16]) {
        if self.chunks.get_mut(id).is_some_and(|s| s.held(held)) {
            self.report_upload(now, id);
        }
    }

    /// Upload `id`'s progress on the upload and on the executes sent behind it.
    fn report_upload(&mut self, now: f64, id: &str) {
        let Some(s) = self.chunks.get(id) else {
            return;
        };
        let (held_bytes, bytes) = s.progress();
        let (chunks, held_chunks) = s.counts();
        let missing_s = self
            .tracker
            .link()
            .uplink_bps
            .map_or(0.0, |bps| (bytes - held_bytes) as f64 * 8.0 / bps);
        let eta_s = if held_bytes == bytes {
            0.0
        } else {
            self.tracker.uplink_busy_s(now).max(missing_s) + self.tracker.expected_round_trip_s()
        };
        let progress = UploadProgress {
            bytes,
            held_bytes,
            chunks,
            held_chunks,
            chunk_transmissions: s.transmissions(),
            eta_s,
        };
        self.set_upload_progress(now, id, Some(progress));
    }

    /// Sets (None: clears) the upload progress of upload `id` and of the executes waiting for it.
    pub(super) fn set_upload_progress(
        &mut self,
        now: f64,
        id: &str,
        progress: Option<UploadProgress>,
    ) {
        let waiting = self.waiting.get(id).cloned().unwrap_or_default();
        for cid in std::iter::once(id.to_string()).chain(waiting) {
            if let Some(c) = self.tracker.set_upload(now, &cid, progress) {
                self.changed(c);
            }
        }
    }
}
