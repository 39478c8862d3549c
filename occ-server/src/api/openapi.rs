//! The OpenAPI 3.0 document, generated from [`super::routes`].

use super::{routes, PREFIX};
use axum::Json;
use serde_json::{json, Map, Value};

pub fn build() -> Value {
    let mut paths = Map::new();
    for r in routes() {
        let full = format!("{PREFIX}{}", r.path);
        let mut op = Map::new();
        op.insert("summary".into(), json!(r.summary));
        op.insert(
            "operationId".into(),
            json!(operation_id(r.method.as_str(), r.path)),
        );
        let params: Vec<Value> = r
            .path
            .split('/')
            .filter_map(|seg| seg.strip_prefix('{').and_then(|s| s.strip_suffix('}')))
            .map(|name| json!({"name": name, "in": "path", "required": true, "schema": {"type": "string", "minLength": 1, "maxLength": 128}}))
            .collect();
        let has_params = !params.is_empty();
        let params: Vec<Value> = params
            .into_iter()
            .chain(r.query.iter().map(|(name, schema, required, what)| {
                json!({"name": name, "in": "query", "required": required, "schema": schema, "description": what})
            }))
            .collect();
        if !params.is_empty() {
            op.insert("parameters".into(), Value::Array(params));
        }
        if let Some(schema) = &r.request {
            op.insert(
                "requestBody".into(),
                json!({"required": r.body_required, "content": {"application/json": {"schema": schema}}}),
            );
        }
        let mut responses = Map::new();
        for (code, what) in &r.responses {
            responses.insert(code.to_string(), json!({"description": what}));
        }
        // What every operation with a path id or a body may answer besides its own codes (the
        // extractors' refusals, `api::extract`).
        let mut also = Vec::new();
        if has_params {
            also.push((400, "malformed id in the path"));
        }
        if r.request.is_some() {
            also.extend([
                (400, "malformed JSON"),
                (413, "body larger than this endpoint accepts"),
                (415, "not Content-Type: application/json"),
                (422, "a body of the wrong shape (named)"),
            ]);
        }
        for (code, what) in also {
            responses
                .entry(code.to_string())
                .or_insert_with(|| json!({"description": what}));
        }
        if r.operator && !r.responses.iter().any(|(c, _)| *c == 401) {
            responses.insert(
                "401".into(),
                json!({"description": "missing or invalid operator token"}),
            );
        }
        op.insert("responses".into(), Value::Object(responses));
        if r.operator {
            op.insert("security".into(), json!([{"operatorToken": []}]));
        }
        let entry = paths
            .entry(full)
            .or_insert_with(|| Value::Object(Map::new()));
        if let Value::Object(methods) = entry {
            methods.insert(r.method.as_str().to_ascii_lowercase(), Value::Object(op));
        }
    }
    json!({
        "openapi": "3.0.3",
        "info": {
            "title": "OCC server API",
            "version": env!("CARGO_PKG_VERSION"),
            "description": "Operation control centre of the UDMP ROV system. Errors are {\"error\": \"...\"}. \
                            State-changing requests need Authorization: Bearer TOKEN.",
        },
        "paths": Value::Object(paths),
        "components": {
            "securitySchemes": {"operatorToken": {"type": "http", "scheme": "bearer"}},
            "schemas": {"Error": {"type": "object", "properties": {"error": {"type": "string"}}, "required": ["error"]}},
        },
    })
}

fn operation_id(method: &str, path: &str) -> String {
    let mut id = method.to_ascii_lowercase();
    for seg in path.split('/').filter(|s| !s.is_empty()) {
        let seg = seg.trim_start_matches('{').trim_end_matches('}');
        id.push('_');
        id.extend(
            seg.chars()
                .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' }),
        );
    }
    id
}

pub async fn document() -> Json<Value> {
    Json(build())
}
