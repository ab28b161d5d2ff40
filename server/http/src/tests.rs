//! Route tests: the real router over a real SQLite file, driven with `oneshot` requests, and a
//! participant walking the demo study the way the browser does.

use super::*;
use attune_service::runtime::PreparedStudy;
use attune_service::{StudyRuntime, active, trainer};
use attune_store::Store;
use attune_study::protocol::Protocol;
use attune_study::step_key::StepKey;
use attune_study::step_payload::StepPayload;
use axum::body::Body;
use axum::http::{Request, StatusCode};
use serde_json::{Value, json};
use tower::ServiceExt;

/// The server's state over a fresh SQLite file, and the folder that holds it (which must outlive
/// the state).
async fn state(name: &str) -> (AppState, tempfile::TempDir) {
    state_training(name, trainer::Training::with_workers(2)).await
}

/// The same, with a trainer of its own settings.
async fn state_training(name: &str, training: trainer::Training) -> (AppState, tempfile::TempDir) {
    state_on(name, training, attune_store::Clock::system()).await
}

/// The same, on a manual clock that starts at the system's time: a test moves it to pass time.
async fn state_clocked(name: &str) -> (AppState, tempfile::TempDir, attune_store::Clock) {
    let clock = attune_store::Clock::manual(attune_store::now_ms());
    let (state, dir) = state_on(name, trainer::Training::with_workers(2), clock.clone()).await;
    (state, dir, clock)
}

async fn state_on(
    name: &str,
    training: trainer::Training,
    clock: attune_store::Clock,
) -> (AppState, tempfile::TempDir) {
    let dir = tempfile::Builder::new().prefix(&format!("attune-routes-{name}-")).tempdir().expect("a scratch folder");
    let store = Store::open(&format!("sqlite://{}", dir.path().join("attune.db").display())).await.unwrap();
    let store = store.with_clock(clock);
    let state = AppState::serving(serving(store, studies()).await);
    // The trainer runs until the runtime ends with the test.
    let _ = trainer::spawn(state.service.clone(), training);
    (state, dir)
}

/// Every study in `studies/`, prepared once for all the route tests: what they sample is a
/// function of their protocols, so each test registers the same preparation in its own store
/// instead of sampling thousands of reference states per study again.
fn studies() -> &'static [PreparedStudy] {
    static STUDIES: std::sync::LazyLock<Vec<PreparedStudy>> = std::sync::LazyLock::new(|| {
        let studies = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../studies");
        Protocol::load_dir(&studies).unwrap().into_iter().map(prepared).collect()
    });
    &STUDIES
}

/// `protocol` prepared, once per protocol text for the whole test binary: the variants of the
/// demo study that several tests share (the reward round's, the checks') are sampled once too.
pub(crate) fn prepared(protocol: Protocol) -> PreparedStudy {
    static PREPARED: std::sync::LazyLock<std::sync::Mutex<std::collections::HashMap<String, PreparedStudy>>> =
        std::sync::LazyLock::new(Default::default);
    let key = protocol.source.clone();
    if let Some(p) = PREPARED.lock().unwrap().get(&key) {
        return p.clone();
    }
    // Prepared outside the lock: two tests that need two studies do not wait for each other.
    let p = PreparedStudy::prepare(protocol).unwrap();
    PREPARED.lock().unwrap().entry(key).or_insert(p).clone()
}

/// The study services over `store` with these prepared studies registered in it, in their order,
/// as [`attune_service::StudyService::new`] registers the protocols it loads.
pub(crate) async fn serving(store: Store, prepared: &[PreparedStudy]) -> attune_service::StudyService {
    attune_service::StudyService::from_prepared(store, prepared.to_vec()).await.unwrap()
}

pub(crate) async fn call(
    app: &AppState,
    method: &str,
    uri: &str,
    token: Option<&str>,
    body: Option<Value>,
) -> (StatusCode, Value) {
    let mut req = Request::builder().method(method).uri(uri);
    if let Some(t) = token {
        req = req.header("authorization", format!("Bearer {t}"));
    }
    let req = match body {
        Some(b) => req.header("content-type", "application/json").body(Body::from(b.to_string())).unwrap(),
        None => req.body(Body::empty()).unwrap(),
    };
    let res = super::app(app.clone()).oneshot(req).await.unwrap();
    let status = res.status();
    let bytes = axum::body::to_bytes(res.into_body(), usize::MAX).await.unwrap();
    (status, serde_json::from_slice(&bytes).unwrap_or(Value::Null))
}

/// Joins as a new participant with an external id of their own; returns the session token.
pub(crate) async fn join(app: &AppState, slug: &str) -> String {
    static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(42);
    let id = format!("PROLIFIC-{}", NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed));
    let (status, v) =
        call(app, "POST", &format!("/api/studies/{slug}/join"), None, Some(json!({ "external_id": id }))).await;
    assert_eq!(status, StatusCode::CREATED, "{v}");
    v["token"].as_str().unwrap().to_string()
}

/// The current step, as `GET /api/session/step` answers it (the whole response: the step is
/// under `step`).
pub(crate) async fn current(app: &AppState, token: &str) -> Value {
    let (s, v) = call(app, "GET", "/api/session/step", Some(token), None).await;
    assert_eq!(s, StatusCode::OK, "{v}");
    v
}

/// Completes whatever the current step is, as a participant would (the shared walk, with its
/// steady answers); returns the kind of the step it acted on.
pub(crate) async fn do_step(app: &AppState, token: &str) -> String {
    let now = current(app, token).await;
    act(app, token, &now).await
}

/// Completes `now`, the step the caller read (a [`current`] response), and returns its kind.
///
/// A walk that decides on one read must act on that read, never on a second one: the trainer
/// ends a break between two reads, and a walk that read "break" and then completed what a second
/// read found would do a step it never counted. At a break this waits for the trainer, or
/// returns at once if the break has ended since `now`; it completes nothing.
pub(crate) async fn act(app: &AppState, token: &str, now: &Value) -> String {
    use crate::participant::{CurrentStep, QueryView};
    use crate::walk::{Move, Steady, answer_body, next_move};
    use attune_sim::Answer;
    let kind = now["step"]["kind"].as_str().unwrap_or_else(|| panic!("a step: {now}")).to_string();
    let step: CurrentStep = serde_json::from_value(now.clone()).unwrap();
    let done = match next_move(&step.step, &mut Steady) {
        Move::Complete(c) => {
            call(app, "POST", "/api/session/steps", Some(token), Some(serde_json::to_value(c).unwrap())).await
        }
        Move::Answer => {
            let (_, q) = call(app, "GET", "/api/session/query", Some(token), None).await;
            let q: QueryView = serde_json::from_value(q).unwrap();
            let answer = [Answer::State1, Answer::State2, Answer::Equal][q.index % 3];
            let mut body = answer_body(&q, answer, 1200);
            body.events = vec![attune_study::interaction::InteractionEvent::Show {
                which: 2,
                via: attune_study::interaction::Via::Key,
                t_ms: Some(640),
            }];
            call(app, "POST", "/api/session/answer", Some(token), Some(serde_json::to_value(body).unwrap())).await
        }
        Move::AnswerReward => {
            let (_, q) = call(app, "GET", "/api/session/reward-query", Some(token), None).await;
            let q: crate::participant::RewardQueryView = serde_json::from_value(q).unwrap();
            let answer = [Answer::State2, Answer::State1, Answer::Equal][q.index % 3];
            let body = crate::walk::reward_answer_body(&q, answer, 900);
            call(app, "POST", "/api/session/answer", Some(token), Some(serde_json::to_value(body).unwrap())).await
        }
        Move::Wait => {
            // Wait for the trainer's signal, not a timer.
            let notified = app.jobs_done.notified();
            let (_, again) = call(app, "GET", "/api/session/step", Some(token), None).await;
            if again["step"]["kind"] == "break" || again["step"]["kind"] == "reward_break" {
                tokio::time::timeout(std::time::Duration::from_secs(60), notified).await.expect("models trained");
            }
            return kind;
        }
        Move::Done { .. } => return kind,
    };
    assert_eq!(done.0, StatusCode::OK, "{kind}: {}", done.1);
    kind
}

#[tokio::test]
async fn a_participant_completes_the_demo_study_and_gets_a_completion_code() {
    let (app, _dir) = state("demo").await;
    let token = join(&app, "demo").await;
    let mut kinds = Vec::new();
    loop {
        let kind = do_step(&app, &token).await;
        let end = kind == "done";
        kinds.push(kind);
        if end {
            break;
        }
        assert!(kinds.len() < 100);
    }
    assert_eq!(kinds.iter().filter(|k| *k == "query").count(), 10);
    // after the last query: the break (while training, if not already done), then the models
    let last_query = kinds.iter().rposition(|k| k == "query").unwrap();
    let first_likert = kinds.iter().position(|k| k == "likert").unwrap();
    assert!(kinds[last_query + 1..first_likert].iter().all(|k| k == "break"), "{kinds:?}");
    assert_eq!(kinds.iter().filter(|k| *k == "likert").count(), 3, "base, 5 and 10 answers");
    let (_, v) = call(&app, "GET", "/api/session/step", Some(&token), None).await;
    assert_eq!(v["step"]["kind"], "done");
    assert_eq!(v["step"]["completion_code"].as_str().unwrap().len(), 10);
    // the models are stored with their provenance
    let p = app.store.participant_by_token(&hash_token(&token)).await.unwrap().unwrap();
    assert!(p.finished_ms.is_some());
    assert!(p.external_id.as_deref().is_some_and(|x| x.starts_with("PROLIFIC-")), "{:?}", p.external_id);
    let cf = app.store.model(p.id, &"stove".parse().unwrap(), 10).await.unwrap().unwrap();
    assert_eq!(cf.provenance.pairs.len(), 10);
    assert_eq!(app.store.answers(p.id).await.unwrap().len(), 10);
    // and served to the researcher
    let researcher = new_token();
    app.store.add_researcher_token(&hash_token(&researcher), "test").await.unwrap();
    let (s, v) = call(&app, "GET", "/api/researcher/studies/demo/participants/0/models", Some(&researcher), None).await;
    assert_eq!(s, StatusCode::OK, "{v}");
    let n: Vec<i64> = v["models"].as_array().unwrap().iter().map(|m| m["n_answers"].as_i64().unwrap()).collect();
    assert_eq!(n, [5, 10]);
    assert!(v["models"][1]["model"]["provenance"].is_object(), "{}", v["models"][1]);
    // the study's plots, with this participant's ratings and ranks in them
    for plot in ["response-times", "likert", "ranking", "figure-6"] {
        let svg = get_text(&app, &format!("/api/researcher/studies/demo/plots/{plot}.svg"), &researcher).await;
        assert!(svg.starts_with("<svg") && svg.contains("1 participants"), "{plot}: {}", &svg[..200.min(svg.len())]);
    }
    let likert = get_text(&app, "/api/researcher/studies/demo/plots/likert.svg", &researcher).await;
    let at = |m: &str| likert.find(&format!(">\n{m}\n<")).unwrap_or_else(|| panic!("a legend entry for {m}"));
    assert!(at("base") < at("trained_5") && at("trained_5") < at("trained_10"), "models in the protocol's order");
    let (s, e) = call(&app, "GET", "/api/researcher/studies/demo/plots/pie.svg", Some(&researcher), None).await;
    assert_eq!(s, StatusCode::NOT_FOUND);
    assert!(e["message"].as_str().unwrap().contains("likert"), "{e}");
}

/// Walks a participant to the end; returns the kinds of the steps they saw.
async fn walk(app: &AppState, token: &str) -> Vec<String> {
    let mut kinds = Vec::new();
    while kinds.last().is_none_or(|k| k != "done") {
        kinds.push(do_step(app, token).await);
        assert!(kinds.len() < 200, "{kinds:?}");
    }
    kinds
}

