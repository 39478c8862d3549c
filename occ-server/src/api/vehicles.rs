//! Vehicles: list, execute/abort, the supervision of a running skill (nudge, pause, resume),
//! commands, control lease, mode, demonstration recording.

use super::demos::{check_name, new_demos};
use super::extract::{Body, Id, Operator, OptionalBody, Shared};
use super::skills::{check_pose, load};
use crate::active_skill::{to_world, ActiveSkill, WorldBand, WorldDemo};
use crate::error::{ApiError, ApiResult};
use crate::gateway::command_json;
use crate::ground::{ExecuteRequest, GroundError, VehicleInfo, VehicleKind};
use axum::extract::State;
use axum::http::StatusCode;
use axum::Json;
use serde::Deserialize;
use serde_json::{json, Value};
use shared::learning::demo::DemonstrationSet;
use shared::pose::Pose;
use shared::wire::protocol::{Command, Mode, SkillUpload, Tolerance};

fn vehicle_json(st: &Shared, v: &VehicleInfo) -> Value {
    json!({"id": v.id, "kind": v.kind, "alive": v.alive, "last_seen_s": v.last_seen_s,
           "status": v.raw_status.as_deref(), "status_received_s": v.status_received_s,
           "verified": v.verified, "auth": v.auth, "ros2_refused": v.ros2_refused,
           "controller": st.leases.controller(&v.id), "recording": st.recordings.is_recording(&v.id)})
}

pub async fn list(State(st): State<Shared>) -> Json<Value> {
    Json(Value::Array(
        st.gateway
            .ground
            .vehicles()
            .iter()
            .map(|v| vehicle_json(&st, v))
            .collect(),
    ))
}

/// A vehicle that has been seen, to act on (every caller commands, plans for or records it): a
/// ROS 2 vehicle is watch only. `alive` additionally requires it to hold its liveliness token.
/// The longest a commanding request of a standby pair's active OCC waits for its standby to hold
/// the command's record before it is answered anyway.
const REPLICATION_WAIT: std::time::Duration = std::time::Duration::from_millis(500);

