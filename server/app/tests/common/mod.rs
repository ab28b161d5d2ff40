//! What the integration tests share: the real `attune` binary started on loopback with a fresh
//! database, and a few paths. Each test file uses what it needs.
#![allow(dead_code)]

use attune_http::stream::ServerMessage;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

/// The binary under test (Mesa kept quiet about a missing runtime directory).
pub fn attune() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_attune"));
    c.env("XDG_RUNTIME_DIR", std::env::temp_dir());
    c
}

/// The repository root.
pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").canonicalize().expect("the repository root exists")
}

/// A fresh, empty folder for one test, removed when the returned value is dropped.
pub fn temp_dir(suite: &str, name: &str) -> tempfile::TempDir {
    tempfile::Builder::new().prefix(&format!("attune-{suite}-{name}-")).tempdir().expect("a scratch folder")
}

/// A server process; killed (SIGKILL) on drop.
pub struct Server {
    /// The process.
    pub child: Child,
    /// `http://127.0.0.1:PORT`.
    pub url: String,
    /// What it printed before it said where it serves.
    pub stderr: Vec<String>,
    /// Its warnings, errors and trainer lines since, kept so that a failing test can say what the
    /// server saw.
    pub warnings: std::sync::Arc<std::sync::Mutex<Vec<String>>>,
}

impl Server {
    /// The warnings, errors and trainer lines it has logged so far, one a line.
    pub fn warnings(&self) -> String {
        self.warnings.lock().map(|w| w.join("\n")).unwrap_or_default()
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Starts `attune serve` on a free port with the repository's studies and pages and `envs`
/// set, and waits for its "serving on" line.
pub fn serve(db: &str, envs: &[(&str, &str)]) -> Server {
    serve_studies(db, &repo().join("studies"), envs)
}

/// Like [`serve`], with the protocols in `studies`. Joins are not limited (every test client
/// joins from 127.0.0.1); [`serve_with`] sets the limits a test is about.
pub fn serve_studies(db: &str, studies: &Path, envs: &[(&str, &str)]) -> Server {
    serve_with(db, studies, envs, &["--join-limit", "0"])
}

/// Like [`serve_studies`], with `args` added to the command line.
pub fn serve_with(db: &str, studies: &Path, envs: &[(&str, &str)], args: &[&str]) -> Server {
    let root = repo();
    let mut cmd = attune();
    cmd.args(["serve", "--addr", "127.0.0.1:0", "--db", db, "--workers", "2"])
        .args(args)
        .arg("--studies")
        .arg(studies)
        .env("ATTUNE_WEB_DIR", root.join("web"))
        .envs(envs.iter().copied())
        .stderr(Stdio::piped());
    if db.starts_with("postgres") {
        // Servers sharing a PostgreSQL database share its key (a SQLite file has one beside it).
        cmd.env("ATTUNE_KEY", "the key of every attune test server of this database");
    }
    let mut child = cmd.spawn().unwrap();
    let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
    let mut stderr = Vec::new();
    let url = loop {
        let line = lines.next().expect("the server printed its address").unwrap();
        stderr.push(line.clone());
        if let Some(rest) = line.strip_prefix("attune serving on ") {
            break rest.split_whitespace().next().unwrap().to_string();
        }
    };
    // Keep draining stderr so the server never blocks on a full pipe; keep what went wrong.
    let warnings = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let kept = warnings.clone();
    std::thread::spawn(move || {
        for line in lines.map_while(Result::ok) {
            if (line.contains(" WARN ") || line.contains(" ERROR ") || line.contains("trainer"))
                && let Ok(mut w) = kept.lock()
                && w.len() < 1000
            {
                w.push(line);
            }
        }
    });
    Server { child, url, stderr, warnings }
}

/// A researcher token for the database at `db`.
pub fn researcher_token(db: &str) -> String {
    let out = attune().args(["researcher-token", "--db", db, "--label", "test", "--create-db"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap().trim().to_string()
}

/// Joins the demo study and completes the steps before the first query; the session token.
pub async fn participant_at_first_query(url: &str) -> String {
    joined_at_first_query(url, serde_json::json!({})).await.token
}

/// Joins the demo study with `join` (the join's body, `{}` for nothing to say); what it answered.
pub async fn join_demo(url: &str, join: serde_json::Value) -> attune_http::participant::Joined {
    let res = reqwest::Client::new().post(format!("{url}/api/studies/demo/join")).json(&join).send().await.unwrap();
    assert!(res.status().is_success(), "the join: {}", res.status());
    res.json().await.unwrap()
}

/// Joins the demo study with `join` (the join's body) and completes the steps before the first
/// query; what the join answered.
pub async fn joined_at_first_query(url: &str, join: serde_json::Value) -> attune_http::participant::Joined {
    use attune_http::participant::CurrentStep;
    use attune_http::walk::{Move, Steady, next_move};
    let http = reqwest::Client::new();
    let joined = join_demo(url, join).await;
    loop {
        let step: CurrentStep = http
            .get(format!("{url}/api/session/step"))
            .bearer_auth(&joined.token)
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        match next_move(&step.step, &mut Steady) {
            Move::Answer => return joined,
            Move::Complete(c) => {
                let r = http
                    .post(format!("{url}/api/session/steps"))
                    .bearer_auth(&joined.token)
                    .json(&c)
                    .send()
                    .await
                    .unwrap();
                assert_eq!(r.status(), 200);
            }
            other => panic!("the demo reaches its first query before {other:?}"),
        }
    }
}

/// A render stream client.
pub type Ws = tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// Opens the stream and authenticates; returns the socket and the server's first answer (`ready`
/// with the frame limits, or an error).
pub async fn connect(url: &str, token: &str) -> (Ws, Option<ServerMessage>) {
    use futures_util::{SinkExt, StreamExt};
    use tokio_tungstenite::tungstenite::Message;
    let ws_url = url.replace("http://", "ws://") + "/api/stream";
    let (mut ws, _) = tokio_tungstenite::connect_async(ws_url).await.unwrap();
    ws.send(Message::text(serde_json::json!({ "type": "auth", "token": token }).to_string())).await.unwrap();
    let first = match tokio::time::timeout(std::time::Duration::from_secs(60), ws.next()).await.unwrap() {
        Some(Ok(Message::Text(t))) => Some(serde_json::from_str(&t).unwrap_or_else(|e| panic!("{e}: {t}"))),
        _ => None,
    };
    (ws, first)
}
