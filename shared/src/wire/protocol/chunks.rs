//! A skill upload crosses the uplink in chunks: the signed header ([`Command::UploadSkill`], JSON,
//! through the vehicle's gate like every command) names the skill, its hash and its size; the
//! compact skill's bytes follow in binary frames on `rov/<id>/cmd/chunk`, each authenticated on its
//! own. The vehicle says which chunks it holds ([`ReplyBody::Chunks`]); the ground sends again only
//! the chunks not held, each on its own retransmission timer. So a lost packet costs the chunk it
//! was part of, not the whole skill, and an upload cut by an outage resumes where it stopped.
//!
//! A chunk frame (all integers big-endian):
//!
//! ```text
//! version u8 (= 1) | index u16 | count u16 | id length u8 | command id | data | tag (16 bytes)
//! ```
//!
//! `tag` is HMAC-SHA256 with the vehicle's key over `"udmp-rov chunk\0" || vehicle || "\0" ||` the
//! frame before the tag, truncated to 128 bits (RFC 2104's truncation, as IPsec's). Chunks need no
//! sequence number: a chunk names its upload and place, so a replayed one is the same bytes again,
//! and the whole skill is checked against the SHA-256 its signed header carries.
//!
//! [`Command::UploadSkill`]: super::Command::UploadSkill
//! [`ReplyBody::Chunks`]: super::ReplyBody::Chunks

use super::AuthKey;
use hmac::Mac;
use thiserror::Error;

/// Version of the chunk frame.
pub const CHUNK_FRAME_VERSION: u8 = 1;
/// Skill bytes per chunk: a frame with its header, tag, key and framing fits one 1,500-byte IP
/// packet, and the bundled skill (2.6 kB compact) crosses in two.
pub const CHUNK_DATA_BYTES: usize = 1400;
/// The largest skill a vehicle takes: 1 MiB (the bundled one is 2.6 kB).
pub const MAX_UPLOAD_BYTES: usize = 1 << 20;
/// Chunks of uploads whose header has not arrived yet that a vehicle keeps (the header and its
/// chunks are sent back to back; a lost header is retransmitted after them).
pub const MAX_EARLY_CHUNKS: usize = 64;

const TAG_BYTES: usize = 16;
const HEADER_BYTES: usize = 6;

/// Why a chunk frame or an upload's chunks were refused.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum ChunkError {
    #[error("chunk frame of {0} bytes is too short")]
    Short(usize),
    #[error("chunk frame version {0} (this build speaks {CHUNK_FRAME_VERSION})")]
    Version(u8),
    #[error("chunk tag does not verify with this vehicle's key")]
    BadTag,
    #[error("chunk command id is not UTF-8")]
    BadId,
    #[error("chunk {index} of {count} does not exist")]
    Index { index: u16, count: u16 },
    #[error("chunk {index} carries {got} bytes where the upload's size makes it {expected}")]
    Size {
        index: u16,
        got: usize,
        expected: usize,
    },
    #[error("chunk says the upload has {got} chunks, its header {expected}")]
    Count { got: u16, expected: u16 },
    #[error("upload of {0} bytes is larger than the {MAX_UPLOAD_BYTES} bytes a vehicle takes")]
    TooLarge(usize),
    #[error("upload of {bytes} bytes cannot be {chunks} chunks of {CHUNK_DATA_BYTES} bytes")]
    Shape { bytes: usize, chunks: u16 },
}

/// Chunks an upload of `bytes` crosses in.
pub fn chunk_count(bytes: usize) -> u16 {
    u16::try_from(bytes.div_ceil(CHUNK_DATA_BYTES).max(1)).unwrap_or(u16::MAX)
}

/// One chunk of an upload.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Chunk {
    /// The upload command this chunk belongs to.
    pub command_id: String,
    pub index: u16,
    pub count: u16,
    pub data: Vec<u8>,
}

impl Chunk {
    /// The chunks of `bytes` for upload `command_id`.
    pub fn split(command_id: &str, bytes: &[u8]) -> Vec<Chunk> {
        let count = chunk_count(bytes.len());
        if bytes.is_empty() {
            return vec![Chunk {
                command_id: command_id.to_string(),
                index: 0,
                count,
                data: Vec::new(),
            }];
        }
        bytes
            .chunks(CHUNK_DATA_BYTES)
            .enumerate()
            .map(|(i, data)| Chunk {
                command_id: command_id.to_string(),
                index: u16::try_from(i).unwrap_or(u16::MAX),
                count,
                data: data.to_vec(),
            })
            .collect()
    }

