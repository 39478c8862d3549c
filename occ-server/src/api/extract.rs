//! Request extractors whose failures are `ApiError`s: JSON bodies (400 malformed, 415 wrong content
//! type, 413 too large, 422 well-formed but wrong shape), path ids, and the operator token.

use crate::error::ApiError;
use crate::state::AppState;
use axum::body::Bytes;
use axum::extract::{FromRequest, FromRequestParts, Path, Request};
use axum::http::header::{AUTHORIZATION, CONTENT_TYPE};
use axum::http::request::Parts;
use axum::http::{HeaderMap, StatusCode};
use serde::de::DeserializeOwned;
use std::sync::Arc;

pub type Shared = Arc<AppState>;

/// Reads the whole body; the only failure worth naming is a body over the limit.
pub async fn body_bytes(req: Request, state: &Shared) -> Result<Bytes, ApiError> {
    Bytes::from_request(req, state).await.map_err(|e| {
        if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
            ApiError::new(
                StatusCode::PAYLOAD_TOO_LARGE,
                "request body is larger than this endpoint accepts",
            )
        } else {
            ApiError::bad_request("could not read the request body")
        }
    })
}

pub fn content_type(headers: &HeaderMap) -> String {
    headers
        .get(CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.split(';').next())
        .map(|v| v.trim().to_ascii_lowercase())
        .unwrap_or_default()
}

/// Parses a JSON object, telling syntax errors (400) from values of the wrong shape (422). Every
/// body of this API is an object; serde would otherwise read a struct from an array of its fields
/// in order (`[null]` as `{"command_id": null}`), which no client means.
pub fn parse_json<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, ApiError> {
    let first = bytes.iter().find(|b| !b.is_ascii_whitespace());
    if first.is_some_and(|b| *b != b'{') {
        serde_json::from_slice::<serde::de::IgnoredAny>(bytes).map_err(malformed)?;
        return Err(ApiError::unprocessable(
            "invalid request body: expected a JSON object",
        ));
    }
    serde_json::from_slice(bytes).map_err(|e| match e.classify() {
        serde_json::error::Category::Data => {
            ApiError::unprocessable(format!("invalid request body: {e}"))
        }
        _ => malformed(e),
    })
}

fn malformed(e: serde_json::Error) -> ApiError {
    ApiError::bad_request(format!("malformed JSON: {e}"))
}

fn require_json(headers: &HeaderMap) -> Result<(), ApiError> {
    if content_type(headers) != "application/json" {
        return Err(ApiError::new(
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            "expected a JSON body with Content-Type: application/json",
        ));
    }
    Ok(())
}

/// A JSON request body of type `T`.
pub struct Body<T>(pub T);

impl<T: DeserializeOwned> FromRequest<Shared> for Body<T> {
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &Shared) -> Result<Self, ApiError> {
        require_json(req.headers())?;
        let bytes = body_bytes(req, state).await?;
        Ok(Body(parse_json(&bytes)?))
    }
}

/// A JSON body that may be absent (empty body, any content type); present, it must be valid and
/// sent as JSON.
pub struct OptionalBody<T>(pub Option<T>);

impl<T: DeserializeOwned> FromRequest<Shared> for OptionalBody<T> {
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &Shared) -> Result<Self, ApiError> {
        let sent_as_json = require_json(req.headers());
        let bytes = body_bytes(req, state).await?;
        if bytes.iter().all(|b| b.is_ascii_whitespace()) {
            return Ok(OptionalBody(None));
        }
        sent_as_json?;
        Ok(OptionalBody(Some(parse_json(&bytes)?)))
    }
}

/// The `{id}` segment of a path.
pub struct Id(pub String);

impl FromRequestParts<Shared> for Id {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &Shared) -> Result<Self, ApiError> {
        let Path(id) = Path::<String>::from_request_parts(parts, state)
            .await
            .map_err(|_| ApiError::bad_request("malformed id in the path"))?;
        if id.is_empty() || id.len() > 128 {
            return Err(ApiError::bad_request("malformed id in the path"));
        }
        Ok(Id(id))
    }
}

/// Proof that the request carried the operator token. Put it first in a handler's arguments, so a
/// request without the token is refused before its body is even read.
pub struct Operator;

impl FromRequestParts<Shared> for Operator {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &Shared) -> Result<Self, ApiError> {
        let header = parts
            .headers
            .get(AUTHORIZATION)
            .and_then(|v| v.to_str().ok());
        state.token.check_header(header)?;
        Ok(Operator)
    }
}
