//! The real server facing what the open internet sends: a client that trickles its headers,
//! more connections than the cap, one participant flooding the render stream from many sockets,
//! SIGTERM with a render stream open, and training that fails on every try.

use attune_http::stream::{FrameMeta, ServerMessage};
use futures_util::{SinkExt, StreamExt};
use serde_json::json;
use std::io::{Read, Write};
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::Message;

mod common;

use common::{Ws, connect, joined_at_first_query, participant_at_first_query};

fn db(scratch: &tempfile::TempDir) -> String {
    format!("sqlite://{}", scratch.path().join("attune.db").display())
}

/// Reads from a raw connection until the server closes it; how long that took, or `None` if it
/// was still open after `within`.
fn closed_within(tcp: &mut std::net::TcpStream, within: Duration) -> Option<Duration> {
    let start = Instant::now();
    tcp.set_read_timeout(Some(within)).unwrap();
    let mut buf = [0u8; 1024];
    loop {
        match tcp.read(&mut buf) {
            Ok(0) => return Some(start.elapsed()),
            Ok(_) => continue, // a response (the 408 hyper may send) before the close
            Err(e) if e.kind() == std::io::ErrorKind::ConnectionReset => return Some(start.elapsed()),
            Err(_) => return None,
        }
    }
}

fn health(url: &str) -> u16 {
    let addr = url.trim_start_matches("http://");
    let Ok(mut tcp) = std::net::TcpStream::connect(addr) else { return 0 };
    tcp.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    if tcp.write_all(b"GET /api/health HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n").is_err() {
        return 0;
    }
    let mut answer = String::new();
    let _ = tcp.read_to_string(&mut answer);
    answer.split_whitespace().nth(1).and_then(|s| s.parse().ok()).unwrap_or(0)
}

#[test]
fn a_client_that_trickles_its_headers_is_cut_and_connections_beyond_the_cap_are_closed() {
    let scratch = common::temp_dir("open", "slow");
    let studies = common::repo().join("studies");
    let server = common::serve_with(
        &db(&scratch),
        &studies,
        &[("ATTUNE_RENDER_BACKENDS", "none")],
        &["--join-limit", "0", "--header-timeout-s", "1", "--max-connections", "6"],
    );
    let addr = server.url.trim_start_matches("http://").to_string();
    // half a request, and then nothing: cut after the header timeout, not kept for ever
    let mut slow = std::net::TcpStream::connect(&addr).unwrap();
    slow.write_all(b"GET /api/health HTTP/1.1\r\nHost: x\r\n").unwrap();
    let cut = closed_within(&mut slow, Duration::from_secs(10)).expect("the half-sent request is cut");
    assert!(cut >= Duration::from_millis(900), "not before its time: {cut:?}");
    assert_eq!(health(&server.url), 200, "the server answers meanwhile");
    // the cap: six idle connections hold every place; a seventh is closed as it arrives. A request
    // on each shows all six were accepted before the seventh comes. The server frees the place of
    // a connection a moment after its client sees it close (the health check's, the cut one's), and
    // nothing tells the client when: while one of the six was turned away, they start over.
    let answered = |c: &mut std::net::TcpStream| {
        let mut status = [0u8; 12];
        c.write_all(b"GET /api/health HTTP/1.1\r\nHost: x\r\n\r\n").is_ok()
            && c.read_exact(&mut status).is_ok()
            && &status == b"HTTP/1.1 200"
    };
    let mut idle: Vec<std::net::TcpStream> = Vec::new();
    for attempt in 0.. {
        assert!(attempt < 50, "six connections were never all accepted under a cap of six");
        idle = (0..6).map(|_| std::net::TcpStream::connect(&addr).unwrap()).collect();
        if idle.iter_mut().all(&answered) {
            break;
        }
        idle.clear();
        std::thread::sleep(Duration::from_millis(100));
    }
    let mut extra = std::net::TcpStream::connect(&addr).unwrap();
    let refused = closed_within(&mut extra, Duration::from_secs(5)).expect("the connection beyond the cap is closed");
    assert!(refused < Duration::from_millis(900), "at once, not by the header timeout: {refused:?}");
    // once the idle ones are cut by the header timeout, new clients get in again
    for c in &mut idle {
        closed_within(c, Duration::from_secs(10)).expect("an idle connection is cut");
    }
    assert_eq!(health(&server.url), 200);
}

