//! The researcher API, behind a researcher token (created with `attune researcher-token`, never
//! shown to participants): studies, participants and their progress, answers with response
//! times, response-time statistics, training jobs, and exports (CSV and JSON Lines of every
//! participant's answers).

use crate::server::error::AppError;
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
use std::fmt::Write as _;

/// The researcher routes.
pub fn router() -> Router<AppState> {
    Router::new()
        .route("/api/researcher/studies", get(studies))
        .route("/api/researcher/studies/{slug}/participants", get(participants))
        .route("/api/researcher/studies/{slug}/participants/{number}/answers", get(answers))
        .route("/api/researcher/studies/{slug}/response-times", get(response_times))
        .route("/api/researcher/studies/{slug}/jobs", get(jobs))
        .route("/api/researcher/studies/{slug}/export/answers.csv", get(export_csv))
        .route("/api/researcher/studies/{slug}/export/answers.jsonl", get(export_jsonl))
        .route("/api/researcher/studies/{slug}/export/bundle.zip", get(export_bundle))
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
                         "rounds": s.protocol.rounds.iter().map(|r| json!({ "id": r.id, "queries": r.queries })).collect::<Vec<_>>() }));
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

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) { format!("\"{}\"", s.replace('"', "\"\"")) } else { s.to_string() }
}

async fn export_csv(
    State(app): State<AppState>,
    headers: HeaderMap,
    Path(slug): Path<String>,
) -> Result<impl IntoResponse, AppError> {
    authorize(&app, &headers).await?;
    let mut out =
        String::from("study,participant,external_id,round,query_index,answer,server_ms,client_ms,answered_ms\n");
    for (p, a) in all_answers(&app, &slug).await? {
        let _ = writeln!(
            out,
            "{},{},{},{},{},{},{},{},{}",
            csv_field(&slug),
            p.number,
            csv_field(p.external_id.as_deref().unwrap_or("")),
            csv_field(&a.round),
            a.query_index,
            a.answer,
            a.server_ms,
            a.client_ms.map(|c| c.to_string()).unwrap_or_default(),
            a.answered_ms
        );
    }
    Ok(([(header::CONTENT_TYPE, "text/csv; charset=utf-8")], out))
}

async fn export_jsonl(
    State(app): State<AppState>,
    headers: HeaderMap,
    Path(slug): Path<String>,
) -> Result<impl IntoResponse, AppError> {
    authorize(&app, &headers).await?;
    let mut out = String::new();
    for (p, a) in all_answers(&app, &slug).await? {
        let line = json!({ "study": slug, "participant": p.number, "external_id": p.external_id, "answer": a });
        out.push_str(&line.to_string());
        out.push('\n');
    }
    Ok(([(header::CONTENT_TYPE, "application/x-ndjson")], out))
}

/// Column descriptions of the bundle's tables (the data dictionary in its manifest).
const DICTIONARY: &[(&str, &[(&str, &str)])] = &[
    (
        "participants.csv",
        &[
            ("participant", "join order within the study, 0-based; what the counterbalancing is keyed on"),
            ("external_id", "the id given in the join link (e.g. a Prolific id), empty if none"),
            ("condition", "JSON: the round order and, per round, the order the unlabeled models were shown in"),
            ("completion_code", "the code shown on the finish page"),
            ("joined_ms", "join time, Unix milliseconds"),
            ("finished_ms", "time the finish page was first shown, Unix milliseconds, empty if not finished"),
        ],
    ),
    (
        "answers.csv",
        &[
            ("participant", "join order within the study"),
            ("round", "round id of the protocol"),
            ("query_index", "0-based index of the query in the round (the same state pair for every participant)"),
            ("answer", "state1, state2 or equal"),
            ("server_ms", "response time measured by the server: first serving of the query to the stored answer"),
            ("client_ms", "response time reported by the browser"),
            ("answered_ms", "time the answer was stored, Unix milliseconds"),
        ],
    ),
    (
        "steps.csv",
        &[
            ("participant", "join order within the study"),
            (
                "step",
                "consent, instructions:PAGE, preference:ROUND, questionnaire:ROUND:NAME, likert:ROUND:POSITION, ranking:ROUND",
            ),
            (
                "payload",
                "JSON as submitted: {text} for preferences, {values} for questionnaires (SUS 1-5, NASA-TLX 0-20), {model, values} for Likert (1-7, S2 negatively worded, stored as given), {ranks} for rankings",
            ),
        ],
    ),
    (
        "jobs.csv",
        &[
            ("participant", "join order within the study"),
            ("round", "round id"),
            ("n_answers", "the model is trained on the round's first n answers"),
            ("status", "queued, running, done or failed"),
            ("attempts", "how many times a worker claimed it"),
        ],
    ),
    (
        "models.jsonl",
        &[(
            "participant, round, n_answers, model",
            "one line per learned calibrated feature; model is the full network with its provenance",
        )],
    ),
];