#[tokio::test]
async fn a_failed_training_try_is_retried_and_after_the_last_the_participant_skips_that_model() {
    let quick = |injected_failures| trainer::Training {
        tries: 2,
        backoff: std::time::Duration::from_millis(5),
        injected_failures,
        ..trainer::Training::with_workers(2)
    };
    // the first try of every job fails, the second trains: nothing is skipped
    let (app, _dir) = state_training("retried", quick(1)).await;
    let token = join(&app, "demo").await;
    let kinds = walk(&app, &token).await;
    assert_eq!(kinds.iter().filter(|k| *k == "likert").count(), 3, "{kinds:?}");
    let p = app.store.participant_by_token(&hash_token(&token)).await.unwrap().unwrap();
    let jobs = app.store.jobs(p.id).await.unwrap();
    assert!(jobs.iter().all(|j| j.status == attune_store::JobStatus::Done && j.attempts == 2), "{jobs:?}");

    // every try fails: after the second the participant moves on with the base feature alone
    let (app, _dir) = state_training("failed", quick(9)).await;
    let token = join(&app, "demo").await;
    let kinds = walk(&app, &token).await;
    assert_eq!(kinds.iter().filter(|k| *k == "likert").count(), 1, "only the base feature is left: {kinds:?}");
    assert!(!kinds.iter().any(|k| k == "ranking"), "one model is not ranked: {kinds:?}");
    let researcher = new_token();
    app.store.add_researcher_token(&hash_token(&researcher), "test").await.unwrap();
    let (_, v) = call(&app, "GET", "/api/researcher/studies/demo/participants", Some(&researcher), None).await;
    let skipped = v["participants"][0]["skipped_models"].as_array().unwrap();
    let names: Vec<&str> = skipped.iter().map(|m| m["model"].as_str().unwrap()).collect();
    assert_eq!(names, ["trained_5", "trained_10"], "{v}");
    assert!(skipped[0]["error"].as_str().unwrap().contains("injected"), "{v}");
    let (_, v) = call(&app, "GET", "/api/researcher/studies/demo/jobs", Some(&researcher), None).await;
    assert!(v["jobs"].as_array().unwrap().iter().all(|j| j["status"] == "failed" && j["attempts"] == 2), "{v}");
    let csv = get_text(&app, "/api/researcher/studies/demo/export/jobs.csv", &researcher).await;
    assert_eq!(csv.lines().next(), Some("participant,round,n_answers,status,attempts,error"));
    assert!(csv.lines().skip(1).all(|l| l.contains(",failed,2,") && l.contains("injected")), "{csv}");
}

#[tokio::test]
async fn the_condition_of_a_participant_who_went_idle_goes_to_the_next_one_and_the_balance_shows_it() {
    let (app, _dir, clock) = state_clocked("balance").await;
    let researcher = new_token();
    app.store.add_researcher_token(&hash_token(&researcher), "test").await.unwrap();
    let first = join(&app, "demo").await;
    let second = join(&app, "demo").await;
    walk(&app, &first).await;
    do_step(&app, &second).await; // consent: a condition number is taken at the start
    // the second went quiet an hour ago (the demo gives a condition back after 30 minutes)
    let p = app.store.participant_by_token(&hash_token(&second)).await.unwrap().unwrap();
    assert_eq!(p.condition_number, 1);
    assert!(clock.advance(3_600_000));
    let third = join(&app, "demo").await;
    do_step(&app, &third).await;
    let t = app.store.participant_by_token(&hash_token(&third)).await.unwrap().unwrap();
    assert_eq!((t.number, t.condition_number), (2, 1), "the third takes the condition the second gave back");
    let (s, v) = call(&app, "GET", "/api/researcher/studies/demo/balance", Some(&researcher), None).await;
    assert_eq!(s, StatusCode::OK, "{v}");
    assert_eq!(v["idle_minutes"], 30);
    let c = &v["conditions"];
    assert_eq!((c[0]["condition_number"].as_i64(), c[0]["finished"].as_u64()), (Some(0), Some(1)), "{v}");
    assert_eq!((c[1]["active"].as_u64(), c[1]["idle"].as_u64()), (Some(1), Some(1)), "{v}");
    let orders: u64 = v["round_orders"].as_array().unwrap().iter().map(|o| o["finished"].as_u64().unwrap()).sum();
    assert_eq!(orders, 1);
    let (_, v) = call(&app, "GET", "/api/researcher/studies/demo/participants", Some(&researcher), None).await;
    let idle: Vec<bool> = v["participants"].as_array().unwrap().iter().map(|p| p["idle"].as_bool().unwrap()).collect();
    assert_eq!(idle, [false, true, false]);
}

/// The console keeps what it computed per participant until their rows change: every poll
/// after a change shows it, whoever changed, and a poll with no change shows the same.
#[tokio::test]
async fn the_consoles_views_follow_every_change_and_only_then_recompute() {
    let (app, _dir) = state("console").await;
    let researcher = new_token();
    app.store.add_researcher_token(&hash_token(&researcher), "test").await.unwrap();
    let poll = |view: &'static str| {
        let (app, researcher) = (app.clone(), researcher.clone());
        async move {
            let (s, v) =
                call(&app, "GET", &format!("/api/researcher/studies/demo/{view}"), Some(&researcher), None).await;
            assert_eq!(s, StatusCode::OK, "{view}: {v}");
            v
        }
    };
    let answered = |v: &Value, who: usize| {
        v["participants"][who]["answered"]
            .as_array()
            .map(|rounds| rounds.iter().filter_map(|r| r["answered"].as_u64()).sum::<u64>())
    };
    let stove_n =
        |v: &Value| v["rounds"].as_array().unwrap().iter().filter_map(|r| r["server_ms"]["n"].as_u64()).sum::<u64>();
    let (first, second) = (join(&app, "demo").await, join(&app, "demo").await);
    for _ in 0..3 {
        do_step(&app, &first).await; // consent, instructions, preference: at the first query
    }
    let before = poll("participants").await;
    assert_eq!((answered(&before, 0), answered(&before, 1)), (Some(0), Some(0)));
    assert_eq!(stove_n(&poll("response-times").await), 0);
    assert_eq!(poll("participants").await, before, "nothing changed: the same view");
    for k in 1..=3u64 {
        assert_eq!(do_step(&app, &first).await, "query");
        let now = poll("participants").await;
        assert_eq!((answered(&now, 0), answered(&now, 1)), (Some(k), Some(0)), "{now}");
        assert_eq!(stove_n(&poll("response-times").await), k, "each answer counted once");
    }
    let steps = |v: &Value| v["participants"][1]["step"]["kind"].as_str().map(str::to_string);
    assert_eq!(steps(&poll("participants").await).as_deref(), Some("consent"));
    do_step(&app, &second).await;
    assert_ne!(steps(&poll("participants").await).as_deref(), Some("consent"), "the second's step shows too");
    // a participant who joins between polls is there at the next one, and the studies list counts them
    join(&app, "demo").await;
    assert_eq!(poll("participants").await["participants"].as_array().unwrap().len(), 3);
    let (_, studies) = call(&app, "GET", "/api/researcher/studies", Some(&researcher), None).await;
    let demo = studies["studies"].as_array().unwrap().iter().find(|s| s["slug"] == "demo").unwrap().clone();
    assert_eq!((demo["participants"].as_u64(), demo["finished"].as_u64()), (Some(3), Some(0)));
}

#[tokio::test]
async fn answers_are_idempotent_in_order_and_resume_after_a_reload() {
    let (app, _dir) = state("answers").await;
    let token = join(&app, "demo").await;
    for _ in 0..3 {
        do_step(&app, &token).await; // consent, instructions, preference
    }
    let (_, q) = call(&app, "GET", "/api/session/query", Some(&token), None).await;
    assert_eq!((q["round"].as_str(), q["index"].as_u64()), (Some("stove"), Some(0)));
    assert_eq!(q["states"].as_array().unwrap().len(), 2);
    assert_eq!(q["states"][0].as_array().unwrap().len(), 23);
    let body = json!({ "round": "stove", "index": 0, "answer": "state2", "client_ms": 900 });
    let (s1, a1) = call(&app, "POST", "/api/session/answer", Some(&token), Some(body.clone())).await;
    let (s2, a2) = call(&app, "POST", "/api/session/answer", Some(&token), Some(body)).await;
    assert_eq!((s1, s2), (StatusCode::OK, StatusCode::OK));
    assert_eq!(a1["answer"], a2["answer"], "the same acknowledgement");
    // a different answer to an answered query, and an answer to a later query, are refused
    let (s, e) = call(
        &app,
        "POST",
        "/api/session/answer",
        Some(&token),
        Some(json!({ "round": "stove", "index": 0, "answer": "equal" })),
    )
    .await;
    assert_eq!(s, StatusCode::CONFLICT, "{e}");
    let (s, e) = call(
        &app,
        "POST",
        "/api/session/answer",
        Some(&token),
        Some(json!({ "round": "stove", "index": 5, "answer": "equal" })),
    )
    .await;
    assert_eq!(s, StatusCode::CONFLICT);
    assert!(e["message"].as_str().unwrap().contains("not the current query"), "{e}");
    // a reload (a fresh GET) resumes at the next query
    let (_, v) = call(&app, "GET", "/api/session/step", Some(&token), None).await;
    assert_eq!((v["step"]["kind"].as_str(), v["step"]["index"].as_u64()), (Some("query"), Some(1)));
}

#[tokio::test]
async fn bad_requests_get_json_errors_that_name_the_problem() {
    let (app, _dir) = state("errors").await;
    let token = join(&app, "demo").await;
    let (s, e) = call(&app, "GET", "/api/session/step", None, None).await;
    assert_eq!(s, StatusCode::UNAUTHORIZED);
    assert!(e["message"].as_str().unwrap().contains("Authorization"));
    let (s, _) = call(&app, "GET", "/api/session/step", Some("not-a-token"), None).await;
    assert_eq!(s, StatusCode::UNAUTHORIZED);
    let (s, e) = call(&app, "POST", "/api/studies/nope/join", None, None).await;
    assert_eq!(s, StatusCode::NOT_FOUND);
    assert!(e["message"].as_str().unwrap().contains("nope"));
    // an answer before consent: not the current step
    let (s, _) = call(
        &app,
        "POST",
        "/api/session/answer",
        Some(&token),
        Some(json!({ "round": "stove", "index": 0, "answer": "state1" })),
    )
    .await;
    assert_eq!(s, StatusCode::CONFLICT);
    // malformed bodies name the field
    let (s, e) = call(
        &app,
        "POST",
        "/api/session/answer",
        Some(&token),
        Some(json!({ "round": "stove", "index": 0, "answer": "maybe" })),
    )
    .await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY);
    assert!(e["message"].as_str().unwrap().contains("answer"), "{e}");
    let ranking = json!({ "kind": "ranking", "values": [1, 2, 3] });
    let (s, e) = call(&app, "POST", "/api/session/steps", Some(&token), Some(ranking)).await;
    assert_eq!(s, StatusCode::CONFLICT, "a completion of a step that is not the current one: {e}");
    let (s, e) = call(
        &app,
        "POST",
        "/api/session/answer",
        Some(&token),
        Some(json!({ "round": "oven", "index": 0, "answer": "equal" })),
    )
    .await;
    assert_eq!(s, StatusCode::NOT_FOUND);
    assert!(e["message"].as_str().unwrap().contains("oven"));
    // an oversized body is refused before it is read
    let big = json!({ "kind": "preference", "text": "x".repeat(MAX_BODY + 10) });
    let (s, _) = call(&app, "POST", "/api/session/steps", Some(&token), Some(big)).await;
    assert_eq!(s, StatusCode::PAYLOAD_TOO_LARGE);
}

