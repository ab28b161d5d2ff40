//! The browser pages: plain HTML, CSS and ES modules from `web/`, served as files (no build step).
//!
//! `/` and `/join/{slug}` give the participant app, `/researcher` the console; any other path is
//! looked up under the folder. Files are read at request time so a researcher can edit a page and
//! reload; paths are resolved component by component so nothing outside the folder is reachable.

use crate::server::error::AppError;
use axum::Router;
use axum::extract::{Path, State};
use axum::http::header;
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use std::path::PathBuf;

use crate::server::AppState;

/// The folder of pages: `ATTUNE_WEB_DIR`, else `web/` of the source tree the binary was built
/// from (what `cargo run` wants), else `web/` under the working directory.
pub fn web_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os("ATTUNE_WEB_DIR") {
        return PathBuf::from(dir);
    }
    let built = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../web"));
    if built.is_dir() { built } else { PathBuf::from("web") }
}

/// The page routes.
pub fn router() -> Router<AppState> {
    Router::new()
        .route("/", get(|| page("index.html")))
        .route("/join/{slug}", get(|| page("index.html")))
        .route("/researcher", get(|| page("researcher.html")))
        .route("/web/{*path}", get(file))
}

async fn page(name: &'static str) -> Response {
    serve(name).await
}

async fn file(State(_): State<AppState>, Path(path): Path<String>) -> Response {
    serve(&path).await
}

fn content_type(path: &str) -> &'static str {
    match path.rsplit_once('.').map(|(_, e)| e) {
        Some("html") => "text/html; charset=utf-8",
        Some("css") => "text/css; charset=utf-8",
        Some("js" | "mjs") => "text/javascript; charset=utf-8",
        Some("svg") => "image/svg+xml",
        Some("png") => "image/png",
        Some("json") => "application/json",
        Some("ico") => "image/x-icon",
        _ => "application/octet-stream",
    }
}

async fn serve(path: &str) -> Response {
    let safe = path.split('/').all(|c| !c.is_empty() && c != "." && c != ".." && !c.contains('\\'));
    if !safe {
        return AppError::BadRequest(format!("path: `{path}` is not a page name")).into_response();
    }
    let full = web_dir().join(path);
    match tokio::fs::read(&full).await {
        Ok(bytes) => {
            ([(header::CONTENT_TYPE, content_type(path)), (header::CACHE_CONTROL, "no-cache")], bytes).into_response()
        }
        Err(_) => AppError::NotFound(format!("no page `{path}`")).into_response(),
    }
}
