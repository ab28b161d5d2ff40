//! Route tests of the checks a recruiter lets a study judge participants by: the comprehension
//! quiz after the instructions and the attention checks among a round's queries.

use super::*;
use crate::tests::{act, call, current, do_step, get_text};
use crate::tests_outcomes::{join_as, owner, step};
use attune_service::trainer;
use attune_store::Store;
use attune_study::outcome::Outcome;
use attune_study::protocol::Protocol;
use axum::http::StatusCode;
use serde_json::{Value, json};

/// The demo study as `checked`: a two-question quiz, checks after the round's 3rd and 6th
/// answers (asking for `equal`, then `state1`), the study ended after two failed checks.
const QUIZ: &str = r#"
[comprehension]
tries = 2
[[comprehension.questions]]
question = "What do you answer when both states respect the feature equally well?"
options = ["State 1", "States are equal", "State 2"]
answer = "States are equal"
[[comprehension.questions]]
question = "Is there a right answer to a query?"
options = ["Yes", "No: I answer by my own preference"]
answer = "No: I answer by my own preference"

[attention]
end_after_failures = 2

[completion.codes]
completed = "generated"
screened_out = "CSCREEN"
failed_checks = "CFAILED"
"#;

async fn checked_state() -> (AppState, tempfile::TempDir) {
    let dir = tempfile::Builder::new().prefix("attune-checks-").tempdir().expect("a scratch folder");
    let store = Store::open(&format!("sqlite://{}", dir.path().join("attune.db").display())).await.unwrap();
    let demo =
        std::fs::read_to_string(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../studies/demo.toml"))
            .unwrap();
    let text = demo.replacen("slug = \"demo\"", "slug = \"checked\"", 1).replacen(
        "queries = 10",
        "queries = 10\nattention_checks = [{ after = 3, answer = \"equal\" }, { after = 6, answer = \"state1\" }]",
        1,
    );
    let protocol = Protocol::parse("checked.toml", &format!("{text}{QUIZ}")).unwrap();
    let state = AppState::serving(crate::tests::serving(store, &[crate::tests::prepared(protocol)]).await);
    let _ = trainer::spawn(state.service.clone(), trainer::Training::with_workers(2));
    (state, dir)
}

async fn join(app: &AppState, id: &str) -> String {
    join_as(app, "checked", json!({ "external_id": id })).await
}

async fn post_step(app: &AppState, token: &str, body: Value) -> (StatusCode, Value) {
    call(app, "POST", "/api/session/steps", Some(token), Some(body)).await
}

/// Walks on (as the steady respondent) until the step is of `kind`.
async fn walk_to(app: &AppState, token: &str, kind: &str) -> Value {
    for _ in 0..100 {
        let now = current(app, token).await;
        if now["step"]["kind"] == kind {
            return now["step"].clone();
        }
        act(app, token, &now).await;
    }
    panic!("never reached a `{kind}` step");
}

#[tokio::test]
async fn the_quiz_gives_its_tries_and_checks_are_recorded_but_never_trained_on_nor_counted() {
    let (app, _dir) = checked_state().await;
    let study = app.studies["checked"].id;
    let token = join(&app, "PID-PASS").await;

    // After the instructions: the quiz, its right answers never sent.
    let quiz = walk_to(&app, &token, "comprehension").await;
    assert_eq!((quiz["attempt"].as_u64(), quiz["tries"].as_u64()), (Some(0), Some(2)), "{quiz}");
    assert_eq!(
        quiz["questions"][0],
        json!({
            "question": "What do you answer when both states respect the feature equally well?",
            "options": ["State 1", "States are equal", "State 2"]
        })
    );
    assert!(quiz["last_try"].is_null());
    assert_eq!(quiz["instructions"].as_array().map(Vec::len), Some(1), "the instructions, to read again");
    for (values, why) in [
        (json!([1]), "one answer for two questions"),
        (json!([1, 2]), "no third option"),
        (json!([-1, 1]), "a negative option"),
    ] {
        let (s, e) = post_step(&app, &token, json!({ "kind": "comprehension", "values": values })).await;
        assert_eq!(s, StatusCode::BAD_REQUEST, "{why}: {e}");
        assert!(e["message"].as_str().unwrap().starts_with("values:"), "{why}: {e}");
    }
    // no answers is no quiz try at all: the body is malformed
    let (s, e) = post_step(&app, &token, json!({ "kind": "comprehension", "values": Value::Null })).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "no answers: {e}");
    assert!(e["message"].as_str().unwrap().contains("kind `comprehension`: values: invalid type: null"), "{e}");
    // A wrong first try: the second shows what was chosen and which answers were wrong.
    let (s, v) =
        post_step(&app, &token, json!({ "kind": "comprehension", "values": [0, 1], "at": "comprehension:0" })).await;
    assert_eq!(s, StatusCode::OK, "{v}");
    let again = &v["step"];
    assert_eq!((again["kind"].as_str(), again["attempt"].as_u64()), (Some("comprehension"), Some(1)), "{again}");
    assert_eq!(again["last_try"], json!({ "chosen": [0, 1], "wrong": [0] }));
    // A retry of the first try's request is recognised as one, not taken for the second try.
    let (s, v) =
        post_step(&app, &token, json!({ "kind": "comprehension", "values": [0, 1], "at": "comprehension:0" })).await;
    assert_eq!((s, v["repeat"].as_bool()), (StatusCode::OK, Some(true)), "{v}");
    let (_, v) = post_step(&app, &token, json!({ "kind": "comprehension", "values": [1, 1] })).await;
    assert_eq!(v["step"]["kind"], "preference", "passed: on to the round");

    // Three answers, then the first check: the query screen with the last query's states and a
    // question that says what to answer.
    do_step(&app, &token).await; // the written preference
    let mut last_states = Value::Null;
    for _ in 0..3 {
        let (_, q) = call(&app, "GET", "/api/session/query", Some(&token), None).await;
        last_states = q["states"].clone();
        do_step(&app, &token).await;
    }
    let check = step(&app, &token).await;
    assert_eq!((check["kind"].as_str(), check["check"].as_u64()), (Some("attention_check"), Some(0)), "{check}");
    assert!(check["prompt"].as_str().unwrap().contains("choose “States are equal”"), "{check}");
    assert_eq!((check["answered"].as_u64(), check["total"].as_u64()), (Some(3), Some(10)));
    assert_eq!(check["states"], last_states, "the pair just answered, shown again");
    let (s, e) = call(&app, "GET", "/api/session/query", Some(&token), None).await;
    assert_eq!(s, StatusCode::CONFLICT, "a check is not a query: {e}");
    let (s, e) = post_step(&app, &token, json!({ "kind": "attention_check" })).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{e}");
    assert!(e["message"].as_str().unwrap().contains("kind `attention_check`: missing field `answer`"), "{e}");
    let (s, v) =
        post_step(&app, &token, json!({ "kind": "attention_check", "answer": "equal", "at": "attention:stove:0" }))
            .await;
    assert_eq!(s, StatusCode::OK, "{v}");
    assert_eq!((v["step"]["kind"].as_str(), v["step"]["index"].as_u64()), (Some("query"), Some(3)), "the 4th query");

    // The second check answered wrongly: recorded, and the study goes on (one failure of two).
    walk_to(&app, &token, "attention_check").await;
    let (_, v) = post_step(&app, &token, json!({ "kind": "attention_check", "answer": "state2" })).await;
    assert_eq!((v["step"]["kind"].as_str(), v["step"]["index"].as_u64()), (Some("query"), Some(6)), "{v}");
    let end = walk_to(&app, &token, "done").await;
    assert_eq!(end["outcome"], "completed");

    // Checks are neither answers nor training data: the round's ten answers, models on them.
    let p = app.store.participant_by_number(study, 0).await.unwrap().unwrap();
    assert_eq!(app.store.answer_counts(p.id).await.unwrap(), vec![("stove".parse().unwrap(), 10)]);
    let jobs = app.store.jobs(p.id).await.unwrap();
    assert_eq!(jobs.iter().map(|j| j.n_answers).collect::<Vec<_>>(), vec![5, 10]);

    // The checks export, the quality reason and the flag.
    let researcher = owner(&app).await;
    let csv = get_text(&app, "/api/researcher/studies/checked/export/checks.csv", &researcher).await;
    let rows: Vec<&str> = csv.lines().collect();
    assert_eq!(rows[0], "participant,check,round,index,after,expected,given,passed");
    assert_eq!(rows.len(), 5, "two tries at the quiz and two checks: {csv}");
    assert!(csv.contains("0,comprehension,,0,,\"[1,1]\",\"[0,1]\",false"), "{csv}");
    assert!(csv.contains("0,comprehension,,1,,\"[1,1]\",\"[1,1]\",true"), "{csv}");
    assert!(csv.contains("0,attention,stove,0,3,equal,equal,true"), "{csv}");
    assert!(csv.contains("0,attention,stove,1,6,state1,state2,false"), "{csv}");
    let back: Vec<attune_report::rows::CheckRow> = attune_report::rows::read_csv(&csv).unwrap();
    assert_eq!(back.iter().filter(|c| c.passed).count(), 2, "{back:?}");
    assert_eq!(back[0].given, attune_report::rows::CheckAnswer::Options(vec![0, 1]), "{back:?}");
    let (_, list) = call(&app, "GET", "/api/researcher/studies/checked/participants", Some(&researcher), None).await;
    let quality = &list["participants"][0]["quality"];
    assert_eq!(quality["attention"], json!({ "hits": 1, "of": 2 }), "{quality}");
    assert!(quality["reasons"].as_array().unwrap().contains(&json!("failed 1 of 2 attention checks")), "{quality}");
    let answers = get_text(&app, "/api/researcher/studies/checked/export/answers.csv", &researcher).await;
    assert_eq!(answers.lines().count(), 11, "the ten answers and a header, no check among them");
}

