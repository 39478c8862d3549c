//! The emulated link: configuration (raw or a named profile) and live statistics.

use super::extract::{Body, Operator, Shared};
use crate::error::{ApiError, ApiResult};
use crate::gateway::{link_config_json, link_stats_json};
use axum::extract::State;
use axum::Json;
use serde_json::Value;
use shared::wire::link::{LinkConfig, Profile};

pub async fn get(State(st): State<Shared>) -> ApiResult<Json<Value>> {
    Ok(Json(link_config_json(&st.gateway.link_config()?)))
}

/// `{"profile": "geo"}` loads a preset; `{"uplink": L, "downlink": L}` sets both directions.
pub async fn put(
    _: Operator,
    State(st): State<Shared>,
    Body(body): Body<Value>,
) -> ApiResult<Json<Value>> {
    let obj = body
        .as_object()
        .ok_or_else(|| ApiError::unprocessable("expected a JSON object"))?;
    let config = if obj.len() == 1 && obj.contains_key("profile") {
        let name = obj["profile"]
            .as_str()
            .ok_or_else(|| ApiError::unprocessable("profile must be a string"))?;
        Profile::parse(name)
            .map_err(|e| ApiError::unprocessable(e.to_string()))?
            .config()
    } else {
        let mut c: LinkConfig = serde_json::from_value(body.clone())
            .map_err(|e| ApiError::unprocessable(format!("invalid link configuration: {e}")))?;
        // The configuration keeps a preset's name only while it is that preset, unedited: a
        // client that sends back what GET showed with one number changed has left the preset.
        c.profile = c
            .profile
            .as_deref()
            .and_then(|name| Profile::parse(name).ok())
            .filter(|p| {
                let preset = p.config();
                preset.uplink == c.uplink && preset.downlink == c.downlink
            })
            .map(|p| p.name().to_string());
        c
    };
    config
        .validate()
        .map_err(|e| ApiError::unprocessable(e.to_string()))?;
    st.gateway.set_link(config)?;
    Ok(Json(link_config_json(&st.gateway.link_config()?)))
}

pub async fn stats(State(st): State<Shared>) -> ApiResult<Json<Value>> {
    Ok(Json(link_stats_json(&st.gateway.link_stats()?)))
}
