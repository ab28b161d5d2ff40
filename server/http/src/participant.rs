//! The participant API: join, the current step, the current query, answers, step completions.

use crate::auth::ParticipantSession;
use crate::error::AppError;
use crate::{AppState, Session, hash_token, new_token};
use attune_sim::Answer;
use attune_store::{NewAnswer, NewParticipant, now_ms};
use attune_study::devices::Device;
use attune_study::flow::{Step, current_step};
use attune_study::protocol::ModelVariant;
use attune_study::questionnaires::{LIKERT_ITEMS, items, validate, validate_ranking};
use attune_study::step_key::StepKey;
use axum::extract::rejection::JsonRejection;
use axum::extract::{Path, Query, State};
use axum::http::StatusCode;
use axum::response::IntoResponse;
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::routing::{get, post};
use axum::{Json, Router};
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

/// The participant routes.
pub fn router() -> Router<AppState> {
    Router::new()
        .route("/api/health", get(|| async { Json(json!({ "ok": true })) }))
        .route("/api/studies/{slug}", get(study_info))
        .route("/api/studies/{slug}/join", post(join))
        .route("/api/session/step", get(step))
        .route("/api/session/events", get(events))
        .route("/api/session/query", get(query))
        .route("/api/session/answer", post(answer))
        .route("/api/session/steps", post(complete))
}

fn body<T>(b: Result<Json<T>, JsonRejection>) -> Result<T, AppError> {
    b.map(|Json(v)| v).map_err(|e| AppError::Rejected(e.status(), e.body_text()))
}

/// Body of a join.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Join {
    /// An id from the recruiting platform (e.g. a Prolific id), recorded with the participant.
    pub external_id: Option<String>,
    /// The kind of device joining, as the page decided it; needed where the study does not
    /// accept every kind.
    pub device: Option<Device>,
    /// The device's screen, recorded with the participant for the researcher.
    pub screen: Option<Screen>,
}

/// A screen as the page reports it: `screen.width` and `screen.height` (CSS pixels) and
/// `devicePixelRatio`.
#[derive(Clone, Copy, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Screen {
    /// CSS pixels.
    pub width: u32,
    /// CSS pixels.
    pub height: u32,
    /// Device pixels per CSS pixel.
    pub dpr: f64,
}

impl Screen {
    /// `WIDTHxHEIGHT@DENSITY`, as stored; refuses what no screen is.
    fn stored(&self) -> Result<String, AppError> {
        let side = 1..=100_000;
        let plausible = side.contains(&self.width) && side.contains(&self.height) && self.dpr > 0.0 && self.dpr <= 16.0;
        if !plausible {
            return Err(AppError::BadRequest(format!(
                "screen: {}x{} at {}x is not a screen (sides 1..=100000 CSS px, density up to 16)",
                self.width, self.height, self.dpr
            )));
        }
        Ok(format!("{}x{}@{}", self.width, self.height, (self.dpr * 1000.0).round() / 1000.0))
    }
}

/// What the join page needs before anyone joins: the title, and which devices may join (so a
/// participant on another one is told before consent, and nothing is stored for them).
#[derive(Debug, Serialize)]
pub struct StudyInfo {
    /// The study's slug.
    pub slug: String,
    /// Its title.
    pub title: String,
    /// The kinds of device that may join.
    pub devices: Vec<Device>,
    /// What to use instead, in words ("a desktop or laptop computer, or a tablet").
    pub devices_in_words: String,
}

async fn study_info(State(app): State<AppState>, Path(slug): Path<String>) -> Result<Json<StudyInfo>, AppError> {
    let study = app.studies.get(&slug).ok_or_else(|| AppError::NotFound(format!("no study `{slug}`")))?;
    let devices = &study.protocol.devices;
    Ok(Json(StudyInfo {
        slug: slug.clone(),
        title: study.protocol.title.clone(),
        devices: devices.devices().to_vec(),
        devices_in_words: devices.in_words(),
    }))
}

