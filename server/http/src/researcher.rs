//! The researcher API, behind a researcher token (created with `attune researcher-token`, never
//! shown to participants): studies, participants and their progress, answers with response
//! times, response-time statistics, training jobs, and exports (CSV and JSON Lines of every
//! participant's answers).

use crate::auth::Researcher;
use crate::error::AppError;
use crate::export::{self, Format};
use crate::{AppState, Session};
use attune_store::AnswerRecord;
use attune_study::counterbalance::Condition;
use attune_study::flow::current_step;
use attune_study::protocol::Questionnaire;
use attune_study::step_key::StepKey;
use axum::extract::{Path, State};
use axum::http::header;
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
        .route("/api/researcher/studies/{slug}/analysis", get(analysis))
}

fn study(app: &AppState, slug: &str) -> Result<std::sync::Arc<crate::StudyRuntime>, AppError> {
    app.studies.get(slug).cloned().ok_or_else(|| AppError::NotFound(format!("no study `{slug}`")))
}

async fn studies(State(app): State<AppState>, _: Researcher) -> Result<Json<Value>, AppError> {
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
    _: Researcher,
    Path(slug): Path<String>,
) -> Result<Json<Value>, AppError> {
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
                         "joined_ms": p.joined_ms, "finished_ms": p.finished_ms, "device": p.device, "screen": p.screen,
                         "step": step.summary(&s.protocol), "answered": answered }));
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
        .participant_by_number(s.id, number)
        .await?
        .ok_or_else(|| AppError::NotFound(format!("study `{slug}` has no participant {number}")))?;
    let answers = app.store.answers(p.id).await?;
    Ok((p, answers))
}

async fn answers(
    State(app): State<AppState>,
    _: Researcher,
    Path((slug, number)): Path<(String, i64)>,
) -> Result<Json<Value>, AppError> {
    let (p, answers) = participant_answers(&app, &slug, number).await?;
    Ok(Json(json!({ "study": slug, "participant": p.number, "external_id": p.external_id, "answers": answers })))
}

/// Response-time statistics (null when there are no times), defined as in the plots.
fn stats(v: Vec<f64>) -> Value {
    attune_study::stats::Summary::of(&v).map_or(Value::Null, |s| json!(s))
}

