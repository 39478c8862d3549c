//! The vehicles the ground has seen: liveliness, the latest status, and the alerts a status or its
//! absence raises. Part of [`super::GroundCore`]; no I/O, time an argument.

use super::trust::AuthCounters;
use shared::wire::protocol::Status;
use std::collections::BTreeMap;

/// What a vehicle speaks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum VehicleKind {
    /// This system's own protocol (docs/protocol.md): status, video, commands.
    Native,
    /// A ROS 2 vehicle through rmw_zenoh: its `PoseStamped` only; watch only.
    Ros2,
}

/// A vehicle as the ground sees it (`GET /api/v1/vehicles`).
#[derive(Debug, Clone)]
pub struct VehicleInfo {
    pub id: String,
    pub kind: VehicleKind,
    /// Holds its liveliness token (as mirrored across the link); a ROS 2 vehicle: its pose keeps
    /// arriving (within the status timeout).
    pub alive: bool,
    /// Ground time of the last status or liveliness change, seconds.
    pub last_seen_s: Option<f64>,
    /// Shared with the status event it came in (not copied per reader).
    pub status: Option<std::sync::Arc<Status>>,
    /// The latest status exactly as received (other vehicles may send more fields than we know);
    /// for a ROS 2 vehicle, its pose as [`ros2_status`] writes it.
    pub raw_status: Option<std::sync::Arc<serde_json::value::RawValue>>,
    /// Ground time the latest status arrived.
    pub status_received_s: Option<f64>,
    /// Its status authenticates with credentials this OCC holds (`occ-server vehicles add`);
    /// false: watch only, commands to it are refused.
    pub verified: bool,
    /// Downlink messages believed and dropped, by cause.
    pub auth: AuthCounters,
    /// ROS 2 poses under this name refused, by cause.
    pub ros2_refused: super::core::Ros2Refusals,
}