#[tokio::test]
async fn failing_every_try_screens_out_and_the_protocols_number_of_failed_checks_ends_the_study() {
    let (app, _dir) = checked_state().await;
    let study = app.studies["checked"].id;

    // The quiz failed on both tries: screened out (a return, never a rejection), with its code.
    let guesser = join(&app, "PID-QUIZ").await;
    walk_to(&app, &guesser, "comprehension").await;
    post_step(&app, &guesser, json!({ "kind": "comprehension", "values": [0, 0] })).await;
    let (s, v) = post_step(&app, &guesser, json!({ "kind": "comprehension", "values": [2, 0] })).await;
    assert_eq!(s, StatusCode::OK, "{v}");
    let end = &v["step"];
    assert_eq!((end["kind"].as_str(), end["outcome"].as_str()), (Some("done"), Some("screened_out")), "{end}");
    assert_eq!(end["completion_code"], "CSCREEN");
    let (s, e) = post_step(&app, &guesser, json!({ "kind": "comprehension", "values": [1, 1] })).await;
    assert_eq!((s, e["error"].as_str()), (StatusCode::CONFLICT, Some("study_ended")), "no third try: {e}");
    let first = app.store.participant_by_number(study, 0).await.unwrap().unwrap();
    assert_eq!(first.ending.map(|e| e.outcome), Some(Outcome::ScreenedOut));
    assert_eq!(app.store.places_held(study, 1_800_000).await.unwrap(), 0, "their place goes to the next");

    // Two failed attention checks: the study ends there with the failed_checks code.
    let careless = join(&app, "PID-CHECKS").await;
    walk_to(&app, &careless, "comprehension").await;
    post_step(&app, &careless, json!({ "kind": "comprehension", "values": [1, 1] })).await;
    walk_to(&app, &careless, "attention_check").await;
    let (_, v) = post_step(&app, &careless, json!({ "kind": "attention_check", "answer": "state1" })).await;
    assert_eq!(v["step"]["kind"], "query", "one failure: on with the queries");
    walk_to(&app, &careless, "attention_check").await;
    let (_, v) = post_step(&app, &careless, json!({ "kind": "attention_check", "answer": "equal" })).await;
    let end = &v["step"];
    assert_eq!((end["kind"].as_str(), end["outcome"].as_str()), (Some("done"), Some("failed_checks")), "{end}");
    assert_eq!(end["completion_code"], "CFAILED");
    let (s, e) = call(&app, "GET", "/api/session/query", Some(&careless), None).await;
    assert_eq!((s, e["error"].as_str()), (StatusCode::CONFLICT, Some("study_ended")), "{e}");
    let second = app.store.participant_by_number(study, 1).await.unwrap().unwrap();
    let ending = second.ending.expect("ended");
    assert_eq!((ending.outcome, ending.code.as_deref()), (Outcome::FailedChecks, Some("CFAILED")));
    assert_eq!(app.store.answer_counts(second.id).await.unwrap(), vec![("stove".parse().unwrap(), 6)], "answers kept");
    let researcher = owner(&app).await;
    let csv = get_text(&app, "/api/researcher/studies/checked/export/participants.csv", &researcher).await;
    assert!(
        csv.lines().any(|l| l.contains(",failed_checks,") && l.contains("failed 2 of 2 attention checks")),
        "{csv}"
    );
}
