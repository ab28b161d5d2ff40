//! Route tests of a reward round: its queries, its job, the behaviour comparisons and what they
//! store, and the refusals on the way.

use super::*;
use crate::tests::{act, call, current};
use crate::tests_outcomes::join_as;
use attune_learn::reward_round::{RewardBasis, RoundRewards};
use attune_service::trainer;
use attune_store::Store;
use attune_study::protocol::Protocol;
use attune_study::step_payload::{BehaviourChoice, RewardVariant, StepPayload};
use axum::http::StatusCode;
use serde_json::{Value, json};

/// The demo study as `reward`: its stove round, then a reward round over the stove feature it
/// taught (human and point as base features), 5 queries, compared in two contexts.
pub(crate) const REWARD_ROUND: &str = r#"
[[rounds]]
kind = "reward"
id = "reward"
environment = "utensil"
features_from = ["stove"]
base_features = ["human", "point"]
queries = 5
inspection_contexts = [{ heat = 0.0, sharpness = 1.0 }, { heat = 1.0, sharpness = 0.0 }]
"#;

async fn reward_state() -> (AppState, tempfile::TempDir) {
    reward_state_with(REWARD_ROUND, trainer::Training::with_workers(2)).await
}

/// The demo study as `reward` with `round` after its stove round, trained by `training`.
async fn reward_state_with(round: &str, training: trainer::Training) -> (AppState, tempfile::TempDir) {
    let dir = tempfile::Builder::new().prefix("attune-reward-").tempdir().expect("a scratch folder");
    let store = Store::open(&format!("sqlite://{}", dir.path().join("attune.db").display())).await.unwrap();
    let demo =
        std::fs::read_to_string(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../studies/demo.toml"))
            .unwrap();
    let text = demo.replacen("slug = \"demo\"", "slug = \"reward\"", 1);
    // The reward round after the stove round, before the counterbalancing table.
    let at = text.find("[counterbalance]").unwrap();
    let text = format!("{}{round}\n{}", &text[..at], &text[at..]);
    let protocol = Protocol::parse("reward.toml", &text).unwrap();
    let state = AppState::serving(crate::tests::serving(store, &[crate::tests::prepared(protocol)]).await);
    let _ = trainer::spawn(state.service.clone(), training);
    (state, dir)
}

/// Completes steps until the current one is of `kind`.
async fn walk_to(app: &AppState, token: &str, kind: &str) -> Value {
    for _ in 0..200 {
        let now = current(app, token).await;
        if now["step"]["kind"] == kind {
            return now["step"].clone();
        }
        act(app, token, &now).await;
    }
    panic!("never reached a `{kind}` step");
}

#[tokio::test]
async fn a_participant_answers_reward_queries_waits_for_the_rewards_and_compares_behaviours() {
    let (app, _dir) = reward_state().await;
    let token = join_as(&app, "reward", json!({ "external_id": "R-1" })).await;
    let first = walk_to(&app, &token, "reward_query").await;
    assert_eq!((first["index"].as_u64(), first["total"].as_u64()), (Some(0), Some(5)));
    assert_eq!(first["round"]["number"], 2, "after the feature round");
    assert_eq!(first["round"]["taught"], json!(["distance to the stove"]));
    let (s, q) = call(&app, "GET", "/api/session/reward-query", Some(&token), None).await;
    assert_eq!(s, StatusCode::OK, "{q}");
    let states = q["states"].as_array().unwrap();
    assert_eq!(states.len(), 2);
    let context = |state: &Value| state.as_array().unwrap()[21..23].to_vec();
    assert_eq!(context(&states[0]), context(&states[1]), "both states in one context");
    assert_eq!(q["context_values"].as_array().unwrap().len(), 2);
    assert_eq!(q["context_values"][0]["element"], "heat");
    // only a participant's session reads its reward query: no token, or a researcher's, is 401
    assert_eq!(call(&app, "GET", "/api/session/reward-query", None, None).await.0, StatusCode::UNAUTHORIZED);
    let researcher = crate::tests_outcomes::owner(&app).await;
    let (s, _) = call(&app, "GET", "/api/session/reward-query", Some(&researcher), None).await;
    assert_eq!(s, StatusCode::UNAUTHORIZED);
    // a feature query's route is not this step's; an answer out of turn or past the round is refused
    let (s, _) = call(&app, "GET", "/api/session/query", Some(&token), None).await;
    assert_eq!(s, StatusCode::CONFLICT);
    let out_of_turn = json!({ "round": "reward", "index": 2, "answer": "state1" });
    let (s, v) = call(&app, "POST", "/api/session/answer", Some(&token), Some(out_of_turn)).await;
    assert_eq!(s, StatusCode::CONFLICT, "{v}");
    let past = json!({ "round": "reward", "index": 5, "answer": "state1" });
    let (s, v) = call(&app, "POST", "/api/session/answer", Some(&token), Some(past)).await;
    assert_eq!(s, StatusCode::NOT_FOUND, "{v}");
    assert!(v.to_string().contains("has 5 queries"), "{v}");

    let comparison = walk_to(&app, &token, "behaviour").await;
    let p = app.store.participant_by_token(&hash_token(&token)).await.unwrap().unwrap();
    let jobs: Vec<_> = app.store.jobs(p.id).await.unwrap().into_iter().filter(|j| j.round == "reward").collect();
    assert_eq!(jobs.len(), 1, "one job learns both rewards");
    assert_eq!((jobs[0].n_answers, jobs[0].status), (5, attune_store::JobStatus::Done));
    let rewards: RoundRewards = app.store.reward(p.id, &"reward".parse().unwrap()).await.unwrap().unwrap();
    assert_eq!((rewards.calibrated.basis, rewards.comparison.basis), (RewardBasis::Calibrated, RewardBasis::Base));
    assert_eq!(rewards.calibrated_features.len(), 1);
    assert_eq!(rewards.calibrated_features[0].n_answers, Some(10), "the stove round's last model");
    assert!(rewards.comparison_features.is_empty());
    assert_eq!(rewards.behaviours.len(), 2);
    for b in &rewards.behaviours {
        let best = b.calibrated.returns.iter().cloned().fold(f64::MIN, f64::max);
        assert_eq!(b.calibrated.returns[b.calibrated.chosen], best, "the trajectory its reward ranks first");
        assert_eq!(b.calibrated.returns.len(), attune_study::protocol::TRAJECTORIES_PER_CONTEXT);
    }
    assert!(app.store.models(p.id).await.unwrap().iter().all(|(round, _, _)| round == "stove"));

    // The comparison: both behaviours' paths, unlabelled, in the participant's order.
    assert_eq!((comparison["context"].as_u64(), comparison["contexts"].as_u64()), (Some(0), Some(2)));
    assert_eq!(comparison["frames"].as_u64(), Some(attune_study::protocol::BEHAVIOUR_FRAMES as u64));
    assert_eq!(comparison["labels"], json!(["Behaviour 1", "Behaviour 2"]));
    assert_eq!(
        comparison["context_values"],
        json!([{ "element": "heat", "value": 0.0 }, { "element": "sharpness", "value": 1.0 }])
    );
    let condition = &app.studies["reward"];
    let c = attune_study::counterbalance::Condition::assign(&condition.protocol, p.condition_number as u32);
    let first = c.shown_first(0, 0);
    let shown_first = match first {
        RewardVariant::Calibrated => &rewards.behaviours[0].calibrated,
        RewardVariant::Comparison => &rewards.behaviours[0].comparison,
    };
    let waypoints = comparison["waypoints"].as_array().unwrap();
    assert_eq!(waypoints.len(), 2);
    let first_path: Vec<Vec<f32>> = serde_json::from_value(waypoints[0].clone()).unwrap();
    assert_eq!(first_path, shown_first.waypoints.iter().map(|w| w.to_array().to_vec()).collect::<Vec<_>>());
    assert!(condition.protocol.reward_rounds[0].contexts.len() == 2);

    let at = comparison["at"].clone();
    assert_eq!(at, "behaviour:reward:0");
    let (s, v) = call(
        &app,
        "POST",
        "/api/session/steps",
        Some(&token),
        Some(json!({ "kind": "behaviour", "values": [6, 3], "at": at })),
    )
    .await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{v}");
    assert!(v.to_string().contains("kind `behaviour`: missing field `answer`"), "{v}");
    for (body, problem) in [
        (json!({ "kind": "behaviour", "answer": "state1", "values": [6], "at": at }), "expected 2 values"),
        (json!({ "kind": "behaviour", "answer": "state1", "values": [6, 8], "at": at }), "outside 1..=7"),
    ] {
        let (s, v) = call(&app, "POST", "/api/session/steps", Some(&token), Some(body)).await;
        assert_eq!(s, StatusCode::BAD_REQUEST, "{v}");
        assert!(v.to_string().contains(problem), "{v}");
    }
    for (body, problem) in [
        (
            json!({ "kind": "behaviour", "answer": "state1", "values": [6, 3], "events": [{ "kind": "play", "which": 3, "frame": 0, "t_ms": 1 }], "at": at }),
            "events[0]",
        ),
        (
            json!({ "kind": "behaviour", "answer": "state1", "values": [6, 3], "events": [{ "kind": "play", "which": 1, "frame": 36, "t_ms": 1 }], "at": at }),
            "frame` below 36",
        ),
        (json!({ "kind": "behaviour", "answer": "state1", "values": [6, 3], "client_ms": -5, "at": at }), "client_ms"),
    ] {
        let (s, v) = call(&app, "POST", "/api/session/steps", Some(&token), Some(body)).await;
        assert_eq!(s, StatusCode::BAD_REQUEST, "{v}");
        assert!(v.to_string().contains(problem), "{v}");
    }
    // Behaviour 2 chosen, rated 2 and 6 in the order shown, with what the page logged
    let events = json!([{ "kind": "play", "which": 1, "frame": 0, "t_ms": 800 }, { "kind": "end", "which": 1, "frame": 35, "t_ms": 3800 }]);
    let body = json!({ "kind": "behaviour", "answer": "state2", "values": [2, 6], "client_ms": 14000, "events": events, "at": at });
    let (s, v) = call(&app, "POST", "/api/session/steps", Some(&token), Some(body.clone())).await;
    assert_eq!(s, StatusCode::OK, "{v}");
    assert_eq!(v["step"]["kind"], "behaviour");
    assert_eq!(v["step"]["context"], 1);
    let (s, v) = call(&app, "POST", "/api/session/steps", Some(&token), Some(body)).await;
    assert_eq!((s, v["repeat"].as_bool()), (StatusCode::OK, Some(true)), "a retry is acknowledged again: {v}");
    let steps = app.store.completed_steps(p.id).await.unwrap();
    let (_, payload) = steps.iter().find(|(k, _)| k.to_string() == "behaviour:reward:0").unwrap();
    let want = StepPayload::Behaviour {
        shown_first: first,
        preferred: BehaviourChoice::from(first.other()),
        calibrated_rating: if first == RewardVariant::Calibrated { 2 } else { 6 },
        comparison_rating: if first == RewardVariant::Calibrated { 6 } else { 2 },
        client_ms: Some(14_000),
        events: vec![
            attune_study::step_payload::BehaviourEvent {
                kind: attune_study::step_payload::BehaviourAction::Play,
                which: 1,
                frame: 0,
                t_ms: 800,
            },
            attune_study::step_payload::BehaviourEvent {
                kind: attune_study::step_payload::BehaviourAction::End,
                which: 1,
                frame: 35,
                t_ms: 3800,
            },
        ],
    };
    assert_eq!(payload, &want, "stored by reward, not by position");
    // the second context, then the end
    let last = walk_to(&app, &token, "done").await;
    assert_eq!(last["outcome"], "completed");
    let compared = app.store.completed_steps(p.id).await.unwrap();
    assert_eq!(compared.iter().filter(|(k, _)| k.to_string().starts_with("behaviour:reward:")).count(), 2);
    researchers_see_and_export_it(&app, p.number, &rewards, first).await;
}

/// The console's view of a participant's reward round, who may read it, the bundle's tables and
/// the analysis, after participant `number` compared in both contexts (choosing Behaviour 2 in
/// the first, whose first-shown reward was `first`).
async fn researchers_see_and_export_it(app: &AppState, number: i64, rewards: &RoundRewards, first: RewardVariant) {
    use crate::tests_outcomes::owner;
    let researcher = owner(app).await;
    let uri = format!("/api/researcher/studies/reward/participants/{number}/rewards");
    let (s, v) = call(app, "GET", &uri, Some(&researcher), None).await;
    assert_eq!(s, StatusCode::OK, "{v}");
    let round = &v["rounds"][0];
    assert_eq!(
        (round["round"].as_str(), round["answered"].as_u64(), round["job"].as_str()),
        (Some("reward"), Some(5), Some("done"))
    );
    assert_eq!(round["features"], json!(["stove", "human", "point"]));
    let weights: Vec<f32> = serde_json::from_value(round["calibrated"]["weights"].clone()).unwrap();
    assert_eq!(weights, rewards.calibrated.weights.to_vec());
    assert_eq!(round["calibrated"]["reads"], json!([{ "feature": "stove", "round": "stove", "n_answers": 10 }]));
    assert_eq!(round["comparison_kind"], "base");
    let c0 = &round["contexts"][0];
    assert_eq!(c0["calibrated"]["chosen"].as_u64(), Some(rewards.behaviours[0].calibrated.chosen as u64));
    assert_eq!(c0["choice"]["preferred"], first.other().name());
    assert_eq!(c0["choice"]["shown_first"], first.name());
    // a participant's token and no token are refused; a viewer watches progress, not this
    let token = join_as(app, "reward", json!({ "external_id": "R-3" })).await;
    assert_eq!(call(app, "GET", &uri, Some(&token), None).await.0, StatusCode::UNAUTHORIZED);
    assert_eq!(call(app, "GET", &uri, None, None).await.0, StatusCode::UNAUTHORIZED);
    let viewer = crate::new_token();
    let new = attune_store::NewResearcherToken {
        token_hash: &crate::hash_token(&viewer),
        label: "assistant",
        study: None,
        expires_ms: None,
        role: attune_store::Role::Viewer,
        external_ids: false,
    };
    app.store.create_researcher_token(&new, &attune_store::Actor::command_line("pi")).await.unwrap();
    assert_eq!(call(app, "GET", &uri, Some(&viewer), None).await.0, StatusCode::FORBIDDEN);
    let (s, _) =
        call(app, "GET", "/api/researcher/studies/reward/participants/99/rewards", Some(&researcher), None).await;
    assert_eq!(s, StatusCode::NOT_FOUND);

    // The exports: the reward queries' pairs and answers, both rewards, the behaviours, the
    // choices and the trajectories they were chosen from.
    let (h, rows) = table(app, &researcher, "pairs.csv").await;
    let round_col = h.iter().position(|c| c == "round").unwrap();
    assert_eq!(rows.iter().filter(|r| r[round_col] == "reward").count(), 10, "5 queries, 2 states each");
    let (h, rows) = table(app, &researcher, "answers.csv").await;
    let (rc, pc) = (h.iter().position(|c| c == "round").unwrap(), h.iter().position(|c| c == "pair_index").unwrap());
    let reward_answers: Vec<&Vec<String>> = rows.iter().filter(|r| r[rc] == "reward").collect();
    assert_eq!(reward_answers.len(), 5);
    assert!(
        reward_answers.iter().enumerate().all(|(i, r)| r[pc] == i.to_string()),
        "a reward query asks the pair of its index"
    );
    let (h, rows) = table(app, &researcher, "rewards.csv").await;
    assert_eq!(h, ["participant", "round", "reward", "weights", "bias", "reads", "pairs", "seed"]);
    assert_eq!(rows.len(), 2);
    let w: serde_json::Map<String, Value> = serde_json::from_str(&rows[0][3]).unwrap();
    assert_eq!(w["stove"].as_f64().unwrap() as f32, rewards.calibrated.weights[0]);
    let (h, rows) = table(app, &researcher, "behaviours.csv").await;
    assert_eq!(h.len(), 9);
    assert_eq!(rows.len(), 4, "two contexts, two rewards");
    let returns: Vec<f64> = serde_json::from_str(&rows[0][8]).unwrap();
    assert_eq!(returns.len(), attune_study::protocol::TRAJECTORIES_PER_CONTEXT);
    let (h, rows) = table(app, &researcher, "comparisons.csv").await;
    assert_eq!(rows.len(), 2);
    assert_eq!((h[7].as_str(), rows[0][7].as_str()), ("client_ms", "14000"));
    let logged: Vec<Value> = serde_json::from_str(&rows[0][8]).unwrap();
    assert_eq!(logged.len(), 2);
    assert_eq!((rows[0][3].as_str(), rows[0][4].as_str()), (first.name(), first.other().name()));
    let (_, rows) = table(app, &researcher, "trajectories.csv").await;
    assert_eq!(rows.len(), 2 * attune_study::protocol::TRAJECTORIES_PER_CONTEXT);
    let waypoints: Vec<Vec<f32>> = serde_json::from_str(&rows[0][3]).unwrap();
    let joints: Vec<Vec<f64>> = serde_json::from_str(&rows[0][4]).unwrap();
    assert_eq!((waypoints.len(), waypoints[0].len(), joints.len(), joints[0].len()), (10, 23, 10, 7));
    // Each table reads back into its row type, as an analyst's bundle is read.
    use attune_report::rows::{BehaviourRow, ComparisonRow, RewardRow, TrajectoryRow, read_csv, read_jsonl};

    let rewards_back: Vec<RewardRow> = read_csv(&export_text(app, &researcher, "rewards.csv").await).unwrap();
    assert_eq!(rewards_back[0].weights["stove"], rewards.calibrated.weights[0]);
    assert_eq!(read_jsonl::<RewardRow>(&export_text(app, &researcher, "rewards.jsonl").await).unwrap(), rewards_back);
    let behaviours_back: Vec<BehaviourRow> = read_csv(&export_text(app, &researcher, "behaviours.csv").await).unwrap();
    assert_eq!(behaviours_back.len(), 4);
    let comparisons_back: Vec<ComparisonRow> =
        read_csv(&export_text(app, &researcher, "comparisons.csv").await).unwrap();
    assert_eq!((comparisons_back[0].client_ms, comparisons_back[0].events.len()), (Some(14000), 2));
    let trajectories_back: Vec<TrajectoryRow> =
        read_csv(&export_text(app, &researcher, "trajectories.csv").await).unwrap();
    assert_eq!(trajectories_back[0].joints.len(), 10);

    // The analysis counts the choices.
    let (s, a) = call(app, "GET", "/api/researcher/studies/reward/analysis", Some(&researcher), None).await;
    assert_eq!(s, StatusCode::OK, "{a}");
    let r = &a["reward_rounds"][0];
    assert_eq!(r["contexts"][0]["compared"], 1);
    assert_eq!(r["overall"]["participants"], 1);
}

#[tokio::test]
async fn a_reward_job_that_fails_for_good_skips_the_comparisons() {
    // Every job fails every try, quickly: the feature models are skipped, then the reward job.
    let training = trainer::Training {
        tries: 1,
        backoff: std::time::Duration::from_millis(1),
        injected_failures: 5,
        ..trainer::Training::with_workers(1)
    };
    let (app, _dir) = reward_state_with(REWARD_ROUND, training).await;
    let token = join_as(&app, "reward", json!({ "external_id": "R-2" })).await;
    let last = walk_to(&app, &token, "done").await;
    assert_eq!(last["outcome"], "completed");
    let p = app.store.participant_by_token(&hash_token(&token)).await.unwrap().unwrap();
    let jobs = app.store.jobs(p.id).await.unwrap();
    let reward = jobs.iter().find(|j| j.round == "reward").unwrap();
    assert_eq!(reward.status, attune_store::JobStatus::Failed);
    assert!(app.store.reward(p.id, &"reward".parse().unwrap()).await.unwrap().is_none());
    let steps = app.store.completed_steps(p.id).await.unwrap();
    assert!(steps.iter().all(|(k, _)| !k.to_string().starts_with("behaviour:")), "nothing to compare");
}

/// An exported table as a header and rows of text.
async fn export_text(app: &AppState, researcher: &str, name: &str) -> String {
    crate::tests::get_text(app, &format!("/api/researcher/studies/reward/export/{name}"), researcher).await
}

async fn table(app: &AppState, researcher: &str, name: &str) -> (Vec<String>, Vec<Vec<String>>) {
    let text = crate::tests::get_text(app, &format!("/api/researcher/studies/reward/export/{name}"), researcher).await;
    let mut r = csv::Reader::from_reader(text.as_bytes());
    let header: Vec<String> = r.headers().unwrap().iter().map(String::from).collect();
    let rows: Vec<Vec<String>> = r.records().map(|x| x.unwrap().iter().map(String::from).collect()).collect();
    (header, rows)
}

#[tokio::test]
async fn a_comparison_over_earlier_models_reads_the_models_after_that_count() {
    let round = REWARD_ROUND.replace("queries = 5", "queries = 5\ncomparison = { models_after = 5 }");
    let (app, _dir) = reward_state_with(&round, trainer::Training::with_workers(2)).await;
    let token = join_as(&app, "reward", json!({ "external_id": "R-4" })).await;
    walk_to(&app, &token, "behaviour").await;
    let p = app.store.participant_by_token(&hash_token(&token)).await.unwrap().unwrap();
    let rewards: RoundRewards = app.store.reward(p.id, &"reward".parse().unwrap()).await.unwrap().unwrap();
    assert_eq!(rewards.comparison.basis, RewardBasis::Calibrated, "a reward over calibrated features too");
    assert_eq!(rewards.calibrated_features[0].n_answers, Some(10), "the round's last model");
    assert_eq!(rewards.comparison_features[0].n_answers, Some(5), "the model after 5 answers");
    assert_eq!(rewards.calibrated.pairs, rewards.comparison.pairs, "from the same answers");
}
