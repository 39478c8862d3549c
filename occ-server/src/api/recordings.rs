//! `GET /recordings...`: the telemetry recordings of the data folder, for replay in the console and
//! as MCAP files for Foxglove (`crate::replay` reads them; this module only speaks HTTP).

use super::extract::{Id, Shared};
use crate::error::{ApiError, ApiResult};
use crate::replay::{Catalog, RecordingInfo, ReplayError};
use crate::store::rfc3339;
use axum::body::{Body, Bytes};
use axum::extract::{Query, State};
use axum::http::header;
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde_json::{json, Value};
use std::collections::HashMap;
use std::sync::Arc;

type QueryMap = Result<Query<HashMap<String, String>>, axum::extract::rejection::QueryRejection>;

/// Runs a read of the catalog on a blocking thread (it reads files).
async fn blocking<T: Send + 'static>(
    st: &Shared,
    f: impl FnOnce(&Catalog) -> Result<T, ReplayError> + Send + 'static,
) -> ApiResult<T> {
    let catalog: Arc<Catalog> = st.replay.clone();
    tokio::task::spawn_blocking(move || f(&catalog))
        .await
        .map_err(|e| ApiError::internal("reading a recording", e))?
        .map_err(ApiError::from)
}

fn info_json(r: &RecordingInfo) -> Value {
    let (start, end) = match r.span_ns {
        Some((a, b)) => (json!(rfc3339(a)), json!(rfc3339(b))),
        None => (Value::Null, Value::Null),
    };
    json!({
        "id": r.id, "vehicle": r.vehicle, "file": r.file, "complete": r.complete,
        "bytes": r.bytes, "messages": r.messages, "start": start, "end": end,
        "start_unix_s": r.span_ns.map(|(a, _)| a as f64 * 1e-9),
        "duration_s": r.duration_s(),
    })
}

/// A number of seconds from the query, `default` when absent.
fn seconds(q: &HashMap<String, String>, name: &str, default: Option<f64>) -> ApiResult<f64> {
    match q.get(name) {
        None => default.ok_or_else(|| {
            ApiError::bad_request(format!("missing query parameter {name} (seconds)"))
        }),
        Some(text) => text.trim().parse::<f64>().map_err(|_| {
            ApiError::bad_request(format!(
                "query parameter {name} is not a number of seconds: {text:?}"
            ))
        }),
    }
}

fn query(q: QueryMap) -> ApiResult<HashMap<String, String>> {
    let Query(q) = q.map_err(|_| ApiError::bad_request("malformed query string"))?;
    Ok(q)
}

pub async fn list(State(st): State<Shared>) -> ApiResult<Json<Value>> {
    let all = blocking(&st, |c| Ok(c.list())).await?;
    Ok(Json(Value::Array(all.iter().map(info_json).collect())))
}

pub async fn get_one(State(st): State<Shared>, Id(id): Id) -> ApiResult<Json<Value>> {
    let r = blocking(&st, move |c| c.info(&id)).await?;
    Ok(Json(info_json(&r)))
}

/// Default length of a status window, seconds.
const DEFAULT_WINDOW_S: f64 = 30.0;

pub async fn statuses(State(st): State<Shared>, Id(id): Id, q: QueryMap) -> ApiResult<Json<Value>> {
    let q = query(q)?;
    let from = seconds(&q, "from", Some(0.0))?;
    let to = seconds(&q, "to", Some(from + DEFAULT_WINDOW_S))?;
    let answer_id = id.clone();
    let (vehicle, w) = blocking(&st, move |c| {
        let w = c.statuses(&id, from, to)?;
        Ok((c.info(&id)?.vehicle, w))
    })
    .await?;
    Ok(Json(json!({
        "recording": answer_id, "vehicle": vehicle, "from": w.from_s, "to": w.to_s,
        "statuses": w.statuses.into_iter().map(|s| json!({"t": s.t_s, "status": s.status})).collect::<Vec<_>>(),
        "video": w.video_s, "next": w.next_s,
    })))
}

pub async fn video(State(st): State<Shared>, Id(id): Id, q: QueryMap) -> ApiResult<Json<Value>> {
    let q = query(q)?;
    let at = seconds(&q, "at", None)?;
    let answer_id = id.clone();
    let f = blocking(&st, move |c| c.frame_at(&id, at)).await?;
    Ok(Json(json!({
        "recording": answer_id, "t": f.t_s, "format": f.format, "data": f.data,
    })))
}

/// The recording as one MCAP file, read from disk as it is sent (never whole in memory).
pub async fn file(State(st): State<Shared>, Id(id): Id) -> ApiResult<Response> {
    use futures::StreamExt;
    use tokio::io::AsyncReadExt;
    let d = blocking(&st, move |c| c.download(&id)).await?;
    let opened = tokio::fs::File::open(&d.path)
        .await
        .map_err(|e| ApiError::internal("opening a recording", e))?;
    let length = d.len + d.closing.len() as u64;
    let body = futures::stream::unfold(Some(opened.take(d.len)), |from| async move {
        let mut from = from?;
        let mut buf = vec![0u8; 64 * 1024];
        match from.read(&mut buf).await {
            Ok(0) => None,
            Ok(n) => {
                buf.truncate(n);
                Some((Ok::<_, std::io::Error>(Bytes::from(buf)), Some(from)))
            }
            Err(e) => Some((Err(e), None)),
        }
    })
    .chain(futures::stream::iter(
        (!d.closing.is_empty()).then(|| Ok(Bytes::from(d.closing))),
    ));
    Ok((
        [
            (header::CONTENT_TYPE, "application/x-mcap".to_string()),
            (header::CONTENT_LENGTH, length.to_string()),
            (
                header::CONTENT_DISPOSITION,
                format!("attachment; filename=\"{}\"", d.file_name),
            ),
        ],
        Body::from_stream(body),
    )
        .into_response())
}