/// Sends a view and waits for its picture (skipping other messages); the frame's metadata.
async fn frame(ws: &mut Ws, seq: u64, width: u32, format: &str) -> FrameMeta {
    let view = json!({ "type": "view", "seq": seq, "show": { "kind": "state", "which": 1 },
        "camera": { "yaw": seq as f64, "pitch": 30.0, "distance": 2.4 }, "width": width, "height": width * 9 / 16, "format": format });
    ws.send(Message::text(view.to_string())).await.unwrap();
    let mut meta = None;
    loop {
        match tokio::time::timeout(Duration::from_secs(60), ws.next()).await.expect("a frame within a minute") {
            Some(Ok(Message::Text(t))) => match serde_json::from_str(&t).unwrap() {
                ServerMessage::Frame(m) => meta = Some(m),
                other => panic!("a frame, not {other:?}"),
            },
            Some(Ok(Message::Binary(_))) => return meta.expect("the frame's description before its bytes"),
            other => panic!("the stream ended: {other:?}"),
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn one_participant_flooding_the_render_stream_gets_a_few_sockets_and_the_others_still_get_frames() {
    let scratch = common::temp_dir("open", "flood");
    let studies = common::repo().join("studies");
    let server = common::serve_with(&db(&scratch), &studies, &[], &["--join-limit", "0", "--streams-per-token", "3"]);
    let flooder = participant_at_first_query(&server.url).await;
    let other = participant_at_first_query(&server.url).await;
    let mut sockets = Vec::new();
    for _ in 0..3 {
        let (ws, ready) = connect(&server.url, &flooder).await;
        assert!(matches!(ready, Some(ServerMessage::Ready { .. })), "{ready:?}");
        sockets.push(ws);
    }
    // a socket counts from the moment it authenticates, drawing or not: the fourth (the three
    // have drawn nothing yet) is refused at once
    let (mut fourth, refused) = connect(&server.url, &flooder).await;
    let Some(ServerMessage::Error { message, seq: None }) = &refused else { panic!("refused: {refused:?}") };
    assert!(message.contains("3 render streams"), "{message}");
    match tokio::time::timeout(Duration::from_secs(10), fourth.next()).await.unwrap() {
        Some(Ok(Message::Close(Some(f)))) => assert_eq!(u16::from(f.code), 1013, "try again later"),
        other => panic!("the refused socket is closed: {other:?}"),
    }
    for ws in sockets.iter_mut() {
        frame(ws, 100, 320, "jpeg").await;
    }
    // the flood: every socket asks for full-HD PNGs without pause
    let flood = tokio::spawn(async move {
        let mut drawn = 0;
        for seq in 0..4u64 {
            for ws in sockets.iter_mut() {
                frame(ws, seq, 1920, "png").await;
                drawn += 1;
            }
        }
        drawn
    });
    let (mut ws, ready) = connect(&server.url, &other).await;
    assert!(matches!(ready, Some(ServerMessage::Ready { .. })), "{ready:?}");
    for seq in 0..5 {
        let meta = frame(&mut ws, seq, 640, "jpeg").await;
        assert_eq!((meta.seq, meta.width), (seq, 640), "{meta:?}");
    }
    assert_eq!(flood.await.unwrap(), 12, "the flood's own frames are drawn too, in their turns");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_closes_an_open_render_stream_with_a_reconnect_hint() {
    let scratch = common::temp_dir("open", "sigterm-ws");
    let mut server = common::serve(&db(&scratch), &[]);
    let token = participant_at_first_query(&server.url).await;
    let (mut ws, ready) = connect(&server.url, &token).await;
    assert!(matches!(ready, Some(ServerMessage::Ready { .. })), "{ready:?}");
    frame(&mut ws, 0, 640, "jpeg").await;
    let sent = Instant::now();
    assert!(
        std::process::Command::new("kill").args(["-TERM", &server.child.id().to_string()]).status().unwrap().success()
    );
    let mut closing = None;
    let code = loop {
        match tokio::time::timeout(Duration::from_secs(10), ws.next()).await.expect("the stream ends") {
            Some(Ok(Message::Text(t))) => closing = Some(serde_json::from_str::<ServerMessage>(&t).unwrap()),
            Some(Ok(Message::Close(f))) => break f.map(|f| u16::from(f.code)),
            other => panic!("{other:?}"),
        }
    };
    let Some(ServerMessage::Closing { retry_ms, .. }) = &closing else { panic!("a closing message: {closing:?}") };
    assert_eq!(*retry_ms, Some(1000));
    assert_eq!(code, Some(1012), "1012: the service is restarting");
    let status = loop {
        if let Some(status) = server.child.try_wait().unwrap() {
            break status;
        }
        assert!(sent.elapsed() < Duration::from_secs(10), "the server stops within 10 s of SIGTERM");
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    assert!(status.success(), "{status:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn when_training_fails_on_every_try_the_participant_finishes_without_those_models_and_the_export_says_why() {
    let scratch = common::temp_dir("open", "fault");
    let db = db(&scratch);
    let researcher = common::researcher_token(&db);
    let studies = common::repo().join("studies");
    let server = common::serve_with(
        &db,
        &studies,
        &[("ATTUNE_RENDER_BACKENDS", "none"), ("ATTUNE_INJECT_TRAINING_FAULT", "9")],
        &["--join-limit", "0", "--training-tries", "3", "--training-backoff-ms", "20"],
    );
    let out = common::attune()
        .args(["simulate", "--url", &server.url, "--study", "demo", "--participants", "2", "--seed", "4"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let summary = String::from_utf8_lossy(&out.stdout);
    assert!(summary.contains("participants 2 (finished 2)"), "{summary}");
    let http = reqwest::Client::new();
    let export = |file: &str| {
        let req =
            http.get(format!("{}/api/researcher/studies/demo/export/{file}", server.url)).bearer_auth(&researcher);
        async move { req.send().await.unwrap().text().await.unwrap() }
    };
    let jobs = export("jobs.csv").await;
    let rows: Vec<&str> = jobs.lines().skip(1).collect();
    assert_eq!(rows.len(), 4, "two models for each of two participants: {jobs}");
    assert!(rows.iter().all(|r| r.contains(",failed,3,") && r.contains("injected fault")), "{jobs}");
    let steps = export("steps.csv").await;
    let likert = steps.lines().filter(|l| l.contains(",likert:")).count();
    assert_eq!(likert, 2, "each rated the base feature alone: {steps}");
}

/// Waits (at most 15 s: one credential recheck and then some) for the server to end the stream;
/// the closing message and the close code.
async fn ended(ws: &mut Ws) -> (Option<ServerMessage>, Option<u16>) {
    let mut closing = None;
    loop {
        match tokio::time::timeout(Duration::from_secs(15), ws.next()).await.expect("the stream ends") {
            Some(Ok(Message::Text(t))) => closing = Some(serde_json::from_str::<ServerMessage>(&t).unwrap()),
            Some(Ok(Message::Close(f))) => return (closing, f.map(|f| u16::from(f.code))),
            Some(Ok(Message::Binary(_) | Message::Ping(_) | Message::Pong(_))) => continue,
            other => panic!("{other:?}"),
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_revoked_researcher_token_and_a_replaced_session_lose_their_open_render_streams() {
    let scratch = common::temp_dir("open", "credentials");
    let db = db(&scratch);
    let server = common::serve(&db, &[]);
    // a participant's stream, and the participant going on on another device with their code
    let joined = joined_at_first_query(&server.url, json!({ "external_id": "PROLIFIC-MOVES" })).await;
    let (mut ws, ready) = connect(&server.url, &joined.token).await;
    assert!(matches!(ready, Some(ServerMessage::Ready { .. })), "{ready:?}");
    frame(&mut ws, 0, 640, "jpeg").await;
    let resume = json!({ "external_id": "PROLIFIC-MOVES", "resume_code": joined.resume_code });
    assert!(common::join_demo(&server.url, resume).await.resumed, "the same participant, on another device");
    let (closing, code) = ended(&mut ws).await;
    let Some(ServerMessage::Closing { message, retry_ms: None }) = &closing else { panic!("{closing:?}") };
    assert!(message.contains("goes on elsewhere"), "{message}");
    assert_eq!(code, Some(1008), "1008: the credentials no longer hold");
    // a researcher's stream, and the token revoked from the command line
    let researcher = common::researcher_token(&db);
    let (mut ws, ready) = connect(&server.url, &researcher).await;
    assert!(matches!(ready, Some(ServerMessage::Ready { .. })), "{ready:?}");
    let out = common::attune().args(["researcher-token", "revoke", "--db", &db, "1"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let (closing, code) = ended(&mut ws).await;
    let Some(ServerMessage::Closing { message, .. }) = &closing else { panic!("{closing:?}") };
    assert!(message.contains("revoked"), "{message}");
    assert_eq!(code, Some(1008));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn connections_beyond_the_cap_per_address_are_closed_and_other_addresses_still_get_in() {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let scratch = common::temp_dir("open", "per-address");
    let studies = common::repo().join("studies");
    let server = common::serve_with(
        &db(&scratch),
        &studies,
        &[("ATTUNE_RENDER_BACKENDS", "none")],
        &["--join-limit", "0", "--max-connections-per-address", "3"],
    );
    let addr: std::net::SocketAddr = server.url.trim_start_matches("http://").parse().unwrap();
    let from = |source: &'static str| async move {
        let socket = tokio::net::TcpSocket::new_v4().unwrap();
        socket.bind(format!("{source}:0").parse().unwrap()).unwrap();
        socket.connect(addr).await.unwrap()
    };
    // a request on a connection shows it was accepted; a closed one answers nothing
    let answered = |mut c: tokio::net::TcpStream| async move {
        let mut status = [0u8; 12];
        let ok = c.write_all(b"GET /api/health HTTP/1.1\r\nHost: x\r\n\r\n").await.is_ok()
            && c.read_exact(&mut status).await.is_ok()
            && &status == b"HTTP/1.1 200";
        (ok, c)
    };
    let mut held = Vec::new();
    for _ in 0..3 {
        let (ok, c) = answered(from("127.0.0.1").await).await;
        assert!(ok, "within the cap");
        held.push(c);
    }
    let (ok, _) = answered(from("127.0.0.1").await).await;
    assert!(!ok, "a fourth connection from the address is closed");
    let (ok, _) = answered(from("127.0.0.2").await).await;
    assert!(ok, "another address is not held back by the first one's connections");
    held.clear();
    // the places come back once those connections end (the server notices their close a moment later)
    let mut back = false;
    for _ in 0..50 {
        if answered(from("127.0.0.1").await).await.0 {
            back = true;
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert!(back, "the address gets in again once its connections closed");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sockets_of_participants_with_nothing_to_show_hold_no_place_and_the_one_at_a_query_gets_frames() {
    let scratch = common::temp_dir("open", "crowd");
    // the demo, taking the crowd's 300 joins in a minute (it takes 120 by default)
    let studies = scratch.path().join("studies");
    std::fs::create_dir_all(&studies).unwrap();
    let demo = std::fs::read_to_string(common::repo().join("studies/demo.toml")).unwrap();
    let demo = demo.replacen("slug = \"demo\"", "slug = \"demo\"\njoins_per_minute = 1000", 1);
    std::fs::write(studies.join("demo.toml"), demo).unwrap();
    // the server's own limit of render places (1000), joins unlimited
    let server =
        common::serve_with(&db(&scratch), &studies, &[], &["--join-limit", "0", "--max-connections-per-address", "0"]);
    // 300 fake participants at consent, four authenticated sockets each, every one asking for a
    // view: 1,200 sockets, more than the server's places
    let mut crowd = Vec::new();
    for _ in 0..300 {
        let joined = common::join_demo(&server.url, json!({})).await;
        for seq in 0..4u64 {
            let (mut ws, ready) = connect(&server.url, &joined.token).await;
            assert!(matches!(ready, Some(ServerMessage::Ready { .. })), "{ready:?}");
            let view = json!({ "type": "view", "seq": seq, "show": { "kind": "state", "which": 1 }, "width": 320, "height": 180, "format": "jpeg" });
            ws.send(Message::text(view.to_string())).await.unwrap();
            match tokio::time::timeout(Duration::from_secs(10), ws.next()).await.unwrap() {
                Some(Ok(Message::Text(t))) => {
                    let m = serde_json::from_str::<ServerMessage>(&t).unwrap();
                    assert!(matches!(m, ServerMessage::Error { .. }), "nothing to show at consent: {m:?}");
                }
                other => panic!("{other:?}"),
            }
            crowd.push(ws);
        }
    }
    assert_eq!(crowd.len(), 1200);
    // the participant at a query still gets a place, and frames
    let real = participant_at_first_query(&server.url).await;
    let (mut ws, ready) = connect(&server.url, &real).await;
    assert!(matches!(ready, Some(ServerMessage::Ready { .. })), "{ready:?}");
    let meta = frame(&mut ws, 0, 640, "jpeg").await;
    assert_eq!(meta.width, 640);
    drop(crowd);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn when_every_render_place_is_taken_the_longest_idle_stream_gives_way() {
    let scratch = common::temp_dir("open", "give-way");
    let studies = common::repo().join("studies");
    // two places; a stream gives way as soon as it is the idlest (0 s), so no test waits
    let server = common::serve_with(
        &db(&scratch),
        &studies,
        &[],
        &["--join-limit", "0", "--max-streams", "2", "--stream-give-way-s", "0"],
    );
    let mut streams = Vec::new();
    for _ in 0..3 {
        let token = participant_at_first_query(&server.url).await;
        let (ws, ready) = connect(&server.url, &token).await;
        assert!(matches!(ready, Some(ServerMessage::Ready { .. })), "{ready:?}");
        streams.push(ws);
    }
    // the first two take both places; the third's view makes the first (idle longest) give way
    for (seq, ws) in streams.iter_mut().enumerate() {
        assert_eq!(frame(ws, seq as u64, 320, "jpeg").await.width, 320);
    }
    // the one that gave way is still open, and its next view takes a place again (from the
    // second, now the idlest); the third draws on in the place it has
    assert_eq!(frame(&mut streams[0], 10, 320, "jpeg").await.width, 320);
    assert_eq!(frame(&mut streams[2], 11, 320, "jpeg").await.width, 320);
    assert_eq!(frame(&mut streams[1], 12, 320, "jpeg").await.width, 320);
}