    /// The signed frame, for `vehicle`.
    pub fn encode(&self, key: &AuthKey, vehicle: &str) -> Vec<u8> {
        let id = self.command_id.as_bytes();
        let id_len = u8::try_from(id.len()).unwrap_or(u8::MAX);
        let mut frame = Vec::with_capacity(HEADER_BYTES + id.len() + self.data.len() + TAG_BYTES);
        frame.push(CHUNK_FRAME_VERSION);
        frame.extend_from_slice(&self.index.to_be_bytes());
        frame.extend_from_slice(&self.count.to_be_bytes());
        frame.push(id_len);
        frame.extend_from_slice(&id[..usize::from(id_len)]);
        frame.extend_from_slice(&self.data);
        let tag = tag(key, vehicle, &frame);
        frame.extend_from_slice(&tag[..TAG_BYTES]);
        frame
    }

    /// Checks a frame's version and tag and reads it.
    pub fn decode(frame: &[u8], key: &AuthKey, vehicle: &str) -> Result<Chunk, ChunkError> {
        if frame.len() < HEADER_BYTES + TAG_BYTES {
            return Err(ChunkError::Short(frame.len()));
        }
        if frame[0] != CHUNK_FRAME_VERSION {
            return Err(ChunkError::Version(frame[0]));
        }
        let (body, tag_bytes) = frame.split_at(frame.len() - TAG_BYTES);
        let mut mac = mac(key, vehicle);
        mac.update(body);
        mac.verify_truncated_left(tag_bytes)
            .map_err(|_| ChunkError::BadTag)?;
        let index = u16::from_be_bytes([body[1], body[2]]);
        let count = u16::from_be_bytes([body[3], body[4]]);
        let id_len = usize::from(body[5]);
        let rest = &body[HEADER_BYTES..];
        if rest.len() < id_len {
            return Err(ChunkError::Short(frame.len()));
        }
        let (id, data) = rest.split_at(id_len);
        let command_id = std::str::from_utf8(id)
            .map_err(|_| ChunkError::BadId)?
            .to_string();
        if index >= count {
            return Err(ChunkError::Index { index, count });
        }
        Ok(Chunk {
            command_id,
            index,
            count,
            data: data.to_vec(),
        })
    }
}

fn mac(key: &AuthKey, vehicle: &str) -> super::auth::HmacSha256 {
    let mut mac = key.mac();
    mac.update(b"udmp-rov chunk\0");
    mac.update(vehicle.as_bytes());
    mac.update(b"\0");
    mac
}

fn tag(key: &AuthKey, vehicle: &str, body: &[u8]) -> Vec<u8> {
    let mut mac = mac(key, vehicle);
    mac.update(body);
    mac.finalize().into_bytes().to_vec()
}

/// The vehicle's side of one upload: its chunks as they arrive, in any order, each once.
#[derive(Debug, Clone, PartialEq)]
pub struct Assembly {
    bytes: usize,
    parts: Vec<Option<Vec<u8>>>,
}

impl Assembly {
    /// An upload of `bytes` in `chunks` chunks, as its header says.
    pub fn new(bytes: usize, chunks: u16) -> Result<Self, ChunkError> {
        if bytes > MAX_UPLOAD_BYTES {
            return Err(ChunkError::TooLarge(bytes));
        }
        if chunks != chunk_count(bytes) {
            return Err(ChunkError::Shape { bytes, chunks });
        }
        Ok(Self {
            bytes,
            parts: vec![None; usize::from(chunks)],
        })
    }

    /// Takes a chunk; true when it was new.
    pub fn add(&mut self, chunk: Chunk) -> Result<bool, ChunkError> {
        let count = u16::try_from(self.parts.len()).unwrap_or(u16::MAX);
        if chunk.count != count {
            return Err(ChunkError::Count {
                got: chunk.count,
                expected: count,
            });
        }
        let i = usize::from(chunk.index);
        let expected = if i + 1 == self.parts.len() {
            self.bytes - CHUNK_DATA_BYTES * i
        } else {
            CHUNK_DATA_BYTES
        };
        if chunk.data.len() != expected {
            return Err(ChunkError::Size {
                index: chunk.index,
                got: chunk.data.len(),
                expected,
            });
        }
        let slot = self.parts.get_mut(i).ok_or(ChunkError::Index {
            index: chunk.index,
            count,
        })?;
        let new = slot.is_none();
        *slot = Some(chunk.data);
        Ok(new)
    }

