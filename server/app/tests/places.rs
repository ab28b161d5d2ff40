//! The real server and a scripted crowd: forty addresses of 127.0.0.0/8 each join a study of
//! five places and never consent, and the five real participants who come after them all start;
//! a sixth who consents once the places are gone is told the study is full.

use serde_json::{Value, json};
use std::net::{IpAddr, Ipv4Addr};

mod common;

/// A client whose connections come from `127.0.0.<host>` (every loopback address is this
/// machine's, so each stands for another computer).
fn from(host: u8) -> reqwest::Client {
    reqwest::Client::builder().local_address(IpAddr::V4(Ipv4Addr::new(127, 0, 0, host))).build().unwrap()
}

async fn post(http: &reqwest::Client, url: String, token: Option<&str>, body: Value) -> (u16, Value) {
    let mut req = http.post(url).json(&body);
    if let Some(t) = token {
        req = req.bearer_auth(t);
    }
    let res = req.send().await.unwrap();
    (res.status().as_u16(), res.json().await.unwrap_or(Value::Null))
}

async fn enrolment(url: &str) -> Value {
    let info: Value = reqwest::get(format!("{url}/api/studies/crowd")).await.unwrap().json().await.unwrap();
    info["enrolment"].clone()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_crowd_from_many_addresses_that_never_consents_keeps_no_real_participant_out() {
    let scratch = common::temp_dir("places", "crowd");
    let studies = scratch.path().join("studies");
    std::fs::create_dir_all(&studies).unwrap();
    let demo = std::fs::read_to_string(common::repo().join("studies/demo.toml")).unwrap();
    let crowd = demo.replacen("slug = \"demo\"", "slug = \"crowd\"\nmax_participants = 5", 1);
    std::fs::write(studies.join("crowd.toml"), crowd).unwrap();
    let db = format!("sqlite://{}", scratch.path().join("attune.db").display());
    // the limits a real deployment has: ten joins a minute per address, 120 per study
    let server = common::serve_with(&db, &studies, &[], &[]);
    let join = |host: u8, body: Value| {
        let url = format!("{}/api/studies/crowd/join", server.url);
        async move { post(&from(host), url, None, body).await }
    };
    // forty fakes, one join each from its own address, none refused and none consenting
    for host in 10..50 {
        let (s, v) = join(host, json!({ "external_id": format!("FAKE-{host}") })).await;
        assert_eq!(s, 201, "fake {host}: {v}");
    }
    assert_eq!(enrolment(&server.url).await, "open", "forty joins, no one started: every place is free");
    // five real participants, from five more addresses: each starts
    for host in 100..105 {
        let (s, joined) = join(host, json!({ "external_id": format!("REAL-{host}") })).await;
        assert_eq!(s, 201, "{joined}");
        let token = joined["token"].as_str().unwrap();
        let url = format!("{}/api/session/steps", server.url);
        let (s, ack) = post(&from(host), url, Some(token), json!({ "kind": "consent" })).await;
        assert_eq!((s, ack["step"]["kind"].as_str()), (200, Some("instructions")), "real {host} starts: {ack}");
    }
    assert_eq!(enrolment(&server.url).await, "full");
    // the study takes no one new now
    let (_, late) = join(50, json!({ "external_id": "FAKE-LATE" })).await;
    assert_eq!(late["error"], "study_full", "{late}");
    // the console lists the 45 who joined (the late one was stored nowhere)
    let owner = common::researcher_token(&db);
    let list: Value = reqwest::Client::new()
        .get(format!("{}/api/researcher/studies/crowd/participants", server.url))
        .bearer_auth(&owner)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let rows = list["participants"].as_array().unwrap();
    assert_eq!(rows.len(), 45, "{list}");
    let started = rows.iter().filter(|p| p["external_id"].as_str().is_some_and(|id| id.starts_with("REAL-"))).count();
    assert_eq!(started, 5);
}
