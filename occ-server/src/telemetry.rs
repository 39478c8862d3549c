//! Telemetry of every vehicle recorded to MCAP, by default. One writer thread for all vehicles (a
//! file each), fed through a bounded channel: a slow disk drops telemetry, counted and said
//! ([`DropReport`]), rather than slowing the server. (A thread per vehicle cost a hundred threads
//! woken 22 times a second each at a hundred vehicles.)
//! Files are written as `<name>.mcap.part` and renamed to `<name>.mcap` once complete (summary and
//! footer written), every ten minutes and at shutdown. A chunk is cut every second, so a crash
//! loses about a second of telemetry; the next start completes what it left
//! ([`repair_cut_recordings`]).

use crate::mcap_io::TelemetryWriter;
use crate::store::{now_unix_ns, rfc3339};
use shared::pose::Pose;
use shared::wire::protocol::Status;
use std::collections::HashMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

const ROTATE_AFTER: Duration = Duration::from_secs(600);
/// A chunk is cut (and written to the file) at least this often, so a crash loses at most about
/// this much telemetry: what is in the open chunk lives in memory only.
const CHUNK_EVERY: Duration = Duration::from_secs(1);
/// Messages waiting for the writer, all vehicles together (about 4 s of 100 vehicles' status and
/// video).
const QUEUE: usize = 8192;
/// How long the writer lets messages gather before it writes them (100 vehicles: ~110 messages).
const GATHER: Duration = Duration::from_millis(50);

enum Item {
    Status {
        ns: u64,
        raw: Vec<u8>,
        pose: Pose,
        ee: Pose,
    },
    Video {
        ns: u64,
        format: String,
        data: Vec<u8>,
    },
}

/// The writer thread and the way to it; started with the first message.
struct Writer {
    tx: SyncSender<(String, Item)>,
    thread: JoinHandle<()>,
}

/// One vehicle's open file.
struct OpenFile {
    writer: TelemetryWriter<BufWriter<File>>,
    part: PathBuf,
    since: Instant,
    flushed: Instant,
}

/// Turns the recorder's drop counter into words for the operator, at most once every
/// [`DropReport::EVERY_S`] while drops go on. Pure: the time is an argument.
#[derive(Debug, Default)]
pub struct DropReport {
    reported: u64,
    last_s: Option<f64>,
}

impl DropReport {
    pub const EVERY_S: f64 = 10.0;

    /// What to tell the operator, given the recorder's `dropped` count at `now_s`.
    pub fn check(&mut self, dropped: u64, now_s: f64) -> Option<String> {
        if dropped <= self.reported || self.last_s.is_some_and(|t| now_s - t < Self::EVERY_S) {
            return None;
        }
        let new = dropped - self.reported;
        self.reported = dropped;
        self.last_s = Some(now_s);
        Some(format!(
            "telemetry recording dropped {new} message(s) ({dropped} in all): the disk does not \
             keep up; what the console shows is complete, the recording is not"
        ))
    }
}

/// Records every vehicle's telemetry under `DATA/recordings/<vehicle>/`.
pub struct TelemetryRecorder {
    dir: PathBuf,
    writer: Mutex<Option<Writer>>,
    pub dropped: Arc<AtomicU64>,
    pub written: Arc<AtomicU64>,
}

/// Completes the recordings a crash left as `<name>.mcap.part` under `dir/<vehicle>/`: each is
/// rewritten as `<name>.mcap` with every message up to its last complete chunk (temp, fsync,
/// rename), and the part removed. Returns what it did, in words, one line per file.
pub fn repair_cut_recordings(dir: &Path) -> Vec<String> {
    let mut said = Vec::new();
    let parts = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .filter(|e| e.path().is_dir())
        .flat_map(|vehicle| {
            std::fs::read_dir(vehicle.path())
                .into_iter()
                .flatten()
                .flatten()
        })
        .map(|e| e.path())
        .filter(|p| p.to_string_lossy().ends_with(".mcap.part"));
    for part in parts {
        let done = part.with_extension("");
        let result = std::fs::read(&part)
            .map_err(anyhow::Error::from)
            .and_then(|bytes| Ok(crate::mcap_io::repair_cut(&bytes)?))
            .and_then(|(bytes, kept)| {
                crate::store::atomic_write(&done, &bytes)?;
                std::fs::remove_file(&part)?;
                Ok(kept)
            });
        said.push(match result {
            Ok(kept) => format!(
                "recording {} was cut short by a crash: completed as {} with its {kept} whole \
                 messages",
                part.display(),
                done.display()
            ),
            Err(e) => format!(
                "recording {} was cut short by a crash and cannot be read ({e:#}); kept as it is",
                part.display()
            ),
        });
    }
    said
}

impl TelemetryRecorder {
    pub fn new(dir: &Path) -> Self {
        Self {
            dir: dir.to_path_buf(),
            writer: Mutex::new(None),
            dropped: Arc::new(AtomicU64::new(0)),
            written: Arc::new(AtomicU64::new(0)),
        }
    }

    pub fn status(&self, raw: &[u8], status: &Status) {
        let item = Item::Status {
            ns: now_unix_ns(),
            raw: raw.to_vec(),
            pose: status.pose,
            ee: status.ee,
        };
        self.push(&status.vehicle, item);
    }

