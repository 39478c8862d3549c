//! Skill uploads arriving in chunks: the header (a command through the gate) opens an
//! [`Assembly`], chunk frames fill it in any order, the vehicle answers with the chunks it holds
//! ([`ReplyBody::Chunks`]) once per tick in which something new arrived, and the complete skill is
//! decoded, checked against its hash and cached the moment its last chunk arrives (so an execute
//! right behind it in the same tick finds it). Chunks that come before their header (the header
//! was lost and is on its way again) wait in a small bounded buffer.

use super::{AgentCore, StepOutput};
use crate::sim::Simulation;
use shared::wire::protocol::{Assembly, Chunk, CompactSkill, Outcome, ReplyBody, MAX_EARLY_CHUNKS};
use std::collections::VecDeque;

/// An upload whose header arrived and whose chunks are coming.
#[derive(Clone)]
pub(super) struct PendingUpload {
    skill_id: String,
    sha256: String,
    assembly: Assembly,
}

/// The uploads in progress and the chunks that came early.
#[derive(Clone, Default)]
pub(super) struct Uploads {
    pending: Vec<(String, PendingUpload)>,
    early: VecDeque<Chunk>,
    /// Uploads that took a new chunk this tick.
    advanced: Vec<String>,
}

impl AgentCore {
    /// The header of upload `id` passed the gate: open its assembly (with any chunks that came
    /// first) and answer with what is held, or finish it at once.
    pub(super) fn upload_header(
        &mut self,
        sim: &Simulation,
        now: f64,
        id: &str,
        header: (String, String, usize, u16),
        out: &mut StepOutput,
    ) {
        let (skill_id, sha256, bytes, chunks) = header;
        let mut assembly = match Assembly::new(bytes, chunks) {
            Ok(a) => a,
            Err(e) => {
                let reason = e.to_string();
                self.result(out, id, now, Outcome::Failed, None, Some(reason.clone()));
                self.upload_landed(sim, now, &skill_id, &sha256, Some(reason), out);
                return;
            }
        };
        let early = std::mem::take(&mut self.uploads.early);
        for chunk in early {
            if chunk.command_id == id {
                // A chunk that does not fit its header is dropped; the ground sends it again.
                let _ = assembly.add(chunk);
            } else {
                self.uploads.early.push_back(chunk);
            }
        }
        let complete = assembly.complete().is_some();
        self.uploads.pending.push((
            id.to_string(),
            PendingUpload {
                skill_id,
                sha256,
                assembly,
            },
        ));
        if complete {
            self.upload_complete(sim, now, id, out);
        } else {
            self.mark_advanced(id);
        }
    }

    fn mark_advanced(&mut self, id: &str) {
        if !self.uploads.advanced.iter().any(|a| a == id) {
            self.uploads.advanced.push(id.to_string());
        }
    }

    /// One chunk frame arrived.
    pub(super) fn upload_chunk(
        &mut self,
        sim: &Simulation,
        now: f64,
        frame: &[u8],
        out: &mut StepOutput,
    ) {
        // Refusals (a bad tag, a malformed frame) are counted by the gate and shown in status.
        let Ok(chunk) = self.gate.check_chunk(frame) else {
            return;
        };
        let id = chunk.command_id.clone();
        if let Some((_, p)) = self.uploads.pending.iter_mut().find(|(i, _)| *i == id) {
            if matches!(p.assembly.add(chunk), Ok(true)) {
                if p.assembly.complete().is_some() {
                    self.upload_complete(sim, now, &id, out);
                } else {
                    self.mark_advanced(&id);
                }
            }
            return;
        }
        if self.gate.has_replied(&id) {
            // Its upload is over (a chunk sent again before the ground heard the result).
            return;
        }
        if self
            .uploads
            .early
            .iter()
            .any(|c| c.command_id == id && c.index == chunk.index)
        {
            return;
        }
        if self.uploads.early.len() >= MAX_EARLY_CHUNKS {
            self.uploads.early.pop_front();
        }
        self.uploads.early.push_back(chunk);
        self.mark_advanced(&id);
    }

    /// After the tick's messages: say which chunks are held of every upload that took a new
    /// chunk (or its header) this tick and is not complete.
    pub(super) fn uploads_advanced(&mut self, now: f64, out: &mut StepOutput) {
        for id in std::mem::take(&mut self.uploads.advanced) {
            self.say_held(now, &id, out);
        }
    }

    fn say_held(&mut self, now: f64, id: &str, out: &mut StepOutput) {
        if self
            .gate
            .last_reply(id)
            .is_some_and(|r| r.state().is_terminal())
        {
            return;
        }
        let Some(at) = self.uploads.pending.iter().position(|(i, _)| i == id) else {
            // Chunks without their header: say so, so that the ground sends only the header.
            let mut held: Vec<u16> = (self.uploads.early.iter())
                .filter(|c| c.command_id == id)
                .map(|c| c.index)
                .collect();
            held.sort_unstable();
            if !held.is_empty() {
                let body = ReplyBody::Chunks {
                    held,
                    header_missing: true,
                };
                self.reply(out, id, now, body);
            }
            return;
        };
        let held = self.uploads.pending[at].1.assembly.held();
        let body = ReplyBody::Chunks {
            held,
            header_missing: false,
        };
        self.reply(out, id, now, body);
    }

    /// Upload `id` has every chunk: decode, check and cache the skill, and say the verdict.
    fn upload_complete(&mut self, sim: &Simulation, now: f64, id: &str, out: &mut StepOutput) {
        let Some(at) = self.uploads.pending.iter().position(|(i, _)| i == id) else {
            return;
        };
        let (_, p) = self.uploads.pending.remove(at);
        let Some(bytes) = p.assembly.complete() else {
            return;
        };
        let (outcome, reason) = match CompactSkill(bytes).open(&p.sha256) {
            Ok(parsed) => {
                self.skills
                    .insert(p.skill_id.clone(), (p.sha256.clone(), parsed));
                (Outcome::Succeeded, None)
            }
            Err(e) => (Outcome::Failed, Some(e.to_string())),
        };
        self.result(out, id, now, outcome, None, reason.clone());
        self.upload_landed(sim, now, &p.skill_id, &p.sha256, reason, out);
    }
}