    /// The chunks held, in order.
    pub fn held(&self) -> Vec<u16> {
        (0..self.parts.len())
            .filter(|&i| self.parts[i].is_some())
            .filter_map(|i| u16::try_from(i).ok())
            .collect()
    }

    /// The whole upload, once every chunk is in.
    pub fn complete(&self) -> Option<Vec<u8>> {
        let mut out = Vec::with_capacity(self.bytes);
        for part in &self.parts {
            out.extend_from_slice(part.as_ref()?);
        }
        Some(out)
    }
}

/// The ground's side of one upload: which chunks the vehicle holds and when each other one is due
/// again. Time is an argument; the retransmission timeout comes from the command tracker.
#[derive(Debug, Clone)]
pub struct ChunkSender {
    chunks: Vec<Chunk>,
    parts: Vec<Part>,
}

#[derive(Debug, Clone, Copy)]
struct Part {
    held: bool,
    /// When to send it again; None until first sent, and once held.
    due: Option<f64>,
    rto: f64,
    attempts: u32,
}

impl ChunkSender {
    pub fn new(command_id: &str, bytes: &[u8]) -> Self {
        let chunks = Chunk::split(command_id, bytes);
        let parts = vec![
            Part {
                held: false,
                due: None,
                rto: 0.0,
                attempts: 0,
            };
            chunks.len()
        ];
        Self { chunks, parts }
    }

    pub fn chunks(&self) -> &[Chunk] {
        &self.chunks
    }

    /// The whole upload's bytes again.
    pub fn bytes(&self) -> Vec<u8> {
        self.chunks
            .iter()
            .flat_map(|c| c.data.iter().copied())
            .collect()
    }

    /// Chunks in all, and held by the vehicle.
    pub fn counts(&self) -> (u16, u16) {
        let n = |k: usize| u16::try_from(k).unwrap_or(u16::MAX);
        (
            n(self.parts.len()),
            n(self.parts.iter().filter(|p| p.held).count()),
        )
    }

    /// Chunk `index` was given to the uplink; it will have crossed it at `carried_at`. Its timer
    /// runs `rto` from then (a first transmission), or the doubled timeout of its last one
    /// (`backoff`, at most `max_rto`).
    pub fn sent(&mut self, index: u16, carried_at: f64, rto: f64, backoff: f64, max_rto: f64) {
        if let Some(p) = self.parts.get_mut(usize::from(index)) {
            if p.held {
                return;
            }
            p.rto = if p.attempts == 0 {
                rto
            } else {
                (p.rto * backoff).min(max_rto).max(rto)
            };
            p.attempts += 1;
            p.due = Some(carried_at + p.rto);
        }
    }

    /// The vehicle holds these chunks; true when that is news.
    pub fn held(&mut self, indices: &[u16]) -> bool {
        let mut news = false;
        for &i in indices {
            if let Some(p) = self.parts.get_mut(usize::from(i)) {
                news |= !p.held;
                p.held = true;
                p.due = None;
            }
        }
        news
    }

    /// Chunks whose timers expired at `now`: send them again.
    pub fn due(&self, now: f64) -> Vec<u16> {
        self.parts
            .iter()
            .enumerate()
            .filter(|(_, p)| !p.held && p.due.is_some_and(|d| d <= now))
            .filter_map(|(i, _)| u16::try_from(i).ok())
            .collect()
    }

    /// Every chunk sent and not held is due now (its vehicle is heard again after an outage).
    pub fn due_now(&mut self, now: f64) {
        for p in self.parts.iter_mut().filter(|p| !p.held) {
            if let Some(d) = &mut p.due {
                *d = d.min(now);
            }
        }
    }

    /// Chunks never sent (an upload restored after a restart of the ground) or not held.
    pub fn not_held(&self) -> Vec<u16> {
        self.parts
            .iter()
            .enumerate()
            .filter(|(_, p)| !p.held)
            .filter_map(|(i, _)| u16::try_from(i).ok())
            .collect()
    }

    pub fn next_deadline(&self) -> Option<f64> {
        self.parts
            .iter()
            .filter_map(|p| p.due)
            .min_by(f64::total_cmp)
    }

    /// Skill bytes the vehicle holds, and in all.
    pub fn progress(&self) -> (usize, usize) {
        let held = self
            .chunks
            .iter()
            .zip(&self.parts)
            .filter(|(_, p)| p.held)
            .map(|(c, _)| c.data.len())
            .sum();
        (held, self.chunks.iter().map(|c| c.data.len()).sum())
    }

