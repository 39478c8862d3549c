//! Health and the console's static files.

use axum::http::{header, StatusCode, Uri};
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde_json::json;

/// Liveness, and which OCC commands: `role` is `active` for a single OCC, and for one of a
/// standby pair the role it holds now (`occ`: its id, `active`: the active OCC it knows).
pub async fn health(
    axum::extract::State(st): axum::extract::State<super::extract::Shared>,
) -> Json<serde_json::Value> {
    let mut v = json!({"status": "ok", "version": env!("CARGO_PKG_VERSION"), "role": "active"});
    if let Some(p) = st.gateway.ground.pair_view() {
        v["role"] = json!(p.role);
        v["occ"] = json!(p.occ);
        v["active"] = json!(p.active);
    }
    Json(v)
}

/// The OCC's place in a standby pair: role, fence (term), the peer and when it was last heard,
/// the lease's timings, replication, peer messages refused. A single OCC: `{"pair": false,
/// "role": "active"}`.
pub async fn occ(
    axum::extract::State(st): axum::extract::State<super::extract::Shared>,
) -> Json<serde_json::Value> {
    match st.gateway.ground.pair_view() {
        Some(p) => {
            let mut v = serde_json::to_value(&p).unwrap_or_default();
            v["pair"] = json!(true);
            Json(v)
        }
        None => Json(json!({"pair": false, "role": "active"})),
    }
}

/// Everything outside `/api/v1` is the console, embedded in the binary by the `web-console` crate.
/// Each file has a strong ETag (its content hash) and `no-cache`: a browser asks again each time,
/// and a file it already holds (three.js is 2 MB) is answered 304 without its body.
pub async fn console_asset(uri: Uri, headers: axum::http::HeaderMap) -> Response {
    match web_console::asset(uri.path()) {
        Some(a) if if_none_match(&headers, a.etag) => (
            StatusCode::NOT_MODIFIED,
            [(header::ETAG, a.etag), (header::CACHE_CONTROL, "no-cache")],
        )
            .into_response(),
        Some(a) => (
            [
                (header::CONTENT_TYPE, a.content_type),
                (header::CACHE_CONTROL, "no-cache"),
                (header::ETAG, a.etag),
            ],
            a.body,
        )
            .into_response(),
        None => (
            StatusCode::NOT_FOUND,
            [(header::CONTENT_TYPE, "text/plain; charset=utf-8")],
            "not found",
        )
            .into_response(),
    }
}

/// Whether `If-None-Match` names `etag` (RFC 9110 13.1.2: a list of tags, weak ones compared
/// weakly, or `*`).
fn if_none_match(headers: &axum::http::HeaderMap, etag: &str) -> bool {
    headers
        .get_all(header::IF_NONE_MATCH)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(','))
        .map(|t| t.trim().trim_start_matches("W/"))
        .any(|t| t == "*" || t == etag)
}

/// The latest latency experiment's summary (`DATA/experiments/latency/summary.json`, the contract's
/// `{"rows": [...]}`), with `running` (the run in progress started from the API, or null) and
/// `last_failure` (how the last API-started run failed, or null). 404 when there is neither a
/// result nor a run in progress.
pub async fn last_experiment(
    axum::extract::State(st): axum::extract::State<super::extract::Shared>,
) -> crate::error::ApiResult<Json<serde_json::Value>> {
    let path = st.experiments.out_dir().join("summary.json");
    let (running, last_failure) = st.experiments.status();
    let mut v = match std::fs::read_to_string(&path) {
        Ok(text) => serde_json::from_str(&text)
            .map_err(|e| crate::error::ApiError::internal("reading the experiment summary", e))?,
        Err(_) if running.is_some() || last_failure.is_some() => json!({"rows": []}),
        Err(_) => {
            return Err(crate::error::ApiError::not_found(
                "no latency experiment has been run yet",
            ))
        }
    };
    if let Some(obj) = v.as_object_mut() {
        obj.insert("running".into(), json!(running));
        obj.insert("last_failure".into(), json!(last_failure));
    }
    Ok(Json(v))
}

/// The files of the last latency experiment the API serves, with their content types.
const EXPERIMENT_FILES: [(&str, &str); 3] = [
    ("time_vs_delay.svg", "image/svg+xml"),
    ("success_vs_delay.svg", "image/svg+xml"),
    ("runs.csv", "text/csv; charset=utf-8"),
];

/// One of the last latency experiment's figures, or its runs, as written beside summary.json.
pub async fn experiment_file(
    axum::extract::State(st): axum::extract::State<super::extract::Shared>,
    super::extract::Id(name): super::extract::Id,
) -> crate::error::ApiResult<Response> {
    let Some((_, content_type)) = EXPERIMENT_FILES.iter().find(|(n, _)| *n == name) else {
        let known: Vec<&str> = EXPERIMENT_FILES.iter().map(|(n, _)| *n).collect();
        return Err(crate::error::ApiError::not_found(format!(
            "no experiment file {name:?} (there are {})",
            known.join(", ")
        )));
    };
    let bytes = std::fs::read(st.experiments.out_dir().join(&name))
        .map_err(|_| crate::error::ApiError::not_found("no latency experiment has been run yet"))?;
    Ok((
        [
            (header::CONTENT_TYPE, *content_type),
            (header::CACHE_CONTROL, "no-cache"),
        ],
        bytes,
    )
        .into_response())
}

/// The body of `POST /experiments/latency` (all optional).
#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StartLatency {
    /// quick (default) or full.
    #[serde(default)]
    pub preset: Option<String>,
    /// Seeds per cell (the preset's when absent), 1..=20.
    #[serde(default)]
    pub seeds: Option<u64>,
}

/// Starts the latency experiment in the background: 202 with its progress, 409 while one runs.
pub async fn start_experiment(
    _: super::extract::Operator,
    axum::extract::State(st): axum::extract::State<super::extract::Shared>,
    super::extract::OptionalBody(req): super::extract::OptionalBody<StartLatency>,
) -> crate::error::ApiResult<(StatusCode, Json<serde_json::Value>)> {
    use crate::experiment::job::StartError;
    let req = req.unwrap_or(StartLatency {
        preset: None,
        seeds: None,
    });
    let preset = req.preset.as_deref().unwrap_or("quick");
    match st.experiments.start(preset, req.seeds) {
        Ok(progress) => Ok((StatusCode::ACCEPTED, Json(json!({"running": progress})))),
        Err(e @ StartError::Busy { .. }) => Err(crate::error::ApiError::conflict(e.to_string())),
        Err(StartError::Invalid(msg)) => Err(crate::error::ApiError::unprocessable(msg)),
    }
}
