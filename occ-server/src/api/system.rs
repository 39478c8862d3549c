//! Health and the console's static files.

use axum::http::{header, StatusCode, Uri};
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde_json::json;

pub async fn health() -> Json<serde_json::Value> {
    Json(json!({"status": "ok", "version": env!("CARGO_PKG_VERSION")}))
}

/// The scenario every bundled vehicle runs: valve and panel poses in the world frame (NED).
pub async fn scene() -> Json<shared::scene::Scene> {
    Json(shared::scene::Scene::default())
}

/// Everything outside `/api/v1` is the console, embedded in the binary by the `web-console` crate.
pub async fn console_asset(uri: Uri) -> Response {
    match web_console::asset(uri.path()) {
        Some(a) => ([(header::CONTENT_TYPE, a.content_type), (header::CACHE_CONTROL, "no-cache")], a.body).into_response(),
        None => (StatusCode::NOT_FOUND, [(header::CONTENT_TYPE, "text/plain; charset=utf-8")], "not found").into_response(),
    }
}

/// The latest latency experiment's summary, from `DATA/experiments/latency/summary.json`.
pub async fn last_experiment(
    axum::extract::State(st): axum::extract::State<super::extract::Shared>,
) -> crate::error::ApiResult<Json<serde_json::Value>> {
    let path = st.config.data.join("experiments").join("latency").join("summary.json");
    let text = std::fs::read_to_string(&path)
        .map_err(|_| crate::error::ApiError::not_found("no latency experiment has been run yet"))?;
    let v = serde_json::from_str(&text).map_err(|e| crate::error::ApiError::internal("reading the experiment summary", e))?;
    Ok(Json(v))
}
