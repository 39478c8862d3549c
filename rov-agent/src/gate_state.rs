//! The command gate's high-water mark on disk, so that a restarted vehicle still refuses commands
//! captured before the restart, and the clock-based first sequence number of what it signs.
//!
//! The file holds one decimal number and a newline. It is replaced with temp, fsync, rename, fsync
//! of the folder: after a crash it holds either the old number or the new one, never a torn one.

use anyhow::{anyhow, Context};
use std::io::Write;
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
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let tmp = path.with_extension("tmp");
    let write = || -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        writeln!(f, "{highest}")?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)?;
        std::fs::File::open(dir)?.sync_all()
    };
    write().with_context(|| format!("cannot write {}", path.display()))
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
        let dir = std::env::temp_dir().join(format!("gate-state-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("rov-1.gate");
        let _ = std::fs::remove_file(&path);
        assert_eq!(load(&path).unwrap(), None);
        save(&path, 1_765_560_000_123_457).unwrap();
        save(&path, 1_765_560_000_123_458).unwrap();
        assert_eq!(load(&path).unwrap(), Some(1_765_560_000_123_458));
        assert!(!path.with_extension("tmp").exists());
        std::fs::write(&path, "12a\n").unwrap();
        let err = load(&path).unwrap_err().to_string();
        assert!(err.contains("rov-1.gate") && err.contains("12a"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
