//! The real server and many people behind one address (a lab's NAT, a campus): thirty
//! participants from 127.0.0.1 all get their frames under the default per-address cap; a render
//! socket counts against its token from the moment it authenticates and is closed once it has
//! shown nothing for the time it is given; `--trusted-network` is read as CIDR or refused in one
//! line.

use attune_http::stream::{FrameMeta, ServerMessage};
use futures_util::{SinkExt, StreamExt};
use serde_json::json;
use std::time::Duration;
use tokio_tungstenite::tungstenite::Message;

mod common;

use common::{Ws, connect, joined_at_first_query};

fn db(scratch: &tempfile::TempDir) -> String {
    format!("sqlite://{}", scratch.path().join("attune.db").display())
}

/// Sends a view of state 1 from `yaw` degrees and waits for its picture; the frame's metadata.
async fn frame(ws: &mut Ws, seq: u64, yaw: f64, width: u32) -> FrameMeta {
    let view = json!({ "type": "view", "seq": seq, "show": { "kind": "state", "which": 1 },
        "camera": { "yaw": yaw, "pitch": 30.0, "distance": 2.4 }, "width": width, "height": width * 9 / 16,
        "format": "jpeg" });
    ws.send(Message::text(view.to_string())).await.unwrap();
    let mut meta = None;
    loop {
        match tokio::time::timeout(Duration::from_secs(120), ws.next()).await.expect("a frame within two minutes") {
            Some(Ok(Message::Text(t))) => match serde_json::from_str(&t).unwrap() {
                ServerMessage::Frame(m) => meta = Some(m),
                other => panic!("a frame, not {other:?}"),
            },
            Some(Ok(Message::Binary(bytes))) => {
                assert!(bytes.starts_with(&[0xff, 0xd8]), "a JPEG");
                return meta.expect("the frame's description before its bytes");
            }
            other => panic!("the stream ended: {other:?}"),
        }
    }
}

/// Reads the stream until the server closes it: the `closing` message before the close, and the
/// close frame's code and reason.
async fn closed(ws: &mut Ws) -> (Option<ServerMessage>, Option<(u16, String)>) {
    let mut closing = None;
    loop {
        match tokio::time::timeout(Duration::from_secs(120), ws.next()).await.expect("the server closes the stream") {
            Some(Ok(Message::Text(t))) => closing = Some(serde_json::from_str::<ServerMessage>(&t).unwrap()),
            Some(Ok(Message::Close(f))) => return (closing, f.map(|f| (u16::from(f.code), f.reason.to_string()))),
            Some(Ok(Message::Ping(_) | Message::Pong(_))) => continue,
            other => panic!("{other:?}"),
        }
    }
}

/// One lab computer at its first query: the page's own HTTP connection, its event stream (the
/// break screen's) held open, and its render socket, which has drawn the query's first view.
struct Computer {
    token: String,
    http: reqwest::Client,
    _events: reqwest::Response,
    ws: Ws,
}