#[tokio::test]
async fn researcher_routes_refuse_without_the_token_and_serve_with_it() {
    let (app, _dir) = state("researcher").await;
    let token = join(&app, "demo").await;
    for _ in 0..4 {
        do_step(&app, &token).await; // consent, instructions, preference, one answer
    }
    let (s, _) = call(&app, "GET", "/api/researcher/studies", None, None).await;
    assert_eq!(s, StatusCode::UNAUTHORIZED);
    // a participant's token is not a researcher's
    let (s, e) = call(&app, "GET", "/api/researcher/studies", Some(&token), None).await;
    assert_eq!(s, StatusCode::UNAUTHORIZED, "{e}");
    let researcher = new_token();
    app.store.add_researcher_token(&hash_token(&researcher), "test").await.unwrap();
    let (s, v) = call(&app, "GET", "/api/researcher/studies", Some(&researcher), None).await;
    assert_eq!(s, StatusCode::OK);
    assert_eq!(v["studies"][0]["slug"], "demo");
    assert_eq!(v["studies"][0]["participants"], 1);
    let (_, v) =
        call(&app, "GET", "/api/researcher/studies/demo/participants/0/answers", Some(&researcher), None).await;
    assert_eq!(v["answers"].as_array().unwrap().len(), 1);
    assert!(v["external_id"].as_str().is_some_and(|x| x.starts_with("PROLIFIC-")), "{v}");
    let (s, _) =
        call(&app, "GET", "/api/researcher/studies/demo/participants/7/answers", Some(&researcher), None).await;
    assert_eq!(s, StatusCode::NOT_FOUND);
    let (_, v) = call(&app, "GET", "/api/researcher/studies/demo/response-times", Some(&researcher), None).await;
    assert_eq!(v["rounds"][0]["server_ms"]["n"], 1);
    // the CSV export holds every participant's answers
    let second = join(&app, "demo").await;
    for _ in 0..5 {
        do_step(&app, &second).await;
    }
    let csv = get_text(&app, "/api/researcher/studies/demo/export/answers.csv", &researcher).await;
    let rows: Vec<&str> = csv.lines().collect();
    assert_eq!(
        rows[0],
        "participant,external_id,round,query_index,pair_index,repeat,answer,server_ms,client_ms,answered_ms,events"
    );
    assert_eq!(rows.len(), 1 + 1 + 2, "one answer of the first participant, two of the second");
    assert!(rows.iter().any(|r| r.starts_with("1,PROLIFIC-")), "{rows:?}");
    assert!(
        rows[1].ends_with(r#""[{""kind"":""show"",""t_ms"":640,""via"":""key"",""which"":2}]""#),
        "events exported as JSON: {}",
        rows[1]
    );
    // every table as JSON Lines, every participant in it
    let steps = get_text(&app, "/api/researcher/studies/demo/export/steps.jsonl", &researcher).await;
    let lines: Vec<Value> = steps.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 3 + 3, "consent, instructions, preference of each");
    assert_eq!(lines[2]["payload"]["text"], "Far from a hot stove.");
    assert_eq!(lines[5]["participant"], 1);
    let people = get_text(&app, "/api/researcher/studies/demo/export/participants.csv", &researcher).await;
    assert_eq!(people.lines().count(), 3);
    let (s, e) = call(&app, "GET", "/api/researcher/studies/demo/export/secrets.csv", Some(&researcher), None).await;
    assert_eq!(s, StatusCode::NOT_FOUND);
    assert!(
        e["message"]
            .as_str()
            .unwrap()
            .contains("participants, answers, steps, checks, jobs, models, pairs, quality, choices, priors"),
        "{e}"
    );
}

pub(crate) async fn get_text(app: &AppState, uri: &str, researcher: &str) -> String {
    let req = Request::builder().uri(uri).header("authorization", format!("Bearer {researcher}")).body(Body::empty());
    let res = super::app(app.clone()).oneshot(req.unwrap()).await.unwrap();
    assert_eq!(res.status(), StatusCode::OK, "{uri}");
    String::from_utf8(axum::body::to_bytes(res.into_body(), usize::MAX).await.unwrap().to_vec()).unwrap()
}

#[tokio::test]
async fn the_break_screen_hears_of_each_model_as_it_is_stored() {
    let (app, _dir) = state("events").await;
    let token = join(&app, "demo").await;
    // consent, instructions, preference and the 10 queries: the round closes and training starts
    for _ in 0..13 {
        do_step(&app, &token).await;
    }
    let req = Request::builder()
        .uri("/api/session/events")
        .header("authorization", format!("Bearer {token}"))
        .body(Body::empty())
        .unwrap();
    let res = super::app(app.clone()).oneshot(req).await.unwrap();
    assert_eq!(res.headers()["content-type"], "text/event-stream");
    let mut body = res.into_body().into_data_stream();
    let mut seen = Vec::new();
    use futures_util::StreamExt;
    // events arrive as training progresses, without asking again; the stream ends the test
    // once the step has moved on from the break
    while let Some(chunk) = tokio::time::timeout(std::time::Duration::from_secs(60), body.next()).await.unwrap() {
        let text = String::from_utf8(chunk.unwrap().to_vec()).unwrap();
        for data in text.lines().filter_map(|l| l.strip_prefix("data: ")) {
            let v: Value = serde_json::from_str(data).unwrap();
            seen.push(v["step"].clone());
        }
        if seen.last().is_some_and(|s| s["kind"] != "break") {
            break;
        }
    }
    let kinds: Vec<&str> = seen.iter().map(|s| s["kind"].as_str().unwrap()).collect();
    assert_eq!(kinds.last(), Some(&"likert"), "{kinds:?}");
    let ready: Vec<u64> = seen.iter().filter_map(|s| s["models_ready"].as_u64()).collect();
    assert!(ready.windows(2).all(|w| w[0] < w[1]), "each event says more models are ready: {ready:?}");
}

#[tokio::test]
async fn every_documented_route_exists_and_the_document_describes_it() {
    let (app, _dir) = state("openapi").await;
    let (s, doc) = call(&app, "GET", "/api/openapi.json", None, None).await;
    assert_eq!(s, StatusCode::OK);
    assert_eq!(doc["openapi"], "3.1.0");
    let paths = doc["paths"].as_object().unwrap();
    assert!(paths.len() >= 18, "every route is documented: {:?}", paths.keys().collect::<Vec<_>>());
    for (path, item) in paths {
        for (method, op) in item.as_object().unwrap() {
            // every parameter in the path is declared, with a type
            let declared: Vec<&str> = op["parameters"]
                .as_array()
                .into_iter()
                .flatten()
                .filter(|p| p["in"] == "path")
                .map(|p| p["name"].as_str().unwrap())
                .collect();
            for name in path.split('/').filter_map(|seg| seg.strip_prefix('{').and_then(|s| s.strip_suffix('}'))) {
                assert!(declared.contains(&name), "{method} {path}: path parameter `{name}` declared");
            }
            // a JSON success response says its schema; failures say theirs
            for (code, response) in op["responses"].as_object().unwrap() {
                if let Some(json) = response["content"].get("application/json") {
                    assert!(json["schema"].is_object(), "{method} {path} {code}: a schema");
                }
            }
            assert_eq!(
                op["responses"]["4XX"]["content"]["application/json"]["schema"]["$ref"],
                "#/components/schemas/ErrorBody"
            );
            // and the router serves it
            let uri = path
                .replace("{slug}", "demo")
                .replace("{number}", "0")
                .replace("{file}", if path.contains("plots") { "likert.svg" } else { "answers.csv" });
            let (status, body) = call(&app, &method.to_uppercase(), &uri, None, None).await;
            let unrouted = body["message"].as_str().is_some_and(|m| m.starts_with("no API route"));
            assert!(!unrouted, "{method} {path}: no such route");
            assert_ne!(status, StatusCode::METHOD_NOT_ALLOWED, "{method} {path}");
            if !status.is_success() {
                assert!(body["error"].is_string() && body["message"].is_string(), "{method} {path}: JSON error {body}");
            }
        }
    }
    // the response types are in the document: a step is one of its kinds
    let step = &doc["components"]["schemas"]["StepScreen"];
    assert_eq!(step["oneOf"].as_array().map(Vec::len), Some(14), "{step}");
    // a behaviour comparison's events are bounded in the document as the server checks them
    let event = &doc["components"]["schemas"]["BehaviourEventBody"]["properties"];
    assert_eq!(event["frame"]["maximum"], json!(attune_study::protocol::BEHAVIOUR_FRAMES - 1), "{event}");
    assert_eq!((event["which"]["minimum"].as_u64(), event["which"]["maximum"].as_u64()), (Some(1), Some(2)));
    // the render stream is a WebSocket: not offered as a plain GET, but its messages are described
    // and the route is served (a request without the upgrade is refused in JSON)
    assert!(!paths.contains_key("/api/stream"), "the WebSocket is not an operation");
    let messages = &doc["components"]["schemas"]["ServerMessage"];
    assert_eq!(messages["oneOf"].as_array().map(Vec::len), Some(5), "{messages}");
    assert!(doc["components"]["schemas"]["FrameLimits"].is_object(), "the schemas it refers to are there too");
    assert!(doc["info"]["description"].as_str().unwrap().contains("/api/stream"));
    let (status, body) = call(&app, "GET", "/api/stream", None, None).await;
    assert!(status.is_client_error() && body["message"].as_str().unwrap().contains("WebSocket"), "{status} {body}");
}

#[tokio::test]
async fn a_participants_token_reaches_only_its_own_data() {
    let (app, _dir) = state("isolation").await;
    let a = join(&app, "demo").await;
    let b = join(&app, "demo").await;
    for _ in 0..4 {
        do_step(&app, &a).await; // A: consent, instructions, preference, first answer
    }
    // B is still at consent: A's progress is not B's
    let (_, v) = call(&app, "GET", "/api/session/step", Some(&b), None).await;
    assert_eq!(v["step"]["kind"], "consent");
    // B cannot answer A's current query: the routes act on the token's own participant only
    let (s, _) = call(
        &app,
        "POST",
        "/api/session/answer",
        Some(&b),
        Some(json!({ "round": "stove", "index": 1, "answer": "equal" })),
    )
    .await;
    assert_eq!(s, StatusCode::CONFLICT);
    let pa = app.store.participant_by_token(&hash_token(&a)).await.unwrap().unwrap();
    let pb = app.store.participant_by_token(&hash_token(&b)).await.unwrap().unwrap();
    assert_eq!(app.store.answers(pa.id).await.unwrap().len(), 1);
    assert_eq!(app.store.answers(pb.id).await.unwrap().len(), 0);
    // and a participant's token opens no researcher route
    let (s, _) = call(&app, "GET", "/api/researcher/studies/demo/participants/0/answers", Some(&b), None).await;
    assert_eq!(s, StatusCode::UNAUTHORIZED);
}

#[tokio::test]
async fn a_retried_completion_is_acknowledged_again_not_taken_for_the_next_step() {
    let (app, _dir) = state("retry").await;
    let token = join(&app, "demo").await;
    let (_, v) = call(&app, "GET", "/api/session/step", Some(&token), None).await;
    assert_eq!(v["step"]["at"], "consent");
    let consent = json!({ "kind": "consent", "at": "consent" });
    let (s, first) = call(&app, "POST", "/api/session/steps", Some(&token), Some(consent.clone())).await;
    assert_eq!(s, StatusCode::OK, "{first}");
    assert_eq!(first["step"]["at"], "instructions:0");
    // the response was lost; the browser sends the same completion again
    let (s, again) = call(&app, "POST", "/api/session/steps", Some(&token), Some(consent)).await;
    assert_eq!(s, StatusCode::OK, "{again}");
    assert_eq!(again["repeat"], true);
    assert_eq!(again["step"]["at"], "instructions:0", "the instructions page was not skipped");
    // the (demo's only) instructions page sent twice completes it once; the preference is next
    let page = json!({ "kind": "instructions", "at": "instructions:0" });
    call(&app, "POST", "/api/session/steps", Some(&token), Some(page.clone())).await;
    let (_, v) = call(&app, "POST", "/api/session/steps", Some(&token), Some(page)).await;
    assert_eq!(v["repeat"], true);
    assert_eq!(v["step"]["at"], "preference:stove", "{v}");
    // a completion of a step that is neither current nor done is refused
    let ahead = json!({ "kind": "instructions", "at": "instructions:7" });
    let (s, e) = call(&app, "POST", "/api/session/steps", Some(&token), Some(ahead)).await;
    assert_eq!(s, StatusCode::CONFLICT);
    assert!(e["message"].as_str().unwrap().contains("instructions:7"), "{e}");
    // what is no step key, and no kind of step a participant completes, is refused by name
    for (body, says) in [
        (json!({ "kind": "preference", "at": "preference" }), "not a step key"),
        (json!({ "kind": "nap" }), "unknown variant `nap`"),
    ] {
        let (s, e) = call(&app, "POST", "/api/session/steps", Some(&token), Some(body.clone())).await;
        assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{body}: {e}");
        assert!(e["message"].as_str().unwrap().contains(says), "{body}: {e}");
    }
}

