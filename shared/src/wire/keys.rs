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

/// Matches every vehicle's replies.
pub const ALL_REPLY: &str = "rov/*/reply";

/// What a vehicle key is for, from its shape `rov/<id>/<what>[/...]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KeyKind<'a> {
    Alive,
    Status,
    Video,
    Reply,
    /// `rov/<id>/cmd/<kind>`
    Command(&'a str),
    /// Any other key under `rov/<id>/`.
    Other,
}

/// Parses a vehicle key into (vehicle id, kind); None when it is not under `rov/<id>/`.
pub fn parse(key: &str) -> Option<(&str, KeyKind<'_>)> {
    let id = vehicle_of(key)?;
    let rest = key
        .get(ROOT.len() + 1 + id.len()..)?
        .strip_prefix('/')
        .unwrap_or("");
    let kind = match rest {
        "alive" => KeyKind::Alive,
        "status" => KeyKind::Status,
        "video" => KeyKind::Video,
        "reply" => KeyKind::Reply,
        r => match r.strip_prefix("cmd/") {
            Some(kind) if !kind.is_empty() => KeyKind::Command(kind),
            _ => KeyKind::Other,
        },
    };
    Some((id, kind))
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
        && id
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_' || b == b'.')
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_start_with_the_vehicle_prefix_and_parse_back() {
        for key in [
            alive("rov-1"),
            status("rov-1"),
            video("rov-1"),
            cmd("rov-1", "execute"),
            reply("rov-1"),
        ] {
            assert!(key.starts_with("rov/rov-1/"), "{key}");
            assert_eq!(vehicle_of(&key), Some("rov-1"));
        }
        assert_eq!(vehicle_of("other/rov-1/status"), None);
        assert!(!is_valid_vehicle_id("a/b"));
        assert!(!is_valid_vehicle_id("*"));
        assert!(is_valid_vehicle_id("rov-2"));
        assert_eq!(
            parse("rov/rov-1/cmd/execute"),
            Some(("rov-1", KeyKind::Command("execute")))
        );
        assert_eq!(parse("rov/rov-1/video"), Some(("rov-1", KeyKind::Video)));
        assert_eq!(parse("rov/rov-1/alive"), Some(("rov-1", KeyKind::Alive)));
        assert_eq!(parse("rov/rov-1/status"), Some(("rov-1", KeyKind::Status)));
        assert_eq!(parse("rov/rov-1/reply"), Some(("rov-1", KeyKind::Reply)));
        assert_eq!(parse("rov/rov-1/cmd"), Some(("rov-1", KeyKind::Other)));
        assert_eq!(parse("rov/rov-1"), Some(("rov-1", KeyKind::Other)));
        assert_eq!(parse("x/rov-1/status"), None);
    }
}
