//! The HTTP API: one route table from which both the axum router and the OpenAPI document are
//! built, so the document cannot drift from what the server serves.

pub mod demos;
pub mod extract;
pub mod openapi;
pub mod skills;
pub mod system;

use crate::error::ApiError;
use axum::extract::DefaultBodyLimit;
use axum::http::Method;
use axum::routing::MethodRouter;
use axum::Router;
use extract::Shared;
use serde_json::{json, Value};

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
    /// Status codes it answers with and what they mean.
    pub responses: Vec<(u16, &'static str)>,
    pub handler: MethodRouter<Shared>,
}

fn route(method: Method, path: &'static str, summary: &'static str, handler: MethodRouter<Shared>) -> Route {
    let operator = method != Method::GET;
    Route { method, path, summary, operator, request: None, responses: vec![(200, "OK")], handler }
}

impl Route {
    fn body(mut self, schema: Value) -> Self {
        self.request = Some(schema);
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

pub(crate) fn trajectory_schema() -> Value {
    json!({"type": "object", "required": ["t", "position", "orientation"], "properties": {
        "t": {"type": "array", "items": {"type": "number"}},
        "position": {"type": "array", "items": {"type": "array", "items": {"type": "number"}}},
        "orientation": {"type": "array", "items": {"type": "array", "items": {"type": "number"}}}}})
}

/// Every endpoint of the API.
pub fn routes() -> Vec<Route> {
    use axum::routing::{delete, get, post};
    vec![
        route(Method::GET, "/health", "Liveness: {\"status\":\"ok\",\"version\"}", get(system::health)),
        route(Method::GET, "/openapi.json", "This OpenAPI 3 document", get(openapi::document)),
        route(Method::POST, "/demonstrations", "Upload demonstrations (JSON set, or one MCAP file as application/x-mcap or application/octet-stream)", post(demos::upload).layer(DefaultBodyLimit::max(DEMO_BODY_LIMIT)))
            .body(json!({"type": "object", "required": ["demonstrations"], "properties": {
                "name": {"type": "string"}, "demonstrations": {"type": "array", "items": trajectory_schema()}}}))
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
                "method": {"type": "string", "enum": ["udmp", "dmp"]},
                "params": {"type": "object", "description": "learning parameters (kmax, basis, ...), see docs/learning.md"}}}))
            .responds(&[(201, "{\"id\", \"report\"}"), (401, "no operator token"), (422, "invalid request, unknown demonstration, or learning failed (named)")]),
        route(Method::GET, "/skills", "List skills", get(skills::list)),
        route(Method::GET, "/skills/{id}", "One skill with report, GMR band and reproduction", get(skills::get_one))
            .responds(&[(200, "OK"), (404, "unknown skill")]),
        route(Method::DELETE, "/skills/{id}", "Delete a skill", delete(skills::delete_one))
            .responds(&[(204, "deleted"), (401, "no operator token"), (404, "unknown skill")]),
        route(Method::POST, "/skills/{id}/generalize", "Preview the skill's trajectory for a new goal (manipulator base frame)", post(skills::generalize))
            .body(json!({"type": "object", "required": ["goal"], "properties": {"goal": pose_schema(), "start": pose_schema(),
                "duration_s": {"type": "number"}, "dt": {"type": "number"}}}))
            .responds(&[(200, "trajectory {t, position, orientation}"), (404, "unknown skill"), (422, "invalid or unreachable goal")]),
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
            ApiError::new(axum::http::StatusCode::METHOD_NOT_ALLOWED, "method not allowed on this endpoint")
        });
    Router::new()
        .nest(PREFIX, api)
        .fallback(system::console_asset)
        .layer(DefaultBodyLimit::max(BODY_LIMIT))
        .with_state(state)
}
