//! The outline of one telemetry MCAP file, read without loading it: where each chunk is, its time
//! span and message count, the channels named outside chunks (a complete file's summary repeats
//! them all), and where the last whole record ends. It walks the file's top-level records by their
//! length fields, reading a few bytes of each and seeking past the rest, so a 10-minute recording's
//! outline costs about two small reads per second of recording, whatever its size.
//!
//! A file cut by a crash (`.mcap.part`) is read as the repair at start-up completes it
//! ([`crate::mcap_io::repair_cut`]): everything up to the last whole record, nothing after the cut.
//! A file still being written is outlined again from where the last outline stopped.

use mcap::records::op;
use std::collections::BTreeMap;
use std::io::{self, Read, Seek, SeekFrom};

/// One chunk record of the data section.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChunkRef {
    /// Offset of the record (its opcode byte) in the file.
    pub offset: u64,
    /// Length of the whole record, opcode and length field included.
    pub length: u64,
    /// Log times of its first and last message (Unix ns).
    pub start_ns: u64,
    pub end_ns: u64,
    /// Messages in it, from the message index records that follow it, or counted in the chunk
    /// itself when it is the last of a file not completed (whose indexes may not be whole yet).
    pub messages: u64,
    /// Counted in the chunk itself: the message index records that follow it add nothing.
    pub counted: bool,
}

impl ChunkRef {
    /// Whether it holds any message (a chunk of schemas and channels only has no time span).
    pub fn has_messages(&self) -> bool {
        self.messages > 0 || self.end_ns > 0
    }
}

/// What the walk found so far.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Outline {
    pub chunks: Vec<ChunkRef>,
    /// Channel id -> topic, of the channel records outside chunks (data section or summary).
    pub channels: BTreeMap<u16, String>,
    /// End of the last whole record: what a reader may use of a file cut or still being written.
    pub whole_end: u64,
    /// The data section ended (a data end record): the file was completed.
    pub data_end: bool,
    /// The file ends with its footer and closing magic.
    pub footer: bool,
}

impl Outline {
    /// Log time of the first and last message, if there is any.
    pub fn span_ns(&self) -> Option<(u64, u64)> {
        let mut with = self.chunks.iter().filter(|c| c.has_messages());
        let first = with.next()?;
        let init = (first.start_ns, first.end_ns);
        Some(with.fold(init, |(a, b), c| (a.min(c.start_ns), b.max(c.end_ns))))
    }

    pub fn messages(&self) -> u64 {
        self.chunks.iter().map(|c| c.messages).sum()
    }
}

/// Why a file cannot be outlined at all.
#[derive(Debug, thiserror::Error)]
pub enum ScanError {
    #[error("not an MCAP file (its first bytes are not the MCAP magic)")]
    NotMcap,
    #[error("cannot read the file: {0}")]
    Io(#[from] io::Error),
}

const RECORD_HEAD: u64 = 9; // opcode + u64 length

/// Reads up to `buf.len()` bytes at the reader's position; fewer only at the end of the file.
fn read_up_to(r: &mut impl Read, buf: &mut [u8]) -> io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match r.read(&mut buf[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(n)
}

fn u64_at(b: &[u8], at: usize) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[at..at + 8]);
    u64::from_le_bytes(a)
}

fn u32_at(b: &[u8], at: usize) -> u32 {
    let mut a = [0u8; 4];
    a.copy_from_slice(&b[at..at + 4]);
    u32::from_le_bytes(a)
}

/// Largest channel record read whole (topic, encoding and metadata; ours are under 200 bytes).
const CHANNEL_RECORD_MAX: u64 = 64 * 1024;