async fn join(
    State(app): State<AppState>,
    Path(slug): Path<String>,
    b: axum::body::Bytes,
) -> Result<(StatusCode, Json<Value>), AppError> {
    let study = app.studies.get(&slug).cloned().ok_or_else(|| AppError::NotFound(format!("no study `{slug}`")))?;
    // An empty body is a join with nothing to say; anything else must be the JSON of a join.
    let join: Join = if b.iter().all(u8::is_ascii_whitespace) {
        Join::default()
    } else {
        serde_json::from_slice(&b)
            .map_err(|e| AppError::Rejected(StatusCode::UNPROCESSABLE_ENTITY, format!("the join's body: {e}")))?
    };
    if let Some(x) = &join.external_id
        && (x.is_empty() || x.len() > 200 || x.chars().any(char::is_control))
    {
        return Err(AppError::BadRequest("external_id: must be 1-200 printable characters".into()));
    }
    // Checked before anything is stored: a refused device leaves no participant behind.
    let devices = &study.protocol.devices;
    match join.device {
        Some(d) if !devices.accepts(d) => {
            return Err(AppError::DeviceNotAccepted(format!(
                "this study cannot be done on a {d}; please open the link on {}",
                devices.in_words()
            )));
        }
        None if !devices.accepts_all() => {
            return Err(AppError::BadRequest(format!(
                "device: this study accepts only {}; say which device joins (desktop, tablet or phone)",
                devices.devices().iter().map(|d| d.name()).collect::<Vec<_>>().join(", ")
            )));
        }
        _ => {}
    }
    let token = new_token();
    let code: String = new_token().chars().take(10).collect::<String>().to_uppercase();
    let screen = join.screen.map(|s| s.stored()).transpose()?;
    let p = app
        .store
        .create_participant(&NewParticipant {
            study: study.id,
            token_hash: &hash_token(&token),
            external_id: join.external_id.as_deref(),
            device: join.device.map(Device::name),
            screen: screen.as_deref(),
            condition: "{}",
            completion_code: &code,
        })
        .await?;
    let condition = attune_study::counterbalance::Condition::assign(&study.protocol, p.number as u32);
    let condition_json = json!({
        "round_order": condition.round_order.iter().map(|&r| study.protocol.rounds[r].id.clone()).collect::<Vec<_>>(),
        "model_orders": condition.model_orders.iter().map(|o| o.iter().map(model_name).collect::<Vec<_>>()).collect::<Vec<_>>(),
    });
    app.store.set_condition(p.id, &condition_json.to_string()).await?;
    Ok((StatusCode::CREATED, Json(json!({ "token": token, "participant": p.number, "study": slug }))))
}

fn model_name(m: &ModelVariant) -> String {
    m.name()
}

