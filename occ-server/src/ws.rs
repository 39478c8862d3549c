//! `GET /api/v1/ws`: one WebSocket per console. Server -> client: every live event (status, video,
//! link stats, command progress, alerts) as it arrives, pre-serialised once for all clients.
//! Client -> server: teleoperation input, rate-limited to 25 Hz per vehicle, with a dead-man: when a
//! flying client's input stops for 0.5 s (or it lets go of the switch, or disconnects) the vehicle is
//! told to hold.

use crate::api::extract::Shared;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::{Query, State};
use axum::response::Response;
use serde::Deserialize;
use serde_json::json;
use shared::protocol::{GripperCommand, TeleopTarget};
use std::collections::HashMap;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::broadcast::error::RecvError;

/// Minimum spacing of forwarded teleop samples per vehicle (25 Hz).
pub const TELEOP_MIN_INTERVAL: Duration = Duration::from_millis(40);
/// No input for this long while flying: the vehicle is told to hold.
pub const DEADMAN_TIMEOUT: Duration = Duration::from_millis(500);

#[derive(Deserialize)]
pub struct WsQuery {
    token: Option<String>,
}

pub async fn upgrade(
    ws: WebSocketUpgrade,
    State(st): State<Shared>,
    query: Result<Query<WsQuery>, axum::extract::rejection::QueryRejection>,
) -> Response {
    let operator = query.ok().and_then(|Query(q)| q.token).is_some_and(|t| st.token.matches(&t));
    ws.max_message_size(64 * 1024).on_upgrade(move |socket| session(socket, st, operator))
}

#[derive(Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
enum ClientMessage {
    Teleop(TeleopInput),
}

#[derive(Deserialize)]
pub struct TeleopInput {
    pub vehicle: String,
    pub master: [f64; 3],
    #[serde(default = "identity")]
    pub master_orientation: [f64; 4],
    #[serde(default = "arm")]
    pub target: TeleopTarget,
    pub deadman: bool,
    #[serde(default)]
    pub gripper: Option<GripperCommand>,
    #[serde(default)]
    pub lease: Option<String>,
}

fn identity() -> [f64; 4] {
    [1.0, 0.0, 0.0, 0.0]
}
fn arm() -> TeleopTarget {
    TeleopTarget::Arm
}

/// Master-device workspace half-extents (0.2 x 0.2 x 0.13 m, centred).
const MASTER_HALF: [f64; 3] = [0.1, 0.1, 0.065];

impl TeleopInput {
    fn check(&self) -> Result<(), String> {
        if !shared::keys::is_valid_vehicle_id(&self.vehicle) {
            return Err("teleop: invalid vehicle id".into());
        }
        if self.master.iter().chain(&self.master_orientation).any(|v| !v.is_finite()) {
            return Err("teleop: master and master_orientation must be finite".into());
        }
        if self.master.iter().zip(MASTER_HALF).any(|(v, h)| v.abs() > h + 1e-9) {
            return Err("teleop: master position outside the 0.2 x 0.2 x 0.13 m master workspace".into());
        }
        if self.master_orientation.iter().map(|v| v * v).sum::<f64>() < 1e-12 {
            return Err("teleop: master_orientation is a zero quaternion".into());
        }
        Ok(())
    }
}

struct Flying {
    last_input: Instant,
    last_forward: Option<Instant>,
    deadman: bool,
}

async fn session(mut socket: WebSocket, st: Shared, operator: bool) {
    let mut events = st.live.subscribe();
    let mut stopping = st.stopping.clone();
    // The guard `wait_for` returns must not live across an await: finish it inside its own future.
    let mut stop_signal = Box::pin(async move {
        let _ = stopping.wait_for(|s| *s).await;
    });
    let hello = json!({"type": "hello", "server_time_s": st.now_s(),
                       "vehicles": st.gateway.vehicle_ids(), "watch_only": !operator});
    if socket.send(Message::Text(hello.to_string().into())).await.is_err() {
        return;
    }
    let mut flying: HashMap<String, Flying> = HashMap::new();
    let mut watchdog = tokio::time::interval(Duration::from_millis(100));
    watchdog.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        tokio::select! {
            ev = events.recv() => match ev {
                Ok(text) => {
                    if socket.send(Message::Text(text.as_ref().into())).await.is_err() { break; }
                }
                // A slow client misses events rather than slowing everyone; it is told so.
                Err(RecvError::Lagged(n)) => {
                    let m = json!({"type": "error", "message": format!("connection too slow: {n} events skipped")});
                    if socket.send(Message::Text(m.to_string().into())).await.is_err() { break; }
                }
                Err(RecvError::Closed) => break,
            },
            msg = socket.recv() => match msg {
                Some(Ok(Message::Text(text))) => {
                    if let Err(e) = on_client_text(&st, operator, &mut flying, text.as_str()).await {
                        let m = json!({"type": "error", "message": e});
                        if socket.send(Message::Text(m.to_string().into())).await.is_err() { break; }
                    }
                }
                Some(Ok(Message::Binary(_))) => {
                    let m = json!({"type": "error", "message": "binary messages are not understood; send JSON text"});
                    if socket.send(Message::Text(m.to_string().into())).await.is_err() { break; }
                }
                Some(Ok(_)) => {}
                Some(Err(_)) | None => break,
            },
            _ = &mut stop_signal => {
                let _ = socket.send(Message::Close(None)).await;
                break;
            }
            _ = watchdog.tick() => {
                for (vehicle, f) in flying.iter_mut() {
                    if f.deadman && f.last_input.elapsed() > DEADMAN_TIMEOUT {
                        f.deadman = false;
                        st.gateway.hold(vehicle, "teleop input stopped").await;
                    }
                }
            }
        }
    }
    // The console went away: whatever it was flying holds.
    for (vehicle, f) in flying {
        if f.deadman {
            st.gateway.hold(&vehicle, "console disconnected").await;
        }
    }
}

async fn on_client_text(st: &Shared, operator: bool, flying: &mut HashMap<String, Flying>, text: &str) -> Result<(), String> {
    let msg: ClientMessage = serde_json::from_str(text).map_err(|e| format!("unreadable message: {e}"))?;
    match msg {
        ClientMessage::Teleop(input) => {
            if !operator {
                return Err("watch-only connection: connect with ?token=... to fly".into());
            }
            input.check()?;
            st.leases.check(&input.vehicle, input.lease.as_deref()).map_err(|e| e.message)?;
            let now = Instant::now();
            let f = flying
                .entry(input.vehicle.clone())
                .or_insert(Flying { last_input: now, last_forward: None, deadman: false });
            f.last_input = now;
            let releasing = f.deadman && !input.deadman;
            // Rate limit: forward at most one sample per 40 ms, but never drop the release of the
            // dead-man switch.
            if !releasing && f.last_forward.is_some_and(|t| now.duration_since(t) < TELEOP_MIN_INTERVAL) {
                return Ok(());
            }
            f.last_forward = Some(now);
            f.deadman = input.deadman;
            st.gateway.teleop(&input).await.map_err(|e| e.message)
        }
    }
}

/// Publishes a JSON value to every WebSocket client.
pub fn publish(tx: &tokio::sync::broadcast::Sender<Arc<str>>, value: &serde_json::Value) {
    let _ = tx.send(Arc::from(value.to_string()));
}
