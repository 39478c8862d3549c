//! Telemetry recordings for replay: the recordings the data folder holds
//! (`DATA/recordings/<vehicle>/<vehicle>-<time>.mcap`, `.mcap.part` while written), and bounded
//! reads of one of them: its statuses over a time window, its video frame at a time, the file itself.
//!
//! A recording is only ever found by its id among the files listed here, never by a path built from
//! what a client sent. Reads go chunk by chunk ([`scan`] outlines where each chunk is and what time
//! it spans), so no answer holds more than its window's chunks in memory, however long the
//! recording. Blocking file I/O: the API calls it on a blocking thread.

pub mod scan;

use scan::{ChunkFailure, ChunkRef, Outline, ScanError};
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{self, BufReader};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// The longest time window one status read may span, seconds.
pub const MAX_WINDOW_S: f64 = 120.0;
/// The most statuses one answer holds; past it the answer says where to go on from.
pub const MAX_STATUSES: usize = 3000;
/// How far back from the asked time a video frame is looked for, seconds.
pub const FRAME_LOOKBACK_S: f64 = 10.0;
/// Times asked for are within this many seconds of a recording's start.
const LATEST_S: f64 = 1.0e7;

const DONE: &str = ".mcap";
const PART: &str = ".mcap.part";

#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error("unknown recording {0} (GET /api/v1/recordings lists them)")]
    UnknownRecording(String),
    #[error("recording {id} holds no message yet")]
    Empty { id: String },
    #[error("{0}")]
    BadRequest(String),
    #[error("recording {id} has no video frame in the {FRAME_LOOKBACK_S} s up to {at_s} s")]
    NoFrame { id: String, at_s: f64 },
    #[error("recording {id} cannot be read: {reason}")]
    Unreadable { id: String, reason: String },
    #[error("reading recording {id}: {source}")]
    Io { id: String, source: io::Error },
}

/// What the list says about one recording.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordingInfo {
    pub id: String,
    pub vehicle: String,
    /// Its file name in `DATA/recordings/<vehicle>/`.
    pub file: String,
    /// Completed (`.mcap`: summary and footer written); false while it is being written.
    pub complete: bool,
    pub bytes: u64,
    /// Messages in its whole chunks (every topic: status, poses, transform, video).
    pub messages: u64,
    /// Log times of its first and last message (Unix ns), if it has any.
    pub span_ns: Option<(u64, u64)>,
}

impl RecordingInfo {
    pub fn duration_s(&self) -> f64 {
        self.span_ns.map_or(0.0, |(a, b)| (b - a) as f64 * 1e-9)
    }
}

/// One status of a window: seconds since the recording's start, and the status as the vehicle
/// sent it.
#[derive(Debug, Clone)]
pub struct TimedStatus {
    pub t_s: f64,
    pub status: serde_json::Value,
}

/// The statuses of `[from_s, to_s)`, and when the video frames in it were recorded.
#[derive(Debug, Clone)]
pub struct Window {
    pub from_s: f64,
    pub to_s: f64,
    pub statuses: Vec<TimedStatus>,
    pub video_s: Vec<f64>,
    /// Where the next read goes on from, when [`MAX_STATUSES`] cut this one short.
    pub next_s: Option<f64>,
}

/// One recorded video frame.
#[derive(Debug, Clone, serde::Deserialize)]
pub struct Frame {
    #[serde(skip)]
    pub t_s: f64,
    pub format: String,
    /// Base64, as recorded.
    pub data: String,
}

/// How to send a recording as one MCAP file: the first `len` bytes of `path`, then `closing`
/// (empty for a complete file; for one still being written, the records that make its whole
/// chunks a complete file: [`scan::closing_records`]).
#[derive(Debug, Clone)]
pub struct Download {
    pub path: PathBuf,
    pub len: u64,
    pub closing: Vec<u8>,
    pub file_name: String,
}

struct Cached {
    len: u64,
    outline: Outline,
}

/// The recordings under one folder, with each file's outline kept between requests (a file still
/// being written is outlined on from where it was).
pub struct Catalog {
    root: PathBuf,
    outlines: Mutex<HashMap<PathBuf, Cached>>,
}

/// A listed recording and what reading it needs.
struct Found {
    info: RecordingInfo,
    path: PathBuf,
    outline: Outline,
}