/// The JSON a participant's browser renders for a step.
async fn step_view(app: &AppState, s: &Session) -> Result<Value, AppError> {
    let progress = app.progress(s).await?;
    let protocol = &s.study.protocol;
    let step = current_step(protocol, &s.condition, &progress);
    let round_info = |round: usize| {
        let r = &protocol.rounds[round];
        let position = s.condition.round_order.iter().position(|&x| x == round).unwrap_or(0);
        json!({ "id": r.id, "number": position + 1, "of": protocol.rounds.len(), "environment": r.environment.name(),
                "feature": r.feature.name(), "feature_name": r.feature_name, "context": r.context.name(),
                "context_values": r.context.discrete_values() })
    };
    let at = StepKey::of(protocol, &step).map(|k| k.to_string());
    let mut view = match step {
        Step::Consent => json!({ "kind": "consent", "title": protocol.title, "text": protocol.consent }),
        Step::Instructions { page } => json!({
            "kind": "instructions", "page": page, "pages": protocol.instruction_pages.len(),
            "text": protocol.instruction_pages[page],
            "example": if page + 1 == protocol.instruction_pages.len() {
                json!({ "environment": protocol.example.0.name(), "feature": protocol.example.1.name(), "text": protocol.example.2 })
            } else { Value::Null },
        }),
        Step::Preference { round } => {
            json!({ "kind": "preference", "round": round_info(round), "prompt": protocol.rounds[round].preference_prompt })
        }
        Step::Query { round, index } => json!({ "kind": "query", "round": round_info(round), "index": index,
            "total": protocol.rounds[round].queries, "prompt": protocol.rounds[round].prompt() }),
        Step::Questionnaire { round, questionnaire } => {
            let (list, lo, hi) = items(questionnaire);
            json!({ "kind": "questionnaire", "round": round_info(round), "questionnaire": questionnaire.name(), "items": list, "min": lo, "max": hi })
        }
        Step::Break { round } => {
            let r = &protocol.rounds[round];
            let jobs = app.store.jobs(s.participant.id).await?;
            let done = jobs.iter().filter(|j| j.round == r.id && j.status == attune_store::JobStatus::Done).count();
            json!({ "kind": "break", "round": round_info(round), "models_ready": done, "models_total": r.models_after.len() })
        }
        Step::Likert { round, position, .. } => {
            json!({ "kind": "likert", "round": round_info(round), "position": position,
            // Models are shown unlabeled: "Relationship 1..k" in the participant's order.
            "model_label": format!("Relationship {}", position + 1), "models": s.condition.model_orders[round].len(),
            "items": LIKERT_ITEMS, "min": 1, "max": 7 })
        }
        Step::Ranking { round } => {
            let k = s.condition.model_orders[round].len();
            json!({ "kind": "ranking", "round": round_info(round), "models": (1..=k).map(|i| format!("Relationship {i}")).collect::<Vec<_>>() })
        }
        Step::Done => {
            if s.participant.finished_ms.is_none() {
                app.store.finish_participant(s.participant.id).await?;
            }
            json!({ "kind": "done", "message": protocol.completion_message, "completion_code": s.participant.completion_code })
        }
    };
    // The key the step's completion is stored under: sent back with the completion so a retry is
    // recognised as one.
    if let Some(at) = at {
        view["at"] = json!(at);
    }
    Ok(view)
}

/// Query of `GET /api/session/step`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StepQuery {
    /// During a break, wait up to this long (ms, at most 30 s) for a model to finish before
    /// answering, so that a client learns of progress without polling.
    pub wait_ms: Option<u64>,
}

async fn step(
    State(app): State<AppState>,
    ParticipantSession(s): ParticipantSession,
    Query(q): Query<StepQuery>,
) -> Result<Json<Value>, AppError> {
    let wait = std::time::Duration::from_millis(q.wait_ms.unwrap_or(0).min(30_000));
    let deadline = tokio::time::Instant::now() + wait;
    loop {
        // Subscribe before looking, so a model finished in between still wakes us.
        let notified = app.jobs_done.notified();
        let view = step_view(&app, &s).await?;
        if view["kind"] != "break" || tokio::time::Instant::now() >= deadline {
            return Ok(Json(json!({ "step": view })));
        }
        let _ = tokio::time::timeout_at(deadline, notified).await;
    }
}

/// `GET /api/session/events`: Server-Sent Events, one `step` event now and another whenever the
/// step changes while the stream is open. Training finishing is what changes it without the
/// participant doing anything: the break screen listens here to show models becoming ready and to
/// move on the moment the last one is stored. (Browsers read it with `fetch`, which can send the
/// bearer token; a comment every 15 s keeps proxies from closing an idle stream.)
async fn events(
    State(app): State<AppState>,
    ParticipantSession(s): ParticipantSession,
) -> Result<impl IntoResponse, AppError> {
    let s = std::sync::Arc::new(s);
    // The stream ends after an error (the client reconnects, with its own backoff) and after
    // the finish page: nothing changes once a participant is done.
    let stream = futures_util::stream::unfold((app, s, None::<Value>, false), |(app, s, last, ended)| async move {
        if ended {
            return None;
        }
        loop {
            let jobs_done = app.jobs_done.clone();
            let notified = jobs_done.notified();
            let view = match step_view(&app, &s).await {
                Ok(v) => v,
                Err(e) => {
                    let event = Event::default().event("error").data(e.public_message());
                    return Some((Ok::<_, std::convert::Infallible>(event), (app, s, last, true)));
                }
            };
            if last.as_ref() != Some(&view) {
                let done = view["kind"] == "done";
                let event = Event::default().event("step").data(json!({ "step": view }).to_string());
                return Some((Ok(event), (app, s, Some(view), done)));
            }
            // A participant's own actions change the step too; re-reading every few seconds
            // keeps a second tab in step without a notification for every write.
            let _ = tokio::time::timeout(std::time::Duration::from_secs(5), notified).await;
        }
    });
    Ok(Sse::new(stream).keep_alive(KeepAlive::new().interval(std::time::Duration::from_secs(15))))
}

