//! The render stream of the real server on loopback: frames for a participant's query states and
//! camera changes, a researcher's model views in two contexts, and the server without a graphics
//! adapter still serving the study and saying what to install. Plus golden images of the
//! pictures `attune render` makes of the study's scenes.

use attune_http::stream::{FrameMeta, ServerMessage};
use attune_render::Image;
use futures_util::{SinkExt, StreamExt};
use serde_json::{Value, json};
use tokio_tungstenite::tungstenite::Message;

mod common;

use common::{Server, Ws, attune, connect, participant_at_first_query, repo};

fn temp_dir(name: &str) -> tempfile::TempDir {
    common::temp_dir("stream", name)
}

fn serve(db: &str, backends: Option<&str>) -> Server {
    match backends {
        Some(b) => common::serve(db, &[("ATTUNE_RENDER_BACKENDS", b)]),
        None => common::serve(db, &[]),
    }
}

/// Sends a view; returns the answer: the frame's metadata and bytes, or the error's message.
async fn view(ws: &mut Ws, mut v: Value) -> Result<(FrameMeta, Vec<u8>), String> {
    v["type"] = json!("view");
    ws.send(Message::text(v.to_string())).await.unwrap();
    let meta = loop {
        match tokio::time::timeout(std::time::Duration::from_secs(60), ws.next()).await.unwrap().unwrap().unwrap() {
            Message::Text(t) => match serde_json::from_str(&t).unwrap() {
                ServerMessage::Frame(m) => break m,
                ServerMessage::Error { message, .. } => return Err(message),
                other => panic!("a frame or an error, not {other:?}"),
            },
            Message::Close(_) => panic!("the stream closed"),
            _ => {}
        }
    };
    match tokio::time::timeout(std::time::Duration::from_secs(60), ws.next()).await.unwrap().unwrap().unwrap() {
        Message::Binary(b) => Ok((meta, b.to_vec())),
        other => panic!("expected the frame's bytes after {meta:?}, got {other:?}"),
    }
}

/// The limits of a `ready` message.
fn limits_of(ready: &Option<ServerMessage>) -> attune_service::rendering::FrameLimits {
    match ready {
        Some(ServerMessage::Ready { limits, .. }) => *limits,
        other => panic!("ready, not {other:?}"),
    }
}