    /// Transmissions of chunks so far, all chunks together.
    pub fn transmissions(&self) -> u32 {
        self.parts.iter().map(|p| p.attempts).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn key() -> AuthKey {
        AuthKey::from_bytes(&[7u8; 32]).unwrap()
    }

    #[test]
    fn chunks_cross_as_signed_frames_and_reassemble_in_any_order() {
        let bytes: Vec<u8> = (0..3000u32).map(|i| (i * 31 % 251) as u8).collect();
        let chunks = Chunk::split("c1-5", &bytes);
        assert_eq!(chunks.len(), 3);
        assert_eq!(chunk_count(3000), 3);
        assert_eq!(chunks[2].data.len(), 3000 - 2 * CHUNK_DATA_BYTES);
        let frames: Vec<Vec<u8>> = chunks.iter().map(|c| c.encode(&key(), "rov-1")).collect();
        // Header 6 + id 4 + tag 16 bytes around the data.
        assert_eq!(frames[0].len(), CHUNK_DATA_BYTES + 26);
        let mut assembly = Assembly::new(3000, 3).unwrap();
        for i in [2, 0, 0, 1] {
            let chunk = Chunk::decode(&frames[i], &key(), "rov-1").unwrap();
            assert_eq!(chunk, chunks[i]);
            assembly.add(chunk).unwrap();
        }
        assert_eq!(assembly.held(), vec![0, 1, 2]);
        assert_eq!(assembly.complete().unwrap(), bytes);
    }

    #[test]
    fn a_changed_frame_another_vehicle_or_key_is_refused() {
        let chunk = &Chunk::split("c1-5", &[1, 2, 3])[0];
        let frame = chunk.encode(&key(), "rov-1");
        let other = AuthKey::from_bytes(&[8u8; 32]).unwrap();
        assert_eq!(
            Chunk::decode(&frame, &other, "rov-1"),
            Err(ChunkError::BadTag)
        );
        assert_eq!(
            Chunk::decode(&frame, &key(), "rov-2"),
            Err(ChunkError::BadTag)
        );
        for i in 0..frame.len() {
            let mut bad = frame.clone();
            bad[i] ^= 0x10;
            assert!(Chunk::decode(&bad, &key(), "rov-1").is_err(), "byte {i}");
        }
        assert_eq!(
            Chunk::decode(&frame[..10], &key(), "rov-1"),
            Err(ChunkError::Short(10))
        );
    }

    #[test]
    fn an_assembly_refuses_chunks_that_do_not_fit_its_header() {
        assert_eq!(
            Assembly::new(3000, 2),
            Err(ChunkError::Shape {
                bytes: 3000,
                chunks: 2
            })
        );
        assert!(matches!(
            Assembly::new(MAX_UPLOAD_BYTES + 1, 750),
            Err(ChunkError::TooLarge(_))
        ));
        let mut a = Assembly::new(3000, 3).unwrap();
        let mut short = Chunk::split("c", &[0u8; 3000])[0].clone();
        short.data.pop();
        assert!(matches!(
            a.add(short),
            Err(ChunkError::Size { index: 0, .. })
        ));
        let other = Chunk::split("c", &[0u8; 1000])[0].clone();
        assert_eq!(
            a.add(other),
            Err(ChunkError::Count {
                got: 1,
                expected: 3
            })
        );
        assert_eq!(a.complete(), None);
    }

    #[test]
    fn the_sender_repeats_only_what_is_not_held_with_backoff() {
        let mut s = ChunkSender::new("c", &[0u8; 3000]);
        for i in 0..3 {
            s.sent(i, 1.0 + f64::from(i), 2.0, 2.0, 30.0);
        }
        assert_eq!(s.next_deadline(), Some(3.0));
        assert!(s.held(&[1]));
        assert!(!s.held(&[1]));
        assert_eq!(s.due(4.5), vec![0]);
        assert_eq!(s.due(5.0), vec![0, 2]);
        // Sent again at 5 (carried at 5.5): the timeout doubles to 4 s.
        s.sent(0, 5.5, 2.0, 2.0, 30.0);
        assert_eq!(s.due(9.4), vec![2]);
        assert_eq!(s.due(9.5), vec![0, 2]);
        assert_eq!(s.progress(), (CHUNK_DATA_BYTES, 3000));
        assert_eq!(s.not_held(), vec![0, 2]);
        assert_eq!(s.transmissions(), 4);
        s.held(&[0, 2]);
        assert_eq!(s.next_deadline(), None);
        assert_eq!(s.progress(), (3000, 3000));
    }
}
