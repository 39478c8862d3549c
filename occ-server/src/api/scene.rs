//! The work site: `GET /scene` (its panels and valves, world frame) and `PUT /scene/valves/{id}`
//! (a valve moved in the simulation: kept in the data folder, then sent to every provisioned
//! vehicle that is alive).

use super::extract::{Body, Id, Operator, Shared};
use super::skills::check_pose;
use crate::error::{ApiError, ApiResult};
use axum::extract::State;
use axum::Json;
use serde_json::{json, Value};
use shared::models::scene::{Scene, SceneError};
use shared::pose::Pose;

pub async fn get(State(st): State<Shared>) -> Json<Scene> {
    Json(st.gateway.ground.scene())
}

pub async fn move_valve(
    _: Operator,
    State(st): State<Shared>,
    Id(id): Id,
    Body(pose): Body<Pose>,
) -> ApiResult<Json<Value>> {
    check_pose("the valve's pose", &pose)?;
    let _writing = st.site_writes.lock().await;
    let mut next = st.gateway.ground.scene();
    next.move_valve(&id, pose).map_err(|e| match e {
        SceneError::UnknownValve(_) => ApiError::not_found(e.to_string()),
        _ => ApiError::unprocessable(e.to_string()),
    })?;
    // Kept before it is applied: a 200 is never lost to a crash.
    st.store
        .save_scene(&next)
        .map_err(|e| ApiError::internal("keeping the site in the data folder", e))?;
    let moved = st.gateway.ground.move_valve(&id, pose)?;
    let valve = moved
        .scene
        .valves
        .iter()
        .find(|v| v.id == id)
        .ok_or_else(|| ApiError::internal("moving a valve", "the valve is gone"))?;
    let commands: Vec<Value> = moved
        .commands
        .iter()
        .map(|(vehicle, command_id)| json!({"vehicle": vehicle, "command_id": command_id}))
        .collect();
    Ok(Json(json!({"valve": valve, "commands": commands})))
}
