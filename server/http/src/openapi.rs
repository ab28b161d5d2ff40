//! The OpenAPI 3.1 document, served at `GET /api/openapi.json`.
//!
//! Nothing here lists routes: each handler carries its operation (`#[utoipa::path]`, with its
//! parameters and its request and response types), and [`crate::routes`] registers every handler
//! with the router and the document in one call. A route therefore cannot be served undocumented
//! or documented unserved, and a response type changed in Rust changes the document with it.
//! This module adds what is common to all operations: the two bearer schemes and the JSON error
//! body that every 4xx and 5xx response carries.

use crate::error::{ErrorBody, ErrorCode};
use crate::extract::Json;
use crate::stream::ServerMessage;
use serde_json::Value;
use std::sync::OnceLock;
use utoipa::PartialSchema;
use utoipa::openapi::content::ContentBuilder;
use utoipa::openapi::response::ResponseBuilder;
use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityScheme};
use utoipa::openapi::{ComponentsBuilder, InfoBuilder, OpenApi, OpenApiBuilder, Ref, RefOr};

/// The document before the routes are added to it: title, version, security schemes and the
/// error body's schema.
pub fn base() -> OpenApi {
    let bearer = |description: &str| {
        SecurityScheme::Http(HttpBuilder::new().scheme(HttpAuthScheme::Bearer).description(Some(description)).build())
    };
    let components = ComponentsBuilder::new()
        .security_scheme("session", bearer("The token returned by a join (`POST /api/studies/{slug}/join`)."))
        .security_scheme("researcher", bearer("Created with `attune researcher-token`; never shown to participants."))
        .schema("ErrorBody", ErrorBody::schema())
        .schema("ErrorCode", ErrorCode::schema())
        .schemas_from_iter(stream_messages())
        .build();
    OpenApiBuilder::new()
        .info(
            InfoBuilder::new()
                .title("attune")
                .version(env!("CARGO_PKG_VERSION"))
                .description(Some(concat!(
                    "The study server's API: participants join and answer contextual feature queries; researchers watch, inspect and export.\n\n",
                    "The render stream, `GET /api/stream`, is a WebSocket and so not an operation here: the client sends ",
                    "`{\"type\": \"auth\", \"token\": ...}` with a session or researcher token, then views ",
                    "(`{\"type\": \"view\", \"seq\", \"camera\" or \"preset\", \"show\", \"width\", \"height\", \"format\"}`); ",
                    "the server answers with the `ServerMessage` schema below, each `frame` followed by its image as a binary message."
                )))
                .build(),
        )
        .components(Some(components))
        .build()
}

/// The render stream's server messages and the schemas they refer to, for the components.
fn stream_messages() -> Vec<(String, RefOr<utoipa::openapi::schema::Schema>)> {
    use utoipa::ToSchema;
    let mut schemas = vec![(ServerMessage::name().into_owned(), ServerMessage::schema())];
    ServerMessage::schemas(&mut schemas);
    schemas
}

/// Adds the failure responses every operation has: a 4XX and a 5XX with the JSON error body.
pub fn with_errors(mut api: OpenApi) -> OpenApi {
    let error = |description: &str| {
        RefOr::T(
            ResponseBuilder::new()
                .description(description)
                .content(
                    "application/json",
                    ContentBuilder::new().schema(Some(Ref::from_schema_name("ErrorBody"))).build(),
                )
                .build(),
        )
    };
    for item in api.paths.paths.values_mut() {
        let operations = [
            &mut item.get,
            &mut item.put,
            &mut item.post,
            &mut item.delete,
            &mut item.options,
            &mut item.head,
            &mut item.patch,
            &mut item.trace,
        ];
        for op in operations.into_iter().flatten() {
            let responses = &mut op.responses.responses;
            responses
                .entry("4XX".into())
                .or_insert_with(|| error("The request cannot be served; the body names the problem"));
            responses.entry("5XX".into()).or_insert_with(|| error("The server failed; the details are in its log"));
        }
    }
    api
}

/// The document, as served.
pub fn document() -> &'static Value {
    static DOCUMENT: OnceLock<Value> = OnceLock::new();
    // The document is plain data built from the handlers; it always serialises.
    DOCUMENT.get_or_init(|| serde_json::to_value(crate::routes().1).expect("the OpenAPI document serialises"))
}

/// This document.
#[utoipa::path(get, path = "/api/openapi.json", tag = "meta",
    responses((status = OK, description = "The OpenAPI 3.1 document of every route", body = Object)))]
pub async fn serve() -> Json<&'static Value> {
    Json(document())
}
