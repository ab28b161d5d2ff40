//! The participant API: join, the current step, the current query, answers, step completions.

mod answer;
mod completion;
mod join;

pub use answer::*;
pub use completion::*;
pub use join::*;

use crate::auth::ParticipantSession;
use crate::error::AppError;
use crate::extract::{Json, Path, Query};
use crate::{AppState, Session, hash_token, new_token};
use attune_service::ending;
use attune_service::enrolment::{self, Enrolled, JoinRefused};
use attune_sim::{Answer, BaseFeature, ContextElement, Environment};
use attune_store::AnswerRecord;
use attune_store::NewAnswer;
use attune_study::completion::CompletionError;
use attune_study::devices::Device;
use attune_study::flow::StepKind;
use attune_study::flow::{Progress, Step, current_step};
use attune_study::outcome::{CompletionCode, Outcome, RedirectValues};
use attune_study::protocol::{Enrolment, RoundId};
use attune_study::screen::{self, EndPage, QuizTry, StepScreen, Stored};
use attune_study::step_key::StepKey;
use attune_study::step_payload::{BehaviourEvent, RewardVariant, StepPayload};
use axum::extract::State;
use axum::http::StatusCode;
use axum::response::IntoResponse;
use axum::response::sse::{Event, KeepAlive, Sse};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use utoipa::{IntoParams, ToSchema};
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

/// The participant routes, each registered with its OpenAPI operation.
pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(health))
        .routes(routes!(study_info))
        .routes(routes!(join::join))
        .routes(routes!(join::screened_out))
        .routes(routes!(join::decline))
        .routes(routes!(join::withdraw))
        .routes(routes!(step))
        .routes(routes!(events))
        .routes(routes!(answer::query))
        .routes(routes!(answer::reward_query))
        .routes(routes!(answer::answer))
        .routes(routes!(completion::complete))
}

/// The answer of `GET /api/health`.
#[derive(Debug, Serialize, ToSchema)]
pub struct Health {
    /// Always true: the server answers.
    pub ok: bool,
}

/// Liveness.
#[utoipa::path(get, path = "/api/health", tag = "participant", responses((status = OK, description = "The server answers", body = Health)))]
async fn health() -> Json<Health> {
    Json(Health { ok: true })
}

/// What the join page needs before anyone joins: the title, and which devices may join (so a
/// participant on another one is told before consent, and nothing is stored for them).
#[derive(Debug, Serialize, ToSchema)]
pub struct StudyInfo {
    /// The study's slug.
    pub slug: String,
    /// Its title.
    pub title: String,
    /// The kinds of device that may join.
    pub devices: Vec<Device>,
    /// What to use instead, in words ("a desktop or laptop computer, or a tablet").
    pub devices_in_words: String,
    /// Whether it takes new participants.
    pub enrolment: EnrolmentState,
}

/// Whether a study takes new participants (those enrolled always come back).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum EnrolmentState {
    /// New participants may join.
    Open,
    /// The study has all the participants its protocol enrols.
    Full,
    /// The researcher closed the study to new participants.
    Closed,
}

/// A study's title and the devices it accepts, for the join page.
#[utoipa::path(get, path = "/api/studies/{slug}", tag = "participant",
    params(("slug" = String, Path, description = "The study's slug", example = "demo")),
    responses((status = OK, description = "The study", body = StudyInfo)))]
async fn study_info(State(app): State<AppState>, Path(slug): Path<String>) -> Result<Json<StudyInfo>, AppError> {
    let study = app.studies.get(slug.as_str()).ok_or_else(|| AppError::NotFound(format!("no study `{slug}`")))?;
    let devices = &study.protocol.devices;
    let enrolment = match study.protocol.enrolment {
        Enrolment::Closed => EnrolmentState::Closed,
        Enrolment::Open { max_participants: None } => EnrolmentState::Open,
        Enrolment::Open { max_participants: Some(cap) } => {
            let held = app.store.places_held(study.id, study.protocol.idle_after.as_millis() as i64).await?;
            if held >= i64::from(cap) { EnrolmentState::Full } else { EnrolmentState::Open }
        }
    };
    Ok(Json(StudyInfo {
        slug: slug.clone(),
        title: study.protocol.title.clone(),
        devices: devices.devices().to_vec(),
        devices_in_words: devices.in_words(),
        enrolment,
    }))
}

