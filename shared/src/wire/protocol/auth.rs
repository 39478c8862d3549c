//! Message authentication: HMAC-SHA256 over a canonical JSON form, and content hashes of skills.
//!
//! The canonical form of a JSON value is compact JSON with object keys sorted (bytewise) at every
//! level, numbers and strings written as serde_json writes them. A tag is computed over the
//! canonical form of the message without its `tag` field, so the receiver checks it on the parsed
//! message, independently of the sender's field order or whitespace.

use hmac::{Hmac, Mac};
use serde_json::Value;
use sha2::{Digest, Sha256};
use thiserror::Error;

pub(super) type HmacSha256 = Hmac<Sha256>;

/// Shortest key accepted: 128 bits.
pub const MIN_KEY_BYTES: usize = 16;

#[derive(Debug, Error, PartialEq)]
pub enum AuthKeyError {
    #[error("command key must be hex: {0}")]
    NotHex(String),
    #[error("command key too short: {0} bytes, at least {MIN_KEY_BYTES} needed")]
    TooShort(usize),
}

/// A vehicle's command key (from configuration). Its `Debug` form never shows the key.
#[derive(Clone, PartialEq, Eq)]
pub struct AuthKey(Vec<u8>);

impl std::fmt::Debug for AuthKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "AuthKey(<{} bytes>)", self.0.len())
    }
}

impl AuthKey {
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, AuthKeyError> {
        if bytes.len() < MIN_KEY_BYTES {
            return Err(AuthKeyError::TooShort(bytes.len()));
        }
        Ok(Self(bytes.to_vec()))
    }

    /// A key written as hex in a configuration file (at least 32 hex digits).
    pub fn from_hex(text: &str) -> Result<Self, AuthKeyError> {
        let bytes = hex::decode(text.trim()).map_err(|e| AuthKeyError::NotHex(e.to_string()))?;
        Self::from_bytes(&bytes)
    }

    /// Derives a per-vehicle key from a site secret: HMAC(secret, "udmp-rov command key" || id).
    /// Lets one configured secret serve a fleet while each vehicle still has its own key.
    pub fn derive(secret: &[u8], vehicle: &str) -> Result<Self, AuthKeyError> {
        if secret.len() < MIN_KEY_BYTES {
            return Err(AuthKeyError::TooShort(secret.len()));
        }
        let mut mac =
            HmacSha256::new_from_slice(secret).map_err(|_| AuthKeyError::TooShort(secret.len()))?;
        mac.update(b"udmp-rov command key\0");
        mac.update(vehicle.as_bytes());
        Ok(Self(mac.finalize().into_bytes().to_vec()))
    }

    pub(super) fn mac(&self) -> HmacSha256 {
        // HMAC accepts keys of any length; the constructor cannot fail for it.
        HmacSha256::new_from_slice(&self.0)
            .unwrap_or_else(|_| unreachable!("HMAC takes any key length"))
    }

    /// Hex tag of a message (without its `tag` field).
    pub fn tag_message(&self, unsigned: &Value) -> String {
        let mut mac = self.mac();
        mac.update(canonical_json(unsigned).as_bytes());
        hex::encode(mac.finalize().into_bytes())
    }

    /// Checks a hex tag in constant time.
    pub fn verify_message(&self, unsigned: &Value, tag_hex: &str) -> bool {
        let Ok(tag) = hex::decode(tag_hex) else {
            return false;
        };
        let mut mac = self.mac();
        mac.update(canonical_json(unsigned).as_bytes());
        mac.verify_slice(&tag).is_ok()
    }
}

/// Compact JSON with sorted object keys (see the module documentation).
pub fn canonical_json(value: &Value) -> String {
    let mut out = String::new();
    write_canonical(value, &mut out);
    out
}

fn write_canonical(value: &Value, out: &mut String) {
    match value {
        Value::Object(map) => {
            let mut keys: Vec<&String> = map.keys().collect();
            keys.sort();
            out.push('{');
            for (i, k) in keys.into_iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                out.push_str(&Value::String(k.clone()).to_string());
                out.push(':');
                if let Some(v) = map.get(k) {
                    write_canonical(v, out);
                }
            }
            out.push('}');
        }
        Value::Array(items) => {
            out.push('[');
            for (i, v) in items.iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                write_canonical(v, out);
            }
            out.push(']');
        }
        scalar => out.push_str(&scalar.to_string()),
    }
}

/// Content hash of a skill document: hex SHA-256 of its canonical JSON.
pub fn skill_sha256(skill: &Value) -> String {
    hex::encode(Sha256::digest(canonical_json(skill).as_bytes()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn canonical_form_ignores_key_order_and_whitespace() {
        let a: Value =
            serde_json::from_str(r#"{"b": [1, 2.5, {"y": null, "x": "é\n"}], "a": true}"#).unwrap();
        let b: Value =
            serde_json::from_str(r#"{"a":true,"b":[1,2.5,{"x":"é\n","y":null}]}"#).unwrap();
        assert_eq!(
            canonical_json(&a),
            r#"{"a":true,"b":[1,2.5,{"x":"é\n","y":null}]}"#
        );
        assert_eq!(canonical_json(&a), canonical_json(&b));
        assert_eq!(skill_sha256(&a), skill_sha256(&b));
        // SHA-256 of "{}" (a known vector).
        assert_eq!(
            skill_sha256(&serde_json::json!({})),
            "44136fa355b3678a1146ad16f7e8649e94fb4fc21fe77e8310c060f61caaff8a"
        );
    }

    #[test]
    fn hmac_matches_rfc_4231_case_2_and_rejects_changes() {
        // RFC 4231 test case 2 uses the 4-byte key "Jefe", shorter than we accept for commands;
        // check the primitive directly, then the accept/reject behaviour of a real key.
        let mut mac = HmacSha256::new_from_slice(b"Jefe").unwrap();
        mac.update(b"what do ya want for nothing?");
        assert_eq!(
            hex::encode(mac.finalize().into_bytes()),
            "5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843"
        );
        let key = AuthKey::from_hex("000102030405060708090a0b0c0d0e0f").unwrap();
        let msg = serde_json::json!({"v": 1, "seq": 3});
        let tag = key.tag_message(&msg);
        assert!(key.verify_message(&msg, &tag));
        assert!(!key.verify_message(&serde_json::json!({"v": 1, "seq": 4}), &tag));
        let other = AuthKey::derive(b"0123456789abcdef-site", "rov-2").unwrap();
        assert!(!other.verify_message(&msg, &tag));
        assert!(!key.verify_message(&msg, "zz"));
        assert_eq!(AuthKey::from_hex("abcd"), Err(AuthKeyError::TooShort(2)));
        assert!(format!("{key:?}").contains("16 bytes") && !format!("{key:?}").contains("0102"));
    }
}