fn vehicle(st: &Shared, id: &str, alive: bool) -> ApiResult<VehicleInfo> {
    let v = st
        .gateway
        .ground
        .vehicle(id)
        .ok_or_else(|| ApiError::not_found(format!("unknown vehicle {id}")))?;
    if v.kind == VehicleKind::Ros2 {
        return Err(GroundError::Ros2WatchOnly(id.to_string()).into());
    }
    if alive && !v.alive {
        return Err(ApiError::conflict(format!(
            "vehicle {id} is not reachable (no liveliness)"
        )));
    }
    Ok(v)
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Execute {
    skill: String,
    target: Pose,
    tolerance: Option<Tolerance>,
    deadline_s: Option<f64>,
    lease: Option<String>,
}

pub async fn execute(
    _: Operator,
    State(st): State<Shared>,
    Id(id): Id,
    Body(req): Body<Execute>,
) -> ApiResult<(StatusCode, Json<Value>)> {
    check_pose("target", &req.target)?;
    if let Some(t) = &req.tolerance {
        let ok = |v: f64| v.is_finite() && v > 0.0;
        if !ok(t.position_m)
            || !ok(t.orientation_rad)
            || t.position_m > 1.0
            || t.orientation_rad > 3.2
        {
            return Err(ApiError::unprocessable(
                "tolerance: position_m in (0, 1], orientation_rad in (0, 3.2]",
            ));
        }
    }
    if let Some(d) = req.deadline_s {
        if !(d.is_finite() && d > 0.0 && d <= 3600.0) {
            return Err(ApiError::unprocessable("deadline_s must be in (0, 3600] s"));
        }
    }
    let v = vehicle(&st, &id, true)?;
    if let Some(lease) = &req.lease {
        // A standby commands nothing: the operator is told which OCC is active.
        st.gateway.ground.check_active()?;
        st.leases.check(&id, Some(lease))?;
    }
    let (stored, skill, plan) = plan_for(&st, &v, &req.skill, req.target).await?;
    if let Err(conflict) = &plan.clearance {
        let bent = match &plan.avoidance {
            crate::reach::Avoidance::Failed(why) => format!("; {why}"),
            _ => String::new(),
        };
        return Err(ApiError::unprocessable(format!(
            "the skill's path to the target does not keep off the panels: {conflict}{bent}; \
             nothing was sent"
        )));
    }
    // Only what the vehicle needs crosses the link: the skill's compact form, without its band.
    let upload = SkillUpload::of(&skill)
        .map_err(|e| ApiError::internal("preparing a skill for upload", e))?;
    st.gateway.ground.register_skill(&stored.id, upload);
    let deadline_s = req
        .deadline_s
        .unwrap_or_else(|| (4.0 * skill.duration()).max(60.0));
    let request = ExecuteRequest {
        skill_id: stored.id.clone(),
        target: req.target,
        tolerance: req.tolerance.unwrap_or_default(),
        deadline_s,
        avoid_panels: plan.bends(),
    };
    let command_id = st.gateway.ground.execute(&id, request)?;
    // One of a standby pair answers once its standby holds the command's record.
    st.gateway.ground.replicated(REPLICATION_WAIT).await;
    if st.active_skills.watched() {
        st.active_skills
            .publish(drawing(&st, &id, &command_id, &stored, &skill, &plan));
    }
    Ok((
        StatusCode::ACCEPTED,
        Json(json!({"command_id": command_id})),
    ))
}

/// What the accepted execute `command_id` on `vehicle` draws for a viewer: the demonstrations the
/// skill was learned from (those its report names `excluded` left out, and any deleted since) and
/// its band where the plan puts the arm base, and the path the vehicle is asked to fly.
fn drawing(
    st: &Shared,
    vehicle: &str,
    command_id: &str,
    stored: &crate::store::StoredSkill,
    skill: &shared::learning::skill::Skill,
    plan: &crate::reach::ExecutePlan,
) -> ActiveSkill {
    let excluded: Vec<usize> = stored
        .report
        .get("excluded")
        .and_then(Value::as_array)
        .map(|a| {
            a.iter()
                .filter_map(|i| i.as_u64().and_then(|i| usize::try_from(i).ok()))
                .collect()
        })
        .unwrap_or_default();
    let demonstrations = stored
        .demonstrations
        .iter()
        .enumerate()
        .filter(|(i, _)| !excluded.contains(i))
        .filter_map(|(_, demo_id)| {
            let d = st.store.demo(demo_id)?;
            Some(WorldDemo::place(&plan.base, demo_id, &d.trajectory))
        })
        .collect();
    ActiveSkill {
        vehicle: vehicle.to_string(),
        command_id: command_id.to_string(),
        skill_id: stored.id.clone(),
        demonstrations,
        band: skill.band().map(|b| WorldBand::place(&plan.base, b)),
        path: to_world(&plan.base, &plan.path.position),
    }
}

/// The stored skill `skill_id` (an unknown one is 422: it is named in the body) and the ground's
/// foresight of an execute of it at `target` on vehicle `v` (`reach::plan_execute`), off the async
/// runtime: the path check follows the arm through a few hundred samples.
async fn plan_for(
    st: &Shared,
    v: &VehicleInfo,
    skill_id: &str,
    target: Pose,
) -> ApiResult<(
    crate::store::StoredSkill,
    shared::learning::skill::Skill,
    crate::reach::ExecutePlan,
)> {
    let (stored, skill) = match load(st, skill_id) {
        Err(e) if e.status == StatusCode::NOT_FOUND => {
            return Err(ApiError::unprocessable(e.message))
        }
        other => other?,
    };
    let status = v
        .status
        .clone()
        .ok_or_else(|| ApiError::conflict(format!("no status from {} yet", v.id)))?;
    let scene = st.gateway.ground.scene();
    let for_plan = skill.clone();
    let plan = tokio::task::spawn_blocking(move || {
        crate::reach::plan_execute(&status, &target, &for_plan, &scene)
    })
    .await
    .map_err(|e| ApiError::internal("planning an execute", e))?
    .map_err(ApiError::from)?;
    Ok((stored, skill, plan))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanRequest {
    skill: String,
    target: Pose,
}

/// `POST /vehicles/{id}/plan`: what an execute at `target` would do, without sending anything:
/// from where (here, or the standoff the vehicle flies to first), the skill's generalised path in
/// the world, and how close it comes to the site's panels, or where it would run into one.
pub async fn plan(
    _: Operator,
    State(st): State<Shared>,
    Id(id): Id,
    Body(req): Body<PlanRequest>,
) -> ApiResult<Json<Value>> {
    check_pose("target", &req.target)?;
    let v = vehicle(&st, &id, false)?;
    let (_, _, plan) = plan_for(&st, &v, &req.skill, req.target).await?;
    // The same placement an execute draws its path with (`ActiveSkill::path`).
    let world = to_world(&plan.base, &plan.path.position);
    let station = match plan.approach {
        crate::reach::Approach::FromHere => None,
        crate::reach::Approach::FromStandoff(s) => Some(s),
    };
    let said = |c: &shared::models::clearance::Conflict| json!({"message": c.to_string(), "sample": c.sample, "t": c.time_s});
    let (clearance_m, conflict) = match &plan.clearance {
        Ok(c) => (Some(c.min_m), None),
        Err(c) => (None, Some(said(c))),
    };
    Ok(Json(json!({
        "approach": if station.is_some() { "standoff" } else { "here" },
        "station": station,
        "hull_m": rov_agent::config::work_class().size_m,
        "base": plan.base,
        "goal": plan.goal,
        "path": plan.path,
        "path_world": world,
        "clearance_m": clearance_m,
        "conflict": conflict,
        // The skill's own path would have run into a panel and bends off it (`avoided`), or
        // could not be bent clear (`unbendable`, why).
        "avoided": match &plan.avoidance {
            crate::reach::Avoidance::Bent(c) => Some(said(c)),
            _ => None,
        },
        "unbendable": match &plan.avoidance {
            crate::reach::Avoidance::Failed(why) => Some(why.clone()),
            _ => None,
        },
    })))
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct Abort {
    command_id: Option<String>,
}

pub async fn abort(
    _: Operator,
    State(st): State<Shared>,
    Id(id): Id,
    OptionalBody(req): OptionalBody<Abort>,
) -> ApiResult<(StatusCode, Json<Value>)> {
    vehicle(&st, &id, false)?;
    let req = req.unwrap_or_default();
    let command_id = st.gateway.ground.abort(&id, req.command_id.as_deref())?;
    // One of a standby pair answers once its standby holds the command's record.
    st.gateway.ground.replicated(REPLICATION_WAIT).await;
    Ok((
        StatusCode::ACCEPTED,
        Json(json!({"command_id": command_id})),
    ))
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct Supervise {
    /// The running skill's execute command (any running skill when absent).
    command_id: Option<String>,
    /// World frame (NED), metres: only for a nudge.
    offset: Option<[f64; 3]>,
    lease: Option<String>,
}

/// Which supervision a route asks for.
#[derive(Clone, Copy)]
pub enum Supervision {
    Nudge,
    Pause,
    Resume,
}

/// `POST /vehicles/{id}/nudge|pause|resume`: supervised autonomy of the running skill.
pub async fn supervise(
    what: Supervision,
    st: Shared,
    id: String,
    req: Option<Supervise>,
) -> ApiResult<(StatusCode, Json<Value>)> {
    let req = req.unwrap_or_default();
    vehicle(&st, &id, false)?;
    if let Some(lease) = &req.lease {
        // A standby commands nothing: the operator is told which OCC is active.
        st.gateway.ground.check_active()?;
        st.leases.check(&id, Some(lease))?;
    }
    let command_id = req.command_id;
    let command = match (what, req.offset) {
        (Supervision::Nudge, Some(offset)) => Command::Nudge { command_id, offset },
        (Supervision::Nudge, None) => {
            return Err(ApiError::unprocessable(
                "a nudge needs \"offset\": [north, east, down] in metres",
            ))
        }
        (_, Some(_)) => {
            return Err(ApiError::unprocessable(
                "\"offset\" belongs to a nudge, not to a pause or resume",
            ))
        }
        (Supervision::Pause, None) => Command::Pause { command_id },
        (Supervision::Resume, None) => Command::Resume { command_id },
    };
    let command_id = st.gateway.ground.supervise(&id, command)?;
    // One of a standby pair answers once its standby holds the command's record.
    st.gateway.ground.replicated(REPLICATION_WAIT).await;
    Ok((
        StatusCode::ACCEPTED,
        Json(json!({"command_id": command_id})),
    ))
}

pub async fn nudge(
    _: Operator,
    State(st): State<Shared>,
    Id(id): Id,
    OptionalBody(req): OptionalBody<Supervise>,
) -> ApiResult<(StatusCode, Json<Value>)> {
    supervise(Supervision::Nudge, st, id, req).await
}

pub async fn pause(
    _: Operator,
    State(st): State<Shared>,
    Id(id): Id,
    OptionalBody(req): OptionalBody<Supervise>,
) -> ApiResult<(StatusCode, Json<Value>)> {
    supervise(Supervision::Pause, st, id, req).await
}

pub async fn resume(
    _: Operator,
    State(st): State<Shared>,
    Id(id): Id,
    OptionalBody(req): OptionalBody<Supervise>,
) -> ApiResult<(StatusCode, Json<Value>)> {
    supervise(Supervision::Resume, st, id, req).await
}

pub async fn command(State(st): State<Shared>, Id(id): Id) -> ApiResult<Json<Value>> {
    let c = st
        .gateway
        .ground
        .command(&id)
        .ok_or_else(|| ApiError::not_found(format!("unknown command {id}")))?;
    Ok(Json(command_json(&c)))
}

pub async fn commands(State(st): State<Shared>) -> Json<Value> {
    Json(Value::Array(
        st.gateway
            .ground
            .commands()
            .iter()
            .map(command_json)
            .collect(),
    ))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Control {
    operator: String,
    #[serde(default)]
    takeover: bool,
}

pub async fn take_control(
    _: Operator,
    State(st): State<Shared>,
    Id(id): Id,
    Body(req): Body<Control>,
) -> ApiResult<Json<Value>> {
    let operator = check_name(&req.operator)?;
    vehicle(&st, &id, false)?;
    // A standby controls nothing: the console is told which OCC is active.
    st.gateway.ground.check_active()?;
    let lease = st.leases.acquire(&id, &operator, req.takeover)?;
    st.gateway.ground.set_control_leases(st.leases.list());
    Ok(Json(
        json!({"lease": lease.lease, "operator": lease.operator, "vehicle": id}),
    ))
}

pub async fn release_control(
    _: Operator,
    State(st): State<Shared>,
    Id(id): Id,
) -> ApiResult<StatusCode> {
    st.gateway.ground.check_active()?;
    if st.leases.release(&id) {
        st.gateway.ground.set_control_leases(st.leases.list());
        Ok(StatusCode::NO_CONTENT)
    } else {
        Err(ApiError::conflict(format!("nobody controls {id}")))
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SetMode {
    mode: String,
    lease: Option<String>,
}

pub async fn set_mode(
    _: Operator,
    State(st): State<Shared>,
    Id(id): Id,
    Body(req): Body<SetMode>,
) -> ApiResult<(StatusCode, Json<Value>)> {
    let mode = match req.mode.as_str() {
        "station_keeping" => Mode::StationKeeping,
        "teleoperation" => Mode::Teleoperation,
        "hold" => Mode::Hold,
        other => {
            return Err(ApiError::unprocessable(format!(
                "mode {other:?} cannot be set: use station_keeping, teleoperation or hold (skills start with execute)"
            )))
        }
    };
    vehicle(&st, &id, true)?;
    // A standby commands nothing: the operator is told which OCC is active.
    st.gateway.ground.check_active()?;
    st.leases.check(&id, req.lease.as_deref())?;
    let command_id = st.gateway.ground.set_mode(&id, mode)?;
    // One of a standby pair answers once its standby holds the command's record.
    st.gateway.ground.replicated(REPLICATION_WAIT).await;
    Ok((
        StatusCode::ACCEPTED,
        Json(json!({"command_id": command_id})),
    ))
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct StartRecording {
    name: Option<String>,
}

pub async fn start_recording(
    _: Operator,
    State(st): State<Shared>,
    Id(id): Id,
    OptionalBody(req): OptionalBody<StartRecording>,
) -> ApiResult<(StatusCode, Json<Value>)> {
    let req = req.unwrap_or_default();
    let name = check_name(req.name.as_deref().unwrap_or(&format!("recording of {id}")))?;
    vehicle(&st, &id, true)?;
    let recording_id = st.recordings.start(&id, name)?;
    Ok((
        StatusCode::CREATED,
        Json(json!({"recording_id": recording_id})),
    ))
}

pub async fn stop_recording(
    _: Operator,
    State(st): State<Shared>,
    Id(id): Id,
) -> ApiResult<(StatusCode, Json<Value>)> {
    let r = st.recordings.stop(&id)?;
    let set = DemonstrationSet {
        demonstrations: vec![r.trajectory],
    };
    set.validate().map_err(|e| {
        ApiError::unprocessable(format!("the recording cannot be a demonstration: {e}"))
    })?;
    let demos = new_demos(set.demonstrations, &r.name, "recording");
    let ids = st.store.add_demos(demos)?;
    Ok((
        StatusCode::CREATED,
        Json(json!({"ids": ids, "truncated": r.truncated})),
    ))
}