/// 409 `study_ended` for a participant whose part has ended, whose time has just run out, or
/// whose failed checks end it (which ends it now): nothing more is taken from them.
async fn ended_or_out_of_time(app: &AppState, s: &Session, step: &Step) -> Result<(), AppError> {
    let ended = app.store.ending_of(s.participant.id).await?.is_some();
    if ended {
        return Err(attune_store::StoreError::Ended.into());
    }
    let ends = match step {
        Step::Stopped { outcome } => Some(*outcome),
        _ if ending::out_of_time(&app.store, s, step).await? => Some(Outcome::TimedOut),
        _ => None,
    };
    if let Some(outcome) = ends {
        end_participation(app, s, outcome).await?;
        return Err(attune_store::StoreError::Ended.into());
    }
    Ok(())
}

impl utoipa::PartialSchema for Confirmed {
    fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
        use utoipa::openapi::schema::{ObjectBuilder, Type};
        ObjectBuilder::new()
            .schema_type(Type::Boolean)
            .enum_values(Some([true]))
            .description(Some("`true`: the participant confirmed"))
            .into()
    }
}

/// Ends the participant's part with `outcome` (the first ending stands: a second returns it) and
/// forgets their cached session, so this process takes nothing more from them at once.
pub(crate) async fn end_participation(
    app: &AppState,
    s: &Session,
    outcome: Outcome,
) -> Result<attune_store::Ending, AppError> {
    let ending = ending::end(&app.store, s, outcome).await?;
    app.forget_sessions_of(s.participant.id);
    Ok(ending)
}

/// The end page of a participant whose part has ended, as the step view.
fn end_view(s: &Session, ending: attune_store::Ending) -> StepView {
    let page = ending::end_page(s, ending);
    StepView { screen: page.screen(), at: None, resume_code: None, time_left_ms: None, warning_ms: None }
}

/// The current step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct StepView {
    /// What to show.
    #[serde(flatten)]
    pub screen: StepScreen,
    /// The key the step's completion is stored under, for steps that are completed: sent back
    /// with the completion, so a retry is recognised as one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub at: Option<StepKey>,
    /// What the participant enters on another device to continue there; absent once they have
    /// finished (no other device may resume them then).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub resume_code: Option<String>,
    /// Time left before the study's time limit ends it (ms), for a study with a limit; the page
    /// counts down from here.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub time_left_ms: Option<i64>,
    /// How long before the limit the page warns (ms), with `time_left_ms`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub warning_ms: Option<i64>,
}

/// `{ "step": ... }`: the answer of `GET /api/session/step` and the data of each `step` event.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct CurrentStep {
    /// The current step.
    pub step: StepView,
}

/// The view a participant's browser renders for their current step.
async fn step_view(app: &AppState, s: &Session) -> Result<StepView, AppError> {
    // Read now, not from the session: it may have ended in another request or process.
    if let Some(ending) = app.store.ending_of(s.participant.id).await? {
        return Ok(end_view(s, ending));
    }
    let progress = app.progress(s).await?;
    let protocol = &s.study.protocol;
    let step = current_step(protocol, &s.condition, &progress);
    if ending::out_of_time(&app.store, s, &step).await? {
        let ending = end_participation(app, s, Outcome::TimedOut).await?;
        return Ok(end_view(s, ending));
    }
    let ends = match step {
        Step::Done => Some(Outcome::Completed),
        Step::Stopped { outcome } => Some(outcome),
        _ => None,
    };
    if let Some(outcome) = ends {
        let ending = end_participation(app, s, outcome).await?;
        return Ok(end_view(s, ending));
    }
    let stored = stored_for(app, s, &progress, &step).await?;
    let screen = screen::screen(protocol, &s.condition, &progress, &step, stored)
        .map_err(|e| AppError::Internal(format!("the screen of {step:?}: {e}")))?;
    let time_left_ms = ending::deadline_ms(s).map(|d| (d - app.store.now_ms()).max(0));
    let warning_ms = protocol.time_limit.map(|l| attune_study::protocol::warning_before(l).as_millis() as i64);
    let at = StepKey::of(protocol, &step);
    Ok(StepView { screen, at, resume_code: Some(s.participant.resume_code.clone()), time_left_ms, warning_ms })
}