#[tokio::test]
async fn a_malformed_completion_is_refused_naming_its_kind_field_and_problem() {
    let (app, _dir) = state("malformed").await;
    let token = join(&app, "demo").await;
    for (body, says) in [
        (json!({ "kind": "nap" }), "kind: unknown variant `nap`, expected one of `consent`"),
        (json!({ "kind": "query" }), "kind: unknown variant `query`"),
        (json!({ "kind": 3 }), "kind: invalid type: integer `3`, expected a string"),
        (json!({ "values": [1] }), "missing field `kind`"),
        (json!({ "kind": "questionnaire" }), "kind `questionnaire`: missing field `values`"),
        (json!({ "kind": "attention_check", "at": "consent" }), "kind `attention_check`: missing field `answer`"),
        (json!({ "kind": "likert", "values": "4" }), "kind `likert`: values: invalid type: string \"4\""),
        (json!({ "kind": "likert", "values": [4, 4, "x"] }), "kind `likert`: values[2]: invalid type: string \"x\""),
        (json!({ "kind": "likert", "values": [4, 4.5] }), "kind `likert`: values[1]: 4.5 is not a whole number"),
        (json!({ "kind": "preference", "text": 7 }), "kind `preference`: text: invalid type: integer `7`"),
        (json!({ "kind": "consent", "text": "yes" }), "kind `consent`: text: unknown field `text`, expected `at`"),
        (
            json!({ "kind": "behaviour", "answer": "state1", "values": [6, 3], "events": [{ "kind": "play", "which": 1 }] }),
            "kind `behaviour`: events[0]: missing field `frame`",
        ),
    ] {
        let (s, e) = call(&app, "POST", "/api/session/steps", Some(&token), Some(body.clone())).await;
        assert_eq!((s, e["error"].as_str()), (StatusCode::UNPROCESSABLE_ENTITY, Some("invalid_body")), "{body}: {e}");
        assert!(e["message"].as_str().unwrap().contains(says), "{body}: {e}");
    }
    // nothing was taken: consent is still the step, and a well-formed one completes it
    let (s, v) = call(&app, "POST", "/api/session/steps", Some(&token), Some(json!({ "kind": "consent" }))).await;
    assert_eq!(s, StatusCode::OK, "{v}");
}

#[tokio::test]
async fn the_pages_are_served_and_nothing_outside_their_folder() {
    let (app, _dir) = state("pages").await;
    for (uri, kind) in [
        ("/", "text/html"),
        ("/join/demo?external_id=X", "text/html"),
        ("/researcher", "text/html"),
        ("/web/app.js", "text/javascript"),
        ("/web/style.css", "text/css"),
    ] {
        let req = Request::builder().uri(uri).body(Body::empty()).unwrap();
        let res = super::app(app.clone()).oneshot(req).await.unwrap();
        assert_eq!(res.status(), StatusCode::OK, "{uri}");
        let ct = res.headers()["content-type"].to_str().unwrap().to_string();
        assert!(ct.starts_with(kind), "{uri}: {ct}");
    }
    for uri in [
        "/web/../Cargo.toml",
        "/web/%2e%2e/Cargo.toml",
        "/web/nothing.js",
        // the browser tests are in the folder, not on the site
        "/web/tests/e2e.mjs",
        "/web/tests/package.json",
        "/web/tests/",
        "/web/tests",
        "/web/%74ests/e2e.mjs",
        "/web//./tests/e2e.mjs",
    ] {
        let req = Request::builder().uri(uri).body(Body::empty()).unwrap();
        let res = super::app(app.clone()).oneshot(req).await.unwrap();
        assert!(res.status().is_client_error(), "{uri}: {}", res.status());
    }
}

