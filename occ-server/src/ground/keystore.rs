//! [`KeyStore`]: the credentials the ground holds for its vehicles (provisioned keys, revocations,
//! an optional site secret). Part of [`super::GroundCore`]'s configuration; no I/O.

use shared::wire::protocol::AuthKey;
use std::collections::{HashMap, HashSet};

/// Where the vehicles' keys come from.
#[derive(Clone, Default)]
pub struct KeyStore {
    /// Keys provisioned per vehicle (`DATA/vehicles/<id>.key`).
    pub vehicles: HashMap<String, AuthKey>,
    /// Vehicles whose credentials were revoked: nothing from them is believed, nothing sent.
    pub revoked: HashSet<String>,
    /// A site secret from which the key of any other vehicle is derived ([`AuthKey::derive`]).
    pub site_secret: Option<Vec<u8>>,
}

impl std::fmt::Debug for KeyStore {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("KeyStore")
            .field("vehicles", &self.vehicles.keys().collect::<Vec<_>>())
            .field("revoked", &self.revoked)
            .field("site_secret", &self.site_secret.as_ref().map(|_| "<set>"))
            .finish()
    }
}

impl KeyStore {
    pub fn key_for(&self, vehicle: &str) -> Option<AuthKey> {
        if self.is_revoked(vehicle) {
            return None;
        }
        if let Some(k) = self.vehicles.get(vehicle) {
            return Some(k.clone());
        }
        self.site_secret
            .as_ref()
            .and_then(|s| AuthKey::derive(s, vehicle).ok())
    }

    /// Whether [`Self::key_for`] has a key for the vehicle, without deriving it.
    pub fn has_key(&self, vehicle: &str) -> bool {
        !self.is_revoked(vehicle)
            && (self.vehicles.contains_key(vehicle) || self.site_secret.is_some())
    }

    pub fn is_revoked(&self, vehicle: &str) -> bool {
        self.revoked.contains(vehicle)
    }
}
