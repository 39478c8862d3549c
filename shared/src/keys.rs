//! Every zenoh key expression of the system, in one place. Every key of a vehicle starts with
//! `rov/<vehicle_id>/` (contracts); nothing else in the code base spells a key by hand.

/// Prefix of every vehicle key.
pub const ROOT: &str = "rov";

/// Matches every key of every vehicle.
pub const ALL: &str = "rov/**";
/// Matches every vehicle's liveliness token.
pub const ALL_ALIVE: &str = "rov/*/alive";
/// Matches every vehicle's status.
pub const ALL_STATUS: &str = "rov/*/status";
/// Matches every vehicle's video frames.
pub const ALL_VIDEO: &str = "rov/*/video";

pub fn alive(vehicle: &str) -> String {
    format!("{ROOT}/{vehicle}/alive")
}

pub fn status(vehicle: &str) -> String {
    format!("{ROOT}/{vehicle}/status")
}

pub fn video(vehicle: &str) -> String {
    format!("{ROOT}/{vehicle}/video")
}

/// Commands from the OCC to a vehicle: `rov/<id>/cmd/<kind>`.
pub fn cmd(vehicle: &str, kind: &str) -> String {
    format!("{ROOT}/{vehicle}/cmd/{kind}")
}

/// Matches every command kind of one vehicle.
pub fn cmd_all(vehicle: &str) -> String {
    format!("{ROOT}/{vehicle}/cmd/**")
}

/// Replies from a vehicle to the OCC (acknowledgements, progress, results): `rov/<id>/reply`.
pub fn reply(vehicle: &str) -> String {
    format!("{ROOT}/{vehicle}/reply")
}

/// The vehicle id in a key of the form `rov/<id>/...`, if it has that form.
pub fn vehicle_of(key: &str) -> Option<&str> {
    let rest = key.strip_prefix(ROOT)?.strip_prefix('/')?;
    let id = rest.split('/').next()?;
    (!id.is_empty()).then_some(id)
}

/// A vehicle id must be one key chunk: no `/`, no wildcards, not empty, printable ASCII.
pub fn is_valid_vehicle_id(id: &str) -> bool {
    !id.is_empty()
        && id.len() <= 64
        && id.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_' || b == b'.')
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_start_with_the_vehicle_prefix_and_parse_back() {
        for key in [alive("rov-1"), status("rov-1"), video("rov-1"), cmd("rov-1", "execute"), reply("rov-1")] {
            assert!(key.starts_with("rov/rov-1/"), "{key}");
            assert_eq!(vehicle_of(&key), Some("rov-1"));
        }
        assert_eq!(vehicle_of("other/rov-1/status"), None);
        assert!(!is_valid_vehicle_id("a/b"));
        assert!(!is_valid_vehicle_id("*"));
        assert!(is_valid_vehicle_id("rov-2"));
    }
}