async fn query(
    State(app): State<AppState>,
    ParticipantSession(s): ParticipantSession,
) -> Result<Json<Value>, AppError> {
    let progress = app.progress(&s).await?;
    let Step::Query { round, index } = current_step(&s.study.protocol, &s.condition, &progress) else {
        return Err(AppError::Conflict(
            "the current step is not a query; GET /api/session/step says what it is".into(),
        ));
    };
    let r = &s.study.protocol.rounds[round];
    let served = app.store.mark_served(s.participant.id, &r.id, index as i64, now_ms()).await?;
    let (s1, s2) = &s.study.pairs[round][index];
    Ok(Json(json!({
        "round": r.id, "index": index, "total": r.queries, "prompt": r.prompt(),
        "environment": r.environment.name(), "feature": r.feature.name(), "context": r.context.name(),
        "states": [s1.state.to_array(), s2.state.to_array()], "served_ms": served,
    })))
}

/// Body of an answer.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AnswerBody {
    /// The round id of the query answered.
    pub round: String,
    /// Its index.
    pub index: usize,
    /// `state1`, `state2` or `equal`.
    pub answer: Answer,
    /// Response time measured in the browser (ms).
    pub client_ms: Option<i64>,
    /// Interaction events (state switches, camera moves), stored as given.
    #[serde(default)]
    pub events: Vec<Value>,
}

/// Most interaction events stored with one answer.
pub const MAX_EVENTS: usize = 2000;

async fn answer(
    State(app): State<AppState>,
    ParticipantSession(s): ParticipantSession,
    b: Result<Json<AnswerBody>, JsonRejection>,
) -> Result<Json<Value>, AppError> {
    let a = body(b)?;
    if a.events.len() > MAX_EVENTS {
        return Err(AppError::BadRequest(format!("events: at most {MAX_EVENTS} events per answer")));
    }
    if a.client_ms.is_some_and(|ms| !(0..=86_400_000).contains(&ms)) {
        return Err(AppError::BadRequest("client_ms: must be between 0 and 86400000".into()));
    }
    let protocol = &s.study.protocol;
    let round = protocol
        .rounds
        .iter()
        .position(|r| r.id == a.round)
        .ok_or_else(|| AppError::NotFound(format!("round: no round `{}`", a.round)))?;
    let r = &protocol.rounds[round];
    if a.index >= r.queries {
        return Err(AppError::NotFound(format!("index: round `{}` has {} queries", r.id, r.queries)));
    }
    let progress = app.progress(&s).await?;
    let current = current_step(protocol, &s.condition, &progress);
    let already = a.index < progress.rounds[round].answered;
    if !already && current != (Step::Query { round, index: a.index }) {
        return Err(AppError::Conflict(format!("query {} of round `{}` is not the current query", a.index, r.id)));
    }
    let served = app.store.mark_served(s.participant.id, &r.id, a.index as i64, now_ms()).await?;
    let record = NewAnswer {
        participant: s.participant.id,
        round: r.id.clone(),
        query_index: a.index as i64,
        answer: a.answer.name().into(),
        server_ms: (now_ms() - served).max(0),
        client_ms: a.client_ms,
        events: serde_json::to_string(&a.events).map_err(|e| AppError::Internal(e.to_string()))?,
    };
    // The round's last answer queues its training jobs in the same transaction.
    let jobs: Vec<i64> =
        if a.index + 1 == r.queries { r.models_after.iter().map(|&n| n as i64).collect() } else { Vec::new() };
    // Stored (and synced) before the acknowledgement; a repeat returns the first record.
    let ack = app.store.record_answer(&record, &jobs).await?;
    if !jobs.is_empty() {
        app.jobs_queued.notify_waiters();
    }
    Ok(Json(json!({ "acknowledged": true, "answer": ack, "step": step_view(&app, &s).await? })))
}