/// What the store knows that the screen of `step` shows ([`screen::Stored`]).
async fn stored_for(app: &AppState, s: &Session, progress: &Progress, step: &Step) -> Result<Stored, AppError> {
    let protocol = &s.study.protocol;
    let mut stored = Stored::default();
    match *step {
        Step::Break { round } => {
            let r = protocol.rounds[round].as_done(progress.rounds[round].warm);
            let jobs = app.store.jobs(s.participant.id).await?;
            stored.models_ready =
                jobs.iter().filter(|j| j.round == r.id && j.status == attune_store::JobStatus::Done).count();
        }
        Step::Comprehension { attempt } if attempt > 0 => {
            let steps = app.store.completed_steps(s.participant.id).await?;
            stored.last_try = steps.into_iter().rev().find_map(|(k, payload)| match (k, payload) {
                (StepKey::Comprehension { .. }, StepPayload::Quiz { chosen, wrong }) => Some(QuizTry { chosen, wrong }),
                _ => None,
            });
        }
        Step::AttentionCheck { round, check } => {
            let after = protocol.rounds[round].attention_checks[check].after;
            let (s1, s2) = attune_service::active::check_pair(&app.store, s, round, after).await?;
            stored.check_states = Some([s1.to_array().to_vec(), s2.to_array().to_vec()]);
        }
        Step::Behaviour { round, context } => {
            let rewards = attune_service::reward_round::rewards_of(app, s.participant.id, round, &s.study).await?;
            let pair = rewards.behaviours.get(context).ok_or_else(|| {
                AppError::Internal(format!(
                    "the rewards of round `{}` have no context {context}",
                    protocol.reward_rounds[round].id
                ))
            })?;
            let first = s.condition.shown_first(round, context);
            let waypoints = |v: RewardVariant| {
                let t = match v {
                    RewardVariant::Calibrated => &pair.calibrated,
                    RewardVariant::Comparison => &pair.comparison,
                };
                t.waypoints.iter().map(|w| w.to_array().to_vec()).collect()
            };
            stored.behaviours = Some([waypoints(first), waypoints(first.other())]);
        }
        _ => {}
    }
    Ok(stored)
}

/// Query of `GET /api/session/step`.
#[derive(Debug, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct StepQuery {
    /// During a break (a feature round's or a reward round's), wait up to this long (ms, at most
    /// 30 s) for a job to finish before answering, so that a client learns of progress without
    /// polling.
    #[param(minimum = 0, maximum = 30_000)]
    pub wait_ms: Option<u64>,
}

/// Longest a step request waits for a model during a break (ms).
pub const MAX_WAIT_MS: u64 = 30_000;

/// The current step; during a break, `wait_ms` long-polls for a model to finish.
#[utoipa::path(get, path = "/api/session/step", tag = "participant", params(StepQuery),
    security(("session" = [])), responses((status = OK, description = "The current step", body = CurrentStep)))]
async fn step(
    State(app): State<AppState>,
    ParticipantSession(s): ParticipantSession,
    Query(q): Query<StepQuery>,
) -> Result<Json<CurrentStep>, AppError> {
    let wait_ms = q.wait_ms.unwrap_or(0);
    if wait_ms > MAX_WAIT_MS {
        return Err(AppError::BadRequest(format!("wait_ms: at most {MAX_WAIT_MS}")));
    }
    let wait = std::time::Duration::from_millis(wait_ms);
    let deadline = tokio::time::Instant::now() + wait;
    loop {
        // Subscribe before looking, so a model finished in between still wakes us.
        let notified = app.jobs_done.notified();
        let step = step_view(&app, &s).await?;
        let waiting = matches!(step.screen, StepScreen::Break { .. } | StepScreen::RewardBreak { .. });
        if !waiting || tokio::time::Instant::now() >= deadline {
            return Ok(Json(CurrentStep { step }));
        }
        tokio::select! {
            _ = tokio::time::timeout_at(deadline, notified) => {}
            // A stopping server answers now; the client asks the next server.
            _ = app.stopping() => return Ok(Json(CurrentStep { step: step_view(&app, &s).await? })),
        }
    }
}

