//! Skills: learn from stored demonstrations, list, get (with GMR band and reproduction), delete,
//! generalize (preview the trajectory for a new goal).

use super::demos::check_name;
use super::extract::{Body, Id, Operator, Shared};
use crate::error::{ApiError, ApiResult};
use crate::store::{new_id, now_unix_ns, rfc3339, StoredSkill};
use axum::extract::State;
use axum::http::StatusCode;
use axum::Json;
use serde::Deserialize;
use serde_json::{json, Map, Value};
use shared::learning::demo::DemonstrationSet;
use shared::learning::skill::{learn_excluding, LearnParams, Method, RolloutSpec, Skill};
use shared::pose::Pose;

/// Server-side caps on parameters, so one request cannot occupy the machine for minutes.
const MAX_KMAX: usize = 30;
const MAX_BASIS: usize = 300;
const MAX_GMM_POINTS: usize = 1000;
const MAX_RATE_HZ: f64 = 500.0;
const MAX_DEMOS: usize = 100;
/// Pooled EM runs of the typical trajectory's GMMs (default 8) and of the baseline's, whose skill
/// carries its pooled GMM.
const MAX_EM_RUNS: usize = 16;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CreateSkill {
    name: String,
    demonstrations: Vec<String>,
    method: Option<String>,
    params: Option<Map<String, Value>>,
    /// Demonstrations to leave out, by 0-based index into `demonstrations` (the report's outliers
    /// name them the same way).
    #[serde(default)]
    exclude: Vec<usize>,
}

/// Learning parameters from the request: defaults, overridden by `params`, whose keys must be
/// known (a typo would otherwise silently learn with the default).
fn learn_params(method: Method, params: Option<Map<String, Value>>) -> ApiResult<LearnParams> {
    let mut base = match serde_json::to_value(LearnParams::default()) {
        Ok(Value::Object(m)) => m,
        _ => {
            return Err(ApiError::internal(
                "preparing learning parameters",
                "defaults did not serialise",
            ))
        }
    };
    for (key, value) in params.unwrap_or_default() {
        if key == "method" {
            return Err(ApiError::unprocessable(
                "give the method at the top level, not in params",
            ));
        }
        if !base.contains_key(&key) {
            let known: Vec<&str> = base
                .keys()
                .map(String::as_str)
                .filter(|k| *k != "method")
                .collect();
            return Err(ApiError::unprocessable(format!(
                "unknown parameter {key:?} (known: {})",
                known.join(", ")
            )));
        }
        base.insert(key, value);
    }
    let mut p: LearnParams = serde_json::from_value(Value::Object(base))
        .map_err(|e| ApiError::unprocessable(format!("invalid params: {e}")))?;
    p.method = method;
    if p.kmax > MAX_KMAX
        || p.basis > MAX_BASIS
        || p.gmm_points > MAX_GMM_POINTS
        || p.rate_hz > MAX_RATE_HZ
        || p.em_runs > MAX_EM_RUNS
        || p.baseline_em_runs > MAX_EM_RUNS
    {
        return Err(ApiError::unprocessable(format!(
            "params over the server's limits: kmax <= {MAX_KMAX}, basis <= {MAX_BASIS}, gmm_points <= {MAX_GMM_POINTS}, rate_hz <= {MAX_RATE_HZ}, em_runs and baseline_em_runs <= {MAX_EM_RUNS}"
        )));
    }
    p.threads = p.threads.clamp(1, 2);
    Ok(p)
}

pub async fn create(
    _: Operator,
    State(st): State<Shared>,
    Body(req): Body<CreateSkill>,
) -> ApiResult<(StatusCode, Json<Value>)> {
    let name = check_name(&req.name)?;
    let method: Method = req
        .method
        .as_deref()
        .unwrap_or("udmp")
        .parse()
        .map_err(|_| ApiError::unprocessable("method must be \"udmp\" or \"dmp\""))?;
    if req.demonstrations.is_empty() {
        return Err(ApiError::unprocessable(
            "demonstrations must name at least one demonstration id",
        ));
    }
    if req.demonstrations.len() > MAX_DEMOS {
        return Err(ApiError::unprocessable(format!(
            "at most {MAX_DEMOS} demonstrations per skill"
        )));
    }
    let mut trajectories = Vec::new();
    for id in &req.demonstrations {
        let d = st
            .store
            .demo(id)
            .ok_or_else(|| ApiError::unprocessable(format!("unknown demonstration {id}")))?;
        trajectories.push(d.trajectory);
    }
    let params = learn_params(method, req.params)?;
    let exclude = req.exclude;
    let set = DemonstrationSet {
        demonstrations: trajectories,
    };
    // Learning is CPU work of up to a second: off the async workers.
    let (learned, ms) = tokio::task::spawn_blocking(move || {
        let t0 = std::time::Instant::now();
        let r = learn_excluding(&set, &exclude, &params);
        (r, t0.elapsed().as_secs_f64() * 1e3)
    })
    .await
    .map_err(|e| ApiError::internal("learning a skill", e))?;
    let (skill, mut report) =
        learned.map_err(|e| ApiError::unprocessable(format!("cannot learn: {e}")))?;
    report.timings_ms.total = ms;
    let report = serde_json::to_value(&report)
        .map_err(|e| ApiError::internal("encoding a learn report", e))?;
    let id = new_id("skill");
    let stored = StoredSkill {
        id: id.clone(),
        name,
        method: method.as_str().to_string(),
        created: rfc3339(now_unix_ns()),
        demonstrations: req.demonstrations,
        report: report.clone(),
        skill: skill.to_json(),
    };
    st.store.add_skill(stored)?;
    Ok((
        StatusCode::CREATED,
        Json(json!({"id": id, "report": report})),
    ))
}

