//! Route tests of a warm-started round: who starts from the crowd, who is in the crowd, the
//! shorter round, the prior's provenance, the console's view and erasure.

use super::*;
use crate::tests::{act, call, current};
use crate::tests_outcomes::{join_as, owner};
use attune_learn::CalibratedFeature;
use attune_service::trainer;
use attune_store::Store;
use attune_study::protocol::Protocol;
use axum::http::StatusCode;
use serde_json::{Value, json};

/// The demo study as `warm`: from two participants who completed it on, later ones start the
/// stove round from the crowd and answer 5 of its 10 queries.
async fn warm_state() -> (AppState, tempfile::TempDir) {
    let dir = tempfile::Builder::new().prefix("attune-warm-").tempdir().expect("a scratch folder");
    let store = Store::open(&format!("sqlite://{}", dir.path().join("attune.db").display())).await.unwrap();
    let demo =
        std::fs::read_to_string(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../studies/demo.toml"))
            .unwrap();
    let text = demo.replacen("slug = \"demo\"", "slug = \"warm\"", 1).replacen(
        "models_after = [5, 10]",
        "models_after = [5, 10]\nwarm_start = \"population\"\nwarm_start_minimum = 2\nqueries_after_warm_start = 5",
        1,
    );
    let protocol = Protocol::parse("warm.toml", &text).unwrap();
    let state = AppState::serving(crate::tests::serving(store, &[crate::tests::prepared(protocol)]).await);
    let _ = trainer::spawn(state.service.clone(), trainer::Training::with_workers(2));
    (state, dir)
}

/// Walks a participant to the end, counting the query screens and the Likert pages they saw.
async fn walk_counting(app: &AppState, token: &str) -> (usize, usize, Option<u64>) {
    let (mut queries, mut likert, mut total) = (0, 0, None);
    for _ in 0..200 {
        // One read decides and is acted on: what is counted is what was done.
        let now = current(app, token).await;
        match now["step"]["kind"].as_str() {
            Some("done") => return (queries, likert, total),
            Some("query") => {
                queries += 1;
                total = now["step"]["total"].as_u64();
            }
            Some("likert") => likert += 1,
            _ => {}
        }
        act(app, token, &now).await;
    }
    panic!("never reached the end");
}

async fn models_of(app: &AppState, study: attune_store::StudyId, number: i64) -> Vec<(i64, CalibratedFeature)> {
    let p = app.store.participant_by_number(study, number).await.unwrap().unwrap();
    let mut out: Vec<(i64, CalibratedFeature)> =
        app.store.models(p.id).await.unwrap().into_iter().map(|(_, n, model)| (n, model)).collect();
    out.sort_by_key(|m| m.0);
    out
}

#[tokio::test]
async fn later_participants_start_from_a_crowd_they_are_not_in_and_answer_fewer_queries() {
    let (app, _dir) = warm_state().await;
    let study = app.studies["warm"].id;
    let researcher = owner(&app).await;

    // A pilot walks the study first: from nothing, and afterwards nobody's crowd, nor counted
    // towards anyone's minimum.
    let (s, pilot) = call(&app, "POST", "/api/researcher/studies/warm/pilots", Some(&researcher), None).await;
    assert_eq!(s, StatusCode::CREATED, "{pilot}");
    let pilot_token = pilot["token"].as_str().unwrap().to_string();
    assert_eq!(walk_counting(&app, &pilot_token).await, (10, 3, Some(10)));
    // The first two start from nothing too: all ten queries, three models to rate, no prior.
    for k in 1..3 {
        let token = join_as(&app, "warm", json!({ "external_id": format!("PID-{k}") })).await;
        let (queries, likert, total) = walk_counting(&app, &token).await;
        assert_eq!((queries, likert, total), (10, 3, Some(10)), "participant {k}");
        let models = models_of(&app, study, k).await;
        assert_eq!(models.iter().map(|m| m.0).collect::<Vec<_>>(), [5, 10]);
        assert!(models.iter().all(|m| m.1.provenance.warm_start.is_none()), "from fresh weights");
    }
    let second = app.store.participant_by_number(study, 2).await.unwrap().unwrap();
    assert_eq!(second.earlier_completed, Some(1), "the pilot who completed before them does not count");

    // The third joins after two completed: five queries, the model after five answers only,
    // trained from a prior over participants 0 and 1 and never their own answers.
    let token = join_as(&app, "warm", json!({ "external_id": "PID-3" })).await;
    let third = app.store.participant_by_number(study, 3).await.unwrap().unwrap();
    assert_eq!((third.external_id.as_deref(), third.earlier_completed), (Some("PID-3"), Some(2)));
    let (queries, likert, total) = walk_counting(&app, &token).await;
    assert_eq!((queries, likert, total), (5, 2, Some(5)), "base feature and the 5-answer model");
    let models = models_of(&app, study, 3).await;
    assert_eq!(models.len(), 1);
    let (n, model) = &models[0];
    assert_eq!(*n, 5);
    let version = model.provenance.warm_start.clone().expect("trained from a prior");
    assert_eq!(model.provenance.pairs.len(), 5, "their own five answers, no one else's");
    let priors = app.store.priors(study).await.unwrap();
    let prior = priors.iter().find(|p| p.version == version).expect("the prior is kept under its version");
    assert_eq!(prior.participants, ["1", "2"], "the crowd: who completed, not the pilot, not themselves");
    assert_eq!((prior.answers, prior.kind.name(), prior.round.as_str()), (20, "pretrained", "stove"));

    // The console: the prior and how far the participant's feature moved from it.
    let (s, v) = call(&app, "GET", "/api/researcher/studies/warm/warm-start", Some(&researcher), None).await;
    assert_eq!(s, StatusCode::OK, "{v}");
    assert_eq!(v["priors"].as_array().map(Vec::len), Some(priors.len()), "{v}");
    let warm: Vec<&Value> = v["models"].as_array().unwrap().iter().filter(|m| m["participant"] == 3).collect();
    assert_eq!(warm.len(), 1, "{v}");
    assert_eq!(warm[0]["prior"], json!(version));
    let moved = warm[0]["moved"].as_f64().unwrap();
    assert!(moved > 0.0 && moved < 1.0, "their answers moved it, within [0, 1]: {moved}");
    assert!(v["models"].as_array().unwrap().iter().all(|m| m["participant"] == 3), "cold models are not listed");
    let (s, _) = call(&app, "GET", "/api/researcher/studies/warm/warm-start", Some(&token), None).await;
    assert_eq!(s, StatusCode::UNAUTHORIZED, "a participant's token reads no one's prior");
    let (s, _) = call(&app, "GET", "/api/researcher/studies/warm/warm-start", None, None).await;
    assert_eq!(s, StatusCode::UNAUTHORIZED, "nor does a stranger");
    // who made a prior is an analyst's to read, not a viewer's (who watches progress only)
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
    let (s, e) = call(&app, "GET", "/api/researcher/studies/warm/warm-start", Some(&viewer), None).await;
    assert_eq!(s, StatusCode::FORBIDDEN, "{e}");

    // The same crowd gives the same prior: a fourth participant's model starts from that version.
    let token = join_as(&app, "warm", json!({ "external_id": "PID-4" })).await;
    assert_eq!(walk_counting(&app, &token).await.0, 5);
    let fourth = models_of(&app, study, 4).await;
    let later: Vec<String> = app.store.priors(study).await.unwrap().into_iter().map(|p| p.version).collect();
    // participants 1, 2 and 3 completed: the fourth's crowd has the third in it
    let theirs = fourth[0].1.provenance.warm_start.clone().unwrap();
    assert_ne!(theirs, version, "a crowd of three is another prior");
    assert!(later.contains(&theirs) && later.contains(&version));

    // Erasing a participant erases every prior that pools their answers.
    let zero = app.store.participant_by_number(study, 1).await.unwrap().unwrap();
    let (s, v) = call(
        &app,
        "DELETE",
        &format!("/api/researcher/studies/warm/participants/{}", zero.number),
        Some(&researcher),
        None,
    )
    .await;
    assert!(s.is_success(), "{s}: {v}");
    assert!(app.store.priors(study).await.unwrap().is_empty(), "both priors held participant 1's answers");
    let (_, v) = call(&app, "GET", "/api/researcher/studies/warm/warm-start", Some(&researcher), None).await;
    assert!(v["models"].as_array().unwrap().iter().all(|m| m["moved"].is_null()), "their priors are gone: {v}");
}
