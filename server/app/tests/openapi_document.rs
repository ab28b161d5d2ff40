//! web/api/openapi.json is the document the server serves at `GET /api/openapi.json`. The
//! browser's types (web/api/openapi.d.ts) are generated from that file, and the pages have no
//! build step that could ask a running server, so a response type changed in Rust must fail
//! here until `scripts/web-types` has written the document and the types again.

use std::path::PathBuf;

/// The committed copy.
fn committed_path() -> PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../web/api/openapi.json")
}

/// The served document, pretty-printed with a final newline. It is the `serde_json::Value` that
/// `GET /api/openapi.json` answers with, so its keys are in the Value's order (sorted), the
/// order the served bytes have.
fn served_document() -> String {
    serde_json::to_string_pretty(attune_http::openapi::document()).expect("a JSON value prints") + "\n"
}

#[test]
fn the_committed_openapi_document_is_the_served_one() {
    let path = committed_path();
    let served = served_document();
    if std::env::var_os("ATTUNE_WRITE_OPENAPI").is_some() {
        std::fs::write(&path, &served).unwrap_or_else(|e| panic!("writing {}: {e}", path.display()));
        return;
    }
    let committed = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
    if committed == served {
        return;
    }
    // The whole document is some 200 KB: the first line that differs says what changed.
    let (mut committed_lines, mut served_lines) = (committed.lines(), served.lines());
    let mut line = 1;
    let (was, is) = loop {
        match (committed_lines.next(), served_lines.next()) {
            (Some(a), Some(b)) if a == b => line += 1,
            (None, None) => break ("(the same lines: the line endings or the final newline differ)", ""),
            (a, b) => break (a.unwrap_or("(the file ends)"), b.unwrap_or("(the document ends)")),
        }
    };
    panic!(
        "web/api/openapi.json is not the document the server serves (run scripts/web-types, which writes it and \
         web/api/openapi.d.ts again, and commit both); the first difference is at line {line}:\n  committed: {was}\n  \
         served:    {is}"
    );
}
