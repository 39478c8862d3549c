//! The command gate's high-water mark on disk, so that a restarted vehicle still refuses commands
//! captured before the restart, and the clock-based first sequence number of what it signs.
//!
//! The file holds one decimal number and a newline. It is replaced with temp, fsync, rename, fsync
//! of the folder: after a crash it holds either the old number or the new one, never a torn one.

use anyhow::{anyhow, Context};
use std::path::Path;

/// The highest command sequence number accepted before, or `None` when the file does not exist
/// yet (a vehicle's first start).
pub fn load(path: &Path) -> anyhow::Result<Option<u64>> {
    match std::fs::read_to_string(path) {
        Ok(text) => text.trim().parse::<u64>().map(Some).map_err(|_| {
            anyhow!(
                "{} does not hold a sequence number ({:?}); remove it only if no command \
                 captured before could be replayed",
                path.display(),
                text.trim()
            )
        }),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(e).with_context(|| format!("cannot read {}", path.display())),
    }
}

/// Replaces the stored number durably.
pub fn save(path: &Path, highest: u64) -> anyhow::Result<()> {
    crate::durable::replace(path, format!("{highest}\n").as_bytes())
        .with_context(|| format!("cannot write {}", path.display()))
}

/// Writes the high-water mark on its own thread, so that the control tick never waits for an
/// fsync (a slow disk would otherwise stretch the tick while teleoperation sends 25 commands a
/// second). The tick hands over each new mark and holds the replies of that tick until the mark
/// is durable ([`GateWriter::durable`]): no acknowledgement leaves before the number that makes
/// its command unreplayable is on disk.
pub struct GateWriter {
    marks: std::sync::mpsc::Sender<u64>,
    durable: std::sync::Arc<std::sync::atomic::AtomicU64>,
    failure: std::sync::Arc<std::sync::Mutex<Option<String>>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl GateWriter {
    /// Starts the writer; `floor` is what the file holds already (0 when nothing).
    pub fn start(path: &Path, floor: u64) -> anyhow::Result<Self> {
        use std::sync::atomic::{AtomicU64, Ordering};
        use std::sync::{Arc, Mutex};
        let (marks, rx) = std::sync::mpsc::channel::<u64>();
        let durable = Arc::new(AtomicU64::new(floor));
        let failure = Arc::new(Mutex::new(None));
        let (path, d, f) = (path.to_path_buf(), durable.clone(), failure.clone());
        let thread = std::thread::Builder::new()
            .name("gate-state".into())
            .spawn(move || {
                // Coalesce: only the newest mark matters, each write replaces the file.
                while let Ok(first) = rx.recv() {
                    let mark = rx.try_iter().fold(first, u64::max);
                    if let Err(e) = save(&path, mark) {
                        if let Ok(mut slot) = f.lock() {
                            *slot = Some(format!("{e:#}"));
                        }
                        return;
                    }
                    d.fetch_max(mark, Ordering::Release);
                }
            })
            .context("cannot start the gate-state writer")?;
        Ok(Self {
            marks,
            durable,
            failure,
            thread: Some(thread),
        })
    }

    /// Hands over a new high-water mark; it is written as soon as the writer is free.
    pub fn write(&self, mark: u64) -> anyhow::Result<()> {
        self.check()?;
        self.marks
            .send(mark)
            .map_err(|_| anyhow!("the gate-state writer stopped"))
    }

    /// The highest mark known to be on disk.
    pub fn durable(&self) -> u64 {
        self.durable.load(std::sync::atomic::Ordering::Acquire)
    }

    /// The writer's failure, if it failed: the vehicle must stop accepting commands then.
    pub fn check(&self) -> anyhow::Result<()> {
        match self.failure.lock() {
            Ok(slot) => slot.as_ref().map_or(Ok(()), |e| Err(anyhow!("{e}"))),
            Err(_) => Err(anyhow!("the gate-state writer panicked")),
        }
    }
}

impl GateWriter {
    /// Waits for the last mark handed over to reach the disk and returns it (an error when a
    /// write failed).
    pub fn finish(mut self) -> anyhow::Result<u64> {
        self.join();
        self.check()?;
        Ok(self.durable())
    }

    fn join(&mut self) {
        let (closed, _) = std::sync::mpsc::channel();
        drop(std::mem::replace(&mut self.marks, closed));
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for GateWriter {
    fn drop(&mut self) {
        self.join();
    }
}

/// Microseconds since the Unix epoch: the first sequence number of a run's signed status and
/// replies, so that a restarted vehicle numbers above everything it sent before.
pub fn clock_seq() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(1, |d| d.as_micros() as u64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_number_survives_and_a_damaged_file_is_named() {
        let dir = crate::durable::empty_test_dir("gate-state");
        let path = dir.join("rov-1.gate");
        assert_eq!(load(&path).unwrap(), None);
        save(&path, 1_765_560_000_123_457).unwrap();
        save(&path, 1_765_560_000_123_458).unwrap();
        assert_eq!(load(&path).unwrap(), Some(1_765_560_000_123_458));
        assert!(!dir.join("rov-1.gate.tmp").exists());
        std::fs::write(&path, "12a\n").unwrap();
        let err = load(&path).unwrap_err().to_string();
        assert!(err.contains("rov-1.gate") && err.contains("12a"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_writer_makes_every_mark_durable_and_reports_a_failed_write() {
        let dir = crate::durable::empty_test_dir("gate-writer");
        let path = dir.join("rov-1.gate");
        let writer = GateWriter::start(&path, 0).unwrap();
        for mark in [5, 9, 7, 12] {
            writer.write(mark).unwrap();
        }
        let t0 = std::time::Instant::now();
        while writer.durable() < 12 && t0.elapsed().as_secs() < 10 {
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        assert_eq!(writer.durable(), 12);
        writer.write(15).unwrap();
        assert_eq!(writer.finish().unwrap(), 15);
        assert_eq!(load(&path).unwrap(), Some(15));

        // A folder that does not exist: the write fails and the next hand-over says so.
        let missing = dir.join("no-such-folder").join("rov-1.gate");
        let writer = GateWriter::start(&missing, 3).unwrap();
        writer.write(4).unwrap();
        let t0 = std::time::Instant::now();
        while writer.check().is_ok() && t0.elapsed().as_secs() < 10 {
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        let err = writer.write(5).unwrap_err().to_string();
        assert!(err.contains("no-such-folder"), "{err}");
        assert_eq!(writer.durable(), 3);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