async fn computer(url: &str, i: u64) -> Computer {
    let token = joined_at_first_query(url, json!({})).await.token;
    let http = reqwest::Client::new();
    let mut events = http.get(format!("{url}/api/session/events")).bearer_auth(&token).send().await.unwrap();
    assert_eq!(events.status(), 200, "the event stream opens");
    // open and answering: its first event is the step now
    let first = events.chunk().await.unwrap().expect("a first event");
    assert!(String::from_utf8_lossy(&first).contains("event: step"), "{}", String::from_utf8_lossy(&first));
    let (mut ws, ready) = connect(url, &token).await;
    assert!(matches!(ready, Some(ServerMessage::Ready { .. })), "{ready:?}");
    assert_eq!(frame(&mut ws, 0, i as f64, 320).await.width, 320, "computer {i}'s first view");
    Computer { token, http, _events: events, ws }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn thirty_participants_behind_one_address_all_get_their_frames() {
    let scratch = common::temp_dir("one-address", "lab");
    let studies = common::repo().join("studies");
    // the lab's settings: the default connection cap, joins raised to the lab's size (docs/deploy.md)
    let server = common::serve_with(&db(&scratch), &studies, &[], &["--join-limit", "30"]);
    // thirty computers, every one from 127.0.0.1, arriving one after another and all open at
    // once: an event stream and a render socket each, and the pages' own requests beside them,
    // two at a time: 120 connections, more than the 64 a single address was allowed before
    let mut lab = Vec::new();
    for i in 0..30 {
        lab.push(computer(&server.url, i).await);
    }
    // every page asks for its step and a file of its own, and then for another view, at the
    // same moment
    let url = server.url.clone();
    let asked = lab.into_iter().enumerate().map(|(i, mut c)| {
        let url = url.clone();
        tokio::spawn(async move {
            let step = c.http.get(format!("{url}/api/session/step")).bearer_auth(&c.token).send();
            let page = c.http.get(format!("{url}/web/app.js")).send();
            let (step, page) = tokio::join!(step, page);
            assert_eq!(
                (step.unwrap().status().as_u16(), page.unwrap().status().as_u16()),
                (200, 200),
                "computer {i}'s page requests"
            );
            let seq = 1 + i as u64;
            let meta = frame(&mut c.ws, seq, 180.0 + i as f64, 320).await;
            // under the launch's load a frame may come drawn smaller, and says so
            assert!(meta.seq == seq && (meta.width == 320 || meta.reduced), "computer {i}: {meta:?}");
            c
        })
    });
    let done = futures_util::future::join_all(asked).await;
    let lab: Vec<Computer> = done.into_iter().map(|c| c.expect("every computer got its frame")).collect();
    assert_eq!(lab.len(), 30);
    assert!(!server.warnings().contains("too many open connections"), "{}", server.warnings());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_render_socket_counts_from_authentication_and_one_that_shows_nothing_is_closed() {
    let scratch = common::temp_dir("one-address", "nothing-shown");
    let studies = common::repo().join("studies");
    let server = common::serve_with(
        &db(&scratch),
        &studies,
        &[],
        &["--join-limit", "0", "--streams-per-token", "2", "--stream-show-within-s", "3"],
    );
    // a participant who joined and consented to nothing: no view of theirs can be drawn
    let joined = common::join_demo(&server.url, json!({})).await;
    let (mut first, ready) = connect(&server.url, &joined.token).await;
    assert!(matches!(ready, Some(ServerMessage::Ready { .. })), "{ready:?}");
    let (mut second, ready) = connect(&server.url, &joined.token).await;
    assert!(matches!(ready, Some(ServerMessage::Ready { .. })), "{ready:?}");
    // a third is refused as it authenticates, though neither of the two has drawn anything
    let (mut third, refused) = connect(&server.url, &joined.token).await;
    let Some(ServerMessage::Error { message, seq: None }) = &refused else { panic!("{refused:?}") };
    assert!(message.contains("2 render streams"), "{message}");
    let (_, code) = closed(&mut third).await;
    assert_eq!(code.map(|c| c.0), Some(1013), "try again later");
    // a view with nothing to draw does not keep a socket open
    let view = json!({ "type": "view", "seq": 1, "show": { "kind": "state", "which": 1 } });
    second.send(Message::text(view.to_string())).await.unwrap();
    for ws in [&mut first, &mut second] {
        let (closing, code) = closed(ws).await;
        let Some(ServerMessage::Closing { message, retry_ms: None }) = &closing else { panic!("{closing:?}") };
        assert!(message.starts_with("nothing shown on this render stream in 3 s"), "{message}");
        assert_eq!(code, Some((1000, "nothing shown".to_string())));
    }
    // the token's places come back with the sockets: the server gives them back as it closes
    // each, a moment after the close frame left, so a socket may still find them taken
    let mut again = None;
    for _ in 0..100 {
        let (ws, ready) = connect(&server.url, &joined.token).await;
        if matches!(ready, Some(ServerMessage::Ready { .. })) {
            again = Some(ws);
            break;
        }
    }
    assert!(again.is_some(), "a new socket of the token is let in once the old ones closed");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_socket_that_has_drawn_stays_open_past_the_time_given_to_one_that_shows_nothing() {
    let scratch = common::temp_dir("one-address", "drawn");
    let studies = common::repo().join("studies");
    let server =
        common::serve_with(&db(&scratch), &studies, &[], &["--join-limit", "0", "--stream-show-within-s", "3"]);
    let token = joined_at_first_query(&server.url, json!({})).await.token;
    // `drawn` authenticates first and draws; `blank`, opened after it, draws nothing
    let (mut drawn, ready) = connect(&server.url, &token).await;
    assert!(matches!(ready, Some(ServerMessage::Ready { .. })), "{ready:?}");
    frame(&mut drawn, 0, 0.0, 320).await;
    let (mut blank, ready) = connect(&server.url, &token).await;
    assert!(matches!(ready, Some(ServerMessage::Ready { .. })), "{ready:?}");
    let (closing, _) = closed(&mut blank).await;
    assert!(matches!(closing, Some(ServerMessage::Closing { .. })), "{closing:?}");
    // had the rule for sockets that show nothing held for `drawn`, it would have been closed
    // before `blank` was: it is open, and draws again
    assert_eq!(frame(&mut drawn, 1, 10.0, 320).await.seq, 1);
}

#[test]
fn a_trusted_network_that_is_not_cidr_is_refused_in_one_line_with_exit_code_2() {
    let scratch = common::temp_dir("one-address", "cidr");
    let db = db(&scratch);
    for (value, says) in [
        ("10.0.0.1/8", "the network is 10.0.0.0/8"),
        ("10.0.0.0/33", "/33 is longer than the address's 32 bits"),
        ("2001:db8::/129", "/129 is longer than the address's 128 bits"),
        ("lab", "`lab` is not an IPv4 or IPv6 address"),
        ("192.168.0.0/x", "`x` is not a prefix length"),
    ] {
        let out = common::attune().args(["serve", "--db", &db, "--trusted-network", value]).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "{value}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(stderr.lines().count(), 1, "one line: {stderr}");
        let line = stderr.lines().next().unwrap_or_default();
        assert!(
            line.starts_with(&format!("error: invalid value '{value}' for '--trusted-network <CIDR>'")),
            "{stderr}"
        );
        assert!(line.contains(says), "{value}: {stderr}");
    }
    assert!(!scratch.path().join("attune.db").exists(), "nothing opened for a refused command line");
}

#[test]
fn trusted_networks_are_named_at_start_from_the_flag_and_from_the_environment() {
    let scratch = common::temp_dir("one-address", "named");
    let studies = common::repo().join("studies");
    let server = common::serve_with(
        &db(&scratch),
        &studies,
        &[("ATTUNE_RENDER_BACKENDS", "none")],
        &["--trusted-network", "192.0.2.0/24", "--trusted-network", "2001:db8:40::/44"],
    );
    let named = server.stderr.iter().find(|l| l.starts_with("trusted networks")).expect("a line naming them");
    assert!(named.ends_with(": 192.0.2.0/24, 2001:db8:40::/44"), "{named}");
    drop(server);
    let server = common::serve_with(
        &db(&scratch),
        &studies,
        &[("ATTUNE_RENDER_BACKENDS", "none"), ("ATTUNE_TRUSTED_NETWORKS", "10.1.0.0/16,::ffff:127.0.0.0/104")],
        &[],
    );
    let named = server.stderr.iter().find(|l| l.starts_with("trusted networks")).expect("a line naming them");
    assert!(named.ends_with(": 10.1.0.0/16, 127.0.0.0/8"), "{named}");
}

/// A connection to `addr` from `source` and whether a request on it was answered (a connection
/// beyond a cap is closed, and answers nothing).
async fn answered(addr: std::net::SocketAddr, source: &str) -> (bool, tokio::net::TcpStream) {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let socket = tokio::net::TcpSocket::new_v4().unwrap();
    socket.bind(format!("{source}:0").parse().unwrap()).unwrap();
    let mut c = socket.connect(addr).await.unwrap();
    let mut status = [0u8; 12];
    let ok = c.write_all(b"GET /api/health HTTP/1.1\r\nHost: x\r\n\r\n").await.is_ok()
        && c.read_exact(&mut status).await.is_ok()
        && &status == b"HTTP/1.1 200";
    (ok, c)
}

// The two tests below wait for `serve_on` (server/http/src/lib.rs) to take each connection's
// places with `ConnectionsPerAddress::admit` (which knows the trusted networks) and to hand them
// to its requests as `ConnectionPlaces` (which an upgraded render socket keeps until it closes).

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_trusted_network_is_not_held_to_the_per_address_cap() {
    let scratch = common::temp_dir("one-address", "trusted");
    let studies = common::repo().join("studies");
    let server = common::serve_with(
        &db(&scratch),
        &studies,
        &[("ATTUNE_RENDER_BACKENDS", "none")],
        &["--join-limit", "0", "--max-connections-per-address", "3", "--trusted-network", "127.0.0.2/32"],
    );
    let addr: std::net::SocketAddr = server.url.trim_start_matches("http://").parse().unwrap();
    let mut held = Vec::new();
    for i in 0..20 {
        let (ok, c) = answered(addr, "127.0.0.2").await;
        assert!(ok, "connection {i} from the trusted network");
        held.push(c);
    }
    for _ in 0..3 {
        let (ok, c) = answered(addr, "127.0.0.1").await;
        assert!(ok, "within the cap");
        held.push(c);
    }
    assert!(!answered(addr, "127.0.0.1").await.0, "an address outside it is still capped");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn render_sockets_count_under_the_per_address_cap_until_they_close() {
    let scratch = common::temp_dir("one-address", "sockets-counted");
    let studies = common::repo().join("studies");
    let server = common::serve_with(
        &db(&scratch),
        &studies,
        &[],
        &["--join-limit", "0", "--max-connections-per-address", "3", "--streams-per-token", "3"],
    );
    let addr: std::net::SocketAddr = server.url.trim_start_matches("http://").parse().unwrap();
    // three render sockets (each its own connection, upgraded) hold the address's three places;
    // the join comes from another address, so that its connection, closed a moment after its
    // answer, holds none of 127.0.0.1's
    let from_elsewhere = reqwest::Client::builder()
        .local_address(std::net::IpAddr::V4(std::net::Ipv4Addr::new(127, 0, 0, 2)))
        .build()
        .unwrap();
    let joined = from_elsewhere.post(format!("{}/api/studies/demo/join", server.url)).json(&json!({})).send();
    let joined: attune_http::participant::Joined = joined.await.unwrap().json().await.unwrap();
    let token = joined.token;
    let mut sockets = Vec::new();
    for _ in 0..3 {
        let (ws, ready) = connect(&server.url, &token).await;
        assert!(matches!(ready, Some(ServerMessage::Ready { .. })), "{ready:?}");
        sockets.push(ws);
    }
    assert!(!answered(addr, "127.0.0.1").await.0, "a fourth connection from the address is closed");
    // once they close, their places come back (a moment after the client sees the close: it
    // tries again until it gets in)
    for ws in &mut sockets {
        ws.close(None).await.unwrap();
        while let Some(Ok(_)) = ws.next().await {}
    }
    let mut back = false;
    for _ in 0..100 {
        if answered(addr, "127.0.0.1").await.0 {
            back = true;
            break;
        }
    }
    assert!(back, "the address gets in again once its sockets closed");
}