fn decode_jpeg_size(bytes: &[u8]) -> (u32, u32) {
    // SOF0/SOF2 marker: FF C0/C2, length, precision, height, width
    let i = bytes.windows(2).position(|w| w[0] == 0xFF && (w[1] == 0xC0 || w[1] == 0xC2)).expect("a JPEG frame header");
    let h = u16::from_be_bytes([bytes[i + 5], bytes[i + 6]]) as u32;
    let w = u16::from_be_bytes([bytes[i + 7], bytes[i + 8]]) as u32;
    (w, h)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_stream_answers_each_camera_change_with_a_new_frame() {
    let scratch = temp_dir("camera");
    let dir = scratch.path();
    let server = serve(&format!("sqlite://{}", dir.join("a.db").display()), None);
    assert!(server.stderr.iter().any(|l| l.starts_with("rendering with ")), "{:?}", server.stderr);
    let token = participant_at_first_query(&server.url).await;
    let (mut ws, ready) = connect(&server.url, &token).await;
    // the stream says what it draws before the first view, for the adapter in use
    let limits = limits_of(&ready);
    assert!(limits.max_width >= 1920 && limits.max_height >= 1920, "{limits:?}");
    assert!(limits.pixel_budget <= limits.max_pixels && limits.max_pixels >= 1920 * 1080, "{limits:?}");
    let adapter = server.stderr.iter().find(|l| l.starts_with("rendering with ")).unwrap();
    if ["llvmpipe", "lavapipe", "softpipe"].iter().any(|n| adapter.contains(n)) {
        // a CPU rasteriser draws full HD at most and budgets live views below it
        assert!(limits.max_pixels == 1920 * 1080 && limits.pixel_budget < 1920 * 1080, "{adapter}: {limits:?}");
    }
    let show1 = json!({ "kind": "state", "which": 1 });
    let (meta, first) =
        view(&mut ws, json!({ "seq": 1, "preset": "front", "show": show1, "width": 320, "height": 180 }))
            .await
            .unwrap();
    assert_eq!(meta.seq, 1);
    assert_eq!(&first[..2], &[0xFF, 0xD8], "a JPEG");
    assert_eq!(decode_jpeg_size(&first), (320, 180));
    // a camera change: a new frame, drawn from where the camera now is
    let camera = json!({ "yaw": 60.0, "pitch": 40.0, "distance": 2.0 });
    let (meta, moved) =
        view(&mut ws, json!({ "seq": 2, "camera": camera, "show": show1, "width": 320, "height": 180 })).await.unwrap();
    assert_eq!(meta.seq, 2);
    assert_eq!(meta.camera.yaw, 60.0);
    assert_ne!(first, moved, "the camera moved, the picture must change");
    // the other state of the same query, from the same camera
    let (meta, other) = view(
        &mut ws,
        json!({ "seq": 3, "show": { "kind": "state", "which": 2 }, "width": 320, "height": 180, "format": "png" }),
    )
    .await
    .unwrap();
    assert_eq!(meta.format, attune_service::rendering::ImageFormat::Png);
    assert_eq!(meta.camera.yaw, 60.0, "the camera is kept between views");
    let png = Image::read_png(&other).unwrap();
    assert_eq!((png.width, png.height), (320, 180));
    // bad views are answered with errors that name the problem, and the stream goes on
    let e = view(&mut ws, json!({ "seq": 4, "preset": "behind", "show": show1 })).await.unwrap_err();
    assert!(e.contains("preset"), "{e}");
    let e =
        view(&mut ws, json!({ "seq": 5, "show": { "kind": "base", "study": "demo", "round": "stove", "context": 0 } }))
            .await
            .unwrap_err();
    assert!(e.contains("participant"), "a participant cannot view the base feature: {e}");
    let researchers_view =
        json!({ "kind": "model", "study": "demo", "participant": 0, "round": "stove", "n_answers": 10, "context": 0 });
    let e = view(&mut ws, json!({ "seq": 5, "show": researchers_view })).await.unwrap_err();
    assert!(e.contains("participant may view"), "{e}");
    let e =
        view(&mut ws, json!({ "seq": 5, "show": { "kind": "model", "position": 0, "context": 0 } })).await.unwrap_err();
    assert!(e.contains("models are shown"), "not before the round's models: {e}");
    // a view beyond the limits (a MacBook's 2x view asked for in device pixels) is scaled down
    // to them, keeping its aspect, and the frame says so
    let (meta, big) = view(&mut ws, json!({ "seq": 6, "show": show1, "width": 2200, "height": 1300 })).await.unwrap();
    let (w, h) = decode_jpeg_size(&big);
    assert_eq!((meta.width, meta.height), (w, h));
    assert!(u64::from(w * h) <= 1920 * 1080 && w > 1700, "{meta:?}");
    assert!((f64::from(w) / f64::from(h) - 2200.0 / 1300.0).abs() < 0.01, "{meta:?}");
    assert!(meta.clamped, "{meta:?}");
    assert_eq!(meta.requested, Some(attune_http::stream::RequestedSize { width: 2200, height: 1300 }), "{meta:?}");
    // only nonsense is refused: a zero side, a negative one, an aspect no screen has
    for (width, height, says) in [
        (json!(0), json!(180), "positive"),
        (json!(-320), json!(180), "positive"),
        (json!(4000), json!(100), "elongated"),
    ] {
        let e = view(&mut ws, json!({ "seq": 6, "show": show1, "width": width, "height": height })).await.unwrap_err();
        assert!(e.contains(says), "{width} x {height}: {e}");
    }
    let (meta, _) = view(&mut ws, json!({ "seq": 6, "show": show1, "width": 320, "height": 180 })).await.unwrap();
    assert!(!meta.clamped && meta.requested.is_none(), "a view within the limits is drawn as asked: {meta:?}");
    assert!(view(&mut ws, json!({ "seq": 7, "show": show1, "width": 320, "height": 180 })).await.is_ok());
    // views sent faster than frames are drawn: only the latest is drawn, and it is drawn
    for seq in 10..=15 {
        let v = json!({ "type": "view", "seq": seq, "camera": { "yaw": seq as f64, "pitch": 30.0, "distance": 2.0 }, "show": show1, "width": 320, "height": 180 });
        ws.send(Message::text(v.to_string())).await.unwrap();
    }
    let mut answered = Vec::new();
    while answered.last() != Some(&15) {
        match tokio::time::timeout(std::time::Duration::from_secs(60), ws.next()).await.unwrap().unwrap().unwrap() {
            Message::Text(t) => match serde_json::from_str(&t).unwrap() {
                ServerMessage::Frame(m) => answered.push(m.seq),
                other => panic!("a frame, not {other:?}"),
            },
            Message::Binary(_) => {}
            other => panic!("{other:?}"),
        }
    }
    assert!(answered.windows(2).all(|w| w[0] < w[1]), "never an older view after a newer one: {answered:?}");
    assert!(answered.len() < 6, "stale views are dropped, not queued: {answered:?}");
    let (meta, _) = view(&mut ws, json!({ "seq": 16, "show": show1, "width": 320, "height": 180 })).await.unwrap();
    assert_eq!(meta.seq, 16, "nothing was left queued behind the latest view");
    // a token nobody has is refused
    match connect(&server.url, "not-a-token").await.1 {
        Some(ServerMessage::Error { message, .. }) => assert!(message.contains("unknown token"), "{message}"),
        None => {}
        other => panic!("refused, not {other:?}"),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_researcher_sees_a_learned_model_change_with_its_context() {
    let scratch = temp_dir("model");
    let dir = scratch.path();
    let db = format!("sqlite://{}", dir.join("m.db").display());
    let server = serve(&db, None);
    let out =
        attune().args(["simulate", "--url", &server.url, "--study", "demo", "--participants", "1"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let researcher = common::researcher_token(&db);
    let (mut ws, ready) = connect(&server.url, &researcher).await;
    limits_of(&ready);
    let model = |context: usize| {
        json!({ "show": { "kind": "model", "study": "demo", "participant": 0, "round": "stove", "n_answers": 10, "context": context },
                "preset": "top", "width": 320, "height": 180, "format": "png" })
    };
    let (_, cold) = view(&mut ws, model(0)).await.unwrap();
    // the demo's models are shown, as the paper's were, in four spread-out heats: 0, 2/7, 5/7, 1
    let (_, hot) = view(&mut ws, model(3)).await.unwrap();
    assert_ne!(cold, hot, "the stove feature's point cloud and the glow follow the heat");
    let base = json!({ "show": { "kind": "base", "study": "demo", "round": "stove", "context": 3 }, "width": 320, "height": 180 });
    assert!(view(&mut ws, base).await.is_ok());
    let e = view(&mut ws, json!({ "show": { "kind": "model", "study": "demo", "participant": 5, "round": "stove", "n_answers": 10, "context": 0 } }))
        .await
        .unwrap_err();
    assert!(e.contains("participant"), "{e}");
    let e = view(&mut ws, model(4)).await.unwrap_err();
    assert!(e.contains("has 4 contexts"), "{e}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn without_an_adapter_the_server_runs_the_study_and_says_what_to_install() {
    let scratch = temp_dir("no-adapter");
    let dir = scratch.path();
    let server = serve(&format!("sqlite://{}", dir.join("n.db").display()), Some("none"));
    let said = server.stderr.iter().find(|l| l.starts_with("rendering unavailable")).expect("said at start-up");
    assert!(said.contains("apt-get install"), "{said}");
    // everything else is served
    let token = participant_at_first_query(&server.url).await;
    let http = reqwest::Client::new();
    let q = http.get(format!("{}/api/session/query", server.url)).bearer_auth(&token).send().await.unwrap();
    assert_eq!(q.status(), 200);
    // and the stream says why there are no pictures
    let ws_url = server.url.replace("http://", "ws://") + "/api/stream";
    let (mut ws, _) = tokio_tungstenite::connect_async(ws_url).await.unwrap();
    let Message::Text(t) = ws.next().await.unwrap().unwrap() else { panic!("a text message first") };
    let ServerMessage::Unavailable { message } = serde_json::from_str(&t).unwrap() else { panic!("unavailable: {t}") };
    assert!(message.contains("apt-get install"), "{message}");
}

/// Per-pixel comparison with a committed reference image. `ATTUNE_BLESS=1` rewrites the
/// references (look at them before committing).
fn golden(name: &str, args: &[&str]) {
    let scratch = temp_dir(&format!("golden-{name}"));
    let dir = scratch.path();
    let out = dir.join(format!("{name}.png"));
    let run = attune()
        .arg("render")
        .args(args)
        .args(["--width", "320", "--height", "180", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let reference = repo().join("server/app/tests/golden").join(format!("{name}.png"));
    if std::env::var_os("ATTUNE_BLESS").is_some() {
        std::fs::create_dir_all(reference.parent().unwrap()).unwrap();
        std::fs::copy(&out, &reference).unwrap();
        return;
    }
    let got = Image::read_png(&std::fs::read(&out).unwrap()).unwrap();
    let want =
        Image::read_png(&std::fs::read(&reference).unwrap_or_else(|e| panic!("{}: {e}", reference.display()))).unwrap();
    assert_eq!((got.width, got.height), (want.width, want.height));
    let diffs: Vec<u8> = got.rgba.iter().zip(&want.rgba).map(|(a, b)| a.abs_diff(*b)).collect();
    let mean = diffs.iter().map(|&d| d as f64).sum::<f64>() / diffs.len() as f64;
    let pixels = diffs.chunks(4).filter(|p| p.iter().any(|&d| d > 48)).count() as f64 / (diffs.len() / 4) as f64;
    assert!(
        mean < 2.0 && pixels < 0.01,
        "{name}: mean abs difference {mean:.2}/255, {:.2}% of pixels off by more than 48/255 (frame: {})",
        pixels * 100.0,
        out.display()
    );
}

#[test]
fn golden_images_of_each_environment_and_a_feature_in_two_contexts() {
    golden("block_front", &["--env", "block", "--state-index", "3", "--camera", "front"]);
    golden("cup_side", &["--env", "cup", "--state-index", "5", "--camera", "side"]);
    golden("utensil_top", &["--env", "utensil", "--state-index", "7", "--camera", "top"]);
    let model = repo().join("docs/results/perfect/models/utensil_stove.json");
    let model = model.to_str().unwrap();
    let cloud = ["--env", "utensil", "--model", model, "--points", "3000", "--camera", "side"];
    golden("utensil_stove_cold", &[&cloud[..], &["--context", "heat=0"]].concat());
    golden("utensil_stove_hot", &[&cloud[..], &["--context", "heat=1"]].concat());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_view_drawn_once_is_sent_again_from_the_frame_cache_and_a_changed_one_is_drawn() {
    let scratch = temp_dir("frame-cache");
    let frames = |cache_mb: &str| {
        let db = format!("sqlite://{}", scratch.path().join(format!("cache-{cache_mb}.db")).display());
        // Nothing drawn ahead: which views are drawn is this test's to say.
        let server = common::serve(&db, &[("ATTUNE_FRAME_CACHE_MB", cache_mb), ("ATTUNE_DRAW_AHEAD", "0")]);
        async move {
            let token = participant_at_first_query(&server.url).await;
            let (mut ws, _) = connect(&server.url, &token).await;
            let mut out = Vec::new();
            // state 1, state 2, state 1 again at the front camera; then state 1 from elsewhere
            for (seq, which, yaw) in [(1, 1, None), (2, 2, None), (3, 1, None), (4, 1, Some(30.0))] {
                let mut v =
                    json!({ "seq": seq, "show": { "kind": "state", "which": which }, "width": 320, "height": 180 });
                match yaw {
                    Some(y) => v["camera"] = json!({ "yaw": y, "pitch": 25.0, "distance": 2.2 }),
                    None => v["preset"] = json!("front"),
                }
                out.push(view(&mut ws, v).await.unwrap());
            }
            drop(server);
            out
        }
    };
    let cached = frames("64").await;
    assert!(cached[0].0.render_ms > 0.0 && cached[1].0.render_ms > 0.0, "the first two are drawn");
    assert_eq!(cached[2].0.render_ms, 0.0, "state 1 at the front again: from the cache");
    assert_eq!(cached[2].1, cached[0].1, "the same picture");
    assert_ne!(cached[1].1, cached[0].1, "state 2 is another picture");
    assert!(cached[3].0.render_ms > 0.0, "another camera is drawn");
    assert_ne!(cached[3].1, cached[0].1);
    // without the cache every view is drawn, and the same view gives the same picture
    let drawn = frames("0").await;
    assert!(
        drawn.iter().all(|(m, _)| m.render_ms > 0.0),
        "{:?}",
        drawn.iter().map(|f| f.0.render_ms).collect::<Vec<_>>()
    );
    assert_eq!(drawn[2].1, drawn[0].1);
}

/// The server's render load as the console reads it.
async fn server_load(url: &str, researcher: &str) -> attune_http::researcher::ServerLoad {
    let r = reqwest::Client::new()
        .get(format!("{url}/api/researcher/server"))
        .bearer_auth(researcher)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    r.json().await.unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_other_state_and_the_next_querys_views_are_drawn_ahead_while_the_participant_looks() {
    let scratch = temp_dir("draw-ahead");
    let db = format!("sqlite://{}", scratch.path().join("a.db").display());
    let server = common::serve(&db, &[]);
    let researcher = common::researcher_token(&db);
    let token = participant_at_first_query(&server.url).await;
    let (mut ws, _) = connect(&server.url, &token).await;
    let state = |seq: u64, which: u8| json!({ "seq": seq, "show": { "kind": "state", "which": which }, "preset": "front", "width": 320, "height": 180 });
    let (first, _) = view(&mut ws, state(1, 1)).await.unwrap();
    assert!(first.render_ms > 0.0, "state 1 is drawn for the participant");
    // The participant looks at state 1 and asks for nothing: in the idle render time the server
    // draws state 2 at this camera and the next query's two states at the front camera (the same
    // camera here, so three frames).
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
    let load = loop {
        let load = server_load(&server.url, &researcher).await;
        if load.render.drawn_ahead >= 3 || std::time::Instant::now() > deadline {
            break load;
        }
        tokio::time::sleep(std::time::Duration::from_millis(20)).await;
    };
    assert_eq!(load.render.drawn_ahead, 3, "{load:?}");
    assert_eq!(load.frame_cache.held_ahead, 3, "{load:?}");
    assert_eq!(load.render.drawn, 1, "only state 1 was drawn for a viewer: {load:?}");
    assert_eq!(load.render.backlog, 0);
    assert_eq!(load.render_streams, 1);
    // state 2 is then sent from the cache, as the other state would have been drawn
    let (second, picture) = view(&mut ws, state(2, 2)).await.unwrap();
    assert_eq!(second.render_ms, 0.0, "state 2 was drawn ahead: {second:?}");
    assert_eq!(&picture[..2], &[0xFF, 0xD8], "a JPEG");
    // answered, the next query's state 1 at the front camera is there too
    let http = reqwest::Client::new();
    let query: attune_http::participant::QueryView = http
        .get(format!("{}/api/session/query", server.url))
        .bearer_auth(&token)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let body = attune_http::walk::answer_body(&query, attune_sim::Answer::Equal, 2000);
    let r =
        http.post(format!("{}/api/session/answer", server.url)).bearer_auth(&token).json(&body).send().await.unwrap();
    assert_eq!(r.status(), 200);
    let (next, next_picture) = view(&mut ws, state(3, 1)).await.unwrap();
    assert_eq!(next.render_ms, 0.0, "the next query's state 1 was drawn ahead: {next:?}");
    assert_ne!(next_picture, picture, "another query, another picture");
    let load = server_load(&server.url, &researcher).await;
    assert_eq!(load.frame_cache.ahead_used, 2, "two of the three frames drawn ahead were asked for: {load:?}");
    // a viewer who is not a researcher gets no load figures
    let r = http.get(format!("{}/api/researcher/server", server.url)).bearer_auth(&token).send().await.unwrap();
    assert_eq!(r.status(), 401);
    // nor does anyone without a token
    let r = http.get(format!("{}/api/researcher/server", server.url)).send().await.unwrap();
    assert_eq!(r.status(), 401);
}