/// Continues `outline` (empty for a new file) over a file of `len` bytes.
pub fn outline<R: Read + Seek>(
    r: &mut R,
    len: u64,
    outline: &mut Outline,
) -> Result<(), ScanError> {
    if outline.whole_end == 0 {
        let mut magic = [0u8; 8];
        if len < magic.len() as u64 {
            // Just created: nothing written yet (the writer's buffer holds its first bytes).
            return Ok(());
        }
        r.seek(SeekFrom::Start(0))?;
        if read_up_to(r, &mut magic)? < magic.len() || magic != mcap::MAGIC {
            return Err(ScanError::NotMcap);
        }
        outline.whole_end = magic.len() as u64;
    }
    if outline.footer {
        return Ok(());
    }
    let mut pos = outline.whole_end;
    loop {
        if pos + RECORD_HEAD > len {
            break;
        }
        r.seek(SeekFrom::Start(pos))?;
        // The record's head and the first bytes of its content: all a chunk's or an index's
        // outline needs.
        let mut head = [0u8; 9 + 24];
        let got = read_up_to(r, &mut head)?;
        if got < RECORD_HEAD as usize {
            break;
        }
        let opcode = head[0];
        let content = u64_at(&head, 1);
        let Some(end) = pos
            .checked_add(RECORD_HEAD)
            .and_then(|p| p.checked_add(content))
        else {
            break;
        };
        if end > len {
            // Cut here: the record is not whole.
            break;
        }
        let body = &head[9..got];
        match opcode {
            op::CHUNK if body.len() >= 16 => outline.chunks.push(ChunkRef {
                offset: pos,
                length: end - pos,
                start_ns: u64_at(body, 0),
                end_ns: u64_at(body, 8),
                messages: 0,
                counted: false,
            }),
            // channel id (u16), then the entries' byte length (u32), 16 bytes per message.
            op::MESSAGE_INDEX if body.len() >= 6 => {
                if let Some(last) = outline.chunks.last_mut().filter(|c| !c.counted) {
                    last.messages += u64::from(u32_at(body, 2)) / 16;
                }
            }
            op::CHANNEL if content <= CHANNEL_RECORD_MAX => {
                r.seek(SeekFrom::Start(pos + RECORD_HEAD))?;
                let mut buf = vec![0u8; content as usize];
                r.read_exact(&mut buf)?;
                if let Ok(mcap::records::Record::Channel(c)) = mcap::parse_record(op::CHANNEL, &buf)
                {
                    outline.channels.insert(c.id, c.topic);
                }
            }
            op::DATA_END => outline.data_end = true,
            op::FOOTER => {
                let mut magic = [0u8; 8];
                r.seek(SeekFrom::Start(end))?;
                outline.footer = read_up_to(r, &mut magic)? == magic.len() && magic == mcap::MAGIC;
                outline.whole_end = end;
                return Ok(());
            }
            _ => {}
        }
        pos = end;
        outline.whole_end = end;
    }
    // Not completed: the last chunk's message indexes may be cut or not written yet.
    if let Some(last) = outline.chunks.last_mut().filter(|c| !c.counted) {
        let mut n = 0;
        match chunk_records(r, last, &mut |record| {
            n += u64::from(matches!(record, mcap::records::Record::Message { .. }))
        }) {
            Ok(()) => {
                last.messages = n;
                last.counted = true;
            }
            Err(ChunkFailure::Io(e)) => return Err(e.into()),
            // Left as its indexes say; reading it will say what is wrong with it.
            Err(ChunkFailure::Bad(_)) => {}
        }
    }
    Ok(())
}

/// A chunk larger than this (uncompressed) is refused rather than read (ours are about 1 MB).
pub const CHUNK_MAX_BYTES: u64 = 256 << 20;

/// Why a chunk could not be read.
#[derive(Debug)]
pub enum ChunkFailure {
    Io(io::Error),
    Bad(String),
}