impl Catalog {
    pub fn new(root: &Path) -> Self {
        Self {
            root: root.to_path_buf(),
            outlines: Mutex::new(HashMap::new()),
        }
    }

    /// Every readable recording, newest first. A file that is not MCAP is left out (and logged).
    pub fn list(&self) -> Vec<RecordingInfo> {
        let mut all: Vec<RecordingInfo> = self.found().into_iter().map(|f| f.info).collect();
        all.sort_by(|a, b| {
            let start = |r: &RecordingInfo| r.span_ns.map_or(0, |s| s.0);
            start(b).cmp(&start(a)).then_with(|| a.id.cmp(&b.id))
        });
        all
    }

    /// The recording files: `<root>/<vehicle>/<id>.mcap[.part]`, regular files only, one per id
    /// (the completed one when a crash left both).
    fn files(&self) -> BTreeMap<String, (String, PathBuf, bool)> {
        let mut files = BTreeMap::new();
        let vehicles = std::fs::read_dir(&self.root)
            .into_iter()
            .flatten()
            .flatten();
        for dir in vehicles {
            let Some(vehicle) = dir.file_name().to_str().map(str::to_string) else {
                continue;
            };
            if !shared::wire::keys::is_valid_vehicle_id(&vehicle)
                || !dir.file_type().is_ok_and(|t| t.is_dir())
            {
                continue;
            }
            for entry in std::fs::read_dir(dir.path())
                .into_iter()
                .flatten()
                .flatten()
            {
                let Some(name) = entry.file_name().to_str().map(str::to_string) else {
                    continue;
                };
                if !entry.file_type().is_ok_and(|t| t.is_file()) {
                    continue;
                }
                let (id, complete) = if let Some(id) = name.strip_suffix(PART) {
                    (id, false)
                } else if let Some(id) = name.strip_suffix(DONE) {
                    (id, true)
                } else {
                    continue;
                };
                if id.is_empty() {
                    continue;
                }
                let keep =
                    files
                        .get(id)
                        .is_none_or(|(_, _, had_complete): &(String, PathBuf, bool)| {
                            complete && !had_complete
                        });
                if keep {
                    files.insert(id.to_string(), (vehicle.clone(), entry.path(), complete));
                }
            }
        }
        files
    }

    fn found(&self) -> Vec<Found> {
        let files = self.files();
        let mut cache = self.outlines.lock().unwrap_or_else(|p| p.into_inner());
        cache.retain(|path, _| files.values().any(|(_, p, _)| p == path));
        let mut out = Vec::new();
        for (id, (vehicle, path, complete)) in files {
            match outline_cached(&mut cache, &path) {
                Ok((len, outline)) => out.push(Found {
                    info: RecordingInfo {
                        file: path
                            .file_name()
                            .map(|n| n.to_string_lossy().into_owned())
                            .unwrap_or_default(),
                        id,
                        vehicle,
                        complete: complete && outline.data_end,
                        bytes: len,
                        messages: outline.messages(),
                        span_ns: outline.span_ns(),
                    },
                    path,
                    outline,
                }),
                // Gone since it was listed (completed and renamed): the next list has it.
                Err(ScanError::Io(e)) if e.kind() == io::ErrorKind::NotFound => {}
                Err(e) => tracing::warn!("recording {} left out of the list: {e}", path.display()),
            }
        }
        out
    }

    fn find(&self, id: &str) -> Result<Found, ReplayError> {
        self.found()
            .into_iter()
            .find(|f| f.info.id == id)
            .ok_or_else(|| ReplayError::UnknownRecording(id.to_string()))
    }

    pub fn info(&self, id: &str) -> Result<RecordingInfo, ReplayError> {
        Ok(self.find(id)?.info)
    }

    /// How to send recording `id` as an MCAP file.
    pub fn download(&self, id: &str) -> Result<Download, ReplayError> {
        let f = self.find(id)?;
        let (len, closing) = if f.info.complete {
            (f.info.bytes, Vec::new())
        } else {
            (f.outline.whole_end, scan::closing_records())
        };
        Ok(Download {
            file_name: format!("{id}.mcap"),
            path: f.path,
            len,
            closing,
        })
    }