#[tokio::test]
async fn a_study_for_desktops_refuses_a_phone_before_anything_is_stored() {
    let scratch = tempfile::tempdir().expect("a scratch folder");
    let dir = scratch.path();
    let store = Store::open(&format!("sqlite://{}", dir.join("attune.db").display())).await.unwrap();
    let demo =
        std::fs::read_to_string(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../studies/demo.toml"))
            .unwrap()
            .replacen("slug = \"demo\"", "slug = \"desk\"", 1)
            .replacen("devices = [\"desktop\", \"tablet\", \"phone\"]", "devices = [\"desktop\", \"tablet\"]", 1);
    let protocol = Protocol::parse("desk.toml", &demo).unwrap();
    let app = AppState::serving(serving(store.clone(), &[prepared(protocol)]).await);

    // the join page learns what the study accepts before anyone joins
    let (s, info) = call(&app, "GET", "/api/studies/desk", None, None).await;
    assert_eq!(s, StatusCode::OK, "{info}");
    assert_eq!(info["devices"], json!(["desktop", "tablet"]));
    assert_eq!(info["devices_in_words"], "a desktop or laptop computer, or a tablet");
    assert!(info["title"].as_str().unwrap().contains("demo"), "{info}");
    let (s, e) = call(&app, "GET", "/api/studies/nope", None, None).await;
    assert_eq!((s, e["error"].as_str()), (StatusCode::NOT_FOUND, Some("not_found")));

    // a phone is refused with what to use instead; a join that does not say is refused too
    let (s, e) =
        call(&app, "POST", "/api/studies/desk/join", None, Some(json!({ "external_id": "P1", "device": "phone" })))
            .await;
    assert_eq!(s, StatusCode::FORBIDDEN, "{e}");
    assert_eq!(e["error"], "device_not_accepted");
    assert!(e["message"].as_str().unwrap().contains("a desktop or laptop computer, or a tablet"), "{e}");
    let (s, e) = call(&app, "POST", "/api/studies/desk/join", None, Some(json!({ "external_id": "P2" }))).await;
    assert_eq!(s, StatusCode::BAD_REQUEST, "{e}");
    assert!(e["message"].as_str().unwrap().starts_with("device:"), "{e}");
    let (s, e) = call(&app, "POST", "/api/studies/desk/join", None, Some(json!({ "device": "watch" }))).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{e}");
    assert!(e["message"].as_str().unwrap().contains("watch"), "{e}");
    let (s, e) = call(&app, "POST", "/api/studies/desk/join", None, Some(json!("not a join"))).await;
    assert_eq!((s, e["error"].as_str()), (StatusCode::UNPROCESSABLE_ENTITY, Some("invalid_body")), "{e}");
    let study = app.studies["desk"].id;
    assert!(store.participants(study).await.unwrap().is_empty(), "nothing stored for refused devices");

    // a tablet joins and takes participant number 0: no number went to the refused ones
    let bad_screen = json!({ "device": "tablet", "screen": { "width": 0, "height": 1180, "dpr": 2.0 } });
    let (s, e) = call(&app, "POST", "/api/studies/desk/join", None, Some(bad_screen)).await;
    assert!(s == StatusCode::BAD_REQUEST && e["message"].as_str().unwrap().starts_with("screen:"), "{s} {e}");
    // a side is a whole number of pixels, written as an integer or not (JSON Schema's `integer`)
    let half_pixel = json!({ "device": "tablet", "screen": { "width": 820.5, "height": 1180, "dpr": 2.0 } });
    let (s, e) = call(&app, "POST", "/api/studies/desk/join", None, Some(half_pixel)).await;
    assert!(
        s == StatusCode::UNPROCESSABLE_ENTITY && e["message"].as_str().unwrap().contains("whole number"),
        "{s} {e}"
    );
    let tablet =
        json!({ "external_id": "P3", "device": "tablet", "screen": { "width": 820.0, "height": 1180, "dpr": 2.0 } });
    let (s, v) = call(&app, "POST", "/api/studies/desk/join", None, Some(tablet)).await;
    assert_eq!(s, StatusCode::CREATED, "{v}");
    assert_eq!(v["participant"], 0);
    // the researcher sees the device and the screen with the participant, and in the export
    let researcher = new_token();
    store.add_researcher_token(&hash_token(&researcher), "test").await.unwrap();
    let (_, list) = call(&app, "GET", "/api/researcher/studies/desk/participants", Some(&researcher), None).await;
    let p = &list["participants"][0];
    assert_eq!((p["device"].as_str(), p["screen"].as_str()), (Some("tablet"), Some("820x1180@2")), "{list}");
    assert_eq!(p["step"], json!({ "kind": "consent" }), "the current step as plain data: {list}");
    let csv = get_text(&app, "/api/researcher/studies/desk/export/participants.csv", &researcher).await;
    // the device columns, then the quality flag and the recruiter's ids (none here; the
    // condition before them is quoted JSON with commas)
    assert!(
        csv.lines().next().unwrap().ends_with(
            ",device,screen,flagged,flag_reasons,study_id,session_id,pilot,outcome,outcome_ms,earlier_completed"
        ),
        "{csv}"
    );
    // the first to join: nobody had completed the study before them
    assert!(csv.lines().nth(1).unwrap().ends_with(",tablet,820x1180@2,false,,,,false,,,0"), "{csv}");
    // a study that accepts every device does not ask
    let (all, _all_dir) = state("devices-all").await;
    let (s, info) = call(&all, "GET", "/api/studies/demo", None, None).await;
    assert_eq!((s, info["devices"].clone()), (StatusCode::OK, json!(["desktop", "tablet", "phone"])));
    assert_eq!(call(&all, "POST", "/api/studies/demo/join", None, Some(json!({}))).await.0, StatusCode::CREATED);
}

#[tokio::test]
async fn an_external_id_alone_takes_over_no_one_and_the_resume_code_moves_a_participant_to_another_device() {
    let (app, _dir) = state("enrolment").await;
    let app = app.with_limits(limits::Limits { joins_per_minute: 100, ..limits::Limits::default() });
    let join = |body: Value| {
        let app = app.clone();
        async move { call(&app, "POST", "/api/studies/demo/join", None, Some(body)).await }
    };
    // keys as the page makes them: 43 characters of URL-safe base64
    let key = |n: char| std::iter::repeat_n(n, 43).collect::<String>();
    let (s, first) = join(json!({ "external_id": "PROLIFIC-AGAIN", "join_key": key('1') })).await;
    assert_eq!((s, &first["resumed"]), (StatusCode::CREATED, &json!(false)), "{first}");
    let old = first["token"].as_str().unwrap().to_string();
    let code = first["resume_code"].as_str().unwrap().to_string();
    assert!(code.len() == 11 && code.as_bytes()[5] == b'-', "XXXXX-XXXXX: {code}");
    do_step(&app, &old).await; // consent
    let (_, v) = call(&app, "GET", "/api/session/step", Some(&old), None).await;
    assert_eq!(v["step"]["resume_code"].as_str(), Some(code.as_str()), "every step shows it: {v}");
    let unchanged = |app: AppState, old: String| async move {
        let (s, v) = call(&app, "GET", "/api/session/step", Some(&old), None).await;
        assert_eq!((s, v["step"]["kind"].as_str()), (StatusCode::OK, Some("instructions")), "the session goes on: {v}");
        assert_eq!(app.store.participants(app.studies["demo"].id).await.unwrap().len(), 1, "no one else enrolled");
    };
    // someone who knows the id, from another browser: refused, and nothing changed
    let (s, e) = join(json!({ "external_id": "PROLIFIC-AGAIN", "join_key": key('2') })).await;
    assert_eq!((s, e["error"].as_str()), (StatusCode::CONFLICT, Some("resume_code_needed")), "{e}");
    assert!(e["message"].as_str().unwrap().contains("resume code"), "{e}");
    unchanged(app.clone(), old.clone()).await;
    let (s, e) = join(json!({ "external_id": "PROLIFIC-AGAIN", "resume_code": "AAAAA-AAAAA" })).await;
    assert_eq!((s, e["error"].as_str()), (StatusCode::CONFLICT, Some("wrong_resume_code")), "{e}");
    assert!(e["message"].as_str().unwrap().contains("after a few wrong codes"), "{e}");
    unchanged(app.clone(), old.clone()).await;
    // the participant on their new device, typing the code as people do: where they were
    let typed = code.to_lowercase().replace('-', " ");
    let (s, again) = join(json!({ "external_id": "PROLIFIC-AGAIN", "join_key": key('2'), "resume_code": typed })).await;
    assert_eq!(s, StatusCode::OK, "{again}");
    assert_eq!((again["resumed"].as_bool(), &again["participant"]), (Some(true), &first["participant"]));
    let new = again["token"].as_str().unwrap();
    let (s, v) = call(&app, "GET", "/api/session/step", Some(new), None).await;
    assert_eq!((s, v["step"]["kind"].as_str()), (StatusCode::OK, Some("instructions")), "{v}");
    let (s, _) = call(&app, "GET", "/api/session/step", Some(&old), None).await;
    assert_eq!(s, StatusCode::UNAUTHORIZED, "the old token stops working");
    // a join without an id, repeated with its key after a lost response: one participant
    let (s1, a) = join(json!({ "join_key": key('7') })).await;
    let (s2, b) = join(json!({ "join_key": key('7') })).await;
    assert_eq!((s1, s2), (StatusCode::CREATED, StatusCode::OK));
    assert_eq!(a["participant"], b["participant"]);
    // the same key with an id it did not come with names no one: a new participant
    let (s3, c) = join(json!({ "join_key": key('7'), "external_id": "PROLIFIC-OTHER" })).await;
    assert_eq!(s3, StatusCode::CREATED, "{c}");
    assert_ne!(c["participant"], a["participant"]);
    let people = app.store.participants(app.studies["demo"].id).await.unwrap();
    assert_eq!(people.len(), 3, "PROLIFIC-AGAIN, the keyed join, PROLIFIC-OTHER");
    // a code that is not one
    let (s, e) = join(json!({ "external_id": "P01", "resume_code": "a_b" })).await;
    assert_eq!((s, e["error"].as_str()), (StatusCode::BAD_REQUEST, Some("bad_request")), "{e}");
    // a key that is not one, and one too short to be unguessable
    for bad in [json!("a b"), json!("tab-7f3a"), json!(key('x')[..31])] {
        let (s, e) = join(json!({ "join_key": bad })).await;
        assert_eq!((s, e["error"].as_str()), (StatusCode::BAD_REQUEST, Some("bad_request")), "{e}");
        assert!(e["message"].as_str().unwrap().contains("32-100"), "{e}");
    }
}

#[tokio::test]
async fn wrong_resume_codes_lock_resuming_by_code_but_never_the_participants_own_browser() {
    let (app, _dir) = state("locked").await;
    let app = app.with_limits(limits::Limits { joins_per_minute: 100, ..limits::Limits::default() });
    let join = |body: Value| {
        let app = app.clone();
        async move { call(&app, "POST", "/api/studies/demo/join", None, Some(body)).await }
    };
    // five wrong codes lock resuming by code (the right one too); the session itself goes on.
    // Every refusal reads the same, locked or not, and as for an id that never took part.
    let (_, p01) = join(json!({ "external_id": "P01" })).await;
    let (s, stranger) = join(json!({ "external_id": "NEVER-JOINED", "resume_code": "WRONG" })).await;
    assert_eq!((s, stranger["error"].as_str()), (StatusCode::CONFLICT, Some("wrong_resume_code")), "{stranger}");
    let participants = || async { app.store.participants(app.studies["demo"].id).await.unwrap() };
    let before = participants().await;
    assert_eq!(before.len(), 1, "the stranger's code made no one");
    for code in ["WRONG", "WRONG", "WRONG", "WRONG", "WRONG", "WRONG", p01["resume_code"].as_str().unwrap()] {
        let (s, e) = join(json!({ "external_id": "P01", "resume_code": code })).await;
        assert_eq!((s, &e), (StatusCode::CONFLICT, &stranger), "{code}");
    }
    assert_eq!(participants().await, before, "nothing changed");
    let (s, _) = call(&app, "GET", "/api/session/step", p01["token"].as_str(), None).await;
    assert_eq!(s, StatusCode::OK);
    // the ninth and tenth wrong codes from this address are counted too; then every code from
    // it is refused before any lookup, whichever id it names (the right one as well)
    for id in ["A", "B"] {
        assert_eq!(join(json!({ "external_id": id, "resume_code": "WRONG" })).await.0, StatusCode::CONFLICT);
    }
    for id in ["P01", "NEVER-JOINED"] {
        let (s, e) = join(json!({ "external_id": id, "resume_code": p01["resume_code"] })).await;
        assert_eq!((s, e["error"].as_str()), (StatusCode::TOO_MANY_REQUESTS, Some("too_many_requests")), "{e}");
    }
    // a join without a code is not held to it
    assert_eq!(join(json!({ "external_id": "P02" })).await.0, StatusCode::CREATED);
}

#[tokio::test]
async fn only_json_joins_so_no_page_of_another_site_enrols_its_visitors() {
    let (app, _dir) = state("json-joins").await;
    // what a form or a script of another site can send without a preflight, and no type at all
    for (content_type, body) in [
        (Some("application/x-www-form-urlencoded"), "external_id=VISITOR"),
        (Some("text/plain"), r#"{"external_id":"VISITOR"}"#),
        (Some("multipart/form-data; boundary=x"), "--x--"),
        (None, ""),
    ] {
        let mut req = Request::post("/api/studies/demo/join");
        if let Some(t) = content_type {
            req = req.header("content-type", t);
        }
        let res = super::app(app.clone()).oneshot(req.body(Body::from(body)).unwrap()).await.unwrap();
        let status = res.status();
        let bytes = axum::body::to_bytes(res.into_body(), usize::MAX).await.unwrap();
        let e: Value = serde_json::from_slice(&bytes).unwrap();
        assert_eq!(
            (status, e["error"].as_str()),
            (StatusCode::UNSUPPORTED_MEDIA_TYPE, Some("unsupported_media_type")),
            "{content_type:?}: {e}"
        );
    }
    // JSON that is not a join's object: refused as the document says (`{}` is the empty join)
    for body in ["", "null", "[]"] {
        let req = Request::post("/api/studies/demo/join").header("content-type", "application/json");
        let res = super::app(app.clone()).oneshot(req.body(Body::from(body)).unwrap()).await.unwrap();
        assert_eq!(res.status(), StatusCode::UNPROCESSABLE_ENTITY, "{body:?}");
    }
    assert_eq!(app.store.participants(app.studies["demo"].id).await.unwrap().len(), 0, "nothing stored");
    // JSON, with its parameters, joins
    let req = Request::post("/api/studies/demo/join").header("content-type", "application/json; charset=utf-8");
    let res = super::app(app.clone()).oneshot(req.body(Body::from("{}")).unwrap()).await.unwrap();
    assert_eq!(res.status(), StatusCode::CREATED);
}

#[tokio::test]
async fn the_server_makes_every_request_id_and_a_clients_own_is_not_taken_for_one() {
    let (app, _dir) = state("request-ids").await;
    let id_of = |res: &axum::response::Response| res.headers()["x-request-id"].to_str().unwrap().to_string();
    let plain =
        super::app(app.clone()).oneshot(Request::get("/api/health").body(Body::empty()).unwrap()).await.unwrap();
    let forged = Request::get("/api/health").header("x-request-id", id_of(&plain)).body(Body::empty()).unwrap();
    let forged = super::app(app.clone()).oneshot(forged).await.unwrap();
    assert_eq!(forged.status(), StatusCode::OK);
    assert_ne!(id_of(&forged), id_of(&plain), "a client's id is not the request's");
    let made = id_of(&forged);
    let (prefix, n) = made.split_once('-').unwrap();
    assert!(prefix.len() == 8 && prefix.chars().all(|c| c.is_ascii_hexdigit()) && n.parse::<u64>().is_ok(), "{made}");
}

#[tokio::test]
async fn a_replaced_sessions_event_stream_ends_and_sends_no_more_steps() {
    let (app, _dir) = state("replaced-events").await;
    let (_, joined) =
        call(&app, "POST", "/api/studies/demo/join", None, Some(json!({ "external_id": "PROLIFIC-TAB" }))).await;
    let old = joined["token"].as_str().unwrap().to_string();
    let req = Request::get("/api/session/events").header("authorization", format!("Bearer {old}"));
    let res = super::app(app.clone()).oneshot(req.body(Body::empty()).unwrap()).await.unwrap();
    assert_eq!(res.status(), StatusCode::OK);
    let mut body = res.into_body().into_data_stream();
    use futures_util::StreamExt;
    let wait = std::time::Duration::from_secs(15);
    let first = tokio::time::timeout(wait, body.next()).await.expect("the first event").unwrap().unwrap();
    assert!(String::from_utf8_lossy(&first).contains("event: step"), "the current step first");
    // the participant goes on on another device: this stream says so, and ends
    let resume = json!({ "external_id": "PROLIFIC-TAB", "resume_code": joined["resume_code"] });
    let (s, _) = call(&app, "POST", "/api/studies/demo/join", None, Some(resume)).await;
    assert_eq!(s, StatusCode::OK);
    let mut rest = String::new();
    while let Some(chunk) = tokio::time::timeout(wait, body.next()).await.expect("an event or the end") {
        rest.push_str(&String::from_utf8_lossy(&chunk.unwrap()));
    }
    assert!(rest.contains("event: closing") && rest.contains("goes on elsewhere"), "{rest}");
    assert!(!rest.contains("event: step"), "no step after the session moved: {rest}");
}

#[tokio::test]
async fn an_answers_events_are_capped_in_bytes_and_a_refused_answer_stores_nothing() {
    let (app, _dir) = state("event-bytes").await;
    let token = join(&app, "demo").await;
    walk_to_query(&app, &token, "stove", 0).await;
    let (_, q) = call(&app, "GET", "/api/session/query", Some(&token), None).await;
    let round = q["round"].clone();
    // what the page does not log is refused, naming what is wrong
    let odd = json!([{ "kind": "camera", "how": "drag", "yaw": 1.0, "pitch": 2.0, "distance": 2.0, "note": "x" }]);
    let body = json!({ "round": round, "index": 0, "answer": "state1", "client_ms": 900, "events": odd });
    let (s, e) = call(&app, "POST", "/api/session/answer", Some(&token), Some(body)).await;
    assert_eq!((s, e["error"].as_str()), (StatusCode::UNPROCESSABLE_ENTITY, Some("invalid_body")), "{e}");
    assert!(e["message"].as_str().unwrap().contains("unknown field `note`"), "{e}");
    let odd = json!([{ "kind": "switch", "t_ms": 3 }]);
    let body = json!({ "round": round, "index": 0, "answer": "state1", "client_ms": 900, "events": odd });
    let (s, e) = call(&app, "POST", "/api/session/answer", Some(&token), Some(body)).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{e}");
    assert!(e["message"].as_str().unwrap().contains("unknown variant `switch`"), "{e}");
    // within the count (2,000) but 1,500 camera moves of a browser's full doubles: over 128 KiB
    let heavy: Vec<Value> = (0..1500)
        .map(|i| {
            let x = 1.0 / 3.0 + f64::from(i);
            json!({ "kind": "camera", "how": "drag", "yaw": x, "pitch": x / 7.0, "distance": x / 11.0, "t_ms": 100_000 + i })
        })
        .collect();
    let body = json!({ "round": round, "index": 0, "answer": "state1", "client_ms": 900, "events": heavy });
    let (s, e) = call(&app, "POST", "/api/session/answer", Some(&token), Some(body)).await;
    assert_eq!((s, e["error"].as_str()), (StatusCode::PAYLOAD_TOO_LARGE, Some("invalid_body")), "{e}");
    assert!(e["message"].as_str().unwrap().contains("at most 131072"), "{e}");
    let (_, v) = call(&app, "GET", "/api/session/step", Some(&token), None).await;
    assert_eq!(
        (v["step"]["kind"].as_str(), &v["step"]["index"]),
        (Some("query"), &json!(0)),
        "still the same query: {v}"
    );
    // what the page sends (a few hundred small events) is taken
    let light: Vec<Value> = (0..300)
        .map(|i| json!({ "kind": "camera", "how": "drag", "yaw": 12.5, "pitch": 30.25, "distance": 2.4, "t_ms": i }))
        .collect();
    let body = json!({ "round": round, "index": 0, "answer": "state1", "client_ms": 900, "events": light });
    let (s, v) = call(&app, "POST", "/api/session/answer", Some(&token), Some(body)).await;
    assert_eq!(s, StatusCode::OK, "{v}");
}

#[tokio::test]
async fn a_finished_participants_completion_code_is_never_shown_to_another_browser() {
    let (app, _dir) = state("finished").await;
    let (s, joined) =
        call(&app, "POST", "/api/studies/demo/join", None, Some(json!({ "external_id": "PROLIFIC-DONE" }))).await;
    assert_eq!(s, StatusCode::CREATED);
    let token = joined["token"].as_str().unwrap();
    let steps = walk(&app, token).await;
    assert_eq!(steps.last().map(String::as_str), Some("done"), "{steps:?}");
    let (_, v) = call(&app, "GET", "/api/session/step", Some(token), None).await;
    let completion = v["step"]["completion_code"].as_str().unwrap().to_string();
    assert!(v["step"].get("resume_code").is_none(), "no resume code once finished: {v}");
    // Without their code the id gets what every id that joined before gets; with it, that they
    // have finished; never the completion code.
    for (body, code) in [
        (json!({ "external_id": "PROLIFIC-DONE" }), "resume_code_needed"),
        (json!({ "external_id": "PROLIFIC-DONE", "resume_code": joined["resume_code"] }), "already_finished"),
    ] {
        let (s, e) = call(&app, "POST", "/api/studies/demo/join", None, Some(body)).await;
        assert_eq!((s, e["error"].as_str()), (StatusCode::CONFLICT, Some(code)), "{e}");
        assert!(!e.to_string().contains(&completion), "the completion code stays where it was shown: {e}");
    }
    let (s, v) = call(&app, "GET", "/api/session/step", Some(token), None).await;
    assert_eq!(
        (s, v["step"]["completion_code"].as_str()),
        (StatusCode::OK, Some(completion.as_str())),
        "their own browser still shows it"
    );
}

#[tokio::test]
async fn unknown_api_routes_wrong_methods_and_panics_answer_in_json() {
    let (app, _dir) = state("fallbacks").await;
    let (s, e) = call(&app, "GET", "/api/no-such-thing", None, None).await;
    assert_eq!((s, e["error"].as_str()), (StatusCode::NOT_FOUND, Some("not_found")), "{e}");
    let (s, e) = call(&app, "DELETE", "/api/session/step", None, None).await;
    assert_eq!((s, e["error"].as_str()), (StatusCode::METHOD_NOT_ALLOWED, Some("method_not_allowed")), "{e}");
    assert!(e["message"].as_str().unwrap().contains("DELETE"), "{e}");
    let (s, e) = call(&app, "GET", "/api/researcher/studies/demo/participants/x/answers", None, None).await;
    assert!(s.is_client_error() && e["error"].is_string(), "a bad path value: {s} {e}");
    // a handler that panics: a JSON 500, and the next request is served
    async fn boom() -> &'static str {
        panic!("boom")
    }
    let boom = Router::new().route("/api/boom", axum::routing::get(boom));
    let router = served(boom.merge(routes().0), app.clone());
    let get = |uri: &'static str| Request::get(uri).body(Body::empty()).unwrap();
    let res = router.clone().oneshot(get("/api/boom")).await.unwrap();
    assert_eq!(res.status(), StatusCode::INTERNAL_SERVER_ERROR);
    let body: Value = serde_json::from_slice(&axum::body::to_bytes(res.into_body(), 4096).await.unwrap()).unwrap();
    assert_eq!(body["error"], "internal");
    assert!(!body["message"].as_str().unwrap().contains("boom"), "internals stay in the log: {body}");
    let res = router.oneshot(get("/api/health")).await.unwrap();
    assert_eq!(res.status(), StatusCode::OK);
}

#[tokio::test]
async fn every_response_carries_the_security_and_cache_headers_and_text_is_compressed() {
    let (app, _dir) = state("headers").await;
    for (uri, cache) in [
        ("/api/health", "no-store"),
        ("/join/demo", "no-cache"),
        ("/web/app.js", "no-cache"),
        ("/api/nope", "no-store"),
    ] {
        let req = Request::get(uri).header("accept-encoding", "gzip").body(Body::empty()).unwrap();
        let res = super::app(app.clone()).oneshot(req).await.unwrap();
        let h = res.headers();
        let csp = h.get("content-security-policy").and_then(|v| v.to_str().ok()).unwrap_or_default();
        assert!(csp.contains("script-src 'self'") && csp.contains("frame-ancestors 'none'"), "{uri}: {csp}");
        assert_eq!(h.get("x-content-type-options").map(|v| v.as_bytes()), Some(&b"nosniff"[..]), "{uri}");
        assert_eq!(h.get("referrer-policy").map(|v| v.as_bytes()), Some(&b"no-referrer"[..]), "{uri}");
        assert_eq!(h.get("cache-control").and_then(|v| v.to_str().ok()), Some(cache), "{uri}");
        if uri == "/web/app.js" {
            assert_eq!(h.get("content-encoding").map(|v| v.as_bytes()), Some(&b"gzip"[..]), "scripts go gzipped");
        }
    }
    // a streamed export goes gzipped to its end (the compression layer polls a body once more
    // after it ended); the bundle, deflated already, is sent as it is
    let researcher = new_token();
    app.store.add_researcher_token(&hash_token(&researcher), "test").await.unwrap();
    join(&app, "demo").await;
    for (file, gzipped) in [("participants.csv", true), ("bundle.zip", false)] {
        let req = Request::get(format!("/api/researcher/studies/demo/export/{file}"))
            .header("accept-encoding", "gzip")
            .header("authorization", format!("Bearer {researcher}"))
            .body(Body::empty())
            .unwrap();
        let res = super::app(app.clone()).oneshot(req).await.unwrap();
        assert_eq!(res.status(), StatusCode::OK, "{file}");
        let encoding = res.headers().get("content-encoding").map(|v| v.as_bytes().to_vec());
        assert_eq!(encoding.is_some(), gzipped, "{file}: {encoding:?}");
        let mut body = res.into_body().into_data_stream();
        let mut bytes = 0;
        while let Some(chunk) = futures_util::StreamExt::next(&mut body).await {
            bytes += chunk.expect("the export runs to its end").len();
        }
        assert!(bytes > 0, "{file}");
        assert!(futures_util::StreamExt::next(&mut body).await.is_none(), "{file}: polled again after its end");
    }
}

#[tokio::test]
async fn a_scoped_token_reaches_its_study_only_and_expired_or_revoked_tokens_none() {
    use attune_store::NewResearcherToken;
    let (app, _dir) = state("tokens").await;
    let token = |label: &'static str| (new_token(), label);
    let (scoped, _) = token("scoped");
    let new = |hash: &str, study, expires_ms| {
        let (app, hash) = (app.clone(), hash.to_string());
        async move {
            let t = NewResearcherToken {
                token_hash: &hash,
                label: "t",
                study,
                expires_ms,
                role: attune_store::Role::Owner,
                external_ids: false,
            };
            app.store.create_researcher_token(&t, &attune_store::Actor::command_line("test")).await.unwrap()
        }
    };
    new(&hash_token(&scoped), Some("demo"), None).await;
    let (s, v) = call(&app, "GET", "/api/researcher/studies", Some(&scoped), None).await;
    assert_eq!(s, StatusCode::OK);
    let slugs: Vec<&str> = v["studies"].as_array().unwrap().iter().map(|x| x["slug"].as_str().unwrap()).collect();
    assert_eq!(slugs, vec!["demo"], "a scoped token lists its study only");
    let (s, _) = call(&app, "GET", "/api/researcher/studies/demo/participants", Some(&scoped), None).await;
    assert_eq!(s, StatusCode::OK);
    for uri in ["/api/researcher/studies/hri26/participants", "/api/researcher/studies/hri26/export/answers.csv"] {
        let (s, e) = call(&app, "GET", uri, Some(&scoped), None).await;
        assert_eq!((s, e["error"].as_str()), (StatusCode::FORBIDDEN, Some("forbidden")), "{uri}: {e}");
        assert!(e["message"].as_str().unwrap().contains("`demo` only"), "{e}");
    }
    let (expired, _) = token("expired");
    new(&hash_token(&expired), None, Some(attune_store::now_ms() - 1)).await;
    let (s, e) = call(&app, "GET", "/api/researcher/studies", Some(&expired), None).await;
    assert_eq!(s, StatusCode::UNAUTHORIZED);
    assert!(e["message"].as_str().unwrap().contains("expired"), "{e}");
    let (revoked, _) = token("revoked");
    let t = new(&hash_token(&revoked), None, None).await;
    assert_eq!(call(&app, "GET", "/api/researcher/studies", Some(&revoked), None).await.0, StatusCode::OK);
    app.store.revoke_researcher_token(t.id, &attune_store::Actor::command_line("test")).await.unwrap();
    let (s, e) = call(&app, "GET", "/api/researcher/studies", Some(&revoked), None).await;
    assert_eq!(s, StatusCode::UNAUTHORIZED);
    assert!(e["message"].as_str().unwrap().contains("revoked"), "{e}");
}

/// A GET's status and body bytes.
async fn get_bytes(app: &AppState, uri: &str, token: &str) -> (StatusCode, Vec<u8>) {
    let req = Request::builder().uri(uri).header("authorization", format!("Bearer {token}")).body(Body::empty());
    let res = super::app(app.clone()).oneshot(req.unwrap()).await.unwrap();
    let status = res.status();
    (status, axum::body::to_bytes(res.into_body(), usize::MAX).await.unwrap().to_vec())
}

/// The files of a zip archive, by name.
fn unzip(bytes: &[u8]) -> std::collections::BTreeMap<String, String> {
    let mut zip = zip::ZipArchive::new(std::io::Cursor::new(bytes)).unwrap();
    (0..zip.len())
        .map(|i| {
            let mut f = zip.by_index(i).unwrap();
            let mut text = String::new();
            std::io::Read::read_to_string(&mut f, &mut text).unwrap();
            (f.name().unwrap().to_string(), text)
        })
        .collect()
}

/// Prolific's STUDY_ID and SESSION_ID come with the join and leave in the participants export
/// (the session id, like the participant's, as its pseudonym for an analyst); a malformed one is
/// refused by name and enrols no one.
#[tokio::test]
async fn the_recruiters_study_and_session_ids_are_kept_with_the_participant_and_exported() {
    use attune_store::{Actor, NewResearcherToken, Role};
    let (app, _dir) = state("recruiter").await;
    let make = |role: Role| {
        let app = app.clone();
        async move {
            let token = new_token();
            let hash = hash_token(&token);
            let new = NewResearcherToken {
                token_hash: &hash,
                label: "t",
                study: None,
                expires_ms: None,
                role,
                external_ids: false,
            };
            app.store.create_researcher_token(&new, &Actor::command_line("pi")).await.unwrap();
            token
        }
    };
    let (owner, analyst) = (make(Role::Owner).await, make(Role::Analyst).await);
    let bad = json!({ "external_id": "PROLIFIC-R1", "study_id": "S1", "session_id": "bad\u{7}id" });
    let (s, e) = call(&app, "POST", "/api/studies/demo/join", None, Some(bad)).await;
    assert_eq!(s, StatusCode::BAD_REQUEST, "{e}");
    assert!(e["message"].as_str().unwrap().starts_with("session_id:"), "{e}");
    assert!(app.store.participants(app.studies["demo"].id).await.unwrap().is_empty(), "no one enrolled");
    let good = json!({ "external_id": "PROLIFIC-R1", "study_id": "65ab12STUDY", "session_id": "77cdSESSION" });
    let (s, e) = call(&app, "POST", "/api/studies/demo/join", None, Some(good)).await;
    assert_eq!(s, StatusCode::CREATED, "{e}");
    let row = |text: String| serde_json::from_str::<Value>(text.lines().next().unwrap()).unwrap();
    let mine = row(get_text(&app, "/api/researcher/studies/demo/export/participants.jsonl", &owner).await);
    assert_eq!((mine["study_id"].as_str(), mine["session_id"].as_str()), (Some("65ab12STUDY"), Some("77cdSESSION")));
    let theirs = row(get_text(&app, "/api/researcher/studies/demo/export/participants.jsonl", &analyst).await);
    assert_eq!(theirs["study_id"], "65ab12STUDY", "the study's id is no one's");
    let session = theirs["session_id"].as_str().unwrap().to_string();
    assert!(session.starts_with("ps-") && session.len() == 19, "an analyst sees the session's pseudonym: {session}");
}

#[tokio::test]
async fn roles_bound_what_a_token_may_do_and_every_export_is_on_the_audit_log() {
    use attune_store::{Actor, NewResearcherToken, Role};
    let (app, _dir) = state("roles").await;
    let make = |label: &'static str, role: Role, external_ids: bool| {
        let app = app.clone();
        async move {
            let token = new_token();
            let hash = hash_token(&token);
            let new =
                NewResearcherToken { token_hash: &hash, label, study: None, expires_ms: None, role, external_ids };
            app.store.create_researcher_token(&new, &Actor::command_line("pi")).await.unwrap();
            token
        }
    };
    let owner = make("pi", Role::Owner, false).await;
    let analyst = make("statistician", Role::Analyst, false).await;
    let payer = make("payments", Role::Analyst, true).await;
    let viewer = make("assistant", Role::Viewer, false).await;
    let (s, first) =
        call(&app, "POST", "/api/studies/demo/join", None, Some(json!({ "external_id": "PROLIFIC-A1" }))).await;
    assert_eq!(s, StatusCode::CREATED);
    join(&app, "demo").await;
    let audit = |app: AppState| {
        let owner = owner.clone();
        async move {
            let (s, v) = call(&app, "GET", "/api/researcher/studies/demo/audit", Some(&owner), None).await;
            assert_eq!(s, StatusCode::OK, "{v}");
            v["entries"].as_array().unwrap().clone()
        }
    };
    let before = audit(app.clone()).await;

    // The viewer watches progress without ids, and reads nothing participants gave.
    let (s, v) = call(&app, "GET", "/api/researcher/studies", Some(&viewer), None).await;
    assert_eq!(
        (s, v["token"]["role"].as_str(), v["token"]["external_ids"].as_str()),
        (StatusCode::OK, Some("viewer"), Some("hidden"))
    );
    let (s, v) = call(&app, "GET", "/api/researcher/studies/demo/participants", Some(&viewer), None).await;
    assert_eq!(s, StatusCode::OK);
    assert!(v["participants"].as_array().unwrap().iter().all(|p| p["external_id"].is_null()), "{v}");
    for uri in ["jobs", "balance"] {
        let (s, v) = call(&app, "GET", &format!("/api/researcher/studies/demo/{uri}"), Some(&viewer), None).await;
        assert_eq!(s, StatusCode::OK, "{uri}: {v}");
    }
    for uri in [
        "participants/0/answers",
        "participants/0/models",
        "response-times",
        "analysis",
        "plots/likert.svg",
        "export/answers.csv",
        "export/bundle.zip",
    ] {
        let (s, e) = call(&app, "GET", &format!("/api/researcher/studies/demo/{uri}"), Some(&viewer), None).await;
        assert_eq!((s, e["error"].as_str()), (StatusCode::FORBIDDEN, Some("insufficient_role")), "{uri}: {e}");
        assert!(e["message"].as_str().unwrap().contains("`viewer`"), "{e}");
    }
    // Owners only: the audit log and resume codes, for the viewer and the analyst alike.
    for token in [&viewer, &analyst] {
        let (s, e) = call(&app, "GET", "/api/researcher/studies/demo/audit", Some(token), None).await;
        assert_eq!((s, e["error"].as_str()), (StatusCode::FORBIDDEN, Some("insufficient_role")), "{e}");
        assert!(e["message"].as_str().unwrap().contains("`owner` token"), "{e}");
        let uri = "/api/researcher/studies/demo/participants/0/resume-code";
        let (s, e) = call(&app, "POST", uri, Some(token), None).await;
        assert_eq!((s, e["error"].as_str()), (StatusCode::FORBIDDEN, Some("insufficient_role")), "{e}");
    }
    let (s, e) = call(&app, "GET", "/api/researcher/studies/demo/export/audit.csv", Some(&analyst), None).await;
    assert_eq!((s, e["error"].as_str()), (StatusCode::FORBIDDEN, Some("insufficient_role")), "{e}");
    assert_eq!(audit(app.clone()).await, before, "a refused request leaves no line and changes nothing");

    // The analyst reads and exports with pseudonyms, the same in every table and every export.
    let (_, v) = call(&app, "GET", "/api/researcher/studies/demo/participants", Some(&analyst), None).await;
    let pseudonym = v["participants"][0]["external_id"].as_str().unwrap().to_string();
    assert!(pseudonym.starts_with("ps-") && pseudonym.len() == 19, "{pseudonym}");
    let (_, v) = call(&app, "GET", "/api/researcher/studies/demo/participants/0/answers", Some(&analyst), None).await;
    assert_eq!(v["external_id"], pseudonym.as_str());
    let people = get_text(&app, "/api/researcher/studies/demo/export/participants.csv", &analyst).await;
    assert!(people.contains(&pseudonym) && !people.contains("PROLIFIC-"), "{people}");
    let (s, zip) = get_bytes(&app, "/api/researcher/studies/demo/export/bundle.zip", &analyst).await;
    assert_eq!(s, StatusCode::OK);
    let files = unzip(&zip);
    assert!(!files.contains_key("audit.csv"), "an analyst's bundle holds no audit log");
    assert!(files["participants.csv"].contains(&pseudonym), "the same pseudonym in a re-export");
    assert!(files.values().all(|f| !f.contains("PROLIFIC-")), "no external id anywhere in the bundle");
    // An analyst the owner allowed sees the ids (to pay or reject); the owner does.
    for token in [&payer, &owner] {
        let (_, v) = call(&app, "GET", "/api/researcher/studies/demo/participants", Some(token), None).await;
        assert_eq!(v["participants"][0]["external_id"], "PROLIFIC-A1");
    }

    // Every export is on the log with who, what and from where; the owner's bundle holds it.
    let (s, zip) = get_bytes(&app, "/api/researcher/studies/demo/export/bundle.zip", &owner).await;
    assert_eq!(s, StatusCode::OK);
    let files = unzip(&zip);
    let log = audit(app.clone()).await;
    let exports: Vec<(&str, &str)> = log
        .iter()
        .filter(|e| e["action"] == "export")
        .map(|e| (e["who"].as_str().unwrap(), e["detail"].as_str().unwrap()))
        .collect();
    assert_eq!(
        exports,
        vec![
            ("statistician", "participants.csv (pseudonymised external ids)"),
            ("statistician", "bundle.zip (pseudonymised external ids)"),
            ("pi", "bundle.zip (real external ids)"),
        ]
    );
    let last = log.last().unwrap();
    assert!(
        last["token_id"].as_i64().is_some() && last["address"].as_str().is_some() && last["at_ms"].as_i64().is_some(),
        "{last}"
    );
    let audit_csv = &files["audit.csv"];
    assert!(audit_csv.starts_with("id,at_ms,token_id,who,action,detail,address\n"), "{audit_csv}");
    assert!(audit_csv.contains("statistician,export,bundle.zip (pseudonymised external ids)"), "{audit_csv}");
    assert!(audit_csv.contains("token_created"), "the tokens' making is on it: {audit_csv}");

    // An owner helps a participant who lost their resume code: the old code stops, the new works.
    let uri = "/api/researcher/studies/demo/participants/0/resume-code";
    let (s, v) = call(&app, "POST", uri, Some(&owner), None).await;
    assert_eq!(s, StatusCode::OK, "{v}");
    let code = v["resume_code"].as_str().unwrap().to_string();
    assert_ne!(Some(code.as_str()), first["resume_code"].as_str());
    let rejoin = |code: Value| {
        let app = app.clone();
        async move {
            let body = json!({ "external_id": "PROLIFIC-A1", "resume_code": code });
            call(&app, "POST", "/api/studies/demo/join", None, Some(body)).await
        }
    };
    let (s, e) = rejoin(first["resume_code"].clone()).await;
    assert_eq!((s, e["error"].as_str()), (StatusCode::CONFLICT, Some("wrong_resume_code")), "{e}");
    let (s, v) = rejoin(json!(code)).await;
    assert_eq!((s, v["resumed"].as_bool()), (StatusCode::OK, Some(true)), "{v}");
    let last = audit(app.clone()).await.pop().unwrap();
    assert_eq!((last["action"].as_str(), last["who"].as_str()), (Some("resume_code_reset"), Some("pi")));
    let (s, e) =
        call(&app, "POST", "/api/researcher/studies/demo/participants/9/resume-code", Some(&owner), None).await;
    assert_eq!((s, e["error"].as_str()), (StatusCode::NOT_FOUND, Some("not_found")), "{e}");
    // a participant who finished has nothing to resume: refused, and nothing is written
    let done = app.store.participant_by_number(app.studies["demo"].id, 0).await.unwrap().unwrap();
    app.store.end_participant(done.id, attune_study::outcome::Outcome::Completed, None).await.unwrap();
    let lines = audit(app.clone()).await.len();
    let (s, e) = call(&app, "POST", uri, Some(&owner), None).await;
    assert_eq!((s, e["error"].as_str()), (StatusCode::CONFLICT, Some("conflict")), "{e}");
    assert_eq!(audit(app.clone()).await.len(), lines, "a refused reset is not on the audit log");
    let after = app.store.participant_by_number(app.studies["demo"].id, 0).await.unwrap().unwrap();
    assert_eq!(after.resume_code, done.resume_code, "the code stands");
}

