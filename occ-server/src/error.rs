//! The one error type of the HTTP API: every failure becomes `{"error": "..."}` with a 4xx status
//! naming the problem in words, or a 5xx whose body says only that something failed inside (the
//! detail goes to the server log, never to the client).

use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use axum::Json;

#[derive(Debug)]
pub struct ApiError {
    pub status: StatusCode,
    pub message: String,
}

pub type ApiResult<T> = Result<T, ApiError>;

impl ApiError {
    pub fn new(status: StatusCode, message: impl Into<String>) -> Self {
        Self {
            status,
            message: message.into(),
        }
    }
    pub fn bad_request(message: impl Into<String>) -> Self {
        Self::new(StatusCode::BAD_REQUEST, message)
    }
    pub fn unprocessable(message: impl Into<String>) -> Self {
        Self::new(StatusCode::UNPROCESSABLE_ENTITY, message)
    }
    pub fn not_found(message: impl Into<String>) -> Self {
        Self::new(StatusCode::NOT_FOUND, message)
    }
    pub fn conflict(message: impl Into<String>) -> Self {
        Self::new(StatusCode::CONFLICT, message)
    }
    pub fn unauthorized() -> Self {
        Self::new(
            StatusCode::UNAUTHORIZED,
            "missing or invalid operator token",
        )
    }
    pub fn unavailable(message: impl Into<String>) -> Self {
        Self::new(StatusCode::SERVICE_UNAVAILABLE, message)
    }
    /// An internal failure: `detail` is logged, the client sees a generic sentence about `what`.
    pub fn internal(what: &str, detail: impl std::fmt::Display) -> Self {
        tracing::error!("{what}: {detail}");
        Self::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            format!("internal error while {what}"),
        )
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        (
            self.status,
            Json(serde_json::json!({"error": self.message})),
        )
            .into_response()
    }
}

impl From<crate::store::StoreError> for ApiError {
    fn from(e: crate::store::StoreError) -> Self {
        use crate::store::StoreError::*;
        match e {
            UnknownDemo(id) => ApiError::not_found(format!("unknown demonstration {id}")),
            UnknownSkill(id) => ApiError::not_found(format!("unknown skill {id}")),
            other => ApiError::internal("writing to the data folder", other),
        }
    }
}

impl From<crate::reach::Unreachable> for ApiError {
    fn from(e: crate::reach::Unreachable) -> Self {
        ApiError::unprocessable(e.0)
    }
}

impl From<crate::recording::RecordingError> for ApiError {
    fn from(e: crate::recording::RecordingError) -> Self {
        ApiError::conflict(e.to_string())
    }
}

impl From<crate::replay::ReplayError> for ApiError {
    fn from(e: crate::replay::ReplayError) -> Self {
        use crate::replay::ReplayError::*;
        match e {
            UnknownRecording(_) | NoFrame { .. } => ApiError::not_found(e.to_string()),
            BadRequest(_) | Empty { .. } => ApiError::unprocessable(e.to_string()),
            Unreadable { .. } | Io { .. } => ApiError::internal("reading a recording", e),
        }
    }
}

/// The ground's refusals.
impl From<crate::ground::GroundError> for ApiError {
    fn from(e: crate::ground::GroundError) -> Self {
        use crate::ground::GroundError::*;
        match e {
            BadVehicle(_) | BadTarget(_) | BadTeleop(_) | BadSupervision(_) | UnknownSkill(_) => {
                ApiError::unprocessable(e.to_string())
            }
            NotProvisioned(_) | Revoked(_) | Ros2WatchOnly(_) | Standby { .. } => {
                ApiError::conflict(e.to_string())
            }
            Scene(shared::models::scene::SceneError::UnknownValve(_)) => {
                ApiError::not_found(e.to_string())
            }
            Scene(_) => ApiError::unprocessable(e.to_string()),
            other => ApiError::internal("sending to the vehicle network", other),
        }
    }
}

impl From<crate::gateway::GatewayError> for ApiError {
    fn from(e: crate::gateway::GatewayError) -> Self {
        use crate::gateway::GatewayError::*;
        match e {
            EmulatorStopped => ApiError::unavailable(e.to_string()),
            NoEmulator(_) => ApiError::conflict(e.to_string()),
            BadLink(_) => ApiError::unprocessable(e.to_string()),
        }
    }
}