async fn response_times(
    State(app): State<AppState>,
    _: Researcher,
    Path(slug): Path<String>,
) -> Result<Json<Value>, AppError> {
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

async fn jobs(State(app): State<AppState>, _: Researcher, Path(slug): Path<String>) -> Result<Json<Value>, AppError> {
    let s = study(&app, &slug)?;
    let mut out = Vec::new();
    for p in app.store.participants(s.id).await? {
        for j in app.store.jobs(p.id).await? {
            out.push(json!({ "participant": p.number, "round": j.round, "n_answers": j.n_answers, "status": j.status.name(), "attempts": j.attempts }));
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
    _: Researcher,
    Path((slug, number)): Path<(String, i64)>,
) -> Result<Json<Value>, AppError> {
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
    _: Researcher,
    Path((slug, file)): Path<(String, String)>,
) -> Result<impl IntoResponse, AppError> {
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
    _: Researcher,
    Path((slug, file)): Path<(String, String)>,
) -> Result<impl IntoResponse, AppError> {
    let s = study(&app, &slug)?;
    let name = file.strip_suffix(".svg").ok_or_else(|| {
        let names: Vec<String> = crate::plots::PLOTS.iter().map(|p| format!("{p}.svg")).collect();
        AppError::NotFound(format!("no plot `{file}`: plots are {}", names.join(", ")))
    })?;
    let svg = crate::plots::plot(&app.store, &s, name).await?;
    Ok(([(header::CONTENT_TYPE, "image/svg+xml")], svg))
}

/// `GET .../analysis`: SUS, raw NASA-TLX, Likert items by model with a repeated-measures ANOVA
/// across models, and mean ranks, per round, over every participant so far.
async fn analysis(
    State(app): State<AppState>,
    _: Researcher,
    Path(slug): Path<String>,
) -> Result<Json<Value>, AppError> {
    use attune_study::analysis::{rm_anova, sus_score, tlx_raw};
    use attune_study::questionnaires::LIKERT_ITEMS;
    use attune_study::stats::mean_sd;
    use std::collections::HashMap;
    let s = study(&app, &slug)?;
    let people = app.store.participants(s.id).await?;
    let summary = |v: &[f64]| match mean_sd(v) {
        Some((mean, sd)) => json!({ "n": v.len(), "mean": mean, "sd": sd }),
        None => json!({ "n": 0 }),
    };
    // per participant: their completed steps' payloads by key
    let mut steps: Vec<(i64, HashMap<StepKey, Value>)> = Vec::new();
    for p in &people {
        let done = app.store.completed_steps(p.id).await?;
        let mut map = HashMap::new();
        for (k, v) in done {
            let key = k
                .parse::<StepKey>()
                .map_err(|e| AppError::Internal(format!("participant {}: stored {e}", p.number)))?;
            map.insert(key, serde_json::from_str(&v).unwrap_or(Value::Null));
        }
        steps.push((p.number, map));
    }
    let values =
        |v: &Value| -> Vec<i64> { v["values"].as_array().into_iter().flatten().filter_map(Value::as_i64).collect() };
    let mut rounds = Vec::new();
    for r in &s.protocol.rounds {
        let mut sus = Vec::new();
        let mut tlx = Vec::new();
        for (number, map) in &steps {
            let questionnaire = |q| map.get(&StepKey::Questionnaire { round: r.id.clone(), questionnaire: q });
            if let Some(score) = questionnaire(Questionnaire::Sus).and_then(|v| sus_score(&values(v))) {
                sus.push((*number, score));
            }
            if let Some(score) = questionnaire(Questionnaire::NasaTlx).and_then(|v| tlx_raw(&values(v))) {
                tlx.push((*number, score));
            }
        }
        let models: Vec<String> = r.models().iter().map(|m| m.name()).collect();
        // participant -> model -> Likert values, from the pages of this round
        let ratings: Vec<HashMap<String, Vec<i64>>> = steps
            .iter()
            .map(|(_, map)| {
                map.iter()
                    .filter(|(k, _)| matches!(k, StepKey::Likert { round, .. } if *round == r.id))
                    .filter_map(|(_, v)| Some((v["model"].as_str()?.to_string(), values(v))))
                    .collect()
            })
            .collect();
        let items: Vec<Value> = LIKERT_ITEMS
            .iter()
            .enumerate()
            .map(|(i, text)| {
                let by_model: serde_json::Map<String, Value> = models
                    .iter()
                    .map(|m| {
                        let v: Vec<f64> = ratings.iter().filter_map(|p| p.get(m)?.get(i).map(|&x| x as f64)).collect();
                        (m.clone(), summary(&v))
                    })
                    .collect();
                // subjects who rated every model on this item
                let rows: Vec<Vec<f64>> = ratings
                    .iter()
                    .filter_map(|p| models.iter().map(|m| p.get(m)?.get(i).map(|&x| x as f64)).collect())
                    .collect();
                json!({ "item": format!("S{}", i + 1), "text": text, "by_model": by_model, "anova": rm_anova(&rows) })
            })
            .collect();
        let mut ranks: HashMap<String, Vec<f64>> = HashMap::new();
        for (_, map) in &steps {
            if let Some(v) = map.get(&StepKey::Ranking { round: r.id.clone() }) {
                for e in v["ranks"].as_array().into_iter().flatten() {
                    if let (Some(m), Some(rank)) = (e["model"].as_str(), e["rank"].as_f64()) {
                        ranks.entry(m.to_string()).or_default().push(rank);
                    }
                }
            }
        }
        let ranking: serde_json::Map<String, Value> =
            models.iter().map(|m| (m.clone(), summary(ranks.get(m).map(Vec::as_slice).unwrap_or(&[])))).collect();
        let scores = |v: &[(i64, f64)]| {
            let only: Vec<f64> = v.iter().map(|x| x.1).collect();
            json!({ "summary": summary(&only), "by_participant": v.iter().map(|(p, s)| json!({ "participant": p, "score": s })).collect::<Vec<_>>() })
        };
        rounds.push(json!({ "round": r.id, "models": models, "sus": scores(&sus), "nasa_tlx_raw": scores(&tlx),
                            "likert": items, "ranking": ranking }));
    }
    Ok(Json(json!({ "study": slug, "participants": people.len(),
        "notes": "SUS 0-100; raw NASA-TLX 0-100 (mean subscale x 5); Likert 1-7 as given (S2 is negatively worded); one-way repeated-measures ANOVA across models per item, participants who rated every model, no sphericity correction; ranks 1 = best",
        "rounds": rounds })))
}
