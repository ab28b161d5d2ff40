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

/// The page routes. `web/tests/` (the browser tests, their scripts and their npm packages) is in
/// the folder but not served: it is for developers, and tells a visitor how the pages are tested.
pub fn router() -> Router<AppState> {
    let dir = web_dir();
    let index = ServeFile::new(dir.join("index.html"));
    Router::new()
        .route_service("/", index.clone())
        .route_service("/join/{slug}", index)
        .route_service("/researcher", ServeFile::new(dir.join("researcher.html")))
        .nest_service("/web", tower::Layer::layer(&axum::middleware::from_fn(not_the_tests), ServeDir::new(dir)))
}

/// Refuses a path under `tests/`, as the file server would read it: percent-decoded, with empty
/// and `.` segments dropped (`/web/%74ests/e2e.mjs` and `/web//./tests/e2e.mjs` are that file too).
async fn not_the_tests(req: axum::extract::Request, next: axum::middleware::Next) -> axum::response::Response {
    use axum::response::IntoResponse;
    let path = percent_decoded(req.uri().path());
    let first = path.split('/').find(|segment| !segment.is_empty() && *segment != ".");
    if first == Some("tests") {
        return (axum::http::StatusCode::NOT_FOUND, "no such page").into_response();
    }
    next.run(req).await
}

/// `%XX` sequences decoded, the rest kept; bytes that are not UTF-8 become U+FFFD.
fn percent_decoded(path: &str) -> String {
    let bytes = path.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        let hex = |b: u8| (b as char).to_digit(16);
        match (bytes[i], bytes.get(i + 1).copied().and_then(hex), bytes.get(i + 2).copied().and_then(hex)) {
            (b'%', Some(hi), Some(lo)) => {
                out.push((hi * 16 + lo) as u8);
                i += 3;
            }
            (b, ..) => {
                out.push(b);
                i += 1;
            }
        }
    }
    String::from_utf8_lossy(&out).into_owned()
}
