//! The OpenAPI document of every route, served at `GET /api/openapi.json`.
//!
//! [`ROUTES`] is the one list of routes: the document is built from it, and a test calls every
//! entry against the router, so a route cannot be added to one and forgotten in the other.

use axum::Json;
use serde_json::{Map, Value, json};

/// Who may call a route.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Auth {
    /// Anyone.
    None,
    /// A participant's session token.
    Session,
    /// A researcher token.
    Researcher,
}

/// Every route: method, path, who may call it, summary.
pub const ROUTES: &[(&str, &str, Auth, &str)] = &[
    ("get", "/api/health", Auth::None, "Liveness."),
    ("get", "/api/openapi.json", Auth::None, "This document."),
    (
        "get",
        "/api/stream",
        Auth::None,
        "WebSocket of rendered frames: first message {type:auth, token} (session or researcher), answered by {type:ready, limits:{max_width, max_height, max_pixels, pixel_budget}}; then {type:view, seq, camera|preset, show, width, height, format}; answers {type:frame, width, height, clamped?, requested?} + a binary JPEG/PNG.",
    ),
    (
        "get",
        "/api/studies/{slug}",
        Auth::None,
        "A study's title and the devices it accepts (devices: desktop, tablet, phone), for the join page.",
    ),
    (
        "post",
        "/api/studies/{slug}/join",
        Auth::None,
        "Join a study (body: {external_id?, device?}); returns a session token; 403 device_not_accepted for a device the study does not accept.",
    ),
    ("get", "/api/session/step", Auth::Session, "The current step (query: wait_ms long-polls a break)."),
    (
        "get",
        "/api/session/query",
        Auth::Session,
        "The current contextual feature query: the two states, the prompt, i of N.",
    ),
    (
        "post",
        "/api/session/answer",
        Auth::Session,
        "Answer the current query (body: round, index, answer, client_ms?, events?).",
    ),
    ("post", "/api/session/steps", Auth::Session, "Complete the current step (body: kind, text?, values?)."),
    ("get", "/api/researcher/studies", Auth::Researcher, "Studies with participant counts."),
    ("get", "/api/researcher/studies/{slug}/participants", Auth::Researcher, "Participants, conditions and progress."),
    (
        "get",
        "/api/researcher/studies/{slug}/participants/{number}/answers",
        Auth::Researcher,
        "A participant's answers with response times.",
    ),
    ("get", "/api/researcher/studies/{slug}/response-times", Auth::Researcher, "Response-time statistics per round."),
    ("get", "/api/researcher/studies/{slug}/jobs", Auth::Researcher, "Training jobs."),
    (
        "get",
        "/api/researcher/studies/{slug}/participants/{number}/models",
        Auth::Researcher,
        "A participant's learned calibrated features (round, n_answers, the model as JSON).",
    ),
    (
        "get",
        "/api/researcher/studies/{slug}/analysis",
        Auth::Researcher,
        "Per round: SUS and raw NASA-TLX scores, Likert items by model with a repeated-measures ANOVA across models, mean ranks.",
    ),
    (
        "get",
        "/api/researcher/studies/{slug}/plots/{file}",
        Auth::Researcher,
        "The study's plots as SVG: response-times.svg, likert.svg (Likert items by model), ranking.svg (mean rank by model).",
    ),
    (
        "get",
        "/api/researcher/studies/{slug}/export/{file}",
        Auth::Researcher,
        "Exports of every participant: bundle.zip (all tables, protocol, manifest with data dictionary), or TABLE.csv / TABLE.jsonl for TABLE in participants, answers, steps, jobs, models.",
    ),
];

/// The document.
pub fn document() -> Value {
    let mut paths = Map::new();
    for &(method, path, auth, summary) in ROUTES {
        let mut op = json!({ "summary": summary, "responses": {
            "200": { "description": "OK" },
            "4XX": { "description": "A JSON body {error, message} naming the problem" } } });
        match auth {
            Auth::None => {}
            Auth::Session => op["security"] = json!([{ "session": [] }]),
            Auth::Researcher => op["security"] = json!([{ "researcher": [] }]),
        }
        let params: Vec<Value> = path
            .split('/')
            .filter_map(|seg| seg.strip_prefix('{').and_then(|s| s.strip_suffix('}')))
            .map(|name| json!({ "name": name, "in": "path", "required": true, "schema": { "type": "string" } }))
            .collect();
        if !params.is_empty() {
            op["parameters"] = Value::Array(params);
        }
        let entry = paths.entry(path.to_string()).or_insert_with(|| json!({}));
        entry[method] = op;
    }
    json!({
        "openapi": "3.1.0",
        "info": { "title": "attune", "version": env!("CARGO_PKG_VERSION") },
        "paths": paths,
        "components": { "securitySchemes": {
            "session": { "type": "http", "scheme": "bearer", "description": "The token returned by join." },
            "researcher": { "type": "http", "scheme": "bearer", "description": "Created with `attune researcher-token`." } } },
    })
}

/// `GET /api/openapi.json`.
pub async fn serve() -> Json<Value> {
    Json(document())
}
