//! The data folder: demonstrations (one MCAP file each), skills (one JSON file each), telemetry
//! recordings and the operator token.
//!
//! Layout under `--data DIR`:
//! ```text
//! demonstrations/<id>.mcap     one demonstration, samples + Foxglove poses + metadata record
//! skills/<id>.json             {"id","name","method","created","demonstrations","report","skill"}
//! recordings/<vehicle>/...     telemetry of every vehicle, MCAP
//! operator-token               the generated operator token (mode 0600)
//! commands.journal             every accepted command and its states (`crate::journal`)
//! ```
//! Every file is written atomically (temporary file in the same folder, fsync, rename, fsync of the
//! folder), so a crash leaves either the old file or the new one, never half of one. The index is
//! kept in memory and rebuilt from the folder at start-up.

use crate::mcap_io::{self, DemoMeta};
use serde::{Deserialize, Serialize};
use shared::learning::demo::Trajectory;
use shared::models::scene::Scene;
use std::collections::BTreeMap;
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::RwLock;
use thiserror::Error;

/// The work site's file in the data folder.
pub const SCENE_FILE: &str = "scene.json";

#[derive(Debug, Error)]
pub enum StoreError {
    #[error("data folder {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{0}")]
    Encode(String),
    #[error("unknown demonstration {0}")]
    UnknownDemo(String),
    #[error("unknown skill {0}")]
    UnknownSkill(String),
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> StoreError + '_ {
    move |source| StoreError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Writes `bytes` to `path` so that `path` holds either its old content or all of `bytes`.
pub fn atomic_write(path: &Path, bytes: &[u8]) -> Result<(), StoreError> {
    let dir = path.parent().unwrap_or(Path::new("."));
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("file");
    let tmp = dir.join(format!(".{name}.tmp-{:016x}", rand::random::<u64>()));
    let result = (|| {
        let mut f = fs::File::create(&tmp).map_err(io_err(&tmp))?;
        f.write_all(bytes).map_err(io_err(&tmp))?;
        f.sync_all().map_err(io_err(&tmp))?;
        drop(f);
        fs::rename(&tmp, path).map_err(io_err(path))?;
        // The rename is durable only once the folder's entry is on disk.
        fs::File::open(dir)
            .and_then(|d| d.sync_all())
            .map_err(io_err(dir))
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result
}

/// A demonstration in the store.
#[derive(Debug, Clone)]
pub struct StoredDemo {
    pub meta: DemoMeta,
    pub trajectory: Trajectory,
}

/// The summary row of `GET /demonstrations`.
#[derive(Debug, Clone, Serialize)]
pub struct DemoSummary {
    pub id: String,
    pub name: String,
    pub samples: usize,
    pub duration_s: f64,
    pub created: String,
    pub source: String,
}

impl StoredDemo {
    pub fn summary(&self) -> DemoSummary {
        DemoSummary {
            id: self.meta.id.clone(),
            name: self.meta.name.clone(),
            samples: self.trajectory.len(),
            duration_s: self.trajectory.duration(),
            created: self.meta.created.clone(),
            source: self.meta.source.clone(),
        }
    }
}

/// A learned skill as stored: the skill itself (the learning core's versioned JSON) and what the
/// API shows about it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StoredSkill {
    pub id: String,
    pub name: String,
    pub method: String,
    pub created: String,
    pub demonstrations: Vec<String>,
    pub report: serde_json::Value,
    /// The skill file exactly as the learning core wrote it.
    pub skill: String,
}

pub struct Store {
    root: PathBuf,
    demos: RwLock<BTreeMap<String, StoredDemo>>,
    skills: RwLock<BTreeMap<String, StoredSkill>>,
}

/// Problems found while loading the folder; they are reported at start-up, not fatal.
pub type LoadWarnings = Vec<String>;

impl Store {
    /// Opens (creating if needed) the data folder and loads its index.
    pub fn open(root: &Path) -> Result<(Self, LoadWarnings), StoreError> {
        for sub in ["demonstrations", "skills", "recordings"] {
            let p = root.join(sub);
            fs::create_dir_all(&p).map_err(io_err(&p))?;
        }
        let mut warnings = Vec::new();
        let mut demos = BTreeMap::new();
        let demo_dir = root.join("demonstrations");
        for path in list_files(&demo_dir, "mcap")? {
            match fs::read(&path)
                .map_err(|e| e.to_string())
                .and_then(|b| mcap_io::demonstrations_from_mcap(&b).map_err(|e| e.to_string()))
            {
                Ok(mut read) if read.len() == 1 => {
                    let d = read.remove(0);
                    match d.meta {
                        Some(meta) if d.trajectory.validate(0).is_ok() => {
                            demos.insert(
                                meta.id.clone(),
                                StoredDemo {
                                    meta,
                                    trajectory: d.trajectory,
                                },
                            );
                        }
                        _ => warnings.push(format!(
                            "{}: not a demonstration written by this server; skipped",
                            path.display()
                        )),
                    }
                }
                Ok(_) => warnings.push(format!(
                    "{}: more than one demonstration; skipped",
                    path.display()
                )),
                Err(e) => warnings.push(format!("{}: {e}; skipped", path.display())),
            }
        }
        let mut skills = BTreeMap::new();
        for path in list_files(&root.join("skills"), "json")? {
            match fs::read(&path)
                .map_err(|e| e.to_string())
                .and_then(|b| serde_json::from_slice::<StoredSkill>(&b).map_err(|e| e.to_string()))
            {
                Ok(s) => {
                    skills.insert(s.id.clone(), s);
                }
                Err(e) => warnings.push(format!("{}: {e}; skipped", path.display())),
            }
        }
        let store = Self {
            root: root.to_path_buf(),
            demos: RwLock::new(demos),
            skills: RwLock::new(skills),
        };
        Ok((store, warnings))
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    pub fn recordings_dir(&self) -> PathBuf {
        self.root.join("recordings")
    }

    fn demo_path(&self, id: &str) -> PathBuf {
        self.root.join("demonstrations").join(format!("{id}.mcap"))
    }

    fn skill_path(&self, id: &str) -> PathBuf {
        self.root.join("skills").join(format!("{id}.json"))
    }

    /// Stores demonstrations, all or none: every file is encoded first; if writing one fails, the
    /// ones already written by this call are removed again.
    pub fn add_demos(&self, demos: Vec<StoredDemo>) -> Result<Vec<String>, StoreError> {
        let encoded = demos
            .iter()
            .map(|d| {
                mcap_io::demonstration_to_mcap(&d.meta, &d.trajectory)
                    .map_err(|e| StoreError::Encode(e.to_string()))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let mut written = Vec::new();
        for (d, bytes) in demos.iter().zip(&encoded) {
            let path = self.demo_path(&d.meta.id);
            if let Err(e) = atomic_write(&path, bytes) {
                for p in &written {
                    let _ = fs::remove_file(p);
                }
                return Err(e);
            }
            written.push(path);
        }
        let mut index = self.demos.write().unwrap_or_else(|p| p.into_inner());
        let ids = demos.iter().map(|d| d.meta.id.clone()).collect();
        for d in demos {
            index.insert(d.meta.id.clone(), d);
        }
        Ok(ids)
    }

    pub fn demo(&self, id: &str) -> Option<StoredDemo> {
        self.demos
            .read()
            .unwrap_or_else(|p| p.into_inner())
            .get(id)
            .cloned()
    }

    pub fn demo_count(&self) -> usize {
        self.demos.read().unwrap_or_else(|p| p.into_inner()).len()
    }

    /// Summaries, oldest first.
    pub fn demo_summaries(&self) -> Vec<DemoSummary> {
        let index = self.demos.read().unwrap_or_else(|p| p.into_inner());
        let mut rows: Vec<_> = index
            .values()
            .map(|d| (d.meta.created_unix_ns, d.summary()))
            .collect();
        rows.sort_by(|a, b| a.0.cmp(&b.0).then_with(|| a.1.id.cmp(&b.1.id)));
        rows.into_iter().map(|(_, s)| s).collect()
    }

    /// The stored MCAP file of a demonstration, as on disk.
    pub fn demo_mcap(&self, id: &str) -> Result<Vec<u8>, StoreError> {
        if self.demo(id).is_none() {
            return Err(StoreError::UnknownDemo(id.to_string()));
        }
        let path = self.demo_path(id);
        fs::read(&path).map_err(io_err(&path))
    }

    pub fn delete_demo(&self, id: &str) -> Result<(), StoreError> {
        let mut index = self.demos.write().unwrap_or_else(|p| p.into_inner());
        if !index.contains_key(id) {
            return Err(StoreError::UnknownDemo(id.to_string()));
        }
        let path = self.demo_path(id);
        fs::remove_file(&path).map_err(io_err(&path))?;
        index.remove(id);
        Ok(())
    }

    /// The work site kept in the data folder (`scene.json`), if any. A file that does not load is
    /// an error naming it, never silently replaced by the default site.
    pub fn load_scene(&self) -> Result<Option<Scene>, StoreError> {
        let path = self.root.join(SCENE_FILE);
        let text = match fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(io_err(&path)(e)),
        };
        serde_json::from_str(&text)
            .map(Some)
            .map_err(|e| StoreError::Encode(format!("{}: {e}", path.display())))
    }

    /// Keeps the work site in the data folder, atomically.
    pub fn save_scene(&self, scene: &Scene) -> Result<(), StoreError> {
        let bytes =
            serde_json::to_vec_pretty(scene).map_err(|e| StoreError::Encode(e.to_string()))?;
        atomic_write(&self.root.join(SCENE_FILE), &bytes)
    }

    pub fn add_skill(&self, skill: StoredSkill) -> Result<(), StoreError> {
        let bytes =
            serde_json::to_vec_pretty(&skill).map_err(|e| StoreError::Encode(e.to_string()))?;
        atomic_write(&self.skill_path(&skill.id), &bytes)?;
        self.skills
            .write()
            .unwrap_or_else(|p| p.into_inner())
            .insert(skill.id.clone(), skill);
        Ok(())
    }

    pub fn skill(&self, id: &str) -> Option<StoredSkill> {
        self.skills
            .read()
            .unwrap_or_else(|p| p.into_inner())
            .get(id)
            .cloned()
    }

    /// Skills, oldest first.
    pub fn skills(&self) -> Vec<StoredSkill> {
        let mut all: Vec<_> = self
            .skills
            .read()
            .unwrap_or_else(|p| p.into_inner())
            .values()
            .cloned()
            .collect();
        all.sort_by(|a, b| a.created.cmp(&b.created).then_with(|| a.id.cmp(&b.id)));
        all
    }

    pub fn delete_skill(&self, id: &str) -> Result<(), StoreError> {
        let mut index = self.skills.write().unwrap_or_else(|p| p.into_inner());
        if !index.contains_key(id) {
            return Err(StoreError::UnknownSkill(id.to_string()));
        }
        let path = self.skill_path(id);
        fs::remove_file(&path).map_err(io_err(&path))?;
        index.remove(id);
        Ok(())
    }
}

fn list_files(dir: &Path, ext: &str) -> Result<Vec<PathBuf>, StoreError> {
    let mut out = Vec::new();
    for entry in fs::read_dir(dir).map_err(io_err(dir))? {
        let path = entry.map_err(io_err(dir))?.path();
        let hidden = path
            .file_name()
            .and_then(|n| n.to_str())
            .is_some_and(|n| n.starts_with('.'));
        if !hidden && path.extension().and_then(|e| e.to_str()) == Some(ext) {
            out.push(path);
        }
    }
    out.sort();
    Ok(out)
}

/// A new random id with a readable prefix, e.g. `demo-3f9a0c1d2b7e`.
pub fn new_id(prefix: &str) -> String {
    format!("{prefix}-{:012x}", rand::random::<u64>() & 0xffff_ffff_ffff)
}

/// Unix time now in nanoseconds (the server's wall clock; the only place the store reads it).
pub fn now_unix_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

/// RFC 3339 UTC with millisecond precision for a Unix time in nanoseconds.
/// The proleptic Gregorian (year, month, day) of a day count since 1970-01-01 (H. Hinnant's
/// civil-from-days algorithm).
pub fn civil_from_days(days: i64) -> (i64, u32, u32) {
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    (year, month as u32, day as u32)
}

pub fn rfc3339(unix_ns: u64) -> String {
    let secs = unix_ns / 1_000_000_000;
    let millis = (unix_ns / 1_000_000) % 1000;
    let rem = secs % 86_400;
    let (year, month, day) = civil_from_days((secs / 86_400) as i64);
    format!(
        "{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}.{millis:03}Z",
        rem / 3600,
        (rem % 3600) / 60,
        rem % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rfc3339_matches_known_dates() {
        assert_eq!(rfc3339(0), "1970-01-01T00:00:00.000Z");
        assert_eq!(rfc3339(951_782_400_000_000_000), "2000-02-29T00:00:00.000Z");
        assert_eq!(
            rfc3339(1_767_225_600_123_000_000),
            "2026-01-01T00:00:00.123Z"
        );
    }

    #[test]
    fn atomic_write_replaces_and_leaves_no_temporary_file() {
        let dir = std::env::temp_dir().join(format!("occ-store-{}", rand::random::<u64>()));
        fs::create_dir_all(&dir).unwrap();
        let p = dir.join("a.json");
        atomic_write(&p, b"one").unwrap();
        atomic_write(&p, b"two").unwrap();
        assert_eq!(fs::read(&p).unwrap(), b"two");
        assert_eq!(fs::read_dir(&dir).unwrap().count(), 1);
        fs::remove_dir_all(&dir).unwrap();
    }
}