async fn export_bundle(
    State(app): State<AppState>,
    headers: HeaderMap,
    Path(slug): Path<String>,
) -> Result<impl IntoResponse, AppError> {
    authorize(&app, &headers).await?;
    let s = study(&app, &slug)?;
    let people = app.store.participants(s.id).await?;
    let mut participants = String::from("participant,external_id,condition,completion_code,joined_ms,finished_ms\n");
    let mut answers = String::from("participant,round,query_index,answer,server_ms,client_ms,answered_ms\n");
    let mut steps = String::from("participant,step,payload\n");
    let mut jobs = String::from("participant,round,n_answers,status,attempts\n");
    let mut models = String::new();
    let mut n_answers = 0;
    for p in &people {
        let _ = writeln!(
            participants,
            "{},{},{},{},{},{}",
            p.number,
            csv_field(p.external_id.as_deref().unwrap_or("")),
            csv_field(&p.condition),
            p.completion_code,
            p.joined_ms,
            p.finished_ms.map(|f| f.to_string()).unwrap_or_default()
        );
        for a in app.store.answers(p.id).await? {
            n_answers += 1;
            let client = a.client_ms.map(|c| c.to_string()).unwrap_or_default();
            let _ = writeln!(
                answers,
                "{},{},{},{},{},{},{}",
                p.number,
                csv_field(&a.round),
                a.query_index,
                a.answer,
                a.server_ms,
                client,
                a.answered_ms
            );
        }
        for (step, payload) in app.store.completed_steps(p.id).await? {
            let _ = writeln!(steps, "{},{},{}", p.number, csv_field(&step), csv_field(&payload));
        }
        for j in app.store.jobs(p.id).await? {
            let _ = writeln!(jobs, "{},{},{},{},{}", p.number, csv_field(&j.round), j.n_answers, j.status, j.attempts);
        }
        for (round, n, model) in app.store.models(p.id).await? {
            let model: Value = serde_json::from_str(&model).unwrap_or(Value::Null);
            models.push_str(
                &json!({ "participant": p.number, "round": round, "n_answers": n, "model": model }).to_string(),
            );
            models.push('\n');
        }
    }
    let dictionary: Value = DICTIONARY
        .iter()
        .map(|(file, cols)| {
            (file.to_string(), cols.iter().map(|(c, d)| json!({ "column": c, "meaning": d })).collect::<Value>())
        })
        .collect::<serde_json::Map<_, _>>()
        .into();
    let manifest = json!({
        "study": slug, "title": s.protocol.title, "seed": s.protocol.seed,
        "software": format!("attune {}", env!("CARGO_PKG_VERSION")),
        "exported_ms": attune_store::now_ms(),
        "participants": people.len(), "answers": n_answers,
        "files": ["manifest.json", "protocol.toml", "participants.csv", "answers.csv", "steps.csv", "jobs.csv", "models.jsonl"],
        "dictionary": dictionary,
    });
    let files: [(&str, &str); 7] = [
        ("manifest.json", &serde_json::to_string_pretty(&manifest).map_err(|e| AppError::Internal(e.to_string()))?),
        ("protocol.toml", &s.protocol.source),
        ("participants.csv", &participants),
        ("answers.csv", &answers),
        ("steps.csv", &steps),
        ("jobs.csv", &jobs),
        ("models.jsonl", &models),
    ];
    let mut buf = std::io::Cursor::new(Vec::new());
    {
        let mut zip = zip::ZipWriter::new(&mut buf);
        let options = zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Deflated);
        for (name, content) in files {
            zip.start_file(name, options).map_err(|e| AppError::Internal(e.to_string()))?;
            std::io::Write::write_all(&mut zip, content.as_bytes()).map_err(|e| AppError::Internal(e.to_string()))?;
        }
        zip.finish().map_err(|e| AppError::Internal(e.to_string()))?;
    }
    let disposition = format!("attachment; filename=\"{slug}-bundle.zip\"");
    Ok((
        [(header::CONTENT_TYPE, "application/zip".to_string()), (header::CONTENT_DISPOSITION, disposition)],
        buf.into_inner(),
    ))
}
