//! Operator access: the operator token (compared in constant time, never logged) and the
//! per-vehicle control lease (one operator in control at a time; takeover only on explicit request).

use crate::error::ApiError;
use sha2::{Digest, Sha256};
use std::collections::HashMap;
use std::path::Path;
use std::sync::Mutex;
use subtle::ConstantTimeEq;

/// The operator token. Only its SHA-256 digest is kept for comparison, so the comparison is over
/// fixed-length values and takes the same time whatever the candidate is.
pub struct OperatorToken {
    digest: [u8; 32],
}

impl OperatorToken {
    pub fn new(token: &str) -> Self {
        Self {
            digest: Sha256::digest(token.as_bytes()).into(),
        }
    }

    pub fn matches(&self, candidate: &str) -> bool {
        let d: [u8; 32] = Sha256::digest(candidate.as_bytes()).into();
        d.ct_eq(&self.digest).into()
    }

    /// Checks an `Authorization: Bearer TOKEN` header value.
    pub fn check_header(&self, header: Option<&str>) -> Result<(), ApiError> {
        match header.and_then(|h| h.strip_prefix("Bearer ")) {
            Some(t) if self.matches(t.trim()) => Ok(()),
            _ => Err(ApiError::unauthorized()),
        }
    }
}

/// A fresh random token: 32 hex characters (128 bits) from the OS-seeded thread RNG.
pub fn generate_token() -> String {
    format!(
        "{:016x}{:016x}",
        rand::random::<u64>(),
        rand::random::<u64>()
    )
}

/// Writes the generated token to `DATA/operator-token`, readable by the owner only.
pub fn write_token_file(data: &Path, token: &str) -> std::io::Result<std::path::PathBuf> {
    let path = data.join("operator-token");
    crate::store::atomic_write(&path, format!("{token}\n").as_bytes())
        .map_err(std::io::Error::other)?;
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600))?;
    }
    Ok(path)
}

#[derive(Debug, Clone, PartialEq)]
pub struct Lease {
    pub lease: String,
    pub operator: String,
}

/// Who controls which vehicle.
#[derive(Default)]
pub struct Leases {
    by_vehicle: Mutex<HashMap<String, Lease>>,
}

impl Leases {
    /// Takes control of `vehicle` for `operator`. Held by someone else: 409 unless `takeover`.
    /// The same operator asking again gets its lease renewed (a new id).
    pub fn acquire(
        &self,
        vehicle: &str,
        operator: &str,
        takeover: bool,
    ) -> Result<Lease, ApiError> {
        let mut map = self.by_vehicle.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(current) = map.get(vehicle) {
            if current.operator != operator && !takeover {
                return Err(ApiError::conflict(format!(
                    "vehicle {vehicle} is controlled by {}; send \"takeover\": true to take control",
                    current.operator
                )));
            }
        }
        let lease = Lease {
            lease: crate::store::new_id("lease"),
            operator: operator.to_string(),
        };
        map.insert(vehicle.to_string(), lease.clone());
        Ok(lease)
    }

    /// Releases control; true when there was a lease.
    pub fn release(&self, vehicle: &str) -> bool {
        self.by_vehicle
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .remove(vehicle)
            .is_some()
    }

    /// Every lease, for the standby OCC (carried in the heartbeats).
    pub fn list(&self) -> Vec<crate::ground::peer::ControlLease> {
        let map = self.by_vehicle.lock().unwrap_or_else(|p| p.into_inner());
        let mut list: Vec<_> = map
            .iter()
            .map(|(vehicle, l)| crate::ground::peer::ControlLease {
                vehicle: vehicle.clone(),
                lease: l.lease.clone(),
                operator: l.operator.clone(),
            })
            .collect();
        list.sort_by(|a, b| a.vehicle.cmp(&b.vehicle));
        list
    }

    /// The leases the OCC this one took over from held: the consoles keep them here.
    pub fn install(&self, leases: &[crate::ground::peer::ControlLease]) {
        let mut map = self.by_vehicle.lock().unwrap_or_else(|p| p.into_inner());
        for l in leases {
            map.insert(
                l.vehicle.clone(),
                Lease {
                    lease: l.lease.clone(),
                    operator: l.operator.clone(),
                },
            );
        }
    }

    pub fn controller(&self, vehicle: &str) -> Option<String> {
        self.by_vehicle
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .get(vehicle)
            .map(|l| l.operator.clone())
    }

    /// A request that needs control of `vehicle`: someone must hold the lease, and a request that
    /// names its lease must name the current one (so an operator whose lease was taken over is told).
    pub fn check(&self, vehicle: &str, lease: Option<&str>) -> Result<(), ApiError> {
        let map = self.by_vehicle.lock().unwrap_or_else(|p| p.into_inner());
        match (map.get(vehicle), lease) {
            (None, _) => Err(ApiError::conflict(format!(
                "take control of {vehicle} first (POST /api/v1/vehicles/{vehicle}/control)"
            ))),
            (Some(current), Some(given)) if current.lease != given => {
                Err(ApiError::conflict(format!(
                    "lease {given} is no longer valid: vehicle {vehicle} is controlled by {}",
                    current.operator
                )))
            }
            _ => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn token_matches_only_itself() {
        let t = OperatorToken::new("secret-token-1");
        assert!(t.matches("secret-token-1"));
        assert!(!t.matches("secret-token-2"));
        assert!(!t.matches(""));
        assert!(t.check_header(Some("Bearer secret-token-1")).is_ok());
        assert!(t.check_header(Some("secret-token-1")).is_err());
        assert!(t.check_header(None).is_err());
    }

    #[test]
    fn lease_needs_takeover_to_change_hands() {
        let l = Leases::default();
        let a = l.acquire("rov-1", "alice", false).unwrap();
        assert!(l
            .acquire("rov-1", "bob", false)
            .unwrap_err()
            .message
            .contains("controlled by alice"));
        let b = l.acquire("rov-1", "bob", true).unwrap();
        assert_eq!(l.controller("rov-1").as_deref(), Some("bob"));
        assert!(l.check("rov-1", Some(&a.lease)).is_err());
        assert!(l.check("rov-1", Some(&b.lease)).is_ok());
        assert!(l.release("rov-1"));
        assert!(l.check("rov-1", None).is_err());
    }
}
