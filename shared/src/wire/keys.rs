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

/// The last chunk of an upload chunk's key: `rov/<id>/cmd/chunk` (a binary frame, not a
/// [`crate::wire::protocol::SignedCommand`]).
pub const CHUNK_KIND: &str = "chunk";

/// A skill upload's chunks: `rov/<id>/cmd/chunk`.
pub fn upload_chunk(vehicle: &str) -> String {
    cmd(vehicle, CHUNK_KIND)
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

/// Prefix of the keys OCCs of a standby pair speak to each other on, on the ground network.
pub const OCC_ROOT: &str = "occ";

/// What one OCC of a standby pair tells its peer (heartbeats, command records):
/// `occ/<occ_id>/peer`.
pub fn occ_peer(occ: &str) -> String {
    format!("{OCC_ROOT}/{occ}/peer")
}

/// Matches every OCC's peer messages.
pub const ALL_OCC_PEER: &str = "occ/*/peer";

/// What a vehicle key is for, from its shape `rov/<id>/<what>[/...]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KeyKind<'a> {
    Alive,
    Status,
    Video,
    Reply,
    /// `rov/<id>/ros2/pose`: a ROS 2 vehicle's pose as the link emulator brought it to the ground.
    Ros2Pose,
    /// `rov/<id>/ros2/alive`: a ROS 2 vehicle's pose publisher's liveliness, mirrored likewise.
    Ros2Alive,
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
        "ros2/pose" => KeyKind::Ros2Pose,
        "ros2/alive" => KeyKind::Ros2Alive,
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

/// The keys of ROS 2 through rmw_zenoh (ros2/rmw_zenoh, docs/design.md and its
/// `liveliness_utils`): topics `<domain>/<topic>/<dds type>/<type hash>`, liveliness tokens
/// `@ros2_lv/<domain>/<zid>/<node id>/<entity id>/<NN|MP>/<enclave>/<namespace>/<node>[/<topic>/<dds
/// type>/<type hash>/<qos>]` with every `/` inside a name written `%` (an empty name is `%`).
pub mod ros2 {
    use super::ROOT;
    use crate::wire::ros2::{RosType, DOMAIN, POSE_STAMPED, QOS_DEFAULT};

    /// Where every rmw_zenoh liveliness token lives.
    pub const ADMIN_SPACE: &str = "@ros2_lv";

    /// What a ROS 2 vehicle on the vehicle network publishes its pose on (`/<name>/pose`, any
    /// type hash: Humble's rmw_zenoh writes none), which the link emulator carries to the ground.
    pub fn vehicle_poses() -> String {
        format!("{DOMAIN}/*/pose/{}/*", POSE_STAMPED.dds_name)
    }

    /// The `<name>` of a ROS 2 vehicle's pose key `<domain>/<name>/pose/<type>/<hash>`.
    pub fn vehicle_of_pose_key(key: &str) -> Option<&str> {
        let mut parts = key.split('/');
        let domain = DOMAIN.to_string();
        match (parts.next(), parts.next(), parts.next(), parts.next()) {
            (Some(d), Some(name), Some("pose"), Some(t))
                if d == domain
                    && t == POSE_STAMPED.dds_name
                    && super::is_valid_vehicle_id(name) =>
            {
                Some(name)
            }
            _ => None,
        }
    }

    /// Where the emulator republishes a ROS 2 vehicle's pose on the ground network: under the
    /// vehicle's own prefix, so only what crossed the link is read as a vehicle (a ROS 2 node on
    /// the ground network publishing `/<x>/pose` is not one).
    pub fn ground_pose(vehicle: &str) -> String {
        format!("{ROOT}/{vehicle}/ros2/pose")
    }

    /// Matches every [`ground_pose`].
    pub const ALL_GROUND_POSES: &str = "rov/*/ros2/pose";

    /// Every rmw_zenoh liveliness token of our domain.
    pub fn all_tokens() -> String {
        format!("{ADMIN_SPACE}/{DOMAIN}/**")
    }

    /// The `<name>` of the token of a publisher of `PoseStamped` on `/<name>/pose` (what a ROS 2
    /// vehicle's pose publisher declares; its node and its other entities are not needed).
    pub fn vehicle_of_pose_token(key: &str) -> Option<&str> {
        let parts: Vec<&str> = key.split('/').collect();
        let domain = DOMAIN.to_string();
        match parts.as_slice() {
            [ADMIN_SPACE, d, _zid, _node, _entity, "MP", _enclave, _ns, _node_name, topic, ty, _hash, _qos]
                if *d == domain && *ty == POSE_STAMPED.dds_name =>
            {
                let name = topic.strip_prefix('%')?.strip_suffix("%pose")?;
                super::is_valid_vehicle_id(name).then_some(name)
            }
            _ => None,
        }
    }

    /// Where the emulator mirrors a ROS 2 vehicle's pose publisher token on the ground network.
    pub fn ground_alive(vehicle: &str) -> String {
        format!("{ROOT}/{vehicle}/ros2/alive")
    }

    /// Matches every [`ground_alive`].
    pub const ALL_GROUND_ALIVE: &str = "rov/*/ros2/alive";

    /// A topic's key: `<domain>/<topic without its leading slash>/<dds type>/<type hash>`.
    pub fn topic(name: &str, ty: &RosType) -> String {
        format!(
            "{DOMAIN}/{}/{}/{}",
            name.trim_matches('/'),
            ty.dds_name,
            ty.hash
        )
    }

    /// A name inside a liveliness token: `/` written `%`, empty written `%`.
    pub fn mangle(name: &str) -> String {
        if name.is_empty() {
            "%".to_string()
        } else {
            name.replace('/', "%")
        }
    }

    /// A node's liveliness token (its namespace `/`, no enclave).
    pub fn node_token(zid: &str, node_id: u32, node: &str) -> String {
        format!(
            "{ADMIN_SPACE}/{DOMAIN}/{zid}/{node_id}/{node_id}/NN/%/%/{}",
            mangle(node)
        )
    }

    /// A publisher's liveliness token, on node `node_id` of session `zid`, with ROS 2's default
    /// QoS.
    pub fn publisher_token(
        zid: &str,
        node_id: u32,
        entity_id: u32,
        node: &str,
        topic: &str,
        ty: &RosType,
    ) -> String {
        format!(
            "{ADMIN_SPACE}/{DOMAIN}/{zid}/{node_id}/{entity_id}/MP/%/%/{}/{}/{}/{}/{}",
            mangle(node),
            mangle(topic),
            ty.dds_name,
            ty.hash,
            QOS_DEFAULT
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn peer_keys_are_outside_the_vehicles_keys() {
        assert_eq!(occ_peer("occ-a"), "occ/occ-a/peer");
        assert_eq!(parse(&occ_peer("occ-a")), None);
    }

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
        assert_eq!(
            parse(&ros2::ground_pose("auv_7")),
            Some(("auv_7", KeyKind::Ros2Pose))
        );
    }

    #[test]
    fn ros2_keys_follow_rmw_zenoh() {
        use crate::wire::ros2::{JOINT_STATE, POSE_STAMPED};
        let key = ros2::topic("/rov_1/pose", &POSE_STAMPED);
        assert_eq!(
            key,
            format!(
                "0/rov_1/pose/geometry_msgs::msg::dds_::PoseStamped_/{}",
                POSE_STAMPED.hash
            )
        );
        assert_eq!(ros2::vehicle_of_pose_key(&key), Some("rov_1"));
        assert_eq!(ros2::vehicle_of_pose_key("0/a/b/pose/x/y"), None);
        assert_eq!(
            ros2::vehicle_of_pose_key("1/rov_1/pose/geometry_msgs::msg::dds_::PoseStamped_/h"),
            None
        );
        assert_eq!(
            ros2::vehicle_poses(),
            "0/*/pose/geometry_msgs::msg::dds_::PoseStamped_/*"
        );
        assert_eq!(
            ros2::node_token("ab12", 0, "occ_server"),
            "@ros2_lv/0/ab12/0/0/NN/%/%/occ_server"
        );
        let token = ros2::publisher_token(
            "ab12",
            0,
            3,
            "occ_server",
            "/rov_1/joint_states",
            &JOINT_STATE,
        );
        let parts: Vec<_> = token.split('/').collect();
        // rmw_zenoh reads 13 parts, none empty.
        assert_eq!(parts.len(), 13, "{token}");
        assert!(parts.iter().all(|p| !p.is_empty()), "{token}");
        assert_eq!(parts[5], "MP");
        assert_eq!(parts[9], "%rov_1%joint_states");
        assert_eq!(parts[11], JOINT_STATE.hash);
        // A ROS 2 vehicle's pose publisher, as rmw_zenoh declares it, names the vehicle.
        let pose_token =
            ros2::publisher_token("cd34", 0, 1, "auv_7_driver", "/auv_7/pose", &POSE_STAMPED);
        assert_eq!(ros2::vehicle_of_pose_token(&pose_token), Some("auv_7"));
        assert_eq!(ros2::vehicle_of_pose_token(&token), None, "not a pose");
        assert_eq!(
            ros2::vehicle_of_pose_token("@ros2_lv/0/cd34/0/0/NN/%/%/auv_7_driver"),
            None
        );
        assert_eq!(
            parse(&ros2::ground_alive("auv_7")),
            Some(("auv_7", KeyKind::Ros2Alive))
        );
    }
}
