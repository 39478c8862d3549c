//! The server's side of the vehicle network: the link emulator (ground network <-> vehicle network),
//! the ground side of the protocol on the ground network, and the pump that turns every ground event
//! into WebSocket messages, telemetry recordings and demonstration samples as it arrives.

use crate::ground::{next_event, Ground, GroundConfig, GroundEvent, KeyStore};
use crate::link_emulator::{EmulatorConfig, LinkEmulator};
use crate::live::{LiveEvent, LiveHub, LiveKind};
use crate::recording::Recordings;
use crate::telemetry::{DropReport, TelemetryRecorder};
use base64::Engine;
use serde_json::{json, Value};
use shared::wire::link::{LinkConfig, LinkStats};
use shared::wire::protocol::LinkHint;
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::time::Duration;

pub struct Gateway {
    pub ground: Ground,
    emulator: Mutex<Option<LinkEmulator>>,
    /// Without an emulator of its own (`--ground-connect`): the ground network it joined and the
    /// vehicle network's endpoint as configured (where the link serves the vehicles).
    joined: Option<(String, String)>,
}

#[derive(Debug, thiserror::Error)]
pub enum GatewayError {
    #[error("the link emulator has stopped")]
    EmulatorStopped,
    #[error(
        "this OCC runs no link emulator: it joined the ground network at {0} (--ground-connect); \
         the link is set where it runs"
    )]
    NoEmulator(String),
    #[error("{0}")]
    BadLink(String),
}

impl Gateway {
    /// Starts the link emulator (listening on both networks) and the ground side on the ground
    /// network, with its command journal at `journal`.
    pub async fn start(
        vehicle_listen: &str,
        ground_listen: &str,
        link: LinkConfig,
        keys: KeyStore,
        journal: Option<&std::path::Path>,
        scene: shared::models::scene::Scene,
    ) -> anyhow::Result<Self> {
        use anyhow::Context;
        let emulator = LinkEmulator::start(EmulatorConfig {
            vehicle_listen: vehicle_listen.to_string(),
            ground_listen: ground_listen.to_string(),
            link,
            seed: rand::random(),
            record_deliveries: false,
        })
        .await
        .context("cannot start the link emulator")?;
        let session = crate::zenoh_net::open_peer(&[], &[emulator.ground_endpoint()])
            .await
            .context("cannot join the ground network")?;
        let config = GroundConfig {
            keys,
            link: LinkHint::of(&emulator.config()),
            scene,
            ..Default::default()
        };
        let ground = Ground::start(session, config, journal)
            .await
            .map_err(|e| anyhow::anyhow!("cannot start the ground side: {e}"))?;
        Ok(Self {
            ground,
            emulator: Mutex::new(Some(emulator)),
            joined: None,
        })
    }

    /// Joins a ground network that exists already (a zenoh router at `ground_connect`: a
    /// standalone link, `occ-server link`, or the ground station's router before a real
    /// satellite link) instead of running the link emulator: what both OCCs of a standby pair do,
    /// so that neither one's death cuts the vehicles off. `link` is what the ground assumes of
    /// the link for its retransmission timers.
    pub async fn join(
        ground_connect: &str,
        vehicle_endpoint: &str,
        config: GroundConfig,
        journal: Option<&std::path::Path>,
    ) -> anyhow::Result<Self> {
        use anyhow::Context;
        // A client of that router: the router routes everything between its clients, so the two
        // OCCs of a pair hear each other through it without a connection of their own.
        let session = crate::zenoh_net::open(
            shared::wire::netcfg::SessionMode::Client,
            &[],
            &[ground_connect],
        )
        .await
        .with_context(|| format!("cannot join the ground network at {ground_connect}"))?;
        let ground = Ground::start(session, config, journal)
            .await
            .map_err(|e| anyhow::anyhow!("cannot start the ground side: {e}"))?;
        Ok(Self {
            ground,
            emulator: Mutex::new(None),
            joined: Some((ground_connect.to_string(), vehicle_endpoint.to_string())),
        })
    }