    pub fn video(&self, vehicle: &str, format: &str, data: &[u8]) {
        self.push(
            vehicle,
            Item::Video {
                ns: now_unix_ns(),
                format: format.to_string(),
                data: data.to_vec(),
            },
        );
    }

    fn push(&self, vehicle: &str, item: Item) {
        if !shared::wire::keys::is_valid_vehicle_id(vehicle) {
            return;
        }
        let mut writer = self.writer.lock().unwrap_or_else(|p| p.into_inner());
        let w = writer.get_or_insert_with(|| self.spawn());
        match w.tx.try_send((vehicle.to_string(), item)) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
                self.dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    fn spawn(&self) -> Writer {
        let (tx, rx) = sync_channel::<(String, Item)>(QUEUE);
        let dir = self.dir.clone();
        let written = self.written.clone();
        let thread = std::thread::spawn(move || {
            let mut files: HashMap<String, OpenFile> = HashMap::new();
            // Woken once per batch, not once per message (a hundred vehicles send ~2,200 a
            // second): once something arrives, more gathers for a moment, then all is written.
            while let Ok(first) = rx.recv() {
                std::thread::sleep(GATHER);
                for (vehicle, item) in std::iter::once(first).chain(rx.try_iter()) {
                    if write_item(&mut files, &dir, &vehicle, &item) {
                        written.fetch_add(1, Ordering::Relaxed);
                    }
                }
            }
            for (_, f) in files.drain() {
                close(f.writer, &f.part);
            }
        });
        Writer { tx, thread }
    }

    /// Completes every open file (waits for the writer thread).
    pub fn finish(&self) {
        let writer = self.writer.lock().unwrap_or_else(|p| p.into_inner()).take();
        if let Some(w) = writer {
            drop(w.tx);
            let _ = w.thread.join();
        }
    }
}

/// Writes one message into its vehicle's file (opened, or rotated after [`ROTATE_AFTER`], as
/// needed), cutting a chunk every [`CHUNK_EVERY`]; whether it was written.
fn write_item(
    files: &mut HashMap<String, OpenFile>,
    dir: &Path,
    vehicle: &str,
    item: &Item,
) -> bool {
    if files
        .get(vehicle)
        .is_some_and(|f| f.since.elapsed() > ROTATE_AFTER)
    {
        if let Some(f) = files.remove(vehicle) {
            close(f.writer, &f.part);
        }
    }
    if !files.contains_key(vehicle) {
        match open(&dir.join(vehicle), vehicle) {
            Ok(f) => {
                files.insert(vehicle.to_string(), f);
            }
            Err(e) => {
                tracing::warn!("cannot record telemetry of {vehicle}: {e}");
                return false;
            }
        }
    }
    let Some(f) = files.get_mut(vehicle) else {
        return false;
    };
    let r = match item {
        Item::Status { ns, raw, pose, ee } => f.writer.status(*ns, raw, pose, ee),
        Item::Video { ns, format, data } => f.writer.video(*ns, format, data),
    };
    if f.flushed.elapsed() >= CHUNK_EVERY {
        f.flushed = Instant::now();
        if let Err(e) = f.writer.flush() {
            tracing::warn!("telemetry of {vehicle}: {e}");
        }
    }
    match r {
        Ok(()) => true,
        Err(e) => {
            tracing::warn!("telemetry of {vehicle}: {e}");
            false
        }
    }
}

fn open(dir: &Path, vehicle: &str) -> anyhow::Result<OpenFile> {
    std::fs::create_dir_all(dir)?;
    // File names sort by time and contain no ':' (which some file systems refuse).
    let stamp = rfc3339(now_unix_ns()).replace([':', '.'], "-");
    let part = dir.join(format!("{vehicle}-{stamp}.mcap.part"));
    let file = File::create(&part)?;
    let writer = TelemetryWriter::new(BufWriter::new(file), vehicle)?;
    Ok(OpenFile {
        writer,
        part,
        since: Instant::now(),
        flushed: Instant::now(),
    })
}

fn close(w: TelemetryWriter<BufWriter<File>>, part: &Path) {
    let done = w.finish().map_err(anyhow::Error::from).and_then(|buf| {
        let file = buf.into_inner().map_err(|e| anyhow::anyhow!("{e}"))?;
        file.sync_all()?;
        Ok(())
    });
    match done {
        Ok(()) => {
            let final_path = part.with_extension("");
            if let Err(e) = std::fs::rename(part, &final_path) {
                tracing::warn!("cannot complete {}: {e}", part.display());
            } else if let Some(dir) = final_path.parent() {
                let _ = File::open(dir).and_then(|d| d.sync_all());
            }
        }
        Err(e) => tracing::warn!("cannot complete {}: {e}", part.display()),
    }
}

#[cfg(test)]
mod tests {
    use super::DropReport;

    #[test]
    fn drops_are_told_at_once_then_at_most_every_ten_seconds_with_what_came_since() {
        let mut r = DropReport::default();
        assert_eq!(r.check(0, 0.0), None);
        let first = r.check(3, 1.0).expect("the first drops are told");
        assert!(first.contains("dropped 3 message(s) (3 in all)"), "{first}");
        assert_eq!(r.check(50, 5.0), None, "not again within 10 s");
        let next = r.check(60, 11.0).expect("told again after 10 s");
        assert!(next.contains("dropped 57 message(s) (60 in all)"), "{next}");
        assert_eq!(r.check(60, 30.0), None, "nothing new, nothing said");
    }
}
