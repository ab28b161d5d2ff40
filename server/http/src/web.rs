//! The browser pages: plain HTML, CSS and ES modules from `web/`, served as files (no build step).
//!
//! `/` and `/join/{slug}` give the participant app, `/researcher` the console; `/web/...` is the
//! folder itself, served by tower-http (content types, caching headers, and paths that cannot
//! leave the folder). Files are read at request time, so a researcher can edit a page and reload.

use crate::AppState;
use axum::Router;
use std::path::PathBuf;
use tower_http::services::{ServeDir, ServeFile};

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
    let dir = web_dir();
    let index = ServeFile::new(dir.join("index.html"));
    Router::new()
        .route_service("/", index.clone())
        .route_service("/join/{slug}", index)
        .route_service("/researcher", ServeFile::new(dir.join("researcher.html")))
        .nest_service("/web", ServeDir::new(dir))
}