    /// A gateway without the link emulator, around a ground that may be detached
    /// ([`Ground::detached`]): the HTTP layer's tests. Link endpoints answer 503.
    pub fn without_link(ground: Ground) -> Self {
        Self {
            ground,
            emulator: Mutex::new(None),
            joined: None,
        }
    }

    fn with_emulator<T>(&self, f: impl FnOnce(&LinkEmulator) -> T) -> Result<T, GatewayError> {
        if let Some((ground, _)) = &self.joined {
            return Err(GatewayError::NoEmulator(ground.clone()));
        }
        let guard = self.emulator.lock().unwrap_or_else(|p| p.into_inner());
        guard.as_ref().map(f).ok_or(GatewayError::EmulatorStopped)
    }

    /// Where the ground network listens (the link emulator's ground side, a zenoh router), or the
    /// router this OCC joined.
    pub fn ground_endpoint(&self) -> Result<String, GatewayError> {
        if let Some((ground, _)) = &self.joined {
            return Ok(ground.clone());
        }
        self.with_emulator(|e| e.ground_endpoint().to_string())
    }

    pub fn vehicle_endpoint(&self) -> Result<String, GatewayError> {
        if let Some((_, vehicle)) = &self.joined {
            return Ok(vehicle.clone());
        }
        self.with_emulator(|e| e.vehicle_endpoint().to_string())
    }

    pub fn link_config(&self) -> Result<LinkConfig, GatewayError> {
        self.with_emulator(|e| e.config())
    }

    pub fn set_link(&self, config: LinkConfig) -> Result<(), GatewayError> {
        let hint = LinkHint::of(&config);
        self.with_emulator(|e| e.set_config(config))?
            .map_err(|e| GatewayError::BadLink(e.to_string()))?;
        self.ground.set_link(hint);
        Ok(())
    }

    pub fn link_stats(&self) -> Result<LinkStats, GatewayError> {
        self.with_emulator(|e| e.stats())
    }

    pub fn vehicle_ids(&self) -> Vec<String> {
        self.ground.vehicles().into_iter().map(|v| v.id).collect()
    }

    pub async fn stop(&self) {
        let em = self
            .emulator
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .take();
        if let Some(em) = em {
            em.stop().await;
        }
    }
}

/// The JSON of a command as the API shows it.
pub fn command_json(c: &shared::wire::protocol::TrackedCommand) -> Value {
    serde_json::to_value(c).unwrap_or(Value::Null)
}

