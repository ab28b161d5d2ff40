//! The researcher API, behind a researcher token (created with `attune researcher-token`, never
//! shown to participants): studies, participants and their progress, answers with response
//! times, response-time statistics, training jobs, and exports (CSV and JSON Lines of every
//! participant's answers).

use crate::server::error::AppError;
use crate::server::export::{self, Format};
use crate::server::{AppState, Session, bearer, hash_token};
use crate::study::counterbalance::Condition;
use crate::study::flow::current_step;
use attune_store::AnswerRecord;
use axum::extract::{Path, State};
use axum::http::{HeaderMap, header};
use axum::response::IntoResponse;
use axum::routing::get;
use axum::{Json, Router};
use serde_json::{Value, json};

/// The researcher routes.
pub fn router() -> Router<AppState> {
    Router::new()
        .route("/api/researcher/studies", get(studies))
        .route("/api/researcher/studies/{slug}/participants", get(participants))
        .route("/api/researcher/studies/{slug}/participants/{number}/answers", get(answers))
        .route("/api/researcher/studies/{slug}/response-times", get(response_times))
        .route("/api/researcher/studies/{slug}/jobs", get(jobs))
        .route("/api/researcher/studies/{slug}/participants/{number}/models", get(models))
        .route("/api/researcher/studies/{slug}/export/{file}", get(export))
        .route("/api/researcher/studies/{slug}/plots/{file}", get(plot))
}

async fn authorize(app: &AppState, headers: &HeaderMap) -> Result<(), AppError> {
    let token = bearer(headers)?;
    if app.store.researcher_token_exists(&hash_token(&token)).await? {
        Ok(())
    } else {
        Err(AppError::Unauthorized("not a researcher token (create one with `attune researcher-token`)".into()))
    }
}

fn study(app: &AppState, slug: &str) -> Result<std::sync::Arc<crate::server::StudyRuntime>, AppError> {
    app.studies.get(slug).cloned().ok_or_else(|| AppError::NotFound(format!("no study `{slug}`")))
}

async fn studies(State(app): State<AppState>, headers: HeaderMap) -> Result<Json<Value>, AppError> {
    authorize(&app, &headers).await?;
    let mut out = Vec::new();
    let mut slugs: Vec<&String> = app.studies.keys().collect();
    slugs.sort();
    for slug in slugs {
        let s = &app.studies[slug];
        let people = app.store.participants(s.id).await?;
        let finished = people.iter().filter(|p| p.finished_ms.is_some()).count();
        out.push(json!({ "slug": slug, "title": s.protocol.title, "seed": s.protocol.seed,
                         "participants": people.len(), "finished": finished,
                         "rounds": s.protocol.rounds.iter().map(|r| json!({ "id": r.id, "queries": r.queries,
                            "environment": r.environment.name(), "feature": r.feature.name(), "feature_name": r.feature_name,
                            "context": r.context.name(), "context_values": r.context.discrete_values(),
                            "models_after": r.models_after })).collect::<Vec<_>>() }));
    }
    Ok(Json(json!({ "studies": out })))
}

async fn participants(
    State(app): State<AppState>,
    headers: HeaderMap,
    Path(slug): Path<String>,
) -> Result<Json<Value>, AppError> {
    authorize(&app, &headers).await?;
    let s = study(&app, &slug)?;
    let mut out = Vec::new();
    for p in app.store.participants(s.id).await? {
        let condition = Condition::assign(&s.protocol, p.number as u32);
        let session = Session { participant: p.clone(), study: s.clone(), condition };
        let progress = app.progress(&session).await?;
        let step = current_step(&s.protocol, &session.condition, &progress);
        let answered: Vec<Value> = s
            .protocol
            .rounds
            .iter()
            .zip(&progress.rounds)
            .map(|(r, rp)| json!({ "round": r.id, "answered": rp.answered, "of": r.queries }))
            .collect();
        out.push(json!({ "number": p.number, "external_id": p.external_id, "condition": serde_json::from_str::<Value>(&p.condition).unwrap_or(Value::Null),
                         "joined_ms": p.joined_ms, "finished_ms": p.finished_ms, "step": format!("{step:?}"), "answered": answered }));
    }
    Ok(Json(json!({ "study": slug, "participants": out })))
}

async fn participant_answers(
    app: &AppState,
    slug: &str,
    number: i64,
) -> Result<(attune_store::Participant, Vec<AnswerRecord>), AppError> {
    let s = study(app, slug)?;
    let p = app
        .store
        .participants(s.id)
        .await?
        .into_iter()
        .find(|p| p.number == number)
        .ok_or_else(|| AppError::NotFound(format!("study `{slug}` has no participant {number}")))?;
    let answers = app.store.answers(p.id).await?;
    Ok((p, answers))
}

async fn answers(
    State(app): State<AppState>,
    headers: HeaderMap,
    Path((slug, number)): Path<(String, i64)>,
) -> Result<Json<Value>, AppError> {
    authorize(&app, &headers).await?;
    let (p, answers) = participant_answers(&app, &slug, number).await?;
    Ok(Json(json!({ "study": slug, "participant": p.number, "external_id": p.external_id, "answers": answers })))
}

