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
use crate::stream::{ServerMessage, Show, ViewRequest};
use serde_json::Value;
use std::sync::OnceLock;
use utoipa::PartialSchema;
use utoipa::openapi::content::ContentBuilder;
use utoipa::openapi::response::ResponseBuilder;
use utoipa::openapi::schema::{Discriminator, ObjectBuilder, OneOfBuilder, Schema, Type};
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
                    "(`{\"type\": \"view\", \"seq\", \"camera\" or \"preset\", \"show\", \"width\", \"height\", \"format\"}`), ",
                    "the `ClientMessage` schema below; the server answers with the `ServerMessage` schema, each `frame` followed ",
                    "by its image as a binary message."
                )))
                .build(),
        )
        .components(Some(components))
        .build()
}

/// The render stream's messages, both ways, and the schemas they refer to, for the components: a
/// WebSocket's messages are no operation's, so nothing else puts them in the document, and the
/// browser's types of them are generated from it like all the others.
fn stream_messages() -> Vec<(String, RefOr<Schema>)> {
    use utoipa::ToSchema;
    let mut schemas = vec![(ServerMessage::name().into_owned(), ServerMessage::schema())];
    ServerMessage::schemas(&mut schemas);
    let messages = [("auth", "AuthMessage"), ("view", "ViewMessage")];
    let mapping = messages.map(|(tag, name)| (tag, format!("#/components/schemas/{name}")));
    let client = OneOfBuilder::new()
        .description(Some(
            "What the client sends on the render stream: JSON text messages told apart by `type`, an `auth` \
             first and then a `view` whenever what it wants to see changes.",
        ))
        .discriminator(Some(Discriminator::with_mapping("type", mapping)))
        .item(Ref::from_schema_name("AuthMessage"))
        .item(Ref::from_schema_name("ViewMessage"));
    let auth = ObjectBuilder::new()
        .description(Some(
            "The first message: a session or researcher token (browsers cannot set headers on a WebSocket, and a \
             token in the URL would end up in logs).",
        ))
        .property("token", ObjectBuilder::new().schema_type(Type::String).description(Some("The token.")))
        .required("token");
    schemas.extend([
        ("ClientMessage".to_string(), RefOr::T(Schema::OneOf(client.build()))),
        ("AuthMessage".to_string(), tagged(RefOr::T(Schema::Object(auth.build())), "type", "auth")),
        ("ViewMessage".to_string(), tagged(ViewRequest::schema(), "type", "view")),
        (Show::name().into_owned(), Show::schema()),
        ("CameraPreset".to_string(), camera_preset()),
    ]);
    ViewRequest::schemas(&mut schemas);
    schemas
}

/// `fields`, an object's schema, with the property `tag` fixed to `value` and required: one
/// variant of an internally tagged enum whose fields are a struct of their own. (utoipa writes such
/// a variant as `allOf` the struct's schema and the tag's, which no value satisfies when the struct
/// takes no unknown fields: the tag is one to it.)
pub(crate) fn tagged(fields: RefOr<Schema>, tag: &str, value: &str) -> RefOr<Schema> {
    match fields {
        RefOr::T(Schema::Object(mut object)) => {
            let fixed = ObjectBuilder::new().schema_type(Type::String).enum_values(Some([value]));
            object.properties.insert(tag.to_string(), fixed.into());
            object.required.insert(0, tag.to_string());
            RefOr::T(Schema::Object(object))
        }
        // Not an object: nothing to add the tag to (no caller passes one).
        other => other,
    }
}

/// The names of the cameras a view may ask for by name, as the render crate has them.
fn camera_preset() -> RefOr<Schema> {
    let names = attune_render::CameraPreset::ALL.map(|p| p.name());
    let preset = ObjectBuilder::new()
        .schema_type(Type::String)
        .enum_values(Some(names))
        .description(Some("A named camera: over the robot's shoulder (`front`), from the side, from above."));
    RefOr::T(Schema::Object(preset.build()))
}

/// A view's `preset`: a [`camera_preset`] name, or null (none).
pub(crate) fn camera_preset_or_null() -> RefOr<Schema> {
    let one_of = OneOfBuilder::new()
        .description(Some("A named camera (overrides `camera`)."))
        .item(Ref::from_schema_name("CameraPreset"))
        .item(ObjectBuilder::new().schema_type(Type::Null));
    RefOr::T(Schema::OneOf(one_of.build()))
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