    /// The statuses recorded in `[from_s, to_s)` (seconds since the recording's start), at most
    /// [`MAX_STATUSES`] of them, and the times of the video frames among them.
    pub fn statuses(&self, id: &str, from_s: f64, to_s: f64) -> Result<Window, ReplayError> {
        check_time("from", from_s)?;
        check_time("to", to_s)?;
        if to_s <= from_s {
            return Err(ReplayError::BadRequest(format!(
                "to ({to_s} s) must be after from ({from_s} s)"
            )));
        }
        if to_s - from_s > MAX_WINDOW_S {
            return Err(ReplayError::BadRequest(format!(
                "a window of {} s is longer than the {MAX_WINDOW_S} s one read may span: read it \
                 in parts",
                to_s - from_s
            )));
        }
        let mut r = self.reader(id)?;
        let (from_ns, to_ns) = (r.ns(from_s), r.ns(to_s));
        let status_topic = format!("/{}/status", r.found.info.vehicle);
        let video_topic = format!("/{}/video", r.found.info.vehicle);
        let mut statuses: Vec<(u64, serde_json::Value)> = Vec::new();
        let mut video: Vec<u64> = Vec::new();
        let chunks: Vec<ChunkRef> = r
            .found
            .outline
            .chunks
            .iter()
            .filter(|c| c.has_messages() && c.end_ns >= from_ns && c.start_ns < to_ns)
            .cloned()
            .collect();
        for chunk in &chunks {
            r.each_message(chunk, |topic, ns, data| {
                if ns < from_ns || ns >= to_ns {
                    return;
                }
                if topic == status_topic {
                    match serde_json::from_slice(data) {
                        Ok(v) => statuses.push((ns, v)),
                        Err(e) => tracing::warn!("a recorded status is not JSON: {e}"),
                    }
                } else if topic == video_topic {
                    video.push(ns);
                }
            })?;
        }
        statuses.sort_by_key(|(ns, _)| *ns);
        video.sort_unstable();
        let next_s = statuses.get(MAX_STATUSES).map(|(ns, _)| r.seconds(*ns));
        statuses.truncate(MAX_STATUSES);
        let until = next_s.map_or(to_ns, |s| r.ns(s));
        Ok(Window {
            from_s,
            to_s: next_s.unwrap_or(to_s),
            statuses: statuses
                .into_iter()
                .map(|(ns, status)| TimedStatus {
                    t_s: r.seconds(ns),
                    status,
                })
                .collect(),
            video_s: video
                .into_iter()
                .filter(|ns| *ns < until)
                .map(|ns| r.seconds(ns))
                .collect(),
            next_s,
        })
    }

    /// The last video frame recorded at or before `at_s` (seconds since the recording's start),
    /// looked for [`FRAME_LOOKBACK_S`] back.
    pub fn frame_at(&self, id: &str, at_s: f64) -> Result<Frame, ReplayError> {
        check_time("at", at_s)?;
        let mut r = self.reader(id)?;
        let at_ns = r.ns(at_s);
        let since_ns = r.ns((at_s - FRAME_LOOKBACK_S).max(0.0));
        let video_topic = format!("/{}/video", r.found.info.vehicle);
        let chunks: Vec<ChunkRef> = r
            .found
            .outline
            .chunks
            .iter()
            .filter(|c| c.has_messages() && c.start_ns <= at_ns && c.end_ns >= since_ns)
            .cloned()
            .collect();
        for chunk in chunks.iter().rev() {
            let mut best: Option<(u64, Vec<u8>)> = None;
            r.each_message(chunk, |topic, ns, data| {
                if topic == video_topic
                    && ns <= at_ns
                    && ns >= since_ns
                    && best.as_ref().is_none_or(|(b, _)| ns >= *b)
                {
                    best = Some((ns, data.to_vec()));
                }
            })?;
            if let Some((ns, data)) = best {
                let mut frame: Frame =
                    serde_json::from_slice(&data).map_err(|e| ReplayError::Unreadable {
                        id: id.to_string(),
                        reason: format!("a recorded video frame is not a CompressedImage: {e}"),
                    })?;
                frame.t_s = r.seconds(ns);
                return Ok(frame);
            }
        }
        Err(ReplayError::NoFrame {
            id: id.to_string(),
            at_s,
        })
    }