fn summary(s: &StoredSkill) -> Value {
    json!({"id": s.id, "name": s.name, "method": s.method, "created": s.created,
           "demonstrations": s.demonstrations, "size_bytes": s.skill.len(),
           "excluded": s.report.get("excluded").cloned().unwrap_or_else(|| json!([]))})
}

pub async fn list(State(st): State<Shared>) -> Json<Value> {
    Json(Value::Array(
        st.store.skills().iter().map(summary).collect(),
    ))
}

/// The stored skill and its parsed form.
pub fn load(st: &Shared, id: &str) -> ApiResult<(StoredSkill, Skill)> {
    let stored = st
        .store
        .skill(id)
        .ok_or_else(|| ApiError::not_found(format!("unknown skill {id}")))?;
    let skill = Skill::from_json(&stored.skill)
        .map_err(|e| ApiError::internal("reading a stored skill", e))?;
    Ok((stored, skill))
}

pub async fn get_one(State(st): State<Shared>, Id(id): Id) -> ApiResult<Json<Value>> {
    let (stored, skill) = load(&st, &id)?;
    let reproduction = skill.rollout(&RolloutSpec::default());
    let mut v = summary(&stored);
    v["report"] = stored.report.clone();
    v["band"] = json!(skill.band());
    v["reproduction"] = json!(reproduction);
    v["start"] = json!(skill.start());
    v["goal"] = json!(skill.goal());
    v["duration_s"] = json!(skill.duration());
    // What an upload of it carries: its compact form (in chunks behind the upload's header).
    v["upload_bytes"] = json!(skill.to_compact().len());
    Ok(Json(v))
}

pub async fn delete_one(
    _: Operator,
    State(st): State<Shared>,
    Id(id): Id,
) -> ApiResult<StatusCode> {
    st.store.delete_skill(&id)?;
    Ok(StatusCode::NO_CONTENT)
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Generalize {
    goal: Pose,
    start: Option<Pose>,
    duration_s: Option<f64>,
    dt: Option<f64>,
}

pub fn check_pose(what: &str, p: &Pose) -> ApiResult<()> {
    if !p.is_valid() {
        return Err(ApiError::unprocessable(format!(
            "{what} must be finite with a non-zero quaternion"
        )));
    }
    Ok(())
}

pub async fn generalize(
    _: Operator,
    State(st): State<Shared>,
    Id(id): Id,
    Body(req): Body<Generalize>,
) -> ApiResult<Json<Value>> {
    check_pose("goal", &req.goal)?;
    if let Some(s) = &req.start {
        check_pose("start", s)?;
    }
    let dt = req.dt.unwrap_or(0.01);
    if !(dt.is_finite() && (1e-3..=0.1).contains(&dt)) {
        return Err(ApiError::unprocessable(
            "dt must be between 0.001 and 0.1 s",
        ));
    }
    if let Some(d) = req.duration_s {
        if !(d.is_finite() && d > 0.0 && d <= 600.0) {
            return Err(ApiError::unprocessable("duration_s must be in (0, 600] s"));
        }
    }
    let (_, skill) = load(&st, &id)?;
    crate::reach::check_base_goal(&req.goal)?;
    let spec = RolloutSpec {
        start: req.start,
        goal: Some(req.goal),
        start_velocity: None,
        duration: req.duration_s,
        dt,
    };
    let traj = tokio::task::spawn_blocking(move || skill.rollout(&spec))
        .await
        .map_err(|e| ApiError::internal("generalizing a skill", e))?;
    Ok(Json(json!(traj)))
}
