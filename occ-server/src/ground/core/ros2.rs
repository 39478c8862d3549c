//! ROS 2 vehicles: a `geometry_msgs/msg/PoseStamped` on `/<name>/pose` that crossed the link
//! (`rov/<name>/ros2/pose` on the ground network) lists vehicle `<name>`, kind `ros2`, watch only.
//! Part of [`GroundCore`]'s step; no I/O, time an argument.
//!
//! rmw_zenoh authenticates nothing per message, so a ROS 2 pose is never believed as one of our
//! vehicles: a name that a provisioned vehicle (or one seen speaking our protocol) holds, or
//! that is the ROS name of one (`rov_1` for `rov-1`, which our own ROS 2 topics use), is refused,
//! counted and alerted; so is a pose that does not decode. A ROS 2 vehicle is never `verified`
//! and every command to it is refused ([`super::GroundError::Ros2WatchOnly`]).
//!
//! Liveliness: a ROS 2 vehicle is alive while its pose publisher's rmw_zenoh token, mirrored
//! across the link, is there (so a link outage does not make it lost, as it does not ours); one
//! that never declared a token is alive while its poses keep coming (within the status timeout).

use super::GroundCore;
use crate::ground::fleet::AlertLevel;
use crate::ground::GroundEvent;
use serde_json::json;
use serde_json::value::RawValue;
use shared::pose::Pose;
use shared::wire::ros2::{decode_pose_stamped, ros_id};
use std::collections::BTreeMap;
use std::sync::Arc;

/// ROS 2 poses refused for one name, by cause (`GET /api/v1/vehicles`, `"ros2_refused"`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct Ros2Refusals {
    /// The name is one of our vehicles' (or its ROS name).
    pub name_taken: u64,
    /// Not a `PoseStamped` in `world_ned` with a finite pose and a unit quaternion.
    pub undecodable: u64,
}

/// Refusals per name.
#[derive(Debug, Default)]
pub(super) struct Ros2Refused(BTreeMap<String, Ros2Refusals>);

impl Ros2Refused {
    /// Counts one and says whether to alert: the first of each cause, then every 100th.
    fn count(&mut self, name: &str, cause: fn(&mut Ros2Refusals) -> &mut u64) -> Option<u64> {
        let n = cause(self.0.entry(name.to_string()).or_default());
        *n += 1;
        (*n == 1 || n.is_multiple_of(100)).then_some(*n)
    }

    pub(super) fn get(&self, name: &str) -> Ros2Refusals {
        self.0.get(name).copied().unwrap_or_default()
    }
}

/// What the console and the API show as a ROS 2 vehicle's status: its pose and header.
pub fn ros2_status(
    vehicle: &str,
    pose: &Pose,
    frame_id: &str,
    stamp_s: f64,
) -> Option<Arc<RawValue>> {
    let value = json!({"vehicle": vehicle, "kind": "ros2", "pose": pose,
                       "frame_id": frame_id, "stamp_s": stamp_s});
    serde_json::value::to_raw_value(&value).ok().map(Arc::from)
}

impl GroundCore {
    /// Whether `name` is, or is the ROS name of, a vehicle of ours: provisioned with a key of its
    /// own, revoked, or seen speaking our protocol. (A site secret derives a key for any name, so
    /// it says nothing about which names are ours.)
    fn name_taken(&self, name: &str) -> bool {
        let ours = |id: &str| id == name || ros_id(id) == name;
        let keys = &self.config.keys;
        keys.vehicles.keys().any(|id| ours(id))
            || keys.revoked.iter().any(|id| ours(id))
            || self.fleet.native_ids().any(ours)
    }

    pub(super) fn on_ros2_pose(&mut self, now: f64, name: &str, payload: &[u8]) {
        if self.name_taken(name) {
            if let Some(n) = self.ros2_refused.count(name, |r| &mut r.name_taken) {
                self.alert(
                    Some(name),
                    AlertLevel::Warning,
                    format!(
                        "a ROS 2 pose on /{name}/pose claims the name of a vehicle of ours: \
                         ignored ({n} so far; ROS 2 poses carry no credentials)"
                    ),
                );
            }
            return;
        }
        let msg = match decode_pose_stamped(payload) {
            Ok(m) => m,
            Err(e) => {
                if let Some(n) = self.ros2_refused.count(name, |r| &mut r.undecodable) {
                    self.alert(
                        Some(name),
                        AlertLevel::Warning,
                        format!("ROS 2 pose on /{name}/pose refused: {e} ({n} so far)"),
                    );
                }
                return;
            }
        };
        let pose = Pose::from(&msg.pose);
        let Some(raw) = ros2_status(
            name,
            &pose,
            &msg.header.frame_id,
            msg.header.stamp.as_secs(),
        ) else {
            return;
        };
        if self.fleet.on_ros2_pose(now, name, &raw) {
            self.out.events.push(GroundEvent::Vehicle {
                vehicle: name.to_string(),
                alive: true,
            });
        }
        self.out.events.push(GroundEvent::Ros2Pose {
            vehicle: name.to_string(),
            pose,
            raw,
            received_s: now,
        });
    }

    /// A ROS 2 vehicle's pose publisher token came or went: it is alive while it holds it.
    pub(super) fn on_ros2_alive(&mut self, now: f64, name: &str, alive: bool) {
        // A name of ours is refused with its poses (counted and alerted there).
        if self.name_taken(name) {
            return;
        }
        if self.fleet.on_ros2_token(now, name, alive) {
            self.out.events.push(GroundEvent::Vehicle {
                vehicle: name.to_string(),
                alive,
            });
        }
    }

    /// ROS 2 poses refused for `name`, by cause.
    pub fn ros2_refusals(&self, name: &str) -> Ros2Refusals {
        self.ros2_refused.get(name)
    }
}
