//! `GET /api/v1/ws`: one WebSocket per console. Server -> client: the live events (status, video,
//! link stats, command progress, alerts) as they arrive, pre-serialised once for all clients, as
//! much of them as the client watches ([`crate::live::Watch`]). Client -> server: what to watch, and
//! teleoperation input, rate-limited to 25 Hz per vehicle, with a dead-man: when a flying client's
//! input stops for 0.5 s (or it lets go of the switch, or disconnects) the vehicle is told to hold.

use crate::api::extract::Shared;
use crate::error::ApiError;
use crate::ground::{ClientId, GroundError};
use crate::live::{LiveClient, WatchError};
use axum::extract::ws::rejection::WebSocketUpgradeRejection;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::{Query, State};
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use serde_json::json;
use shared::wire::protocol::TeleopSample;

#[derive(Deserialize)]
pub struct WsQuery {
    token: Option<String>,
}

pub async fn upgrade(
    ws: Result<WebSocketUpgrade, WebSocketUpgradeRejection>,
    State(st): State<Shared>,
    query: Result<Query<WsQuery>, axum::extract::rejection::QueryRejection>,
) -> Response {
    let ws = match ws {
        Ok(ws) => ws,
        Err(e) => {
            return ApiError::bad_request(format!("not a WebSocket upgrade request: {e}"))
                .into_response()
        }
    };
    let operator = query
        .ok()
        .and_then(|Query(q)| q.token)
        .is_some_and(|t| st.token.matches(&t));
    ws.max_message_size(64 * 1024)
        // Every look at the socket for client input zero-fills this much buffer (tungstenite's
        // default is 128 KiB): at 100 vehicles and 10 consoles that was 8.5 % of the server's
        // CPU samples. Client messages are small; a longer frame is still read whole.
        .read_buffer_size(4 * 1024)
        .on_upgrade(move |socket| session(socket, st, operator))
}

#[derive(Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
enum ClientMessage {
    Teleop(ClientTeleop),
    /// `{"type": "watch", "vehicles": ["rov-1"] | null}`: full status and video of these vehicles
    /// only (null: of every vehicle, the default).
    Watch {
        vehicles: Option<Vec<String>>,
    },
}

/// `{"type": "teleop", "vehicle", "lease"?, ...the sample}`.
#[derive(Deserialize)]
struct ClientTeleop {
    vehicle: String,
    #[serde(default)]
    lease: Option<String>,
    #[serde(flatten)]
    sample: TeleopSample,
}

/// Why a client's message was not acted on; sent back to it as `{"type": "error", "message"}`.
#[derive(Debug, thiserror::Error)]
enum ClientError {
    #[error("unreadable message: {0}")]
    Unreadable(serde_json::Error),
    #[error("watch-only connection: connect with ?token=... to fly")]
    WatchOnly,
    #[error("{0}")]
    Lease(String),
    #[error("teleop: {0}")]
    Refused(GroundError),
    #[error("{0}")]
    Watch(WatchError),
}

async fn session(mut socket: WebSocket, st: Shared, operator: bool) {
    let mut events = st.live.join();
    let mut stopping = st.stopping.clone();
    // The guard `wait_for` returns must not live across an await: finish it inside its own future.
    let mut stop_signal = Box::pin(async move {
        let _ = stopping.wait_for(|s| *s).await;
    });
    let hello = json!({"type": "hello", "server_time_s": st.now_s(),
                       "vehicles": st.gateway.vehicle_ids(), "watch_only": !operator});
    if socket
        .send(Message::Text(hello.to_string().into()))
        .await
        .is_err()
    {
        return;
    }
    // The ground core rate-limits this connection's teleop input and holds what it flies when the
    // input stops or the connection ends.
    let client = st.gateway.ground.new_client();
    loop {
        tokio::select! {
            ev = events.recv() => match ev {
                Some(event) => {
                    // A slow client misses events rather than slowing everyone; it is told so.
                    let n = events.take_skipped();
                    if n > 0 {
                        let m = json!({"type": "error", "message": format!("connection too slow: {n} events skipped")});
                        if socket.send(Message::Text(m.to_string().into())).await.is_err() { break; }
                    }
                    if socket.send(Message::Text(event.text.as_ref().into())).await.is_err() { break; }
                }
                None => break,
            },
            msg = socket.recv() => match msg {
                Some(Ok(Message::Text(text))) => {
                    let reply = match on_client_text(&st, operator, client, &events, text.as_str()) {
                        Ok(reply) => reply,
                        Err(e) => Some(json!({"type": "error", "message": e.to_string()})),
                    };
                    if let Some(m) = reply {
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
        }
    }
    // The console went away: whatever it was flying holds.
    st.gateway.ground.client_gone(client);
}

/// Acts on one client message; the answer to send back, if it has one.
fn on_client_text(
    st: &Shared,
    operator: bool,
    client: ClientId,
    live: &LiveClient,
    text: &str,
) -> Result<Option<serde_json::Value>, ClientError> {
    let msg: ClientMessage = serde_json::from_str(text).map_err(ClientError::Unreadable)?;
    match msg {
        // Watching is open to watch-only connections too: it only narrows what they are sent.
        ClientMessage::Watch { vehicles } => {
            let watching = live.set_watch(vehicles).map_err(ClientError::Watch)?;
            Ok(Some(json!({"type": "watching", "vehicles": watching,
                           "others": "status once a second, no video"})))
        }
        ClientMessage::Teleop(input) => {
            if !operator {
                return Err(ClientError::WatchOnly);
            }
            if !shared::wire::keys::is_valid_vehicle_id(&input.vehicle) {
                return Err(ClientError::Refused(GroundError::BadVehicle(input.vehicle)));
            }
            st.leases
                .check(&input.vehicle, input.lease.as_deref())
                .map_err(|e| ClientError::Lease(e.message))?;
            st.gateway
                .ground
                .teleop(client, &input.vehicle, input.sample)
                .map_err(ClientError::Refused)?;
            Ok(None)
        }
    }
}