/// Body of a step completion.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Completion {
    /// The step's kind, as `GET /api/session/step` gave it.
    pub kind: String,
    /// Free text (the written preference).
    pub text: Option<String>,
    /// Values (questionnaire items, Likert items, ranks in model order).
    pub values: Option<Vec<i64>>,
    /// The step's `at` as `GET /api/session/step` gave it. With it, a repeat of a completion that
    /// was already stored (a retry after a lost response) is acknowledged again instead of being
    /// taken for the next step of the same kind (the next model's Likert page, say).
    pub at: Option<String>,
}

/// Longest written preference accepted (characters).
pub const MAX_TEXT: usize = 5000;

async fn complete(
    State(app): State<AppState>,
    ParticipantSession(s): ParticipantSession,
    b: Result<Json<Completion>, JsonRejection>,
) -> Result<Json<Value>, AppError> {
    let c = body(b)?;
    let protocol = &s.study.protocol;
    let progress = app.progress(&s).await?;
    let current = current_step(protocol, &s.condition, &progress);
    let current_key = StepKey::of(protocol, &current);
    let at = match &c.at {
        Some(at) => Some(at.parse::<StepKey>().map_err(|e| AppError::BadRequest(format!("at: {e}")))?),
        None => None,
    };
    if let Some(at) = &at
        && current_key.as_ref() != Some(at)
    {
        let done = app.store.completed_steps(s.participant.id).await?;
        let at_text = at.to_string();
        if done.iter().any(|(k, _)| *k == at_text) {
            return Ok(Json(json!({ "acknowledged": true, "repeat": true, "step": step_view(&app, &s).await? })));
        }
        return Err(AppError::Conflict(format!(
            "at: `{at}` is not the current step; GET /api/session/step says what it is"
        )));
    }
    let values = || c.values.clone().ok_or_else(|| AppError::BadRequest("values: required for this step".into()));
    let payload = match (&current, c.kind.as_str()) {
        (Step::Consent, "consent") | (Step::Instructions { .. }, "instructions") => json!({}),
        (Step::Preference { .. }, "preference") => {
            let text = c.text.clone().unwrap_or_default();
            if text.trim().is_empty() || text.chars().count() > MAX_TEXT {
                return Err(AppError::BadRequest(format!(
                    "text: the written preference must have 1-{MAX_TEXT} characters"
                )));
            }
            json!({ "text": text })
        }
        (Step::Questionnaire { questionnaire, .. }, "questionnaire") => {
            let v = values()?;
            let (list, lo, hi) = items(*questionnaire);
            validate(&v, list.len(), lo, hi, questionnaire.name()).map_err(AppError::BadRequest)?;
            json!({ "values": v })
        }
        (Step::Likert { model, .. }, "likert") => {
            let v = values()?;
            validate(&v, LIKERT_ITEMS.len(), 1, 7, "likert").map_err(AppError::BadRequest)?;
            json!({ "model": model_name(model), "values": v })
        }
        (Step::Ranking { round }, "ranking") => {
            let v = values()?;
            let order = &s.condition.model_orders[*round];
            validate_ranking(&v, order.len()).map_err(AppError::BadRequest)?;
            let ranked: Vec<Value> =
                order.iter().zip(&v).map(|(m, r)| json!({ "model": model_name(m), "rank": r })).collect();
            json!({ "ranks": ranked })
        }
        (_, kind) => {
            return Err(AppError::Conflict(format!(
                "`{kind}` is not the current step; GET /api/session/step says what it is"
            )));
        }
    };
    let key = current_key.ok_or_else(|| AppError::Internal("a completed step without a key".into()))?;
    app.store.complete_step(s.participant.id, &key.to_string(), &payload.to_string()).await?;
    Ok(Json(json!({ "acknowledged": true, "step": step_view(&app, &s).await? })))
}
