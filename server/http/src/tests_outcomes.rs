//! Route tests of how a participant's part ends: the outcomes, their codes and the way back to
//! the recruiter, the time limit.

use super::*;
use crate::tests::{call, do_step, get_text, walk_to_query};
use attune_service::trainer;
use attune_store::Store;
use attune_study::outcome::Outcome;
use attune_study::protocol::Protocol;
use axum::http::StatusCode;
use serde_json::{Value, json};

/// The demo study under another slug with `extra` after its `[study]` keys, and `tail` at the
/// end of the file (a `[completion]` section, say), on a fresh SQLite file with a trainer.
async fn variant_state(slug: &str, extra: &str, tail: &str) -> (AppState, tempfile::TempDir) {
    variant_state_on(slug, extra, tail, attune_store::Clock::system()).await
}

/// The same, on `clock`.
async fn variant_state_on(
    slug: &str,
    extra: &str,
    tail: &str,
    clock: attune_store::Clock,
) -> (AppState, tempfile::TempDir) {
    let dir = tempfile::Builder::new().prefix(&format!("attune-outcomes-{slug}-")).tempdir().expect("a scratch folder");
    let store = Store::open(&format!("sqlite://{}", dir.path().join("attune.db").display())).await.unwrap();
    let store = store.with_clock(clock);
    let demo =
        std::fs::read_to_string(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../studies/demo.toml"))
            .unwrap();
    // An `extra` that sets the devices replaces the demo's own line.
    let demo = if extra.starts_with("devices") {
        demo.lines().filter(|l| !l.starts_with("devices")).collect::<Vec<_>>().join("\n")
    } else {
        demo
    };
    let text = format!("{}\n{tail}\n", demo.replacen("slug = \"demo\"", &format!("slug = \"{slug}\"\n{extra}"), 1));
    let protocol = Protocol::parse(&format!("{slug}.toml"), &text).unwrap();
    let state = AppState::serving(crate::tests::serving(store, &[crate::tests::prepared(protocol)]).await);
    let _ = trainer::spawn(state.service.clone(), trainer::Training::with_workers(2));
    (state, dir)
}

const PROLIFIC: &str = r#"
[completion]
redirect = "https://app.prolific.com/submissions/complete?cc={code}&pid={external_id}&s={session_id}"
auto_redirect_seconds = 4
[completion.codes]
completed = "C0MPLETE"
declined = "CDECLINE"
screened_out = "CSCREEN"
timed_out = "generated"
withdrawn = "CWITHDRW"
"#;

pub(crate) async fn owner(app: &AppState) -> String {
    let token = new_token();
    app.store.add_researcher_token(&hash_token(&token), "test").await.unwrap();
    token
}

pub(crate) async fn join_as(app: &AppState, slug: &str, body: Value) -> String {
    let (s, v) = call(app, "POST", &format!("/api/studies/{slug}/join"), None, Some(body)).await;
    assert_eq!(s, StatusCode::CREATED, "{v}");
    v["token"].as_str().unwrap().to_string()
}

pub(crate) async fn step(app: &AppState, token: &str) -> Value {
    crate::tests::current(app, token).await["step"].clone()
}

#[tokio::test]
async fn each_outcome_ends_with_its_code_and_the_way_back_to_the_recruiter() {
    let (app, _dir) = variant_state("paid", "devices = [\"desktop\", \"tablet\"]", PROLIFIC).await;
    let study = app.studies["paid"].id;
    let researcher = owner(&app).await;

    // "I do not agree": the end page with the declined code, and nothing kept but the outcome.
    let declines = join_as(
        &app,
        "paid",
        json!({ "external_id": "PID-D", "study_id": "ST", "session_id": "SE-D", "device": "desktop",
                "screen": { "width": 1440, "height": 900, "dpr": 2 } }),
    )
    .await;
    assert_eq!(step(&app, &declines).await["kind"], "consent");
    let (s, v) = call(&app, "POST", "/api/session/decline", Some(&declines), None).await;
    assert_eq!(s, StatusCode::OK, "{v}");
    let end = &v["step"];
    assert_eq!((end["kind"].as_str(), end["outcome"].as_str()), (Some("done"), Some("declined")), "{end}");
    assert_eq!(end["completion_code"], "CDECLINE");
    assert!(
        end["redirect"].as_str().unwrap().starts_with("https://app.prolific.com/submissions/complete?cc=CDECLINE&")
    );
    assert_eq!(end["auto_redirect_seconds"], 4);
    let stored = app.store.participant_by_number(study, 0).await.unwrap().unwrap();
    let ending = stored.ending.clone().expect("an outcome is stored");
    assert_eq!((ending.outcome, ending.code.as_deref()), (Outcome::Declined, Some("CDECLINE")));
    assert_eq!(
        (&stored.external_id, &stored.device, &stored.screen, &stored.recruiter_session),
        (&None, &None, &None, &None),
        "a participant who declined keeps nothing but the outcome"
    );
    assert!(app.store.completed_steps(stored.id).await.unwrap().is_empty());
    // Declining again is the same end page; anything else is refused with study_ended.
    let (s, again) = call(&app, "POST", "/api/session/decline", Some(&declines), None).await;
    assert_eq!((s, again["repeat"].as_bool()), (StatusCode::OK, Some(true)), "{again}");
    let (s, e) = call(&app, "POST", "/api/session/steps", Some(&declines), Some(json!({ "kind": "consent" }))).await;
    assert_eq!((s, e["error"].as_str()), (StatusCode::CONFLICT, Some("study_ended")), "{e}");
    assert!(app.store.completed_steps(stored.id).await.unwrap().is_empty(), "the consent was not stored");
    assert_eq!(step(&app, &declines).await["outcome"], "declined", "a reload shows the same end");
    // Their place and condition number go to the next to join.
    assert_eq!(app.store.places_held(study, 1_800_000).await.unwrap(), 0);

    // Completing: the fixed code, and the redirect filled with the participant's ids, encoded.
    let completes = join_as(
        &app,
        "paid",
        json!({ "external_id": "PID C&1", "study_id": "ST", "session_id": "SE-C", "device": "tablet" }),
    )
    .await;
    let kinds: Vec<String> = {
        let mut kinds = Vec::new();
        while kinds.last().is_none_or(|k| k != "done") {
            kinds.push(do_step(&app, &completes).await);
            assert!(kinds.len() < 100);
        }
        kinds
    };
    assert_eq!(kinds.first().map(String::as_str), Some("consent"));
    let kinds_code = app.store.participant_by_number(study, 1).await.unwrap().unwrap().resume_code;
    let end = step(&app, &completes).await;
    assert_eq!((end["outcome"].as_str(), end["completion_code"].as_str()), (Some("completed"), Some("C0MPLETE")));
    assert_eq!(
        end["redirect"], "https://app.prolific.com/submissions/complete?cc=C0MPLETE&pid=PID%20C%261&s=SE-C",
        "{end}"
    );
    assert!(end.get("resume_code").is_none(), "no other device may resume a participant who has ended");
    let done = app.store.participant_by_number(study, 1).await.unwrap().unwrap();
    assert!(done.finished_ms.is_some());
    assert_eq!(done.ending.as_ref().map(|e| e.outcome), Some(Outcome::Completed));
    // Their id cannot join again, on this device or another.
    let (s, e) = call(
        &app,
        "POST",
        "/api/studies/paid/join",
        None,
        Some(json!({ "external_id": "PID C&1", "device": "desktop" })),
    )
    .await;
    assert_eq!((s, e["error"].as_str()), (StatusCode::CONFLICT, Some("resume_code_needed")), "{e}");
    // Only with their resume code is it said that they finished (the code shown on every step).
    let code = kinds_code.as_str();
    let (s, e) = call(
        &app,
        "POST",
        "/api/studies/paid/join",
        None,
        Some(json!({ "external_id": "PID C&1", "device": "desktop", "resume_code": code })),
    )
    .await;
    assert_eq!((s, e["error"].as_str()), (StatusCode::CONFLICT, Some("already_finished")), "{e}");

    // Screened out: a phone is refused and counted; its end page has the fixed code.
    let (s, e) = call(&app, "POST", "/api/studies/paid/join", None, Some(json!({ "device": "phone" }))).await;
    assert_eq!((s, e["error"].as_str()), (StatusCode::FORBIDDEN, Some("device_not_accepted")), "{e}");
    let ids = json!({ "external_id": "PID-S", "session_id": "SE-S" });
    let (s, page) = call(&app, "POST", "/api/studies/paid/screened-out", None, Some(ids)).await;
    assert_eq!(s, StatusCode::OK, "{page}");
    assert_eq!((page["outcome"].as_str(), page["completion_code"].as_str()), (Some("screened_out"), Some("CSCREEN")));
    assert_eq!(page["redirect"], "https://app.prolific.com/submissions/complete?cc=CSCREEN&pid=PID-S&s=SE-S");
    let (s, e) = call(&app, "POST", "/api/studies/paid/screened-out", None, Some(json!({ "external_id": "" }))).await;
    assert_eq!(s, StatusCode::BAD_REQUEST, "{e}");
    let (s, e) = call(&app, "GET", "/api/studies/paid/screened-out?external_id=PID-S", None, None).await;
    assert_eq!(s, StatusCode::METHOD_NOT_ALLOWED, "the ids never travel in the address: {e}");
    assert_eq!(app.store.participants(study).await.unwrap().len(), 2, "no one was enrolled for them");

    // The console counts each outcome and each reason for turning someone away.
    let (s, v) = call(&app, "GET", "/api/researcher/studies/paid/participants", Some(&researcher), None).await;
    assert_eq!(s, StatusCode::OK, "{v}");
    let count = |outcome: &str| {
        v["outcomes"].as_array().unwrap().iter().find(|c| c["outcome"] == outcome).unwrap()["participants"].clone()
    };
    assert_eq!((count("completed"), count("declined"), count("timed_out")), (json!(1), json!(1), json!(0)));
    let device = v["screened_out"].as_array().unwrap().iter().find(|c| c["reason"] == "device").unwrap();
    assert_eq!(device["joins"], 1);
    assert_eq!(v["participants"][0]["outcome"], "declined");
    assert_eq!(v["participants"][1]["outcome"], "completed");

    // The export carries the outcome, its time and the code shown.
    let rows: Vec<Value> = get_text(&app, "/api/researcher/studies/paid/export/participants.jsonl", &researcher)
        .await
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(rows[0]["outcome"], "declined");
    assert_eq!(rows[0]["completion_code"], "CDECLINE");
    assert_eq!(rows[1]["outcome"], "completed");
    assert_eq!(rows[1]["completion_code"], "C0MPLETE");
    assert_eq!(rows[1]["outcome_ms"], json!(done.ending.as_ref().unwrap().at_ms));
    assert_eq!(rows[1]["pilot"], false);
}

#[tokio::test]
async fn declining_is_for_the_consent_page_only() {
    let (app, _dir) = variant_state("later", "", PROLIFIC).await;
    let token = join_as(&app, "later", json!({})).await;
    do_step(&app, &token).await; // consent given
    let (s, e) = call(&app, "POST", "/api/session/decline", Some(&token), None).await;
    assert_eq!((s, e["error"].as_str()), (StatusCode::CONFLICT, Some("conflict")), "{e}");
    assert_eq!(step(&app, &token).await["kind"], "instructions", "nothing ended");
}

#[tokio::test]
async fn the_time_limit_ends_the_study_but_never_cuts_an_answer_short() {
    // On a clock of the test's own, moved on where time passes.
    let clock = attune_store::Clock::manual(attune_store::now_ms());
    let (app, _dir) = variant_state_on("timed", "max_minutes = 1", PROLIFIC, clock.clone()).await;
    let study = app.studies["timed"].id;
    let minute = 60_000;

    // In time: the page is told how long is left and when to warn.
    let answering = join_as(&app, "timed", json!({ "external_id": "PID-T1" })).await;
    let first = step(&app, &answering).await;
    let left = first["time_left_ms"].as_i64().unwrap();
    assert!((minute - 5_000..=minute).contains(&left), "{first}");
    assert_eq!(first["warning_ms"], 12_000, "a fifth of a one-minute limit");
    walk_to_query(&app, &answering, "stove", 0).await;
    let (s, q) = call(&app, "GET", "/api/session/query", Some(&answering), None).await;
    assert_eq!(s, StatusCode::OK, "{q}");

    // The limit passes while they look at the query: the query stays, and their answer is taken.
    let p = app.store.participant_by_number(study, 0).await.unwrap().unwrap();
    assert!(clock.advance(minute + 1_000));
    let still = step(&app, &answering).await;
    assert_eq!((still["kind"].as_str(), still["time_left_ms"].as_i64()), (Some("query"), Some(0)), "{still}");
    let body = json!({ "round": "stove", "index": 0, "answer": "state1", "client_ms": 900 });
    let (s, ack) = call(&app, "POST", "/api/session/answer", Some(&answering), Some(body)).await;
    assert_eq!(s, StatusCode::OK, "{ack}");
    assert_eq!(app.store.answers(p.id).await.unwrap().len(), 1, "the answer begun in time is kept");
    let end = &ack["step"];
    assert_eq!((end["kind"].as_str(), end["outcome"].as_str()), (Some("done"), Some("timed_out")), "{end}");
    let code = end["completion_code"].as_str().unwrap();
    assert_eq!(code.len(), 10, "a generated code: {code}");
    assert_ne!(code, p.completion_code, "not the code of those who complete");
    // Nothing more is taken: not the next query, not another answer.
    let (s, e) = call(&app, "GET", "/api/session/query", Some(&answering), None).await;
    assert_eq!((s, e["error"].as_str()), (StatusCode::CONFLICT, Some("study_ended")), "{e}");
    assert_eq!(step(&app, &answering).await["completion_code"], code, "the same code on every reload");

    // Past the limit between steps: the next request ends it, and the step is not stored.
    let idle = join_as(&app, "timed", json!({ "external_id": "PID-T2" })).await;
    let q = app.store.participant_by_number(study, 1).await.unwrap().unwrap();
    assert!(clock.advance(2 * minute));
    let (s, e) = call(&app, "POST", "/api/session/steps", Some(&idle), Some(json!({ "kind": "consent" }))).await;
    assert_eq!((s, e["error"].as_str()), (StatusCode::CONFLICT, Some("study_ended")), "{e}");
    assert!(app.store.completed_steps(q.id).await.unwrap().is_empty());
    let end = step(&app, &idle).await;
    assert_eq!(end["outcome"], "timed_out", "{end}");
    let ended = app.store.participant_by_number(study, 1).await.unwrap().unwrap();
    assert_eq!(ended.external_id.as_deref(), Some("PID-T2"), "kept: the researcher matches the submission by it");
}

#[tokio::test]
async fn withdrawing_erases_the_participant_and_leaves_a_tombstone() {
    let (app, _dir) = variant_state("gdpr", "", PROLIFIC).await;
    let study = app.studies["gdpr"].id;
    let researcher = owner(&app).await;
    let token = join_as(&app, "gdpr", json!({ "external_id": "PID-W", "session_id": "SE-W", "device": "phone" })).await;
    walk_to_query(&app, &token, "stove", 3).await;
    let p = app.store.participant_by_number(study, 0).await.unwrap().unwrap();
    assert_eq!(app.store.answers(p.id).await.unwrap().len(), 3);
    let (s, e) = call(&app, "POST", "/api/session/withdraw", Some(&token), Some(json!({ "confirm": false }))).await;
    assert_eq!((s, e["error"].as_str()), (StatusCode::UNPROCESSABLE_ENTITY, Some("invalid_body")), "{e}");
    assert!(e["message"].as_str().unwrap().contains("must be true"), "{e}");
    assert_eq!(app.store.answers(p.id).await.unwrap().len(), 3, "nothing erased without the confirmation");

    let (s, v) = call(&app, "POST", "/api/session/withdraw", Some(&token), Some(json!({ "confirm": true }))).await;
    assert_eq!(s, StatusCode::OK, "{v}");
    let end = &v["step"];
    assert_eq!((end["outcome"].as_str(), end["completion_code"].as_str()), (Some("withdrawn"), Some("CWITHDRW")));
    assert!(end["redirect"].as_str().unwrap().contains("cc=CWITHDRW"), "{end}");
    // Everything of theirs is gone; the tombstone keeps number, condition and outcome.
    assert!(app.store.answers(p.id).await.unwrap().is_empty());
    assert!(app.store.completed_steps(p.id).await.unwrap().is_empty());
    let tomb = app.store.participant_by_number(study, 0).await.unwrap().unwrap();
    assert_eq!((tomb.condition_number, &tomb.condition), (p.condition_number, &p.condition));
    assert_eq!((&tomb.external_id, &tomb.device, &tomb.recruiter_session), (&None, &None, &None));
    assert_eq!(tomb.ending.clone().map(|e| e.outcome), Some(Outcome::Withdrawn));
    let day = 86_400_000;
    let ending = tomb.ending.clone().unwrap();
    assert_eq!((ending.code, ending.at_ms % day, tomb.joined_ms), (None, 0, ending.at_ms), "the day, no code, no time");
    // Nothing more is taken: the erasure took their session token with it (the page keeps the
    // end page it was given).
    for (method, uri, body) in [
        ("GET", "/api/session/query", None),
        ("GET", "/api/session/step", None),
        ("POST", "/api/session/withdraw", Some(json!({ "confirm": true }))),
    ] {
        let (s, e) = call(&app, method, uri, Some(&token), body).await;
        assert_eq!((s, e["error"].as_str()), (StatusCode::UNAUTHORIZED, Some("unauthorized")), "{uri}: {e}");
    }
    // The audit log names the number and who asked; the console counts the withdrawal.
    let (_, log) = call(&app, "GET", "/api/researcher/studies/gdpr/audit", Some(&researcher), None).await;
    let last = log["entries"].as_array().unwrap().last().unwrap().clone();
    assert_eq!((last["action"].as_str(), last["who"].as_str()), (Some("participant_erased"), Some("participant 0")));
    assert!(!last.to_string().contains("PID-W"), "{last}");
    let (_, list) = call(&app, "GET", "/api/researcher/studies/gdpr/participants", Some(&researcher), None).await;
    let withdrawn = list["outcomes"].as_array().unwrap().iter().find(|c| c["outcome"] == "withdrawn").unwrap();
    assert_eq!(withdrawn["participants"], 1);
    let answers = get_text(&app, "/api/researcher/studies/gdpr/export/answers.csv", &researcher).await;
    assert_eq!(answers.lines().count(), 1, "the answers export has its header only: {answers}");
}

#[tokio::test]
async fn an_owner_erases_a_participant_on_request_and_no_one_else_may() {
    use attune_store::{Actor, NewResearcherToken, Role};
    let (app, _dir) = variant_state("request", "", PROLIFIC).await;
    let study = app.studies["request"].id;
    let researcher = owner(&app).await;
    let analyst = new_token();
    let new = NewResearcherToken {
        token_hash: &hash_token(&analyst),
        label: "analyst",
        study: None,
        expires_ms: None,
        role: Role::Analyst,
        external_ids: false,
    };
    app.store.create_researcher_token(&new, &Actor::command_line("pi")).await.unwrap();
    let token = join_as(&app, "request", json!({ "external_id": "PID-R" })).await;
    while do_step(&app, &token).await != "done" {}
    let uri = "/api/researcher/studies/request/participants/0";
    let (s, e) = call(&app, "DELETE", uri, Some(&analyst), None).await;
    assert_eq!((s, e["error"].as_str()), (StatusCode::FORBIDDEN, Some("insufficient_role")), "{e}");
    let (s, e) = call(&app, "DELETE", "/api/researcher/studies/request/participants/7", Some(&researcher), None).await;
    assert_eq!(s, StatusCode::NOT_FOUND, "{e}");
    let (s, v) = call(&app, "DELETE", uri, Some(&researcher), None).await;
    assert_eq!(s, StatusCode::OK, "{v}");
    assert!(v["rows"].as_u64().unwrap() > 10, "answers, steps, jobs and models: {v}");
    let p = app.store.participant_by_number(study, 0).await.unwrap().unwrap();
    assert!(app.store.answers(p.id).await.unwrap().is_empty());
    assert!(app.store.jobs(p.id).await.unwrap().is_empty());
    let (s, e) = call(&app, "DELETE", uri, Some(&researcher), None).await;
    assert_eq!((s, e["error"].as_str()), (StatusCode::CONFLICT, Some("conflict")), "{e}");
    // Their token went with the rest: it opens nothing now, not even the tombstone.
    let (s, e) = call(&app, "GET", "/api/session/step", Some(&token), None).await;
    assert_eq!((s, e["error"].as_str()), (StatusCode::UNAUTHORIZED, Some("unauthorized")), "{e}");
}

#[tokio::test]
async fn pilots_walk_the_real_flow_and_count_towards_nothing() {
    let (app, _dir) = variant_state("piloted", "max_participants = 1", PROLIFIC).await;
    let researcher = owner(&app).await;
    let uri = "/api/researcher/studies/piloted/pilots";
    let mut pilots = Vec::new();
    for _ in 0..2 {
        let (s, v) = call(&app, "POST", uri, Some(&researcher), None).await;
        assert_eq!(s, StatusCode::CREATED, "{v}");
        let token = v["token"].as_str().unwrap().to_string();
        assert_eq!(v["url"], format!("/join/piloted#pilot={token}"));
        pilots.push(token);
    }
    // Each opened session is on the audit log, with who opened it; the token is not.
    let log = app.store.audit_log("piloted").await.unwrap();
    let opened: Vec<&attune_store::AuditEntry> =
        log.iter().filter(|e| e.action == attune_store::AuditAction::PilotOpened).collect();
    assert_eq!(
        opened.iter().map(|e| e.detail.as_str()).collect::<Vec<_>>(),
        ["pilot participant 0", "pilot participant 1"]
    );
    assert!(opened.iter().all(|e| e.who == "test"), "{opened:?}");
    assert!(log.iter().all(|e| pilots.iter().all(|t| !e.detail.contains(t.as_str()))), "{log:?}");
    // Only an owner opens or erases pilots.
    let analyst = new_token();
    let new = attune_store::NewResearcherToken {
        token_hash: &hash_token(&analyst),
        label: "analyst",
        study: None,
        expires_ms: None,
        role: attune_store::Role::Analyst,
        external_ids: false,
    };
    app.store.create_researcher_token(&new, &attune_store::Actor::command_line("pi")).await.unwrap();
    for method in ["POST", "DELETE"] {
        let (s, e) = call(&app, method, uri, Some(&analyst), None).await;
        assert_eq!((s, e["error"].as_str()), (StatusCode::FORBIDDEN, Some("insufficient_role")), "{method}: {e}");
        let (s, e) = call(&app, method, uri, None, None).await;
        assert_eq!(s, StatusCode::UNAUTHORIZED, "{method} without a token: {e}");
    }
    assert_eq!(app.store.participants(app.studies["piloted"].id).await.unwrap().len(), 2, "no pilot opened by them");
    // Pilots walk the study to its end, with its codes.
    for token in &pilots {
        while do_step(&app, token).await != "done" {}
    }
    assert_eq!(step(&app, &pilots[0]).await["outcome"], "completed");
    // A real participant takes the one place and the first condition number.
    let real = join_as(&app, "piloted", json!({ "external_id": "PID-REAL" })).await;
    while do_step(&app, &real).await != "done" {}
    let (s, e) = call(&app, "POST", "/api/studies/piloted/join", None, Some(json!({ "external_id": "PID-2" }))).await;
    assert_eq!((s, e["error"].as_str()), (StatusCode::FORBIDDEN, Some("study_full")), "{e}");
    let (_, list) = call(&app, "GET", "/api/researcher/studies/piloted/participants", Some(&researcher), None).await;
    let rows = list["participants"].as_array().unwrap();
    let flags: Vec<(bool, i64)> =
        rows.iter().map(|p| (p["pilot"].as_bool().unwrap(), p["condition_number"].as_i64().unwrap())).collect();
    assert_eq!(flags, [(true, 0), (true, 1), (false, 0)], "pilots take turns among themselves: {list}");
    let completed = list["outcomes"].as_array().unwrap().iter().find(|c| c["outcome"] == "completed").unwrap();
    assert_eq!(completed["participants"], 1, "pilots are not counted");
    // Left out of the balance, the analysis and the exports, unless asked for.
    let (_, balance) = call(&app, "GET", "/api/researcher/studies/piloted/balance", Some(&researcher), None).await;
    let finished: i64 = balance["conditions"].as_array().unwrap().iter().map(|c| c["finished"].as_i64().unwrap()).sum();
    assert_eq!(finished, 1, "{balance}");
    let (_, analysis) = call(&app, "GET", "/api/researcher/studies/piloted/analysis", Some(&researcher), None).await;
    assert_eq!(analysis["participants"], 1, "{}", &analysis.to_string()[..200.min(analysis.to_string().len())]);
    let csv = get_text(&app, "/api/researcher/studies/piloted/export/participants.csv", &researcher).await;
    assert_eq!(csv.lines().count(), 2, "the header and the real participant: {csv}");
    let all =
        get_text(&app, "/api/researcher/studies/piloted/export/participants.csv?include_pilots=true", &researcher)
            .await;
    assert_eq!(all.lines().count(), 4, "{all}");
    assert_eq!(all.lines().filter(|l| l.contains(",true,completed,")).count(), 2, "marked pilot: {all}");
    // Erased in one action, the real participant untouched.
    let (s, v) = call(&app, "DELETE", uri, Some(&researcher), None).await;
    assert_eq!((s, v["erased"].as_u64()), (StatusCode::OK, Some(2)), "{v}");
    let study = app.studies["piloted"].id;
    for n in 0..2 {
        let p = app.store.participant_by_number(study, n).await.unwrap().unwrap();
        assert!(app.store.answers(p.id).await.unwrap().is_empty());
    }
    let p = app.store.participant_by_number(study, 2).await.unwrap().unwrap();
    assert_eq!(app.store.answers(p.id).await.unwrap().len(), 10);
}

#[tokio::test]
async fn a_link_without_the_recruiters_id_gets_a_clear_refusal_and_nothing_is_stored() {
    let (app, _dir) = variant_state("needs-id", "external_id = \"prolific\"", PROLIFIC).await;
    let study = app.studies["needs-id"].id;
    for (body, says) in [
        (json!({}), "has no participant id"),
        (json!({ "external_id": "{{%PROLIFIC_PID%}}" }), "^[0-9a-f]{24}$"),
        (json!({ "external_id": "5F0C8A1B2C3D4E5F6A7B8C9D" }), "shape"),
    ] {
        let (s, e) = call(&app, "POST", "/api/studies/needs-id/join", None, Some(body)).await;
        assert_eq!((s, e["error"].as_str()), (StatusCode::FORBIDDEN, Some("external_id_needed")), "{e}");
        assert!(e["message"].as_str().unwrap().contains(says), "{says}: {e}");
    }
    assert!(app.store.participants(study).await.unwrap().is_empty(), "no one was stored");
    let (s, v) = call(
        &app,
        "POST",
        "/api/studies/needs-id/join",
        None,
        Some(json!({ "external_id": "5f0c8a1b2c3d4e5f6a7b8c9d" })),
    )
    .await;
    assert_eq!(s, StatusCode::CREATED, "Prolific's id joins: {v}");
}

#[tokio::test]
async fn a_study_takes_its_joins_a_minute_and_the_console_shows_the_burst() {
    let (app, _dir) = variant_state("burst", "joins_per_minute = 3", PROLIFIC).await;
    let app = app.with_limits(crate::limits::Limits { joins_per_minute: 0, ..Default::default() });
    let researcher = owner(&app).await;
    for i in 0..3 {
        join_as(&app, "burst", json!({ "external_id": format!("PID-{i}") })).await;
    }
    let (s, e) = call(&app, "POST", "/api/studies/burst/join", None, Some(json!({ "external_id": "PID-9" }))).await;
    assert_eq!((s, e["error"].as_str()), (StatusCode::TOO_MANY_REQUESTS, Some("too_many_requests")), "{e}");
    assert!(e["message"].as_str().unwrap().contains("tries again by itself"), "{e}");
    assert_eq!(app.store.participants(app.studies["burst"].id).await.unwrap().len(), 3, "the fourth waits");
    let (_, list) = call(&app, "GET", "/api/researcher/studies/burst/participants", Some(&researcher), None).await;
    assert_eq!(list["joins"], json!({ "this_minute": 3, "busiest_minute": 3, "refused": 1, "per_minute": 3 }));
}

#[tokio::test]
async fn a_crowd_that_joins_and_never_consents_keeps_no_one_out() {
    let (app, _dir) = variant_state("crowd", "max_participants = 2", PROLIFIC).await;
    let app = app.with_limits(crate::limits::Limits { joins_per_minute: 0, ..Default::default() });
    let study = app.studies["crowd"].id;
    // forty joins that go no further (the route test's address is one; the real binary's test
    // joins from many)
    for i in 0..40 {
        join_as(&app, "crowd", json!({ "external_id": format!("FAKE-{i}") })).await;
    }
    let (_, info) = call(&app, "GET", "/api/studies/crowd", None, None).await;
    assert_eq!(info["enrolment"], "open", "{info}");
    for id in ["REAL-1", "REAL-2"] {
        let token = join_as(&app, "crowd", json!({ "external_id": id })).await;
        assert_eq!(do_step(&app, &token).await, "consent");
        assert_eq!(step(&app, &token).await["kind"], "instructions", "{id} started");
    }
    assert_eq!(app.store.places_held(study, 1_800_000).await.unwrap(), 2);
    let (_, info) = call(&app, "GET", "/api/studies/crowd", None, None).await;
    assert_eq!(info["enrolment"], "full");
}

#[tokio::test]
async fn no_credential_column_of_a_live_database_opens_a_session() {
    let (app, _dir) = variant_state("replay", "", PROLIFIC).await;
    let researcher = owner(&app).await;
    let key = "K".repeat(43);
    let mut joined = Vec::new();
    for id in ["PID-1", "PID-2"] {
        let (s, v) = call(
            &app,
            "POST",
            "/api/studies/replay/join",
            None,
            Some(json!({ "external_id": id, "join_key": key, "session_id": "SE" })),
        )
        .await;
        assert_eq!(s, StatusCode::CREATED, "{v}");
        joined.push(v);
    }
    do_step(&app, joined[1]["token"].as_str().unwrap()).await;
    let mut values = attune_store::testing::text_values(&app.store, "participants").await;
    values.extend(attune_store::testing::text_values(&app.store, "researcher_tokens").await);
    for v in &values {
        assert_ne!(v.as_str(), joined[0]["token"].as_str().unwrap(), "no token is stored as it is");
    }
    let app = app.with_limits(crate::limits::Limits { joins_per_minute: 0, ..Default::default() });
    for value in &values {
        let bearer = value.as_str();
        let (s, _) = call(&app, "GET", "/api/session/step", Some(bearer), None).await;
        assert_eq!(s, StatusCode::UNAUTHORIZED, "{value:?} as a session token");
        let (s, _) = call(&app, "GET", "/api/researcher/studies", Some(bearer), None).await;
        assert_eq!(s, StatusCode::UNAUTHORIZED, "{value:?} as a researcher token");
        if value.len() >= 32
            && value.len() <= 100
            && value.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_')
        {
            for id in ["PID-1", "PID-2"] {
                let body = json!({ "external_id": id, "join_key": value });
                let (s, v) = call(&app, "POST", "/api/studies/replay/join", None, Some(body)).await;
                assert_ne!(s, StatusCode::OK, "{value:?} as {id}'s join key resumed them: {v}");
            }
        }
    }
    // resume codes are stored nowhere to be replayed; what is stored near them resumes no one
    let (_, list) = call(&app, "GET", "/api/researcher/studies/replay/participants", Some(&researcher), None).await;
    assert_eq!(list["participants"].as_array().unwrap().len(), 2, "no replay made anyone: {list}");
}
