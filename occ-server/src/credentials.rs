//! Vehicle credentials in the data folder: `DATA/vehicles/<id>.key` holds a provisioned vehicle's
//! key (256 random bits, hex, mode 0600); revoking renames it to `<id>.revoked`, which keeps the
//! record that the id was ours and is refused now. Written with temp, fsync, rename
//! (`store::atomic_write`). `occ-server vehicles add | list | revoke` and the running server read
//! the same folder; the server looks at it again every second, so provisioning needs no restart.

use crate::ground::KeyStore;
use crate::store::{atomic_write, StoreError};
use shared::wire::keys::is_valid_vehicle_id;
use shared::wire::protocol::{AuthKey, AuthKeyError};
use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::time::SystemTime;

const KEY: &str = "key";
const REVOKED: &str = "revoked";

#[derive(Debug, thiserror::Error)]
pub enum CredentialsError {
    #[error("invalid vehicle id `{0}` (letters, digits, - _ . only, up to 64)")]
    BadId(String),
    #[error("vehicle {0} is already provisioned ({1}); revoke it first to give it a new key")]
    Exists(String, PathBuf),
    #[error("vehicle {0} is not provisioned here")]
    Unknown(String),
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path} does not hold a key: {source}")]
    BadKey { path: PathBuf, source: AuthKeyError },
    #[error(transparent)]
    Store(#[from] StoreError),
}

/// Whether a listed vehicle may be commanded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Standing {
    Provisioned,
    Revoked,
}

/// One vehicle in the folder.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Entry {
    pub id: String,
    pub standing: Standing,
    pub path: PathBuf,
}

/// The credentials folder of one data folder.
#[derive(Debug, Clone)]
pub struct Credentials {
    dir: PathBuf,
}

impl Credentials {
    pub fn new(data: &Path) -> Self {
        Self {
            dir: data.join("vehicles"),
        }
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    fn path(&self, id: &str, ext: &str) -> PathBuf {
        self.dir.join(format!("{id}.{ext}"))
    }

    fn io(path: &Path) -> impl FnOnce(std::io::Error) -> CredentialsError + '_ {
        move |source| CredentialsError::Io {
            path: path.to_path_buf(),
            source,
        }
    }

    /// Creates vehicle `id`'s key and returns the key file's path. A revoked id gets a new key.
    pub fn add(&self, id: &str) -> Result<PathBuf, CredentialsError> {
        if !is_valid_vehicle_id(id) {
            return Err(CredentialsError::BadId(id.to_string()));
        }
        let path = self.path(id, KEY);
        if path.exists() {
            return Err(CredentialsError::Exists(id.to_string(), path));
        }
        std::fs::create_dir_all(&self.dir).map_err(Self::io(&self.dir))?;
        let key: [u8; 32] = rand::random();
        write_private(&path, &format!("{}\n", hex::encode(key)))?;
        let revoked = self.path(id, REVOKED);
        if revoked.exists() {
            std::fs::remove_file(&revoked).map_err(Self::io(&revoked))?;
        }
        Ok(path)
    }

    /// The key of `id`, created when it has none yet (the all-in-one server's own vehicles).
    pub fn ensure(&self, id: &str) -> Result<AuthKey, CredentialsError> {
        let path = self.path(id, KEY);
        if !path.exists() {
            self.add(id)?;
        }
        read_key(&path)
    }

    /// Revokes `id`: its traffic is dropped and commands to it are refused from the server's next
    /// look at the folder (within a second).
    pub fn revoke(&self, id: &str) -> Result<PathBuf, CredentialsError> {
        let path = self.path(id, KEY);
        if !path.exists() {
            return Err(CredentialsError::Unknown(id.to_string()));
        }
        let revoked = self.path(id, REVOKED);
        std::fs::rename(&path, &revoked).map_err(Self::io(&revoked))?;
        std::fs::File::open(&self.dir)
            .and_then(|d| d.sync_all())
            .map_err(Self::io(&self.dir))?;
        Ok(revoked)
    }