#[tokio::test]
async fn a_full_or_closed_study_enrols_no_one_new_but_its_participants_come_back() {
    let scratch = tempfile::tempdir().expect("a scratch folder");
    let store = Store::open(&format!("sqlite://{}", scratch.path().join("attune.db").display())).await.unwrap();
    let demo =
        std::fs::read_to_string(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../studies/demo.toml"))
            .unwrap();
    let variant = |slug: &str, line: &str| {
        let text = demo.replacen("slug = \"demo\"", &format!("slug = \"{slug}\"\n{line}"), 1);
        Protocol::parse(&format!("{slug}.toml"), &text).unwrap()
    };
    let app = AppState::serving(
        serving(store, &[prepared(variant("pair", "max_participants = 2")), prepared(variant("shut", "open = false"))])
            .await,
    );
    let join = |slug: &'static str, id: &'static str| {
        let app = app.clone();
        async move {
            call(&app, "POST", &format!("/api/studies/{slug}/join"), None, Some(json!({ "external_id": id }))).await
        }
    };
    let info = |slug: &'static str| {
        let app = app.clone();
        async move { call(&app, "GET", &format!("/api/studies/{slug}"), None, None).await.1["enrolment"].clone() }
    };
    let consent = |token: Value| {
        let app = app.clone();
        async move {
            let token = token.as_str().unwrap().to_string();
            call(&app, "POST", "/api/session/steps", Some(&token), Some(json!({ "kind": "consent" }))).await
        }
    };
    assert_eq!(info("pair").await, "open");
    let (s, a) = join("pair", "A").await;
    assert_eq!(s, StatusCode::CREATED);
    let (s, b) = join("pair", "B").await;
    assert_eq!(s, StatusCode::CREATED);
    let (s, late) = join("pair", "L").await;
    assert_eq!(s, StatusCode::CREATED, "joins take no place: {late}");
    assert_eq!(info("pair").await, "open", "three joined, none started");
    assert_eq!(consent(a["token"].clone()).await.0, StatusCode::OK);
    assert_eq!(consent(b["token"].clone()).await.0, StatusCode::OK);
    assert_eq!(info("pair").await, "full");
    // one who joined while places were free, and consents after they went: refused, not started
    let (s, e) = consent(late["token"].clone()).await;
    assert_eq!((s, e["error"].as_str()), (StatusCode::FORBIDDEN, Some("study_full")), "{e}");
    let late_row = app.store.participant_by_number(app.studies["pair"].id, late["participant"].as_i64().unwrap());
    let late_row = late_row.await.unwrap().unwrap();
    assert_eq!((late_row.started_ms, app.store.completed_steps(late_row.id).await.unwrap().len()), (None, 0));
    // a full study answers every join that does not resume the same, whether the id took part
    let (s, never) = join("pair", "C").await;
    assert_eq!((s, never["error"].as_str()), (StatusCode::FORBIDDEN, Some("study_full")), "{never}");
    let (s, took_part) = join("pair", "A").await;
    assert_eq!((s, &took_part), (StatusCode::FORBIDDEN, &never), "an id that took part is told nothing more");
    assert!(never["message"].as_str().unwrap().contains("resume code"), "the way back for those who did: {never}");
    let with_code = |id: &'static str, code: Value| {
        let app = app.clone();
        async move {
            let body = json!({ "external_id": id, "resume_code": code });
            call(&app, "POST", "/api/studies/pair/join", None, Some(body)).await
        }
    };
    let (s, unknown) = with_code("C", json!("HJKMN-PQRST")).await;
    assert_eq!((s, unknown["error"].as_str()), (StatusCode::CONFLICT, Some("wrong_resume_code")), "{unknown}");
    let (s, wrong) = with_code("A", json!("HJKMN-PQRST")).await;
    assert_eq!((s, &wrong), (StatusCode::CONFLICT, &unknown), "a wrong code of a real id reads the same");
    let (s, back) = with_code("A", a["resume_code"].clone()).await;
    assert_eq!(
        (s, back["resumed"].as_bool()),
        (StatusCode::OK, Some(true)),
        "an enrolled participant comes back: {back}"
    );
    assert_eq!(info("shut").await, "closed");
    let (s, e) = join("shut", "D").await;
    assert_eq!((s, e["error"].as_str()), (StatusCode::FORBIDDEN, Some("study_closed")), "{e}");
    assert_eq!(app.store.participants(app.studies["shut"].id).await.unwrap().len(), 0, "nothing stored");
}

