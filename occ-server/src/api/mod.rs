//! The HTTP API: one route table from which both the axum router and the OpenAPI document are
//! built, so the document cannot drift from what the server serves.

pub mod demos;
pub mod extract;
pub mod link;
pub mod openapi;
pub mod recordings;
pub mod scene;
pub mod skills;
pub mod system;
pub mod vehicles;
pub mod ws;

use crate::error::ApiError;
use axum::extract::DefaultBodyLimit;
use axum::http::Method;
use axum::routing::MethodRouter;
use axum::Router;
use extract::Shared;
use serde_json::{json, Value};
use shared::wire::link::{Profile, MAX_DELAY_MS};

/// Body limit of every endpoint but the demonstration upload.
pub const BODY_LIMIT: usize = 1 << 20;
/// Body limit of `POST /api/v1/demonstrations`.
pub const DEMO_BODY_LIMIT: usize = 32 << 20;

pub const PREFIX: &str = "/api/v1";

/// One endpoint: what the router serves and what the OpenAPI document says about it.
pub struct Route {
    pub method: Method,
    /// Path below [`PREFIX`], axum syntax (`/skills/{id}`), which is also OpenAPI's.
    pub path: &'static str,
    pub summary: &'static str,
    /// Needs `Authorization: Bearer TOKEN`.
    pub operator: bool,
    /// JSON schema of the request body, if it takes one.
    pub request: Option<Value>,
    /// Whether that body must be there (an empty body means the defaults otherwise).
    pub body_required: bool,
    /// Query parameters: name, JSON schema, whether it is required, what it means.
    pub query: Vec<(&'static str, Value, bool, &'static str)>,
    /// Status codes it answers with and what they mean.
    pub responses: Vec<(u16, &'static str)>,
    pub handler: MethodRouter<Shared>,
}

fn route(
    method: Method,
    path: &'static str,
    summary: &'static str,
    handler: MethodRouter<Shared>,
) -> Route {
    let operator = method != Method::GET;
    Route {
        method,
        path,
        summary,
        operator,
        request: None,
        body_required: false,
        query: Vec::new(),
        responses: vec![(200, "OK")],
        handler,
    }
}

impl Route {
    fn body(mut self, schema: Value) -> Self {
        self.request = Some(schema);
        self.body_required = true;
        self
    }
    /// A JSON body that may be left out (`OptionalBody`).
    fn optional_body(mut self, schema: Value) -> Self {
        self.request = Some(schema);
        self.body_required = false;
        self
    }
    fn query(
        mut self,
        name: &'static str,
        schema: Value,
        required: bool,
        what: &'static str,
    ) -> Self {
        self.query.push((name, schema, required, what));
        self
    }
    fn responds(mut self, codes: &[(u16, &'static str)]) -> Self {
        self.responses = codes.to_vec();
        self
    }
}

pub(crate) fn pose_schema() -> Value {
    json!({"type": "object", "required": ["position", "orientation"], "properties": {
        "position": {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3},
        "orientation": {"type": "array", "items": {"type": "number"}, "minItems": 4, "maxItems": 4,
                        "description": "unit quaternion [w, x, y, z]"}}})
}

/// An optional field that may also be sent as null (serde reads null as absent). OpenAPI 3.0
/// wants null listed among an enum's values as well.
fn nullable(mut schema: Value) -> Value {
    schema["nullable"] = json!(true);
    if let Some(values) = schema.get_mut("enum").and_then(Value::as_array_mut) {
        values.push(Value::Null);
    }
    schema
}

/// The body of nudge (`offset` required) and of pause / resume (no `offset`).
fn supervise_schema(nudge: bool) -> Value {
    let mut properties = json!({
        "command_id": nullable(json!({"type": "string", "description": "the running skill's execute command (any running skill when absent)"})),
        "lease": nullable(json!({"type": "string"}))});
    if nudge {
        properties["offset"] = json!({"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3,
            "description": "north, east, down in metres (world frame), at most 0.1 m long"});
        return json!({"type": "object", "required": ["offset"], "properties": properties});
    }
    json!({"type": "object", "properties": properties})
}

/// One direction of the link (`shared::wire::link::DirectionConfig`).
pub(crate) fn link_schema() -> Value {
    let at_least_zero = json!({"type": "number", "minimum": 0});
    let milliseconds = json!({"type": "number", "minimum": 0, "maximum": MAX_DELAY_MS});
    let probability = json!({"type": "number", "minimum": 0, "maximum": 1});
    json!({"type": "object", "additionalProperties": false, "required": ["delay_ms", "bandwidth_bps"], "properties": {
        "delay_ms": milliseconds, "jitter_ms": milliseconds, "bandwidth_bps": at_least_zero,
        "loss": probability,
        "gilbert_elliott": nullable(json!({"type": "object", "required": ["p_good_to_bad", "p_bad_to_good"], "properties": {
            "p_good_to_bad": probability, "p_bad_to_good": probability, "loss_good": probability, "loss_bad": probability}})),
        "queue_bytes": {"type": "integer", "minimum": 0}, "queue_messages": {"type": "integer", "minimum": 0},
        "packet_bytes": {"type": "integer", "minimum": 0},
        "reorder": {"type": "boolean"}, "up": {"type": "boolean"},
        "outages": {"type": "array", "items": {"type": "object", "required": ["start_s", "duration_s"],
            "properties": {"start_s": at_least_zero, "duration_s": at_least_zero}}}}})
}

/// `PUT /link`: a preset by name, or both directions (with the name GET showed, or null).
fn put_link_schema() -> Value {
    let names: Vec<&str> = Profile::ALL.iter().map(|p| p.name()).collect();
    let profile = json!({"type": "string", "enum": names});
    json!({"oneOf": [
        {"type": "object", "additionalProperties": false, "required": ["profile"], "properties": {"profile": profile}},
        {"type": "object", "additionalProperties": false, "required": ["uplink", "downlink"], "properties": {
            "uplink": link_schema(), "downlink": link_schema(),
            "profile": nullable(json!({"type": "string",
                "description": "kept only while both directions are that preset's, else null"}))}}]})
}

pub(crate) fn trajectory_schema() -> Value {
    json!({"type": "object", "required": ["t", "position", "orientation"], "properties": {
        "t": {"type": "array", "items": {"type": "number"}},
        "position": {"type": "array", "items": {"type": "array", "items": {"type": "number"}}},
        "orientation": {"type": "array", "items": {"type": "array", "items": {"type": "number"}}}}})
}

/// A time in a recording, seconds from its start.
fn recording_time_schema() -> Value {
    json!({"type": "number", "minimum": 0, "maximum": 1.0e7})
}

/// Every endpoint of the API.
pub fn routes() -> Vec<Route> {
    use axum::routing::{delete, get, post};
    vec![
        route(Method::GET, "/health", "Liveness: {\"status\":\"ok\",\"version\",\"role\":\"active\"|\"standby\"}", get(system::health)),
        route(Method::GET, "/occ", "This OCC in a standby pair: role active|standby, fence (term), the peer and when it was last heard, takeover time, replication, peer messages refused ({\"pair\": false} for a single OCC)", get(system::occ)),
        route(Method::GET, "/openapi.json", "This OpenAPI 3 document", get(openapi::document)),
        route(Method::GET, "/scene", "The work site in the world frame (NED): panels, valves (the default one also as valve), vehicle start, depth", get(scene::get)),
        route(Method::PUT, "/scene/valves/{id}", "Move a valve in the simulation, onto whichever panel's face holds the pose; kept in the data folder and sent to every provisioned vehicle alive", axum::routing::put(scene::move_valve))
            .body(pose_schema())
            .responds(&[(200, "{\"valve\": {id, panel, position, orientation}, \"commands\": [{vehicle, command_id}]}"), (401, "no operator token"), (404, "unknown valve"), (422, "invalid pose, or not on a panel's face (named)")]),
        route(Method::POST, "/demonstrations", "Upload demonstrations (JSON set, or one MCAP file as application/x-mcap or application/octet-stream)", post(demos::upload).layer(DefaultBodyLimit::max(DEMO_BODY_LIMIT)))
            .body(json!({"type": "object", "required": ["demonstrations"], "properties": {
                "name": nullable(json!({"type": "string"})), "demonstrations": {"type": "array", "items": trajectory_schema()}}}))
            .responds(&[(201, "{\"ids\": [...]}"), (400, "malformed JSON or MCAP"), (401, "no operator token"), (413, "body over 32 MiB"), (415, "unsupported content type"), (422, "invalid demonstration (named)")]),
        route(Method::GET, "/demonstrations", "List demonstrations", get(demos::list)),
        route(Method::GET, "/demonstrations/{id}", "One demonstration with its trajectory", get(demos::get_one))
            .responds(&[(200, "OK"), (404, "unknown demonstration")]),
        route(Method::DELETE, "/demonstrations/{id}", "Delete a demonstration", delete(demos::delete_one))
            .responds(&[(204, "deleted"), (401, "no operator token"), (404, "unknown demonstration")]),
        route(Method::GET, "/demonstrations/{id}/export", "The demonstration as a file: ?format=json|mcap", get(demos::export))
            .responds(&[(200, "the file"), (400, "unknown format"), (404, "unknown demonstration")]),
        route(Method::POST, "/skills", "Learn a skill from stored demonstrations", post(skills::create))
            .body(json!({"type": "object", "required": ["name", "demonstrations"], "properties": {
                "name": {"type": "string"}, "demonstrations": {"type": "array", "items": {"type": "string"}},
                "method": nullable(json!({"type": "string", "enum": ["udmp", "dmp"]})),
                "params": nullable(json!({"type": "object", "description": "learning parameters (kmax, basis, ...), see docs/learning.md"})),
                "exclude": {"type": "array", "items": {"type": "integer", "minimum": 0},
                    "description": "demonstrations to leave out, by 0-based index into demonstrations (as the report's outliers name them)"}}}))
            .responds(&[(201, "{\"id\", \"report\"}"), (401, "no operator token"), (422, "invalid request, unknown demonstration, or learning failed (named)")]),
        route(Method::GET, "/skills", "List skills", get(skills::list)),
        route(Method::GET, "/skills/{id}", "One skill with report, GMR band and reproduction", get(skills::get_one))
            .responds(&[(200, "OK"), (404, "unknown skill")]),
        route(Method::DELETE, "/skills/{id}", "Delete a skill", delete(skills::delete_one))
            .responds(&[(204, "deleted"), (401, "no operator token"), (404, "unknown skill")]),
        route(Method::POST, "/skills/{id}/generalize", "Preview the skill's trajectory for a new goal (manipulator base frame)", post(skills::generalize))
            .body(json!({"type": "object", "required": ["goal"], "properties": {"goal": pose_schema(), "start": nullable(pose_schema()),
                "duration_s": nullable(json!({"type": "number", "exclusiveMinimum": true, "minimum": 0, "maximum": 600})),
                "dt": nullable(json!({"type": "number", "minimum": 0.001, "maximum": 0.1}))}}))
            .responds(&[(200, "trajectory {t, position, orientation}"), (404, "unknown skill"), (422, "invalid or unreachable goal")]),
        route(Method::GET, "/link", "Link configuration {uplink, downlink, profile}", get(link::get)),
        route(Method::PUT, "/link", "Set the link: {profile} preset or {uplink, downlink}", axum::routing::put(link::put))
            .body(put_link_schema())
            .responds(&[(200, "the new configuration"), (401, "no operator token"), (422, "invalid configuration (named)")]),
        route(Method::GET, "/link/stats", "Live link statistics per direction", get(link::stats)),
        route(Method::GET, "/vehicles", "Every vehicle seen on the vehicle network, with its latest status: kind native (this system's protocol) or ros2 (a geometry_msgs/msg/PoseStamped on /<name>/pose through rmw_zenoh, watch only)", get(vehicles::list)),
        route(Method::POST, "/vehicles/{id}/plan", "What an execute at a world-frame target would do, without sending it: from here or from a standoff, the skill's path (base frame and world) and its clearance from the site's panels", post(vehicles::plan))
            .body(json!({"type": "object", "required": ["skill", "target"], "properties": {"skill": {"type": "string"}, "target": pose_schema()}}))
            .responds(&[(200, "{approach: here|standoff, station, hull_m, base, goal, path, path_world, clearance_m, conflict, avoided, unbendable}"), (401, "no operator token"), (404, "unknown vehicle"), (409, "no status from the vehicle yet, or a ROS 2 vehicle (watch only)"), (422, "invalid target, unknown skill, or no station serves the target (named)")]),
        route(Method::POST, "/vehicles/{id}/execute", "Execute a learned skill at a world-frame target", post(vehicles::execute))
            .body(json!({"type": "object", "required": ["skill", "target"], "properties": {"skill": {"type": "string"}, "target": pose_schema(),
                "tolerance": nullable(json!({"type": "object", "required": ["position_m", "orientation_rad"],
                    "properties": {"position_m": {"type": "number"}, "orientation_rad": {"type": "number"}}})),
                "deadline_s": nullable(json!({"type": "number"})), "lease": nullable(json!({"type": "string"}))}}))
            .responds(&[(202, "{\"command_id\"}"), (401, "no operator token"), (404, "unknown vehicle"), (409, "vehicle not reachable, lease taken over, not provisioned, or a ROS 2 vehicle (watch only)"), (422, "invalid or unreachable target, unknown skill, or a path that cannot be kept off the panels even bent (named)")]),
        route(Method::POST, "/vehicles/{id}/abort", "Abort the running skill (or only the command named)", post(vehicles::abort))
            .optional_body(json!({"type": "object", "properties": {"command_id": nullable(json!({"type": "string"}))}}))
            .responds(&[(202, "{\"command_id\"}"), (404, "unknown vehicle"), (409, "a ROS 2 vehicle (watch only)")]),
        route(Method::POST, "/vehicles/{id}/nudge", "Move the running skill's target by an offset (world frame, m) without restarting it", post(vehicles::nudge))
            .body(supervise_schema(true))
            .responds(&[(202, "{\"command_id\"}: the vehicle's verdict is that command's result"), (401, "no operator token"), (404, "unknown vehicle"), (409, "lease taken over, or a ROS 2 vehicle (watch only)"), (422, "no offset, or over 0.1 m")]),
        route(Method::POST, "/vehicles/{id}/pause", "Pause the running skill (the arm holds, the deadline stops)", post(vehicles::pause))
            .optional_body(supervise_schema(false))
            .responds(&[(202, "{\"command_id\"}"), (401, "no operator token"), (404, "unknown vehicle"), (409, "lease taken over, or a ROS 2 vehicle (watch only)")]),
        route(Method::POST, "/vehicles/{id}/resume", "Resume the paused skill", post(vehicles::resume))
            .optional_body(supervise_schema(false))
            .responds(&[(202, "{\"command_id\"}"), (401, "no operator token"), (404, "unknown vehicle"), (409, "lease taken over, or a ROS 2 vehicle (watch only)")]),
        route(Method::GET, "/commands", "Every command, newest first", get(vehicles::commands)),
        route(Method::GET, "/commands/{id}", "One command's state and progress", get(vehicles::command))
            .responds(&[(200, "OK"), (404, "unknown command")]),
        route(Method::POST, "/vehicles/{id}/control", "Take the control lease ({operator}, optional takeover)", post(vehicles::take_control))
            .body(json!({"type": "object", "required": ["operator"], "properties": {"operator": {"type": "string"}, "takeover": {"type": "boolean"}}}))
            .responds(&[(200, "{\"lease\", \"operator\"}"), (404, "unknown vehicle"), (409, "controlled by someone else, or a ROS 2 vehicle (watch only)")]),
        route(Method::DELETE, "/vehicles/{id}/control", "Release the control lease", delete(vehicles::release_control))
            .responds(&[(204, "released"), (409, "nobody in control")]),
        route(Method::PUT, "/vehicles/{id}/mode", "Set the vehicle's mode (needs the lease)", axum::routing::put(vehicles::set_mode))
            .body(json!({"type": "object", "required": ["mode"], "properties": {"mode": {"type": "string", "enum": ["station_keeping", "teleoperation", "hold"]}, "lease": nullable(json!({"type": "string"}))}}))
            .responds(&[(202, "{\"command_id\"}"), (404, "unknown vehicle"), (409, "no lease / lease taken over, or a ROS 2 vehicle (watch only)"), (422, "unknown mode")]),
        route(Method::POST, "/vehicles/{id}/recording/start", "Start recording a demonstration from live status", post(vehicles::start_recording))
            .optional_body(json!({"type": "object", "properties": {"name": nullable(json!({"type": "string"}))}}))
            .responds(&[(201, "{\"recording_id\"}"), (404, "unknown vehicle"), (409, "already recording, not reachable, or a ROS 2 vehicle (watch only)")]),
        route(Method::POST, "/vehicles/{id}/recording/stop", "Stop recording; store the demonstration", post(vehicles::stop_recording))
            .responds(&[(201, "{\"ids\": [demonstration id]}"), (409, "not recording"), (422, "too few samples")]),
        route(Method::GET, "/experiments/latency/last", "The last latency experiment's summary.json, with the run in progress (running) and the last failure", get(system::last_experiment))
            .responds(&[(200, "summary.json {rows} plus running (with rows of the runs done so far), last_failure"), (404, "no experiment yet")]),
        route(Method::GET, "/experiments/latency/last/{file}", "A file of the last latency experiment: time_vs_delay.svg, success_vs_delay.svg or runs.csv", get(system::experiment_file))
            .responds(&[(200, "the file (SVG or CSV)"), (404, "unknown file, or no experiment yet")]),
        route(Method::POST, "/experiments/latency", "Start the latency experiment in the background ({preset: quick|full, seeds}; empty body = quick)", post(system::start_experiment))
            .optional_body(json!({"type": "object", "properties": {
                "preset": nullable(json!({"type": "string", "enum": ["quick", "full"]})),
                "seeds": nullable(json!({"type": "integer", "minimum": 1, "maximum": 20}))}}))
            .responds(&[(202, "started: {running}"), (401, "no token"), (409, "one is already running"), (422, "bad preset or seeds")]),
        route(Method::GET, "/recordings", "The telemetry recordings of the data folder, newest first: [{id, vehicle, file, complete (false while still being written), bytes, messages, start, end, start_unix_s, duration_s}]", get(recordings::list)),
        route(Method::GET, "/recordings/{id}", "One telemetry recording's description (as listed)", get(recordings::get_one))
            .responds(&[(200, "{id, vehicle, file, complete, bytes, messages, start, end, start_unix_s, duration_s}"), (404, "unknown recording")]),
        route(Method::GET, "/recordings/{id}/mcap", "The recording as one MCAP file (for Foxglove and any MCAP reader); one still being written is sent complete up to its last whole chunk", get(recordings::file))
            .responds(&[(200, "the MCAP file (application/x-mcap)"), (404, "unknown recording")]),
        route(Method::GET, "/recordings/{id}/statuses", "The statuses recorded in a time window [from, to) (seconds from the recording's start, at most 120 s, at most 3000 statuses), in time order, with the times of the video frames in it", get(recordings::statuses))
            .query("from", recording_time_schema(), false, "window start, seconds from the recording's start (default 0)")
            .query("to", recording_time_schema(), false, "window end, seconds from the recording's start (default from + 30)")
            .responds(&[(200, "{recording, vehicle, from, to, statuses: [{t, status}], video: [t], next: where to go on from when cut at 3000 statuses, else null}"), (400, "a time that is not a number"), (404, "unknown recording"), (422, "to not after from, a window over 120 s, a time out of range, or a recording without messages (named)")]),
        route(Method::GET, "/recordings/{id}/video", "The recording's last video frame at or before a time (looked for 10 s back)", get(recordings::video))
            .query("at", recording_time_schema(), true, "seconds from the recording's start")
            .responds(&[(200, "{recording, t, format, data (base64)}"), (400, "at missing or not a number"), (404, "unknown recording, or no frame in the 10 s up to at"), (422, "a time out of range, or a recording without messages (named)")]),
        route(Method::GET, "/ws", "WebSocket of live events and teleoperation input (?token=...)", get(ws::upgrade))
            .responds(&[(101, "switching protocols"), (400, "not a WebSocket upgrade request")]),
    ]
}

/// The router of the whole API plus the console's static files.
pub fn router(state: Shared) -> Router {
    let mut api: Router<Shared> = Router::new();
    for r in routes() {
        api = api.route(r.path, r.handler);
    }
    let api = api
        .fallback(|| async { ApiError::not_found("no such endpoint (see /api/v1/openapi.json)") })
        .method_not_allowed_fallback(|| async {
            ApiError::new(
                axum::http::StatusCode::METHOD_NOT_ALLOWED,
                "method not allowed on this endpoint",
            )
        });
    Router::new()
        .nest(PREFIX, api)
        .fallback(system::console_asset)
        .layer(DefaultBodyLimit::max(BODY_LIMIT))
        .with_state(state)
}

#[cfg(test)]
mod tests;