/// Server-Sent Events: one `step` event now and another whenever the step changes while the
/// stream is open. Training finishing is what changes it without the participant doing
/// anything: the break screen listens here to show models becoming ready and to move on the
/// moment the last one is stored. (Browsers read it with `fetch`, which can send the bearer
/// token; a comment every 15 s keeps proxies from closing an idle stream.)
#[utoipa::path(get, path = "/api/session/events", tag = "participant", security(("session" = [])),
    responses((status = OK, content_type = "text/event-stream",
        description = "`step` events, each `{step}` as `GET /api/session/step` gives it; an `error` event ends the stream")))]
async fn events(
    State(app): State<AppState>,
    headers: axum::http::HeaderMap,
    ParticipantSession(s): ParticipantSession,
) -> Result<impl IntoResponse, AppError> {
    let token = std::sync::Arc::new(crate::bearer(&headers)?);
    let slot = app.streams.take(
        crate::limits::StreamKind::Events,
        &format!("participant-{}", s.participant.id),
        &app.limits,
    )?;
    let s = std::sync::Arc::new(s);
    // The stream ends after an error (the client reconnects, with its own backoff) and after
    // the finish page: nothing changes once a participant is done.
    let ended_jobs = app.jobs_ended.subscribe();
    let state = (app, s, None::<StepView>, false, (slot, ended_jobs, token));
    let stream = futures_util::stream::unfold(state, |(app, s, last, ended, mut held)| async move {
        if ended {
            return None;
        }
        loop {
            // A token replaced by a resumed join (another device) ends the stream within one
            // wait below: steps, the completion code among them, go to the session's holder only.
            if !app.session_of_token(&held.2).await.is_ok_and(|now| now.participant.id == s.participant.id) {
                let event = Event::default().event("closing").data("this session goes on elsewhere; it ended here");
                return Some((Ok(event), (app, s, last, true, held)));
            }
            let step = match step_view(&app, &s).await {
                Ok(v) => v,
                Err(e) => {
                    let event = Event::default().event("error").data(e.public_message());
                    return Some((Ok::<_, std::convert::Infallible>(event), (app, s, last, true, held)));
                }
            };
            if last.as_ref() != Some(&step) {
                let done = matches!(step.screen, StepScreen::Done { .. });
                let current = CurrentStep { step };
                let event = match Event::default().event("step").json_data(&current) {
                    Ok(event) => event,
                    Err(e) => {
                        let message = AppError::Internal(e.to_string()).public_message();
                        return Some((Ok(Event::default().event("error").data(message)), (app, s, last, true, held)));
                    }
                };
                return Some((Ok(event), (app, s, Some(current.step), done, held)));
            }
            // A participant's own actions change the step too; re-reading every few seconds
            // keeps a second tab in step without a notification for every write.
            // Only this participant's jobs wake the stream: a finished job costs the others a
            // comparison, not a read of the store.
            let participant = s.participant.id;
            let mine = async {
                loop {
                    match held.1.recv().await {
                        Ok(p) if p == participant => return,
                        Ok(_) => continue,
                        // Missed some (a burst): read the step to be safe.
                        Err(tokio::sync::broadcast::error::RecvError::Lagged(_)) => return,
                        Err(tokio::sync::broadcast::error::RecvError::Closed) => std::future::pending().await,
                    }
                }
            };
            tokio::select! {
                _ = tokio::time::timeout(CREDENTIAL_RECHECK, mine) => {}
                // The stream ends with a hint to reconnect (to this server once it is back, or
                // to another behind the same address).
                _ = app.stopping() => {
                    let event = Event::default().event("closing").retry(RECONNECT_AFTER).data("the server is restarting; reconnect");
                    return Some((Ok(event), (app, s, last, true, held)));
                }
            }
        }
    });
    Ok(Sse::new(stream).keep_alive(KeepAlive::new().interval(std::time::Duration::from_secs(15))))
}

/// How often an open stream (events, renders) checks that its token still holds: a token replaced
/// or revoked loses its streams within this (and the cache's [`crate::SESSION_TTL`] in another
/// process sharing the database).
pub const CREDENTIAL_RECHECK: std::time::Duration = std::time::Duration::from_secs(5);

/// How long a client waits before reconnecting to a stream the server ended while stopping.
pub const RECONNECT_AFTER: std::time::Duration = std::time::Duration::from_secs(1);