fn stats(mut v: Vec<f64>) -> Value {
    if v.is_empty() {
        return Value::Null;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    let mean = v.iter().sum::<f64>() / n as f64;
    let q = |p: f64| v[((n - 1) as f64 * p).round() as usize];
    json!({ "n": n, "mean": mean, "median": q(0.5), "p90": q(0.9), "min": v[0], "max": v[n - 1] })
}

async fn response_times(
    State(app): State<AppState>,
    headers: HeaderMap,
    Path(slug): Path<String>,
) -> Result<Json<Value>, AppError> {
    authorize(&app, &headers).await?;
    let s = study(&app, &slug)?;
    let all: Vec<AnswerRecord> = all_answers(&app, &slug).await?.into_iter().map(|(_, a)| a).collect();
    let rounds: Vec<Value> = s
        .protocol
        .rounds
        .iter()
        .map(|r| {
            let of_round: Vec<&AnswerRecord> = all.iter().filter(|a| a.round == r.id).collect();
            json!({ "round": r.id,
                    "server_ms": stats(of_round.iter().map(|a| a.server_ms as f64).collect()),
                    "client_ms": stats(of_round.iter().filter_map(|a| a.client_ms.map(|c| c as f64)).collect()) })
        })
        .collect();
    Ok(Json(json!({ "study": slug, "rounds": rounds })))
}

async fn jobs(
    State(app): State<AppState>,
    headers: HeaderMap,
    Path(slug): Path<String>,
) -> Result<Json<Value>, AppError> {
    authorize(&app, &headers).await?;
    let s = study(&app, &slug)?;
    let mut out = Vec::new();
    for p in app.store.participants(s.id).await? {
        for j in app.store.jobs(p.id).await? {
            out.push(json!({ "participant": p.number, "round": j.round, "n_answers": j.n_answers, "status": j.status, "attempts": j.attempts }));
        }
    }
    Ok(Json(json!({ "study": slug, "jobs": out })))
}

/// Every answer of every participant of a study, with who gave it.
async fn all_answers(app: &AppState, slug: &str) -> Result<Vec<(attune_store::Participant, AnswerRecord)>, AppError> {
    let s = study(app, slug)?;
    let mut out = Vec::new();
    for p in app.store.participants(s.id).await? {
        for a in app.store.answers(p.id).await? {
            out.push((p.clone(), a));
        }
    }
    Ok(out)
}

/// Where a participant's models are listed: one study, one participant.
async fn models(
    State(app): State<AppState>,
    headers: HeaderMap,
    Path((slug, number)): Path<(String, i64)>,
) -> Result<Json<Value>, AppError> {
    authorize(&app, &headers).await?;
    let (p, _) = participant_answers(&app, &slug, number).await?;
    let models: Vec<Value> = app
        .store
        .models(p.id)
        .await?
        .into_iter()
        .map(|(round, n, model)| {
            let model: Value = serde_json::from_str(&model).unwrap_or(Value::Null);
            json!({ "round": round, "n_answers": n, "model": model })
        })
        .collect();
    Ok(Json(json!({ "study": slug, "participant": p.number, "models": models })))
}

/// `GET .../export/{file}`: `bundle.zip`, or `TABLE.csv` / `TABLE.jsonl` for each table.
async fn export(
    State(app): State<AppState>,
    headers: HeaderMap,
    Path((slug, file)): Path<(String, String)>,
) -> Result<impl IntoResponse, AppError> {
    authorize(&app, &headers).await?;
    let s = study(&app, &slug)?;
    let unknown = || {
        AppError::NotFound(format!(
            "no export `{file}`: ask for bundle.zip or TABLE.csv / TABLE.jsonl with TABLE one of {}",
            export::TABLES.join(", ")
        ))
    };
    let (stem, ext) = file.rsplit_once('.').ok_or_else(unknown)?;
    if file == "bundle.zip" {
        let tables = export::tables(&app.store, &s).await?;
        let zip = export::bundle(&s, &tables)?;
        let disposition = format!("attachment; filename=\"{slug}-bundle.zip\"");
        return Ok((
            [(header::CONTENT_TYPE, "application/zip".to_string()), (header::CONTENT_DISPOSITION, disposition)],
            zip,
        ));
    }
    let format = Format::from_extension(ext).ok_or_else(unknown)?;
    if !export::TABLES.contains(&stem) {
        return Err(unknown());
    }
    let tables = export::tables(&app.store, &s).await?;
    let table = tables.iter().find(|t| t.name == stem).ok_or_else(unknown)?;
    let disposition = format!("attachment; filename=\"{slug}-{file}\"");
    Ok((
        [(header::CONTENT_TYPE, format.content_type().to_string()), (header::CONTENT_DISPOSITION, disposition)],
        table.render(format, &slug).into_bytes(),
    ))
}

/// `GET .../plots/{name}.svg`.
async fn plot(
    State(app): State<AppState>,
    headers: HeaderMap,
    Path((slug, file)): Path<(String, String)>,
) -> Result<impl IntoResponse, AppError> {
    authorize(&app, &headers).await?;
    let s = study(&app, &slug)?;
    let name = file.strip_suffix(".svg").ok_or_else(|| {
        let names: Vec<String> = crate::server::plots::PLOTS.iter().map(|p| format!("{p}.svg")).collect();
        AppError::NotFound(format!("no plot `{file}`: plots are {}", names.join(", ")))
    })?;
    let svg = crate::server::plots::plot(&app.store, &s, name).await?;
    Ok(([(header::CONTENT_TYPE, "image/svg+xml")], svg))
}