impl VehicleInfo {
    fn new(id: &str, kind: VehicleKind, alive: bool) -> Self {
        Self {
            id: id.to_string(),
            kind,
            alive,
            last_seen_s: None,
            status: None,
            raw_status: None,
            status_received_s: None,
            verified: false,
            auth: AuthCounters::default(),
            ros2_refused: Default::default(),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum AlertLevel {
    Warning,
    Error,
}

/// An alert about one vehicle, in words for the operator.
#[derive(Debug, Clone, PartialEq)]
pub struct Alert {
    pub vehicle: String,
    pub level: AlertLevel,
    pub message: String,
}

/// What [`Fleet::stale`] found.
#[derive(Debug, Default)]
pub struct Stale {
    pub alerts: Vec<Alert>,
    /// ROS 2 vehicles without a token that went silent, now listed as not alive.
    pub gone: Vec<String>,
}

#[derive(Debug, Default)]
struct Tracked {
    info: Option<VehicleInfo>,
    /// A ROS 2 vehicle's pose publisher token: None until one was seen.
    ros2_token: Option<bool>,
    stale_alerted: bool,
    rejected_seen: u64,
    alerts_seen: Vec<String>,
}

/// Every vehicle seen (liveliness or status), by id.
#[derive(Debug, Default)]
pub struct Fleet {
    vehicles: BTreeMap<String, Tracked>,
}

impl Fleet {
    /// A status arrived (`verified`: it authenticated as the vehicle's): remember it and return the
    /// alerts it raises (refused commands counted by the vehicle's gate, and alerts the vehicle
    /// reports that are new since its last status).
    pub fn on_status(
        &mut self,
        now: f64,
        vehicle: &str,
        status: &std::sync::Arc<Status>,
        raw: &std::sync::Arc<serde_json::value::RawValue>,
        verified: bool,
    ) -> Vec<Alert> {
        let v = self.vehicles.entry(vehicle.to_string()).or_default();
        let info = v
            .info
            .get_or_insert_with(|| VehicleInfo::new(vehicle, VehicleKind::Native, false));
        info.kind = VehicleKind::Native;
        info.last_seen_s = Some(now);
        info.status = Some(status.clone());
        info.raw_status = Some(raw.clone());
        info.status_received_s = Some(now);
        info.verified = verified;
        v.stale_alerted = false;
        let mut alerts = Vec::new();
        let rejected = status.command_gate.rejected();
        if rejected > v.rejected_seen {
            alerts.push(Alert {
                vehicle: vehicle.to_string(),
                level: AlertLevel::Warning,
                message: format!(
                    "{vehicle} refused {} command(s) that failed authentication or replay checks, \
                     or came from an OCC it no longer obeys ({} so far)",
                    rejected - v.rejected_seen,
                    status.command_gate.rejected_fenced
                ),
            });
        }
        v.rejected_seen = rejected;
        for a in &status.alerts {
            if !v.alerts_seen.contains(a) {
                alerts.push(Alert {
                    vehicle: vehicle.to_string(),
                    level: AlertLevel::Warning,
                    message: a.clone(),
                });
            }
        }
        v.alerts_seen.clone_from(&status.alerts);
        alerts
    }

    /// A liveliness token appeared or went away.
    pub fn on_alive(&mut self, now: f64, vehicle: &str, alive: bool) {
        let v = self.vehicles.entry(vehicle.to_string()).or_default();
        let info = v
            .info
            .get_or_insert_with(|| VehicleInfo::new(vehicle, VehicleKind::Native, alive));
        info.alive = alive;
        info.last_seen_s = Some(now);
    }

    /// A ROS 2 vehicle's pose publisher token came (`alive`) or went. Returns whether its
    /// liveliness changed.
    pub fn on_ros2_token(&mut self, now: f64, vehicle: &str, alive: bool) -> bool {
        let v = self.vehicles.entry(vehicle.to_string()).or_default();
        let new = v.info.is_none();
        let info = v
            .info
            .get_or_insert_with(|| VehicleInfo::new(vehicle, VehicleKind::Ros2, alive));
        v.ros2_token = Some(alive);
        let changed = new || info.alive != alive;
        info.alive = alive;
        info.last_seen_s = Some(now);
        changed
    }

    /// A ROS 2 vehicle's pose arrived (`raw`: what the console is shown as its status). Returns
    /// whether it was not alive before (it has just appeared, or come back).
    pub fn on_ros2_pose(
        &mut self,
        now: f64,
        vehicle: &str,
        raw: &std::sync::Arc<serde_json::value::RawValue>,
    ) -> bool {
        let v = self.vehicles.entry(vehicle.to_string()).or_default();
        let info = v
            .info
            .get_or_insert_with(|| VehicleInfo::new(vehicle, VehicleKind::Ros2, false));
        let appeared = !info.alive;
        info.alive = true;
        info.last_seen_s = Some(now);
        info.raw_status = Some(raw.clone());
        info.status_received_s = Some(now);
        v.stale_alerted = false;
        appeared
    }

    /// The vehicles seen speaking this system's protocol (status or liveliness).
    pub fn native_ids(&self) -> impl Iterator<Item = &str> {
        self.vehicles
            .iter()
            .filter(|(_, v)| {
                v.info
                    .as_ref()
                    .is_some_and(|i| i.kind == VehicleKind::Native)
            })
            .map(|(id, _)| id.as_str())
    }

    /// Live vehicles whose status stopped `timeout_s` ago, alerted once per silence. A ROS 2
    /// vehicle has no liveliness token of ours: its silence also makes it not alive, and it is
    /// listed in [`Stale::gone`].
    pub fn stale(&mut self, now: f64, timeout_s: f64) -> Stale {
        let mut alerts = Vec::new();
        let mut gone = Vec::new();
        for (id, v) in self.vehicles.iter_mut() {
            let Some(info) = &mut v.info else { continue };
            let Some(t) = info.status_received_s else {
                continue;
            };
            if info.alive && !v.stale_alerted && now - t > timeout_s {
                v.stale_alerted = true;
                let message = match info.kind {
                    VehicleKind::Native => format!("no status from {id} for {:.1} s", now - t),
                    // Its token says it is there: it is only silent, as ours can be.
                    VehicleKind::Ros2 if v.ros2_token.is_some() => {
                        format!("no ROS 2 pose from {id} for {:.1} s", now - t)
                    }
                    VehicleKind::Ros2 => {
                        info.alive = false;
                        gone.push(id.clone());
                        format!(
                            "no ROS 2 pose from {id} for {:.1} s (it declares no liveliness \
                             token): listed as not alive",
                            now - t
                        )
                    }
                };
                alerts.push(Alert {
                    vehicle: id.clone(),
                    level: AlertLevel::Warning,
                    message,
                });
            }
        }
        Stale { alerts, gone }
    }

    /// When the next silence would be alerted, if any vehicle is being watched.
    pub fn next_stale_check(&self, timeout_s: f64) -> Option<f64> {
        self.vehicles
            .values()
            .filter(|v| !v.stale_alerted)
            .filter_map(|v| v.info.as_ref())
            .filter(|info| info.alive)
            .filter_map(|info| info.status_received_s)
            // A millisecond past the limit: the check is strictly "longer than".
            .map(|t| t + timeout_s + 1e-3)
            .min_by(f64::total_cmp)
    }

    pub fn list(&self) -> Vec<VehicleInfo> {
        self.vehicles
            .values()
            .filter_map(|v| v.info.clone())
            .collect()
    }

    pub fn get(&self, id: &str) -> Option<&VehicleInfo> {
        self.vehicles.get(id).and_then(|v| v.info.as_ref())
    }
}