#[tokio::test]
async fn joins_beyond_the_limit_get_429_with_retry_after_and_a_stalled_body_408() {
    let (app, _dir) = state("limits").await;
    let app = app.with_limits(limits::Limits {
        joins_per_minute: 2,
        request_timeout: std::time::Duration::from_millis(300),
        ..limits::Limits::default()
    });
    for _ in 0..2 {
        let (s, v) = call(&app, "POST", "/api/studies/demo/join", None, Some(json!({}))).await;
        assert_eq!(s, StatusCode::CREATED, "{v}");
    }
    let req = Request::post("/api/studies/demo/join").body(Body::empty()).unwrap();
    let res = super::app(app.clone()).oneshot(req).await.unwrap();
    assert_eq!(res.status(), StatusCode::TOO_MANY_REQUESTS);
    let wait: u64 = res.headers()["retry-after"].to_str().unwrap().parse().unwrap();
    assert!((1..=60).contains(&wait), "{wait}");
    let body: Value = serde_json::from_slice(&axum::body::to_bytes(res.into_body(), 10_000).await.unwrap()).unwrap();
    assert_eq!(body["error"], "too_many_requests", "{body}");
    assert_eq!(
        app.store.participants(app.studies["demo"].id).await.unwrap().len(),
        2,
        "the refused join stored nothing"
    );
    // a body that never finishes arriving: 408 in JSON once the request's time is up
    let stalled = Body::from_stream(futures_util::stream::pending::<Result<axum::body::Bytes, std::io::Error>>());
    let req = Request::post("/api/studies/demo/join").header("content-type", "application/json").body(stalled).unwrap();
    let app = app.with_limits(limits::Limits {
        request_timeout: std::time::Duration::from_millis(300),
        ..limits::Limits::default()
    });
    let res = super::app(app).oneshot(req).await.unwrap();
    assert_eq!(res.status(), StatusCode::REQUEST_TIMEOUT);
    let body: Value = serde_json::from_slice(&axum::body::to_bytes(res.into_body(), 10_000).await.unwrap()).unwrap();
    assert_eq!(body["error"], "timed_out", "{body}");
}

