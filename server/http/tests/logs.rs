//! What the server logs, in a process of its own: a test's subscriber is the process's global
//! one here, which a test among others (whose code has already logged with none) cannot rely on.

use axum::body::Body;
use axum::http::Request;
use std::sync::{Arc, Mutex};
use tower::ServiceExt;

/// Log lines written by the code under test.
#[derive(Clone, Default)]
struct Captured(Arc<Mutex<Vec<u8>>>);

impl std::io::Write for Captured {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

#[tokio::test]
async fn every_response_carries_a_request_id_and_its_log_lines_name_it() {
    let logs = Captured::default();
    let writer = logs.clone();
    tracing_subscriber::fmt()
        .with_env_filter("info,tower_http=debug")
        .with_ansi(false)
        .with_writer(move || writer.clone())
        .init();
    let store = attune_store::Store::open("sqlite::memory:").await.unwrap();
    let demo = attune_study::protocol::Protocol::load(std::path::Path::new("../../studies/demo.toml")).unwrap();
    let router = attune_http::app(attune_http::AppState::new(store, vec![demo]).await.unwrap());
    let mut ids = Vec::new();
    for uri in ["/api/health", "/api/studies/nope"] {
        let res = router.clone().oneshot(Request::get(uri).body(Body::empty()).unwrap()).await.unwrap();
        let id = res.headers().get("x-request-id").expect("a request id").to_str().unwrap().to_string();
        ids.push((uri, id, res.status()));
    }
    assert_ne!(ids[0].1, ids[1].1, "each request its own id");
    assert_eq!(ids[0].1.split('-').next(), ids[1].1.split('-').next(), "one prefix per server process");
    let text = String::from_utf8(logs.0.lock().unwrap().clone()).unwrap();
    for (uri, id, status) in &ids {
        let line = text
            .lines()
            .find(|l| l.contains(&format!("id={id} method=GET path={uri}")) && l.contains("finished"))
            .unwrap_or_else(|| panic!("{uri}: no line with its id in\n{text}"));
        assert!(line.contains(&format!("status={}", status.as_u16())), "{line}");
    }
}
