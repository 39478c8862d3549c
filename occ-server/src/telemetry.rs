//! Telemetry of every vehicle recorded to MCAP, by default. One writer thread per vehicle, fed
//! through a bounded channel (a slow disk drops telemetry, counted, rather than slowing the server).
//! Files are written as `<name>.mcap.part` and renamed to `<name>.mcap` once complete (summary and
//! footer written), every ten minutes and at shutdown. A chunk is cut every second, so a crash
//! loses about a second of telemetry; the next start completes what it left
//! ([`repair_cut_recordings`]).

use crate::mcap_io::TelemetryWriter;
use crate::store::{now_unix_ns, rfc3339};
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
const QUEUE: usize = 2048;

enum Item {
    Status {
        ns: u64,
        raw: Vec<u8>,
        status: Box<Status>,
    },
    Video {
        ns: u64,
        format: String,
        data: Vec<u8>,
    },
}

struct VehicleRecorder {
    tx: SyncSender<Item>,
    thread: JoinHandle<()>,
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
    vehicles: Mutex<HashMap<String, VehicleRecorder>>,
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
            vehicles: Mutex::new(HashMap::new()),
            dropped: Arc::new(AtomicU64::new(0)),
            written: Arc::new(AtomicU64::new(0)),
        }
    }

    pub fn status(&self, raw: &[u8], status: &Status) {
        let item = Item::Status {
            ns: now_unix_ns(),
            raw: raw.to_vec(),
            status: Box::new(status.clone()),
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
        let mut map = self.vehicles.lock().unwrap_or_else(|p| p.into_inner());
        let rec = map
            .entry(vehicle.to_string())
            .or_insert_with(|| self.spawn(vehicle));
        match rec.tx.try_send(item) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
                self.dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    fn spawn(&self, vehicle: &str) -> VehicleRecorder {
        let (tx, rx) = sync_channel::<Item>(QUEUE);
        let dir = self.dir.join(vehicle);
        let vehicle = vehicle.to_string();
        let written = self.written.clone();
        let thread = std::thread::spawn(move || {
            let mut current: Option<(TelemetryWriter<BufWriter<File>>, PathBuf, Instant)> = None;
            let mut flushed = Instant::now();
            for item in rx {
                if current
                    .as_ref()
                    .is_some_and(|(_, _, since)| since.elapsed() > ROTATE_AFTER)
                {
                    if let Some((w, part, _)) = current.take() {
                        close(w, &part);
                    }
                }
                if current.is_none() {
                    match open(&dir, &vehicle) {
                        Ok(c) => current = Some(c),
                        Err(e) => {
                            tracing::warn!("cannot record telemetry of {vehicle}: {e}");
                            continue;
                        }
                    }
                }
                let Some((w, _, _)) = current.as_mut() else {
                    continue;
                };
                let r = match &item {
                    Item::Status { ns, raw, status } => w.status(*ns, raw, status),
                    Item::Video { ns, format, data } => w.video(*ns, format, data),
                };
                match r {
                    Ok(()) => {
                        written.fetch_add(1, Ordering::Relaxed);
                    }
                    Err(e) => tracing::warn!("telemetry of {vehicle}: {e}"),
                }
                if flushed.elapsed() >= CHUNK_EVERY {
                    flushed = Instant::now();
                    if let Err(e) = w.flush() {
                        tracing::warn!("telemetry of {vehicle}: {e}");
                    }
                }
            }
            if let Some((w, part, _)) = current.take() {
                close(w, &part);
            }
        });
        VehicleRecorder { tx, thread }
    }

    /// Completes every open file (waits for the writer threads).
    pub fn finish(&self) {
        let all: Vec<VehicleRecorder> = self
            .vehicles
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .drain()
            .map(|(_, r)| r)
            .collect();
        for r in all {
            drop(r.tx);
            let _ = r.thread.join();
        }
    }
}

fn open(
    dir: &Path,
    vehicle: &str,
) -> anyhow::Result<(TelemetryWriter<BufWriter<File>>, PathBuf, Instant)> {
    std::fs::create_dir_all(dir)?;
    // File names sort by time and contain no ':' (which some file systems refuse).
    let stamp = rfc3339(now_unix_ns()).replace([':', '.'], "-");
    let part = dir.join(format!("{vehicle}-{stamp}.mcap.part"));
    let file = File::create(&part)?;
    let w = TelemetryWriter::new(BufWriter::new(file), vehicle)?;
    Ok((w, part, Instant::now()))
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