    fn reader(&self, id: &str) -> Result<ChunkFile, ReplayError> {
        let found = self.find(id)?;
        let Some((start_ns, _)) = found.info.span_ns else {
            return Err(ReplayError::Empty { id: id.to_string() });
        };
        let file = File::open(&found.path).map_err(|source| ReplayError::Io {
            id: id.to_string(),
            source,
        })?;
        let channels = found.outline.channels.clone();
        Ok(ChunkFile {
            file: BufReader::new(file),
            start_ns,
            channels,
            first_chunk_read: false,
            found,
        })
    }
}

fn check_time(name: &str, s: f64) -> Result<(), ReplayError> {
    if !s.is_finite() || !(0.0..=LATEST_S).contains(&s) {
        return Err(ReplayError::BadRequest(format!(
            "{name} must be a number of seconds from the recording's start, 0 to {LATEST_S}: got {s}"
        )));
    }
    Ok(())
}

/// The file's outline, outlined on from the cached one when the file grew.
fn outline_cached(
    cache: &mut HashMap<PathBuf, Cached>,
    path: &Path,
) -> Result<(u64, Outline), ScanError> {
    let len = std::fs::metadata(path)?.len();
    if let Some(c) = cache.get(path) {
        if c.len == len {
            return Ok((len, c.outline.clone()));
        }
    }
    // A file only ever grows while written; one that shrank was replaced: outlined anew.
    let mut outline = match cache.remove(path) {
        Some(c) if c.len < len => c.outline,
        _ => Outline::default(),
    };
    let mut file = BufReader::new(File::open(path)?);
    scan::outline(&mut file, len, &mut outline)?;
    cache.insert(
        path.to_path_buf(),
        Cached {
            len,
            outline: outline.clone(),
        },
    );
    Ok((len, outline))
}

/// One recording opened for reading its chunks.
struct ChunkFile {
    file: BufReader<File>,
    start_ns: u64,
    /// Channel id -> topic: the outline's, and those of every chunk read.
    channels: BTreeMap<u16, String>,
    first_chunk_read: bool,
    found: Found,
}

impl ChunkFile {
    fn ns(&self, s: f64) -> u64 {
        self.start_ns.saturating_add((s * 1e9).round() as u64)
    }

    fn seconds(&self, ns: u64) -> f64 {
        ns.saturating_sub(self.start_ns) as f64 * 1e-9
    }

    fn unreadable(&self, reason: impl std::fmt::Display) -> ReplayError {
        ReplayError::Unreadable {
            id: self.found.info.id.clone(),
            reason: reason.to_string(),
        }
    }

    /// Calls `each(topic, log_time_ns, data)` for every message of `chunk` whose channel is known.
    fn each_message(
        &mut self,
        chunk: &ChunkRef,
        mut each: impl FnMut(&str, u64, &[u8]),
    ) -> Result<(), ReplayError> {
        // A file written as it goes names its channels inside its first chunk, not outside.
        if !self.first_chunk_read {
            self.first_chunk_read = true;
            if let Some(first) = self.found.outline.chunks.first().cloned() {
                if first != *chunk {
                    self.each_record(&first, &mut |_, _, _| {})?;
                }
            }
        }
        self.each_record(chunk, &mut each)
    }

    fn each_record(
        &mut self,
        chunk: &ChunkRef,
        each: &mut dyn FnMut(&str, u64, &[u8]),
    ) -> Result<(), ReplayError> {
        use mcap::records::Record;
        let channels = &mut self.channels;
        let read = scan::chunk_records(&mut self.file, chunk, &mut |record| match record {
            Record::Channel(c) => {
                channels.insert(c.id, c.topic);
            }
            Record::Message { header, data } => {
                if let Some(topic) = channels.get(&header.channel_id) {
                    each(topic, header.log_time, &data);
                }
            }
            _ => {}
        });
        match read {
            Ok(()) => Ok(()),
            Err(ChunkFailure::Io(source)) => Err(ReplayError::Io {
                id: self.found.info.id.clone(),
                source,
            }),
            Err(ChunkFailure::Bad(why)) => Err(self.unreadable(why)),
        }
    }
}

#[cfg(test)]
mod tests;