/// Calls `each` with every record inside `chunk` (decompressed), in order.
pub fn chunk_records<R: Read + Seek>(
    r: &mut R,
    chunk: &ChunkRef,
    each: &mut dyn FnMut(mcap::records::Record<'_>),
) -> Result<(), ChunkFailure> {
    use mcap::records::Record;
    let bad = ChunkFailure::Bad;
    if chunk.length > CHUNK_MAX_BYTES + 1024 {
        return Err(bad(format!("a chunk of {} bytes", chunk.length)));
    }
    let mut buf = vec![0u8; chunk.length as usize];
    r.seek(SeekFrom::Start(chunk.offset))
        .map_err(ChunkFailure::Io)?;
    r.read_exact(&mut buf).map_err(ChunkFailure::Io)?;
    let Some(body) = buf.get(9..).filter(|_| buf[0] == op::CHUNK) else {
        return Err(bad(
            "the outline points at a record that is not a chunk".into()
        ));
    };
    let (header, data) = match mcap::parse_record(op::CHUNK, body) {
        Ok(Record::Chunk { header, data }) => (header, data),
        Ok(_) => return Err(bad("not a chunk record".into())),
        Err(e) => return Err(bad(e.to_string())),
    };
    if header.uncompressed_size > CHUNK_MAX_BYTES {
        return Err(bad(format!(
            "a chunk of {} bytes uncompressed",
            header.uncompressed_size
        )));
    }
    let records = mcap::read::ChunkReader::new(header, &data).map_err(|e| bad(e.to_string()))?;
    for record in records {
        each(record.map_err(|e| bad(e.to_string()))?);
    }
    Ok(())
}

/// The bytes that make the first `whole_end` bytes of a file that was cut (or is still being
/// written) a complete MCAP file without a summary: a data end record, a footer that points to no
/// summary, and the closing magic. Readers then read it message by message.
pub fn closing_records() -> Vec<u8> {
    let mut out = Vec::with_capacity(13 + 29 + 8);
    out.push(op::DATA_END);
    out.extend_from_slice(&4u64.to_le_bytes());
    out.extend_from_slice(&0u32.to_le_bytes()); // data section CRC: not computed
    out.push(op::FOOTER);
    out.extend_from_slice(&20u64.to_le_bytes());
    out.extend_from_slice(&0u64.to_le_bytes()); // summary start: none
    out.extend_from_slice(&0u64.to_le_bytes()); // summary offset start: none
    out.extend_from_slice(&0u32.to_le_bytes()); // summary CRC: none
    out.extend_from_slice(mcap::MAGIC);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::replay::tests::recording;
    use std::io::Cursor;

    fn outline_of(bytes: &[u8]) -> Outline {
        let mut o = Outline::default();
        outline(&mut Cursor::new(bytes), bytes.len() as u64, &mut o).expect("outline");
        o
    }

    #[test]
    fn a_complete_recording_is_outlined_with_every_chunk_message_and_channel() {
        let bytes = recording(100);
        let o = outline_of(&bytes);
        // 100 statuses (4 messages each: status, pose, ee pose, transform) and 10 frames.
        assert_eq!(o.messages(), 410);
        assert_eq!(
            o.span_ns(),
            Some((1_000_000_000, 1_000_000_000 + 99 * 50_000_000))
        );
        assert!(o.data_end && o.footer);
        assert_eq!(o.whole_end, bytes.len() as u64 - 8);
        let topics: Vec<&str> = o.channels.values().map(String::as_str).collect();
        assert!(
            topics.contains(&"/rov-1/status") && topics.contains(&"/rov-1/video"),
            "{topics:?}"
        );
        // The mcap crate's own summary agrees.
        let summary = mcap::Summary::read(&bytes).expect("summary").expect("some");
        assert_eq!(o.chunks.len(), summary.chunk_indexes.len());
        for (c, i) in o.chunks.iter().zip(&summary.chunk_indexes) {
            assert_eq!(
                (c.offset, c.length, c.start_ns, c.end_ns),
                (
                    i.chunk_start_offset,
                    i.chunk_length,
                    i.message_start_time,
                    i.message_end_time
                )
            );
        }
    }

    #[test]
    fn a_cut_recording_keeps_what_the_repair_keeps_and_grows_as_it_is_written() {
        let bytes = recording(100);
        // The crash cuts the file in the middle of its third chunk.
        let third = &outline_of(&bytes).chunks[2];
        let cut = &bytes[..(third.offset + third.length / 2) as usize];
        let o = outline_of(cut);
        assert_eq!(o.chunks.len(), 2);
        assert!(!o.data_end && !o.footer);
        let (_, kept) = crate::mcap_io::repair_cut(cut).expect("repair");
        assert_eq!(
            o.messages() as usize,
            kept,
            "the outline keeps what the repair keeps"
        );
        // Made whole with the closing records, the same messages read back in order.
        let mut whole = cut[..o.whole_end as usize].to_vec();
        whole.extend_from_slice(&closing_records());
        let read: Vec<_> = mcap::MessageStream::new(&whole)
            .expect("stream")
            .map(|m| m.expect("message").log_time)
            .collect();
        assert_eq!(read.len(), kept);
        // Written on: the outline goes on from where it stopped and ends as the full file's.
        let mut grown = o.clone();
        outline(&mut Cursor::new(&bytes), bytes.len() as u64, &mut grown).expect("outline");
        let full = outline_of(&bytes);
        assert_eq!(grown.messages(), full.messages());
        assert_eq!(
            (grown.whole_end, grown.chunks.len(), &grown.channels),
            (full.whole_end, full.chunks.len(), &full.channels)
        );
    }

    #[test]
    fn a_cut_between_a_chunk_and_its_message_indexes_counts_the_chunk_itself() {
        let bytes = recording(100);
        let second = &outline_of(&bytes).chunks[1];
        let cut = &bytes[..(second.offset + second.length + 20) as usize];
        let o = outline_of(cut);
        let (_, kept) = crate::mcap_io::repair_cut(cut).expect("repair");
        assert_eq!((o.chunks.len(), o.messages() as usize), (2, kept));
    }

    #[test]
    fn what_is_not_mcap_is_refused() {
        let mut o = Outline::default();
        let err = outline(&mut Cursor::new(b"not an mcap file"), 16, &mut o).unwrap_err();
        assert!(matches!(err, ScanError::NotMcap), "{err}");
        // A file just created holds nothing yet: an empty outline, not an error.
        outline(&mut Cursor::new(b""), 0, &mut o).expect("empty");
        assert_eq!((o.whole_end, o.span_ns()), (0, None));
    }
}
