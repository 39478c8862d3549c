//! Demonstrations: upload (JSON or MCAP), list, get, delete, export.

use super::extract::{body_bytes, content_type, parse_json, Id, Operator, Shared};
use crate::error::{ApiError, ApiResult};
use crate::mcap_io::{self, DemoMeta};
use crate::store::{new_id, now_unix_ns, rfc3339, StoredDemo};
use axum::extract::{Query, Request, State};
use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde::Deserialize;
use serde_json::{json, Value};
use shared::learning::demo::{DemonstrationSet, Trajectory};

#[derive(Deserialize)]
pub struct UploadQuery {
    name: Option<String>,
}

#[derive(Deserialize)]
struct UploadJson {
    name: Option<String>,
    demonstrations: Vec<Trajectory>,
}

/// A name shown to people: short, printable.
pub fn check_name(name: &str) -> Result<String, ApiError> {
    let name = name.trim();
    if name.is_empty() || name.chars().count() > 200 || name.chars().any(char::is_control) {
        return Err(ApiError::unprocessable(
            "name must be 1 to 200 printable characters",
        ));
    }
    Ok(name.to_string())
}

/// Makes stored demonstrations of validated trajectories (nothing is written here).
pub fn new_demos(trajectories: Vec<Trajectory>, name: &str, source: &str) -> Vec<StoredDemo> {
    let now = now_unix_ns();
    let many = trajectories.len() > 1;
    trajectories
        .into_iter()
        .enumerate()
        .map(|(i, trajectory)| StoredDemo {
            meta: DemoMeta {
                id: new_id("demo"),
                name: if many {
                    format!("{name} #{}", i + 1)
                } else {
                    name.to_string()
                },
                source: source.to_string(),
                created: rfc3339(now),
                // Distinct creation times keep the listing in upload order.
                created_unix_ns: now + i as u64,
            },
            trajectory,
        })
        .collect()
}

pub async fn upload(
    _: Operator,
    State(st): State<Shared>,
    query: Result<Query<UploadQuery>, axum::extract::rejection::QueryRejection>,
    req: Request,
) -> ApiResult<(StatusCode, Json<Value>)> {
    let Query(query) = query.map_err(|_| ApiError::bad_request("malformed query string"))?;
    let ct = content_type(req.headers());
    let bytes = body_bytes(req, &st).await?;
    let (name, trajectories) =
        match ct.as_str() {
            "application/json" => {
                let up: UploadJson = parse_json(&bytes)?;
                (up.name, up.demonstrations)
            }
            "application/x-mcap" | "application/octet-stream" => {
                let read = mcap_io::demonstrations_from_mcap(&bytes)
                    .map_err(|e| ApiError::bad_request(e.to_string()))?;
                let name = read
                    .first()
                    .and_then(|d| d.meta.as_ref())
                    .map(|m| m.name.clone());
                (name, read.into_iter().map(|d| d.trajectory).collect())
            }
            _ => return Err(ApiError::new(
                StatusCode::UNSUPPORTED_MEDIA_TYPE,
                "send demonstrations as application/json, or one MCAP file as application/x-mcap",
            )),
        };
    let set = DemonstrationSet {
        demonstrations: trajectories,
    };
    set.validate()
        .map_err(|e| ApiError::unprocessable(e.to_string()))?;
    let name = check_name(
        query
            .name
            .or(name)
            .as_deref()
            .unwrap_or("uploaded demonstration"),
    )?;
    let demos = new_demos(set.demonstrations, &name, "upload");
    let ids = st.store.add_demos(demos)?;
    Ok((StatusCode::CREATED, Json(json!({"ids": ids}))))
}

pub async fn list(State(st): State<Shared>) -> Json<Value> {
    Json(json!(st.store.demo_summaries()))
}

fn find(st: &Shared, id: &str) -> ApiResult<StoredDemo> {
    st.store
        .demo(id)
        .ok_or_else(|| ApiError::not_found(format!("unknown demonstration {id}")))
}

pub async fn get_one(State(st): State<Shared>, Id(id): Id) -> ApiResult<Json<Value>> {
    let d = find(&st, &id)?;
    let mut v = serde_json::to_value(d.summary())
        .map_err(|e| ApiError::internal("encoding a demonstration", e))?;
    v["trajectory"] = json!(d.trajectory);
    Ok(Json(v))
}

pub async fn delete_one(
    _: Operator,
    State(st): State<Shared>,
    Id(id): Id,
) -> ApiResult<StatusCode> {
    st.store.delete_demo(&id)?;
    Ok(StatusCode::NO_CONTENT)
}

#[derive(Deserialize)]
pub struct ExportQuery {
    format: Option<String>,
}

pub async fn export(
    State(st): State<Shared>,
    Id(id): Id,
    query: Result<Query<ExportQuery>, axum::extract::rejection::QueryRejection>,
) -> ApiResult<Response> {
    let Query(q) = query.map_err(|_| ApiError::bad_request("malformed query string"))?;
    let d = find(&st, &id)?;
    match q.format.as_deref().unwrap_or("json") {
        "json" => {
            let set = DemonstrationSet {
                demonstrations: vec![d.trajectory],
            };
            let body = serde_json::to_vec_pretty(&set)
                .map_err(|e| ApiError::internal("encoding a demonstration", e))?;
            Ok(file_response(
                body,
                "application/json",
                &format!("{id}.json"),
            ))
        }
        "mcap" => Ok(file_response(
            st.store.demo_mcap(&id)?,
            "application/x-mcap",
            &format!("{id}.mcap"),
        )),
        other => Err(ApiError::bad_request(format!(
            "unknown export format {other:?}: use json or mcap"
        ))),
    }
}

fn file_response(body: Vec<u8>, content_type: &'static str, file: &str) -> Response {
    (
        [
            (header::CONTENT_TYPE, content_type.to_string()),
            (
                header::CONTENT_DISPOSITION,
                format!("attachment; filename=\"{file}\""),
            ),
        ],
        body,
    )
        .into_response()
}