    /// Every vehicle in the folder, by id.
    pub fn list(&self) -> Result<Vec<Entry>, CredentialsError> {
        let mut out = BTreeMap::new();
        let entries = match std::fs::read_dir(&self.dir) {
            Ok(e) => e,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
            Err(e) => return Err(Self::io(&self.dir)(e)),
        };
        for entry in entries {
            let path = entry.map_err(Self::io(&self.dir))?.path();
            let (Some(id), Some(ext)) = (
                path.file_stem().and_then(|s| s.to_str()),
                path.extension().and_then(|s| s.to_str()),
            ) else {
                continue;
            };
            let standing = match ext {
                KEY => Standing::Provisioned,
                REVOKED => Standing::Revoked,
                _ => continue,
            };
            if !is_valid_vehicle_id(id) {
                continue;
            }
            // A key file wins over a stale revoked record of the same id (re-provisioned).
            let e = out.entry(id.to_string()).or_insert(Entry {
                id: id.to_string(),
                standing,
                path: path.clone(),
            });
            if standing == Standing::Provisioned {
                e.standing = standing;
                e.path = path;
            }
        }
        Ok(out.into_values().collect())
    }

    /// The keys to verify and sign with, and the revoked ids.
    pub fn load(&self) -> Result<(HashMap<String, AuthKey>, HashSet<String>), CredentialsError> {
        let mut keys = HashMap::new();
        let mut revoked = HashSet::new();
        for e in self.list()? {
            match e.standing {
                Standing::Provisioned => {
                    keys.insert(e.id, read_key(&e.path)?);
                }
                Standing::Revoked => {
                    revoked.insert(e.id);
                }
            }
        }
        Ok((keys, revoked))
    }

    /// A key store with these credentials and an optional site secret (for vehicles not listed).
    pub fn key_store(&self, site_secret: Option<Vec<u8>>) -> Result<KeyStore, CredentialsError> {
        let (vehicles, revoked) = self.load()?;
        Ok(KeyStore {
            vehicles,
            revoked,
            site_secret,
        })
    }

    /// Changes whenever a file is added, removed or rewritten: the server reloads when it does.
    pub fn fingerprint(&self) -> Vec<(PathBuf, Option<SystemTime>)> {
        let Ok(entries) = std::fs::read_dir(&self.dir) else {
            return Vec::new();
        };
        let mut out: Vec<_> = entries
            .filter_map(Result::ok)
            .map(|e| (e.path(), e.metadata().ok().and_then(|m| m.modified().ok())))
            .collect();
        out.sort();
        out
    }
}

fn read_key(path: &Path) -> Result<AuthKey, CredentialsError> {
    let text = std::fs::read_to_string(path).map_err(Credentials::io(path))?;
    AuthKey::from_hex(&text).map_err(|source| CredentialsError::BadKey {
        path: path.to_path_buf(),
        source,
    })
}

/// A durable write readable by the owner only.
pub fn write_private(path: &Path, text: &str) -> Result<(), CredentialsError> {
    atomic_write(path, text.as_bytes())?;
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o600))
            .map_err(Credentials::io(path))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn add_list_revoke_and_add_again() {
        let data = std::env::temp_dir().join(format!("occ-credentials-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&data);
        let c = Credentials::new(&data);
        assert!(c.list().unwrap().is_empty());
        let path = c.add("rov-2").unwrap();
        assert!(matches!(c.add("rov-2"), Err(CredentialsError::Exists(..))));
        assert!(matches!(c.add("rov 2"), Err(CredentialsError::BadId(_))));
        let first = read_key(&path).unwrap();
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = std::fs::metadata(&path).unwrap().permissions().mode();
            assert_eq!(mode & 0o777, 0o600);
        }
        let (keys, revoked) = c.load().unwrap();
        assert_eq!(keys.get("rov-2"), Some(&first));
        assert!(revoked.is_empty());

        let before = c.fingerprint();
        c.revoke("rov-2").unwrap();
        assert_ne!(c.fingerprint(), before);
        assert!(matches!(
            c.revoke("rov-2"),
            Err(CredentialsError::Unknown(_))
        ));
        let store = c.key_store(None).unwrap();
        assert!(store.key_for("rov-2").is_none() && store.is_revoked("rov-2"));
        assert_eq!(c.list().unwrap()[0].standing, Standing::Revoked);

        c.add("rov-2").unwrap();
        let store = c.key_store(None).unwrap();
        let second = store.key_for("rov-2").unwrap();
        assert_ne!(second, first, "a re-provisioned vehicle gets a new key");
        assert!(!store.is_revoked("rov-2"));
        std::fs::write(c.dir().join("rov-3.key"), "not hex\n").unwrap();
        let err = c.load().unwrap_err().to_string();
        assert!(err.contains("rov-3.key"), "{err}");
        std::fs::remove_dir_all(&data).unwrap();
    }
}