#[tokio::test]
async fn a_session_may_keep_only_so_many_event_streams_open() {
    let (app, _dir) = state("streams").await;
    let app = app.with_limits(limits::Limits { streams_per_token: 2, ..limits::Limits::default() });
    let token = join(&app, "demo").await;
    let open = || {
        let req = Request::get("/api/session/events").header("authorization", format!("Bearer {token}"));
        super::app(app.clone()).oneshot(req.body(Body::empty()).unwrap())
    };
    let first = open().await.unwrap();
    let second = open().await.unwrap();
    assert_eq!((first.status(), second.status()), (StatusCode::OK, StatusCode::OK));
    let third = open().await.unwrap();
    assert_eq!(third.status(), StatusCode::TOO_MANY_REQUESTS);
    let body: Value = serde_json::from_slice(&axum::body::to_bytes(third.into_body(), 10_000).await.unwrap()).unwrap();
    assert!(body["message"].as_str().unwrap().contains("event streams"), "{body}");
    // a stream that ends (the tab closed) frees its slot
    drop(first);
    let fourth = open().await.unwrap();
    assert_eq!(fourth.status(), StatusCode::OK);
    assert_eq!(app.streams.open(limits::StreamKind::Events), 2);
    drop((second, fourth));
    assert_eq!(app.streams.open(limits::StreamKind::Events), 0);
}

/// A study's analysis as JSON, its participants' steps gathered in number order or reversed.
async fn analysis_in_order(app: &AppState, study: &StudyRuntime, reverse: bool) -> String {
    let mut steps = Vec::new();
    let mut spans = Vec::new();
    for p in app.store.participants(study.id).await.unwrap() {
        let done = app.store.completed_steps(p.id).await.unwrap();
        steps.push((p.number, done.into_iter().collect()));
        let answers = app.store.answers(p.id).await.unwrap();
        spans.extend(attune_study::results::RoundSpan::of_answers(
            p.number,
            answers.iter().map(|a| (a.round.as_str(), a.server_ms, a.answered_ms)),
        ));
    }
    if reverse {
        steps.reverse();
        spans.reverse();
    }
    serde_json::to_string(&attune_study::results::analyze(&study.protocol, steps.len(), &steps, &spans)).unwrap()
}

#[tokio::test]
async fn the_analysis_runs_the_papers_two_way_anova_on_the_composite_score_of_the_experimental_rounds() {
    let (app, _dir) = state("two-way").await;
    let researcher = new_token();
    app.store.add_researcher_token(&hash_token(&researcher), "test").await.unwrap();
    let models = ["base", "trained_25", "trained_50", "trained_100"];
    // four participants' Likert pages of both test rounds, written as the server stores them
    let mut y = Vec::new();
    for p in 0..4i64 {
        let token = join(&app, "hri26").await;
        let id = app.store.participant_by_token(&hash_token(&token)).await.unwrap().unwrap().id;
        let mut cells = Vec::new();
        for (f, round) in ["human", "stove"].iter().enumerate() {
            let mut row = Vec::new();
            for (m, model) in models.iter().enumerate() {
                let v =
                    |k: i64| 1 + (p + k + 2 * m as i64 + f as i64 * (m as i64 % 2) + (p * m as i64) % 3).clamp(0, 6);
                let values = [v(0), 8 - v(1), v(2), v(1)];
                let payload = StepPayload::Rating { model: model.parse().unwrap(), values: values.to_vec() };
                let key =
                    StepKey::Likert { round: attune_study::protocol::RoundId::parse(round).unwrap(), position: m };
                app.store.complete_step(id, &key, &payload).await.unwrap();
                row.push(attune_study::analysis::likert_composite(&values).unwrap());
            }
            cells.push(row);
        }
        y.push(cells);
    }
    let (s, v) = call(&app, "GET", "/api/researcher/studies/hri26/analysis", Some(&researcher), None).await;
    assert_eq!(s, StatusCode::OK, "{v}");
    let effects = v["two_way_anova"]["effects"].as_array().unwrap_or_else(|| panic!("{v}"));
    let names: Vec<&str> = effects.iter().map(|e| e["effect"].as_str().unwrap()).collect();
    assert_eq!(names, ["feature", "query_count", "feature:query_count"]);
    let df: Vec<(f64, f64)> =
        effects.iter().map(|e| (e["df1"].as_f64().unwrap(), e["df2"].as_f64().unwrap())).collect();
    assert_eq!(df, [(1.0, 3.0), (3.0, 9.0), (3.0, 9.0)], "4 participants, 2 features, 4 query counts");
    let want = attune_study::analysis::two_way_rm_anova(&y, ["feature", "query_count", "feature:query_count"]).unwrap();
    for (e, w) in effects.iter().zip(&want.effects) {
        for (key, value) in [("f", w.f), ("p", w.p), ("p_gg", w.p_gg), ("partial_eta_squared", w.partial_eta_squared)] {
            assert!((e[key].as_f64().unwrap() - value).abs() < 1e-12, "{key} of {}: {e}", w.effect);
        }
    }
    let posthoc = v["posthoc"].as_array().unwrap();
    assert_eq!(posthoc.len(), 6, "every two of four query counts");
    assert!(posthoc.iter().all(|p| p["p_bonferroni"].as_f64().unwrap() >= p["p"].as_f64().unwrap()), "{v}");
    let human = v["rounds"].as_array().unwrap().iter().find(|r| r["round"] == "human").unwrap();
    assert_eq!(human["composite"]["trained_100"]["n"], 4, "{human}");
    // the same steps in another order give the same analysis to the last digit (sums over a
    // hash map's order once made the SDs differ in their last bits from run to run)
    let study = app.studies.get("hri26").unwrap().clone();
    let once = analysis_in_order(&app, &study, false).await;
    assert_eq!(once, analysis_in_order(&app, &study, true).await);
    for _ in 0..8 {
        assert_eq!(once, analysis_in_order(&app, &study, false).await, "every hash map's own order");
    }
    // the familiarization round shows one model fewer: not an experimental round
    let demo = call(&app, "GET", "/api/researcher/studies/demo/analysis", Some(&researcher), None).await.1;
    assert!(demo["two_way_anova"].is_null() && demo["posthoc"].as_array().unwrap().is_empty(), "{demo}");
}

/// Walks a participant of `slug` until the current step is query `index` of round `round`.
pub(crate) async fn walk_to_query(app: &AppState, token: &str, round: &str, index: u64) {
    for _ in 0..1000 {
        let now = current(app, token).await;
        let step = &now["step"];
        if step["kind"] == "query" && step["round"]["id"] == round && step["index"] == index {
            return;
        }
        act(app, token, &now).await;
    }
    panic!("never reached query {index} of {round}");
}

#[tokio::test]
async fn an_active_round_chooses_in_the_background_and_an_answer_never_waits_for_it() {
    let (app, _dir) = state("active").await;
    // A query is served with what is stored, at once: whether that is the choice or a stand-in is
    // the test's to say (by letting the choice settle, or holding every slot), not a timer's.
    let choosing = active::Choosing::new(2).with_fallback_after(std::time::Duration::ZERO);
    let app = AppState { service: attune_service::StudyService { choosing, ..app.service.clone() }, ..app };
    let token = join(&app, "hri26-active").await;
    // The human or the stove round comes second; find which and walk past its warm-up.
    walk_to_query(&app, &token, "familiarization", 49).await;
    do_step(&app, &token).await;
    let mut round = String::new();
    for _ in 0..100 {
        let now = current(&app, &token).await;
        if now["step"]["kind"] == "query" {
            round = now["step"]["round"]["id"].as_str().unwrap().to_string();
            break;
        }
        act(&app, &token, &now).await;
    }
    walk_to_query(&app, &token, &round, 11).await;
    let session = app.session_of_token(&token).await.unwrap();
    let k = session.study.protocol.rounds.iter().position(|r| r.id == round).unwrap();
    // Query 11's choice began when query 10 was served; it is let finish before 11 is served, so
    // that what is stored is the choice and not a stand-in for one still being made.
    app.choosing.settled(session.participant.id, k, 11).await;
    walk_to_query(&app, &token, &round, 12).await;
    let choices = app.store.choices(session.participant.id).await.unwrap();
    // queries 10 and 11 were chosen (10 from 9 answers, 11 from 10), none during the warm-up
    let mine: Vec<&attune_store::QueryChoice> = choices.iter().filter(|c| c.round == round).collect();
    assert!(mine.iter().all(|c| c.query >= 10), "{mine:?}");
    let eleven = mine.iter().find(|c| c.query == 11).expect("query 11 was chosen");
    assert!(
        !eleven.fallback && eleven.strategy == attune_learn::selection::Strategy::Information && eleven.score.is_some(),
        "{eleven:?}"
    );
    // Freeze the background choices: the one for query 13 starts when 12 is served and waits.
    let frozen = app.choosing.hold_every_slot().await;
    let (status, q) = call(&app, "GET", "/api/session/query", Some(&token), None).await;
    assert_eq!((status, q["index"].as_u64()), (StatusCode::OK, Some(12)));
    let (status, ack) = call(
        &app,
        "POST",
        "/api/session/answer",
        Some(&token),
        Some(json!({ "round": round, "index": 12, "answer": "state1", "client_ms": 1500 })),
    )
    .await;
    assert_eq!(status, StatusCode::OK, "the answer is acknowledged while the next choice waits: {ack}");
    // Serving query 13 finds its choice held up: a uniform draw stands in.
    let (status, q13) = call(&app, "GET", "/api/session/query", Some(&token), None).await;
    assert_eq!((status, q13["index"].as_u64()), (StatusCode::OK, Some(13)));
    let stored = |choices: Vec<attune_store::QueryChoice>| {
        choices.into_iter().find(|c| c.round == round && c.query == 13).expect("query 13's pair is stored")
    };
    let fallback = stored(app.store.choices(session.participant.id).await.unwrap());
    assert!(
        fallback.fallback
            && fallback.strategy == attune_learn::selection::Strategy::Uniform
            && fallback.score.is_none(),
        "{fallback:?}"
    );
    let shown = session.study.pair_at(k, 13, &app.store.choices(session.participant.id).await.unwrap()).unwrap();
    let served: Vec<f32> = q13["states"][0].as_array().unwrap().iter().map(|v| v.as_f64().unwrap() as f32).collect();
    assert_eq!(served, shown.0.state.to_array().to_vec(), "the stored pair is the pair shown");
    // Let the frozen choice finish and store what it chose: the pair shown stays the pair stored.
    drop(frozen);
    app.choosing.settled(session.participant.id, k, 13).await;
    let (status, _) = call(
        &app,
        "POST",
        "/api/session/answer",
        Some(&token),
        Some(json!({ "round": round, "index": 13, "answer": "equal", "client_ms": 1500 })),
    )
    .await;
    assert_eq!(status, StatusCode::OK);
    let (_, q14) = call(&app, "GET", "/api/session/query", Some(&token), None).await;
    assert_eq!(q14["index"], 14);
    assert_eq!(stored(app.store.choices(session.participant.id).await.unwrap()), fallback);
    // A choice is a function of the answers: made again from the same answers, the same pair.
    let answers = app.store.answers(session.participant.id).await.unwrap();
    let choices = app.store.choices(session.participant.id).await.unwrap();
    let a = active::choose_for(&session.study, k, session.participant.id, 15, &answers, &choices, false).unwrap();
    let b = active::choose_for(&session.study, k, session.participant.id, 15, &answers, &choices, false).unwrap();
    assert_eq!((a.states, a.score, &a.strategy), (b.states, b.score, &b.strategy));
    assert_eq!(a.strategy, attune_learn::selection::Strategy::Information);
}