/// Forwards every ground event, as it arrives, to the WebSocket clients, the telemetry recorder and
/// the demonstration recordings. Ends when the ground's channel closes.
pub fn spawn_event_pump(
    ground: &Ground,
    live: Arc<LiveHub>,
    telemetry: Option<Arc<TelemetryRecorder>>,
    recordings: Arc<Recordings>,
) -> tokio::task::JoinHandle<()> {
    let mut rx = ground.subscribe();
    let started = std::time::Instant::now();
    let mut drops = DropReport::default();
    tokio::spawn(async move {
        loop {
            let Some(ev) = next_event(&mut rx, "event pump").await else {
                break;
            };
            let event = match &ev {
                GroundEvent::Status {
                    vehicle,
                    status,
                    raw,
                    received_s,
                } => {
                    recordings.on_status(status);
                    if let Some(t) = &telemetry {
                        t.status(raw.get().as_bytes(), status);
                    }
                    status_event(vehicle, raw, *received_s)
                }
                // The console draws a ROS 2 vehicle from its pose, as from a status (not recorded:
                // telemetry recordings hold what our vehicles send).
                GroundEvent::Ros2Pose {
                    vehicle,
                    raw,
                    received_s,
                    ..
                } => status_event(vehicle, raw, *received_s),
                GroundEvent::Video {
                    vehicle,
                    format,
                    meta,
                    data,
                    received_s,
                } => {
                    if let Some(t) = &telemetry {
                        t.video(vehicle, format, data);
                    }
                    let (width, height) =
                        meta.as_ref().map(|m| (m.width, m.height)).unwrap_or((0, 0));
                    LiveEvent::about(
                        LiveKind::Video,
                        vehicle,
                        &json!({"type": "video", "vehicle": vehicle, "format": format, "width": width, "height": height,
                                "data": base64::engine::general_purpose::STANDARD.encode(data.as_slice()), "received_s": received_s}),
                    )
                }
                GroundEvent::Command(c) => {
                    LiveEvent::general(&json!({"type": "command", "command": command_json(c)}))
                }
                GroundEvent::Scene(scene) => {
                    LiveEvent::general(&json!({"type": "scene", "scene": scene.as_ref()}))
                }
                GroundEvent::Vehicle { vehicle, alive } => LiveEvent::general(
                    &json!({"type": "vehicle", "vehicle": vehicle, "alive": alive}),
                ),
                GroundEvent::Alert {
                    vehicle,
                    level,
                    message,
                } => LiveEvent::general(
                    &json!({"type": "alert", "vehicle": vehicle, "level": level, "message": message}),
                ),
                GroundEvent::Prediction {
                    vehicle,
                    prediction,
                    gripper,
                } => LiveEvent::about(
                    LiveKind::Prediction,
                    vehicle,
                    &json!({"type": "prediction", "vehicle": vehicle, "prediction": prediction, "gripper": gripper}),
                ),
                // The ground's log says why; the console sees the vehicle's mode change in its status.
                GroundEvent::Held { .. } => continue,
                GroundEvent::Role { role, said } => {
                    LiveEvent::general(&json!({"type": "occ", "role": role, "message": said}))
                }
            };
            live.publish(event);
            // A disk slower than the telemetry drops recording, never the live view: say so.
            let dropped = telemetry
                .as_ref()
                .map(|t| t.dropped.load(Ordering::Relaxed));
            if let Some(said) =
                dropped.and_then(|d| drops.check(d, started.elapsed().as_secs_f64()))
            {
                tracing::warn!("{said}");
                live.publish(LiveEvent::general(
                    &json!({"type": "alert", "vehicle": null, "level": "warning", "message": said}),
                ));
            }
        }
    })
}

/// `{"type": "status", "vehicle", "status", "received_s"}` with the status's text as received
/// copied in, not parsed and serialised again.
fn status_event(vehicle: &str, raw: &serde_json::value::RawValue, received_s: f64) -> LiveEvent {
    // Keys in the order `json!` wrote them before (sorted), so the text is the same.
    #[derive(serde::Serialize)]
    struct StatusEvent<'a> {
        received_s: f64,
        status: &'a serde_json::value::RawValue,
        #[serde(rename = "type")]
        kind: &'static str,
        vehicle: &'a str,
    }
    let text = serde_json::to_string(&StatusEvent {
        kind: "status",
        vehicle,
        status: raw,
        received_s,
    })
    .unwrap_or_default();
    LiveEvent::about_text(LiveKind::Status, vehicle, text)
}

/// Pushes link statistics and configuration to the WebSocket clients once a second.
pub fn spawn_link_ticker(gateway: Arc<Gateway>, live: Arc<LiveHub>) -> tokio::task::JoinHandle<()> {
    tokio::spawn(async move {
        let mut tick = tokio::time::interval(Duration::from_secs(1));
        loop {
            tick.tick().await;
            let (Ok(stats), Ok(config)) = (gateway.link_stats(), gateway.link_config()) else {
                break;
            };
            if live.client_count() == 0 {
                continue;
            }
            live.publish(LiveEvent::general(
                &json!({"type": "link", "stats": link_stats_json(&stats), "config": link_config_json(&config)}),
            ));
        }
    })
}

pub fn link_config_json(c: &LinkConfig) -> Value {
    json!({"uplink": c.uplink, "downlink": c.downlink, "profile": c.profile})
}

pub fn link_stats_json(s: &LinkStats) -> Value {
    json!({"uplink": s.uplink, "downlink": s.downlink})
}
