//! The participant API: join, the current step, the current query, answers, step completions.

use crate::auth::ParticipantSession;
use crate::error::AppError;
use crate::extract::{Json, Path, Query};
use crate::{AppState, Session, hash_token, new_token};
use attune_service::enrolment::{self, Enrolled, JoinRefused};
use attune_sim::{Answer, BaseFeature, ContextElement, Environment};
use attune_store::AnswerRecord;
use attune_store::{NewAnswer, NewParticipant, now_ms};
use attune_study::completion::CompletionError;
use attune_study::devices::Device;
use attune_study::flow::StepKind;
use attune_study::flow::{Progress, Step, current_step};
use attune_study::outcome::{CompletionCode, Outcome, RedirectValues};
use attune_study::protocol::{Enrolment, ModelVariant, RoundId};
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
        .routes(routes!(join))
        .routes(routes!(screened_out))
        .routes(routes!(decline))
        .routes(routes!(withdraw))
        .routes(routes!(step))
        .routes(routes!(events))
        .routes(routes!(query))
        .routes(routes!(reward_query))
        .routes(routes!(answer))
        .routes(routes!(complete))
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

/// Body of a join.
#[derive(Debug, Default, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Join {
    /// An id from the recruiting platform (e.g. a Prolific id), recorded with the participant:
    /// 1-200 characters, none of them a control character.
    #[schema(min_length = 1, max_length = 200, pattern = r"^[^\u0000-\u001f\u007f-\u009f]*$")]
    pub external_id: Option<String>,
    /// The recruiting platform's id of the study (Prolific's `STUDY_ID`), recorded with the
    /// participant so that their submission can be matched to its record: 1-200 printable
    /// characters.
    #[schema(min_length = 1, max_length = 200, pattern = r"^[^\u0000-\u001f\u007f-\u009f]*$")]
    pub study_id: Option<String>,
    /// The recruiting platform's id of this submission (Prolific's `SESSION_ID`): 1-200
    /// printable characters.
    #[schema(min_length = 1, max_length = 200, pattern = r"^[^\u0000-\u001f\u007f-\u009f]*$")]
    pub session_id: Option<String>,
    /// A key the page made for this join (32-100 letters, digits, `-` or `_`, at least 128
    /// random bits): a join repeated with it and the same `external_id` (a retry after a lost
    /// response, a reload mid-join) returns the participant it enrolled instead of enrolling
    /// another, until they give consent. The server keeps only its keyed hash.
    #[schema(min_length = 32, max_length = 100, pattern = r"^[A-Za-z0-9_-]+$")]
    pub join_key: Option<String>,
    /// The participant's resume code, to continue on this device a study that `external_id`
    /// joined on another (1-40 letters, digits, spaces or `-`; case and separators do not matter).
    #[schema(min_length = 1, max_length = 40, pattern = r"^[A-Za-z0-9 -]+$")]
    pub resume_code: Option<String>,
    /// The kind of device joining, as the page decided it; needed where the study does not
    /// accept every kind.
    pub device: Option<Device>,
    /// The device's screen, recorded with the participant for the researcher.
    pub screen: Option<Screen>,
}

/// A screen as the page reports it: `screen.width` and `screen.height` (CSS pixels) and
/// `devicePixelRatio`.
#[derive(Clone, Copy, Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Screen {
    /// CSS pixels.
    #[schema(minimum = 1, maximum = 100_000)]
    #[serde(deserialize_with = "crate::json_integer::pixels")]
    pub width: u32,
    /// CSS pixels.
    #[schema(minimum = 1, maximum = 100_000)]
    #[serde(deserialize_with = "crate::json_integer::pixels")]
    pub height: u32,
    /// Device pixels per CSS pixel.
    #[schema(exclusive_minimum = 0, maximum = 16)]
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

/// The shortest join key taken: 32 characters, 128 bits in hex (the sparsest alphabet a page
/// might use; the join page sends 43 characters of URL-safe base64, 256 bits).
pub const MIN_JOIN_KEY: usize = 32;

/// The answer of a join.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct Joined {
    /// The session token: `Authorization: Bearer <token>` on every participant route.
    pub token: String,
    /// The participant's number in the study (it decides their counterbalanced condition).
    pub participant: i64,
    /// The study's slug.
    pub study: String,
    /// True when the join's key, or its external id with the resume code, named a participant
    /// who had joined before: they go on where they were, with this new token (the old one no
    /// longer works).
    pub resumed: bool,
    /// What the participant enters on another device to continue there (also on every step).
    pub resume_code: String,
}

/// A participant's condition as stored with them and shown to researchers: round ids and model
/// names in the participant's order.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct ConditionNames {
    /// Round ids in the order the participant does them.
    pub round_order: Vec<RoundId>,
    /// Per round (in protocol order), the models in the order they are shown.
    pub model_orders: Vec<Vec<ModelVariant>>,
}

/// Join a study, or resume: a join repeated with its `join_key` (and the same `external_id`)
/// returns the participant it enrolled (200, a new token) until they give consent, and so does
/// one whose `external_id` joined before when it brings that participant's `resume_code`
/// (another device). An `external_id` alone never takes over a session: 409
/// `resume_code_needed` without the code; 409 `wrong_resume_code` for every code that does not
/// resume (wrong, locked after five, or an id that never took part), with 429 after ten wrong
/// codes an hour from one address; 409 `already_finished` only with the right code of a
/// participant who has finished. A join takes no place: consent does. On a study that takes no
/// one new, every join that does not resume gets 403 `study_full` / `study_closed`, whether or
/// not its id took part. 403 `device_not_accepted` for a device the study does not accept, 403
/// `external_id_needed` for a link without the id the protocol requires (or of another shape),
/// 429 beyond the study's joins a minute.
#[utoipa::path(post, path = "/api/studies/{slug}/join", tag = "participant",
    params(("slug" = String, Path, description = "The study's slug", example = "demo")),
    request_body(content = Join, content_type = "application/json", description = "What the page knows of the participant and their device (`{}` when nothing); only as `application/json`, which a page of another site cannot send without the server's leave"),
    responses((status = CREATED, description = "Enrolled: the session token", body = Joined),
              (status = OK, description = "Resumed: a new session token for the participant who joined before", body = Joined)))]
async fn join(
    State(app): State<AppState>,
    crate::limits::ClientAddress(address): crate::limits::ClientAddress,
    Path(slug): Path<String>,
    headers: axum::http::HeaderMap,
    b: axum::body::Bytes,
) -> Result<(StatusCode, Json<Joined>), AppError> {
    let study =
        app.studies.get(slug.as_str()).cloned().ok_or_else(|| AppError::NotFound(format!("no study `{slug}`")))?;
    // Counted before anything is read or stored: a flood of joins costs a map lookup each.
    // A trusted network (a lab, a campus) is many people behind one address: not held to it.
    let per_address = if app.limits.is_trusted(address) { 0 } else { app.limits.joins_per_minute };
    app.joins.admit(address, per_address)?;
    study.joins.admit(study.protocol.joins_per_minute)?;
    // A form or a `text/plain` post from another site's page needs no leave from this server; a
    // JSON one does (a CORS preflight, which it never grants). So only JSON joins: no page of
    // another site enrols its visitors.
    let json = headers
        .get(axum::http::header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.split(';').next())
        .is_some_and(|t| t.trim().eq_ignore_ascii_case("application/json"));
    if !json {
        return Err(AppError::UnsupportedMediaType(
            "a join's body must be JSON, sent as `Content-Type: application/json` (`{}` when there is nothing to say)"
                .into(),
        ));
    }
    // `{}` when there is nothing to say: the document asks for an object, and so does the server.
    let join: Join = serde_json::from_slice(&b)
        .map_err(|e| AppError::Rejected(StatusCode::UNPROCESSABLE_ENTITY, format!("the join's body: {e}")))?;
    recruiter_ids_are_printable(&join.external_id, &join.study_id, &join.session_id)?;
    if let Some(k) = &join.join_key
        && (!(MIN_JOIN_KEY..=100).contains(&k.len())
            || !k.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_'))
    {
        return Err(AppError::BadRequest(format!(
            "join_key: must be {MIN_JOIN_KEY}-100 letters, digits, `-` or `_` (at least 128 random bits)"
        )));
    }
    // The recruiter's id, as the protocol asks it: before anything is stored.
    study.protocol.external_id.check(join.external_id.as_deref()).map_err(AppError::ExternalIdNeeded)?;
    if join.resume_code.is_some() {
        // Before any lookup, so that the refusal is the same whichever id the join names.
        app.wrong_codes.admit(address)?;
    }
    if let Some(c) = &join.resume_code
        && (c.is_empty() || c.len() > 40 || !c.chars().all(|c| c.is_ascii_alphanumeric() || c == ' ' || c == '-'))
    {
        return Err(AppError::BadRequest("resume_code: must be 1-40 letters, digits, spaces or `-`".into()));
    }
    // Checked before anything is stored: a refused device leaves no participant behind.
    let devices = &study.protocol.devices;
    if join.device.is_none() && !devices.accepts_all() {
        return Err(AppError::BadRequest(format!(
            "device: this study accepts only {}; say which device joins (desktop, tablet or phone)",
            devices.devices().iter().map(|d| d.name()).collect::<Vec<_>>().join(", ")
        )));
    }
    enrolment::admit_device(&app.store, &study, join.device).await.map_err(|e| refused(&app, address, e))?;
    let token = new_token();
    let screen = join.screen.map(|s| s.stored()).transpose()?;
    let request = enrolment::JoinRequest {
        external_id: join.external_id.as_deref(),
        recruiter: attune_store::RecruiterIds { study: join.study_id.as_deref(), session: join.session_id.as_deref() },
        join_key: join.join_key.as_deref(),
        resume_code: join.resume_code.as_deref(),
        device: join.device,
        screen: screen.as_deref(),
    };
    let enrolled = enrolment::enrol(&app.store, &study, &request, &hash_token(&token)).await;
    let (p, resumed) = match enrolled.map_err(|e| refused(&app, address, e))? {
        Enrolled::New(p) => (p, false),
        Enrolled::Resumed(p) => {
            // The old token must stop working here at once, not when its cache entry ages out.
            app.forget_sessions_of(p.id);
            (p, true)
        }
    };
    let status = if resumed { StatusCode::OK } else { StatusCode::CREATED };
    Ok((status, Json(Joined { token, participant: p.number, study: slug, resumed, resume_code: p.resume_code })))
}

/// A refused join as its answer; a wrong code counts against the address's tries.
fn refused(app: &AppState, address: std::net::IpAddr, e: JoinRefused) -> AppError {
    let message = e.to_string();
    match e {
        JoinRefused::Closed => AppError::StudyClosed(message),
        JoinRefused::Full => AppError::StudyFull(message),
        JoinRefused::Device { .. } => AppError::DeviceNotAccepted(message),
        JoinRefused::WrongResumeCode => {
            app.wrong_codes.record(address);
            AppError::WrongResumeCode(message)
        }
        JoinRefused::ResumeCodeNeeded => AppError::ResumeCodeNeeded(message),
        JoinRefused::AlreadyFinished => AppError::AlreadyFinished(message),
        JoinRefused::Store(e) => e.into(),
    }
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
        _ if out_of_time(app, s, step).await? => Some(Outcome::TimedOut),
        _ => None,
    };
    if let Some(outcome) = ends {
        end_participation(app, s, outcome).await?;
        return Err(attune_store::StoreError::Ended.into());
    }
    Ok(())
}

/// Body of `POST /api/studies/{slug}/screened-out`: the ids the join link carried, for the
/// redirect's placeholders (in the body, not the address, so that no proxy's access log keeps
/// them).
#[derive(Debug, Default, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ScreenedOutIds {
    /// The participant's id from the join link (1-200 printable characters).
    #[schema(min_length = 1, max_length = 200, pattern = r"^[^\u0000-\u001f\u007f-\u009f]*$")]
    pub external_id: Option<String>,
    /// The recruiting platform's study id (1-200 printable characters).
    #[schema(min_length = 1, max_length = 200, pattern = r"^[^\u0000-\u001f\u007f-\u009f]*$")]
    pub study_id: Option<String>,
    /// The recruiting platform's submission id (1-200 printable characters).
    #[schema(min_length = 1, max_length = 200, pattern = r"^[^\u0000-\u001f\u007f-\u009f]*$")]
    pub session_id: Option<String>,
}

/// The end page for someone the study turns away before they join (a device it does not
/// accept, a full or closed study): the protocol's `screened_out` code and the way back to the
/// recruiter. It records nothing (the refused join counted them).
#[utoipa::path(post, path = "/api/studies/{slug}/screened-out", tag = "participant",
    params(("slug" = String, Path, description = "The study's slug", example = "demo")),
    request_body = ScreenedOutIds,
    responses((status = OK, description = "The end page", body = EndPage)))]
async fn screened_out(
    State(app): State<AppState>,
    Path(slug): Path<String>,
    Json(q): Json<ScreenedOutIds>,
) -> Result<Json<EndPage>, AppError> {
    let study = app.studies.get(slug.as_str()).ok_or_else(|| AppError::NotFound(format!("no study `{slug}`")))?;
    recruiter_ids_are_printable(&q.external_id, &q.study_id, &q.session_id)?;
    let code = match study.protocol.completion.code(Outcome::ScreenedOut) {
        Some(CompletionCode::Fixed(c)) => Some(c.clone()),
        // A protocol cannot say `generated` here (there is no record to keep it with).
        _ => None,
    };
    let ids = RedirectValues {
        code: None,
        external_id: q.external_id.as_deref(),
        study_id: q.study_id.as_deref(),
        session_id: q.session_id.as_deref(),
    };
    Ok(Json(EndPage::of(&study.protocol, Outcome::ScreenedOut, code, ids)))
}

/// Decline consent ("I do not agree"): the participant's part ends with `declined`, and nothing
/// is kept of them but that (their ids, device and screen are cleared). Only on the consent step;
/// a repeat returns the same end page.
#[utoipa::path(post, path = "/api/session/decline", tag = "participant", security(("session" = [])),
    responses((status = OK, description = "Declined: the end page", body = CompletionAck)))]
async fn decline(
    State(app): State<AppState>,
    ParticipantSession(s): ParticipantSession,
) -> Result<Json<CompletionAck>, AppError> {
    match app.store.ending_of(s.participant.id).await? {
        Some(e) if e.outcome == Outcome::Declined => {
            return Ok(Json(CompletionAck { acknowledged: true, repeat: true, step: end_view(&s, e) }));
        }
        Some(_) => return Err(attune_store::StoreError::Ended.into()),
        None => {}
    }
    let progress = app.progress(&s).await?;
    if current_step(&s.study.protocol, &s.condition, &progress) != Step::Consent {
        return Err(AppError::Conflict(
            "consent was given already: to stop taking part, withdraw (GET /api/session/step says where you are)"
                .into(),
        ));
    }
    let ending = end_participation(&app, &s, Outcome::Declined).await?;
    Ok(Json(CompletionAck { acknowledged: true, repeat: false, step: end_view(&s, ending) }))
}

/// Body of a withdrawal.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Withdrawal {
    /// `true`, and nothing else: the page asks the participant to confirm first, because the
    /// erasure cannot be undone.
    pub confirm: Confirmed,
}

/// A confirmation: JSON `true` only (anything else is refused, naming why).
#[derive(Clone, Copy, Debug)]
pub struct Confirmed;

impl<'de> Deserialize<'de> for Confirmed {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Confirmed, D::Error> {
        match bool::deserialize(d)? {
            true => Ok(Confirmed),
            false => Err(serde::de::Error::custom(
                "must be true: withdrawing erases everything you gave in the study and cannot be undone",
            )),
        }
    }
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

impl ToSchema for Confirmed {}

/// Withdraw from the study: everything the participant gave in it is erased (answers, steps and
/// texts, jobs, models) and their part ends with `withdrawn`; a tombstone without any id stays
/// (their number, condition and the outcome), on the audit log by number. From any step, the
/// end page of those who completed or timed out included; a repeat returns the same end page.
#[utoipa::path(post, path = "/api/session/withdraw", tag = "participant", security(("session" = [])),
    request_body = Withdrawal,
    responses((status = OK, description = "Withdrawn and erased: the end page", body = CompletionAck)))]
async fn withdraw(
    State(app): State<AppState>,
    ParticipantSession(s): ParticipantSession,
    Json(w): Json<Withdrawal>,
) -> Result<Json<CompletionAck>, AppError> {
    let Withdrawal { confirm: Confirmed } = w;
    match app.store.ending_of(s.participant.id).await? {
        Some(e) if e.outcome == Outcome::Withdrawn => {
            return Ok(Json(CompletionAck { acknowledged: true, repeat: true, step: end_view(&s, e) }));
        }
        // Nothing was kept of them: there is nothing to erase.
        Some(e) if e.outcome == Outcome::Declined => return Err(attune_store::StoreError::Ended.into()),
        _ => {}
    }
    let code = outcome_code(&s.study.protocol, Outcome::Withdrawn, &s.participant);
    let by = attune_store::Actor::participant(s.participant.number);
    app.store.erase_participant(s.study.protocol.slug.as_str(), &s.participant, &by).await?;
    app.forget_sessions_of(s.participant.id);
    let ending = app
        .store
        .ending_of(s.participant.id)
        .await?
        .ok_or_else(|| AppError::Internal("an erased participant has no ending".into()))?;
    // The tombstone keeps no code: this answer is the one place it is shown.
    let ending = attune_store::Ending { code, ..ending };
    Ok(Json(CompletionAck { acknowledged: true, repeat: false, step: end_view(&s, ending) }))
}

/// Enrols a pilot of `study` (a researcher trying it): the real flow, no place and no condition
/// number of the participants'. Its number and session token.
pub(crate) async fn enrol_pilot(app: &AppState, study: &crate::StudyRuntime) -> Result<(i64, String), AppError> {
    let token = new_token();
    let enrolment = app
        .store
        .enrol(&NewParticipant {
            study: study.id,
            token_hash: &hash_token(&token),
            external_id: None,
            recruiter: attune_store::RecruiterIds::default(),
            join_key: None,
            resume_code: None,
            max_participants: None,
            device: None,
            screen: None,
            condition: "{}",
            completion_code: &new_completion_code(),
            idle_after_ms: study.protocol.idle_after.as_millis() as i64,
            pilot: true,
        })
        .await?;
    let attune_store::Enrolment::New(p) = enrolment else {
        return Err(AppError::Internal("a pilot's new token resumed someone".into()));
    };
    set_condition_names(app, &study.protocol, &p).await?;
    Ok((p.number, token))
}

/// Stores the condition names of a pilot just enrolled (their condition follows from the
/// number enrolment gave them).
async fn set_condition_names(
    app: &AppState,
    protocol: &attune_study::protocol::Protocol,
    p: &attune_store::Participant,
) -> Result<(), AppError> {
    app.store.set_condition(p.id, &condition_names(protocol, p.condition_number)).await?;
    Ok(())
}

/// The condition of condition number `number` as stored with a participant (JSON of
/// [`ConditionNames`]).
fn condition_names(protocol: &attune_study::protocol::Protocol, number: i64) -> String {
    let condition = attune_study::counterbalance::Condition::assign(protocol, number as u32);
    let names = ConditionNames {
        round_order: condition.round_order.iter().map(|&r| protocol.rounds[r].id.clone()).collect(),
        model_orders: condition.model_orders.clone(),
    };
    // Ids and names only: nothing in them fails to serialise.
    serde_json::to_string(&names).unwrap_or_else(|_| "{}".to_string())
}

/// The ids a join link carries (the participant's and the recruiter's study and submission ids),
/// as a join and the screened-out page take them: 1-200 characters, none a control character.
fn recruiter_ids_are_printable(
    external_id: &Option<String>,
    study_id: &Option<String>,
    session_id: &Option<String>,
) -> Result<(), AppError> {
    for (field, id) in [("external_id", external_id), ("study_id", study_id), ("session_id", session_id)] {
        if let Some(x) = id
            && (x.is_empty() || x.len() > 200 || x.chars().any(char::is_control))
        {
            return Err(AppError::BadRequest(format!("{field}: must be 1-200 printable characters")));
        }
    }
    Ok(())
}

fn outcome_code(
    protocol: &attune_study::protocol::Protocol,
    outcome: Outcome,
    p: &attune_store::Participant,
) -> Option<String> {
    match protocol.completion.code(outcome)? {
        CompletionCode::Fixed(code) => Some(code.clone()),
        CompletionCode::Generated if outcome == Outcome::Completed => Some(p.completion_code.clone()),
        CompletionCode::Generated => Some(new_completion_code()),
    }
}

/// A code made for one participant: ten letters and digits, unguessable.
fn new_completion_code() -> String {
    new_token().chars().filter(char::is_ascii_alphanumeric).take(10).collect::<String>().to_uppercase()
}

/// Ends the participant's part with `outcome` (the first ending stands: a second returns it) and
/// forgets their cached session, so this process takes nothing more from them at once.
pub(crate) async fn end_participation(
    app: &AppState,
    s: &Session,
    outcome: Outcome,
) -> Result<attune_store::Ending, AppError> {
    let code = outcome_code(&s.study.protocol, outcome, &s.participant);
    let ending = app.store.end_participant(s.participant.id, outcome, code.as_deref()).await?;
    app.forget_sessions_of(s.participant.id);
    Ok(ending)
}

/// The end page of a participant whose part has ended.
fn end_view(s: &Session, ending: attune_store::Ending) -> StepView {
    let p = &s.participant;
    let ids = RedirectValues {
        code: None,
        external_id: p.external_id.as_deref(),
        study_id: p.recruiter_study.as_deref(),
        session_id: p.recruiter_session.as_deref(),
    };
    let mut page = EndPage::of(&s.study.protocol, ending.outcome, ending.code, ids);
    // Someone who joined is screened out only by the comprehension quiz, and what they gave is
    // kept (unlike those turned away before joining).
    if ending.outcome == Outcome::ScreenedOut {
        page.message = "The answers to the questions on the instructions were not right within the tries the study \
                        gives, so it ends here. Thank you for your time: please go back to the recruiter with the code."
            .into();
    }
    StepView { screen: page.screen(), at: None, resume_code: None, time_left_ms: None, warning_ms: None }
}

/// The moment a participant's time runs out, if the study has a limit.
fn deadline_ms(s: &Session) -> Option<i64> {
    s.study.protocol.time_limit.map(|limit| s.participant.joined_ms + limit.as_millis() as i64)
}

/// Whether the participant is past their study's time limit and not in the middle of a query
/// that was served in time (an answer begun is never cut: they finish it, then the study ends).
async fn out_of_time(app: &AppState, s: &Session, step: &Step) -> Result<bool, AppError> {
    let Some(deadline) = deadline_ms(s) else { return Ok(false) };
    if now_ms() <= deadline {
        return Ok(false);
    }
    let begun = match *step {
        Step::Query { round, index } => Some((&s.study.protocol.rounds[round].id, index)),
        Step::RewardQuery { round, index } => Some((&s.study.protocol.reward_rounds[round].id, index)),
        _ => None,
    };
    if let Some((id, index)) = begun
        && let Some(served) = app.store.served_at(s.participant.id, id, index as i64).await?
        && served <= deadline
    {
        return Ok(false);
    }
    Ok(true)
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

/// The two states an attention check placed after `after` answers of round `round` shows: those
/// of the round's last query answered before it, which the participant has already looked at (a
/// check asks for attention to its question, not for a judgement of new states).
async fn check_pair(
    app: &AppState,
    s: &Session,
    round: usize,
    after: usize,
) -> Result<(attune_sim::State, attune_sim::State), AppError> {
    let r = &s.study.protocol.rounds[round];
    let choices = match r.selection {
        Some(_) => app.store.choices(s.participant.id).await?,
        None => Vec::new(),
    };
    let index = after.saturating_sub(1);
    let (s1, s2) = s
        .study
        .pair_at(round, index, &choices)
        .ok_or_else(|| AppError::Internal(format!("round `{}` has no query {index} to show with a check", r.id)))?;
    Ok((s1.state, s2.state))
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
    if out_of_time(app, s, &step).await? {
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
    let time_left_ms = deadline_ms(s).map(|d| (d - now_ms()).max(0));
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
            let (s1, s2) = check_pair(app, s, round, after).await?;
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

/// The current contextual feature query.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct QueryView {
    /// The round's id.
    pub round: RoundId,
    /// The query (0-based).
    pub index: usize,
    /// Queries in the round.
    pub total: usize,
    /// The question.
    pub prompt: String,
    /// The environment.
    pub environment: Environment,
    /// The feature asked about.
    pub feature: BaseFeature,
    /// The context element.
    pub context: ContextElement,
    /// State 1 and state 2, each in `attune_sim::STATE_LAYOUT` order.
    pub states: Vec<Vec<f32>>,
    /// When the query was first served (ms since the epoch): the server's response time counts
    /// from here.
    pub served_ms: i64,
}

/// The current contextual feature query: the two states, the prompt, i of N.
#[utoipa::path(get, path = "/api/session/query", tag = "participant", security(("session" = [])),
    responses((status = OK, description = "The current query", body = QueryView)))]
async fn query(
    State(app): State<AppState>,
    ParticipantSession(s): ParticipantSession,
) -> Result<Json<QueryView>, AppError> {
    let progress = app.progress(&s).await?;
    let step = current_step(&s.study.protocol, &s.condition, &progress);
    ended_or_out_of_time(&app, &s, &step).await?;
    let Step::Query { round, index } = step else {
        return Err(AppError::Conflict(
            "the current step is not a query; GET /api/session/step says what it is".into(),
        ));
    };
    let full = &s.study.protocol.rounds[round];
    let r = &*full.as_done(progress.rounds[round].warm);
    let served = app.store.mark_served(s.participant.id, &r.id, index as i64, now_ms()).await?;
    // An active round's new query is chosen per participant: its pair, then the next one's
    // choice started while they look at this one.
    let new = match r.slot(index) {
        Some(attune_study::protocol::QuerySlot::New(j)) => Some(j),
        _ => None,
    };
    let choices = match (r.selection, new) {
        (Some(_), Some(j)) => attune_service::active::ensure_chosen(&app, &s, round, j).await?,
        (Some(_), None) => app.store.choices(s.participant.id).await?,
        (None, _) => Vec::new(),
    };
    let (s1, s2) = s
        .study
        .pair_at(round, index, &choices)
        .ok_or_else(|| AppError::Internal(format!("round `{}` has no query {index}", r.id)))?;
    if let Some(j) = new {
        attune_service::active::choose_in_background(&app, &s, round, j + 1);
    }
    Ok(Json(QueryView {
        round: r.id.clone(),
        index,
        total: r.asked(),
        prompt: r.prompt(),
        environment: r.environment,
        feature: r.feature,
        context: r.context,
        states: vec![s1.state.to_array().to_vec(), s2.state.to_array().to_vec()],
        served_ms: served,
    }))
}

/// The current reward query.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct RewardQueryView {
    /// The reward round's id.
    pub round: RoundId,
    /// The query (0-based).
    pub index: usize,
    /// Queries in the round.
    pub total: usize,
    /// The question.
    pub prompt: String,
    /// The environment.
    pub environment: Environment,
    /// The context both states are in, each element's value.
    pub context_values: Vec<attune_service::reward_round::ContextValue>,
    /// State 1 and state 2, each in `attune_sim::STATE_LAYOUT` order.
    pub states: Vec<Vec<f32>>,
    /// When the query was first served (ms since the epoch).
    pub served_ms: i64,
}

/// The current reward query: two states in one context, which is preferred overall.
#[utoipa::path(get, path = "/api/session/reward-query", tag = "participant", security(("session" = [])),
    responses((status = OK, description = "The current reward query", body = RewardQueryView)))]
async fn reward_query(
    State(app): State<AppState>,
    ParticipantSession(s): ParticipantSession,
) -> Result<Json<RewardQueryView>, AppError> {
    let progress = app.progress(&s).await?;
    let step = current_step(&s.study.protocol, &s.condition, &progress);
    ended_or_out_of_time(&app, &s, &step).await?;
    let Step::RewardQuery { round, index } = step else {
        return Err(AppError::Conflict(
            "the current step is not a reward query; GET /api/session/step says what it is".into(),
        ));
    };
    let r = &s.study.protocol.reward_rounds[round];
    let served = app.store.mark_served(s.participant.id, &r.id, index as i64, now_ms()).await?;
    let (s1, s2) = s.study.rewards[round]
        .pairs
        .get(index)
        .ok_or_else(|| AppError::Internal(format!("reward round `{}` has no query {index}", r.id)))?;
    let c = s1.state.context;
    Ok(Json(RewardQueryView {
        round: r.id.clone(),
        index,
        total: r.queries,
        prompt: r.prompt.clone(),
        environment: r.environment,
        context_values: attune_service::reward_round::named(r, [f64::from(c[0]), f64::from(c[1])]),
        states: vec![s1.state.to_array().to_vec(), s2.state.to_array().to_vec()],
        served_ms: served,
    }))
}

/// Body of an answer.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct AnswerBody {
    /// The round id of the query answered.
    pub round: RoundId,
    /// Its index.
    #[serde(deserialize_with = "crate::json_integer::index")]
    pub index: usize,
    /// Which state the participant chose.
    pub answer: Answer,
    /// Response time measured in the browser (ms, at most a day).
    #[schema(minimum = 0, maximum = 86_400_000)]
    #[serde(default, deserialize_with = "crate::json_integer::optional")]
    pub client_ms: Option<i64>,
    /// Interaction events (state switches, camera moves), stored as given; at most
    /// [`MAX_EVENTS`] of them and [`MAX_EVENT_BYTES`] as JSON (413 beyond).
    #[serde(default)]
    #[schema(value_type = Vec<Object>, max_items = 2000)]
    pub events: Vec<Value>,
}

/// Most interaction events stored with one answer.
pub const MAX_EVENTS: usize = 2000;

/// Most bytes of events (as stored JSON) with one answer: the page logs at most 1,000 events of
/// about 100 bytes; 2,000 events of any size would let one participant store a quarter of a
/// megabyte per answer, which every export and quality check reads again.
pub const MAX_EVENT_BYTES: usize = 128 * 1024;

/// The acknowledgement of an answer: it is stored, and what comes next.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct AnswerAck {
    /// Always true: the answer is stored (and synced) before this is sent.
    pub acknowledged: bool,
    /// The stored answer; for a repeat, the record first stored.
    pub answer: AnswerRecord,
    /// The step after it.
    pub step: StepView,
}

/// Answer the current query (a repeat of a stored answer is acknowledged again).
#[utoipa::path(post, path = "/api/session/answer", tag = "participant", security(("session" = [])),
    request_body = AnswerBody, responses((status = OK, description = "The answer is stored", body = AnswerAck),
        (status = PAYLOAD_TOO_LARGE, description = "The events are more than 128 KiB as JSON (`invalid_body`)", body = crate::error::ErrorBody)))]
async fn answer(
    State(app): State<AppState>,
    ParticipantSession(s): ParticipantSession,
    Json(a): Json<AnswerBody>,
) -> Result<Json<AnswerAck>, AppError> {
    if a.events.len() > MAX_EVENTS {
        return Err(AppError::BadRequest(format!("events: at most {MAX_EVENTS} events per answer")));
    }
    if a.client_ms.is_some_and(|ms| !(0..=86_400_000).contains(&ms)) {
        return Err(AppError::BadRequest("client_ms: must be between 0 and 86400000".into()));
    }
    let events = serde_json::to_string(&a.events).map_err(|e| AppError::Internal(e.to_string()))?;
    if events.len() > MAX_EVENT_BYTES {
        return Err(AppError::Rejected(
            StatusCode::PAYLOAD_TOO_LARGE,
            format!("events: {} bytes as JSON, at most {MAX_EVENT_BYTES} per answer", events.len()),
        ));
    }
    let protocol = &s.study.protocol;
    if let Some(k) = attune_service::reward_round::reward_round(protocol, &a.round) {
        return answer_reward(&app, &s, k, a, events).await;
    }
    use attune_study::completion::{AnswerError, answer_turn, answered_round};
    let refused = |e: AnswerError| match e {
        AnswerError::NoRound(_) | AnswerError::NoQuery { .. } => AppError::NotFound(e.to_string()),
        AnswerError::NotCurrent { .. } => AppError::Conflict(e.to_string()),
    };
    // Checked before anything of the participant's is read.
    let round = answered_round(protocol, &a.round, a.index).map_err(refused)?;
    let progress = app.progress(&s).await?;
    let current = current_step(protocol, &s.condition, &progress);
    ended_or_out_of_time(&app, &s, &current).await?;
    // The round's last answer queues its training jobs in the same transaction.
    let turn = answer_turn(protocol, &progress, &current, round, a.index).map_err(refused)?;
    store_answer(&app, &s, &protocol.rounds[round].id, &a, events, &turn.jobs).await
}

/// A behaviour comparison's log, checked: at most [`MAX_EVENTS`] events, each of behaviour 1 or
/// 2 at a frame of the animation, at a time within a day, as is `client_ms`.
fn behaviour_events(events: &[BehaviourEventBody], client_ms: Option<i64>) -> Result<Vec<BehaviourEvent>, String> {
    let day = 0..=86_400_000;
    if client_ms.is_some_and(|ms| !day.contains(&ms)) {
        return Err("client_ms: must be between 0 and 86400000".into());
    }
    if events.len() > MAX_EVENTS {
        return Err(format!("events: at most {MAX_EVENTS} events per comparison"));
    }
    let frames = attune_study::protocol::BEHAVIOUR_FRAMES;
    events
        .iter()
        .enumerate()
        .map(|(i, e)| match u8::try_from(e.which) {
            Ok(which @ 1..=2) if e.frame < frames && day.contains(&e.t_ms) => {
                Ok(BehaviourEvent { kind: e.kind, which, frame: e.frame, t_ms: e.t_ms })
            }
            _ => Err(format!("events[{i}]: `which` is 1 or 2, `frame` below {frames}, `t_ms` within a day")),
        })
        .collect()
}

/// Stores answer `a` to query `a.index` of round `round` with its response time from the query's
/// first serving, and queues `jobs` (answer counts to train at) in the same transaction; stored
/// (and synced) before the acknowledgement, and a repeat returns the first record.
async fn store_answer(
    app: &AppState,
    s: &Session,
    round: &RoundId,
    a: &AnswerBody,
    events: String,
    jobs: &[i64],
) -> Result<Json<AnswerAck>, AppError> {
    let served = app.store.mark_served(s.participant.id, round, a.index as i64, now_ms()).await?;
    let record = NewAnswer {
        participant: s.participant.id,
        round: round.to_string(),
        query_index: a.index as i64,
        answer: a.answer,
        server_ms: (now_ms() - served).max(0),
        client_ms: a.client_ms,
        events,
    };
    let ack = app.store.record_answer(&record, jobs).await?;
    if !jobs.is_empty() {
        app.jobs_queued.notify_waiters();
    }
    Ok(Json(AnswerAck { acknowledged: true, answer: ack, step: step_view(app, s).await? }))
}

/// Stores the answer to query `a.index` of reward round `k`; its last answer queues the round's
/// reward job in the same transaction.
async fn answer_reward(
    app: &AppState,
    s: &Session,
    k: usize,
    a: AnswerBody,
    events: String,
) -> Result<Json<AnswerAck>, AppError> {
    let r = &s.study.protocol.reward_rounds[k];
    if a.index >= r.queries {
        return Err(AppError::NotFound(format!("index: reward round `{}` has {} queries", r.id, r.queries)));
    }
    let progress = app.progress(s).await?;
    let current = current_step(&s.study.protocol, &s.condition, &progress);
    ended_or_out_of_time(app, s, &current).await?;
    let already = a.index < progress.rewards[k].answered;
    if !already && current != (Step::RewardQuery { round: k, index: a.index }) {
        return Err(AppError::Conflict(format!("query {} of round `{}` is not the current query", a.index, r.id)));
    }
    // One job learns both rewards, from every answer of the round.
    let jobs: Vec<i64> = if a.index + 1 == r.queries { vec![r.queries as i64] } else { Vec::new() };
    store_answer(app, s, &r.id, &a, events, &jobs).await
}

/// Body of a step completion.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Completion {
    /// The step's kind, as `GET /api/session/step` gave it.
    pub kind: StepKind,
    /// Free text (the written preference).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub text: Option<String>,
    /// Values (questionnaire items, Likert items, ranks in model order).
    #[serde(default, skip_serializing_if = "Option::is_none", deserialize_with = "crate::json_integer::optional_list")]
    pub values: Option<Vec<i64>>,
    /// The answer to an attention check (`state1`, `state2`, `equal`), or the behaviour chosen
    /// in a comparison (`state1`: Behaviour 1, `state2`: Behaviour 2, `equal`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub answer: Option<Answer>,
    /// A behaviour comparison's time from drawn to submitted, as the browser measured it (ms, at
    /// most a day); other steps leave it unused, as they do `text` and `answer`.
    #[serde(default, skip_serializing_if = "Option::is_none", deserialize_with = "crate::json_integer::optional")]
    #[schema(minimum = 0, maximum = 86_400_000)]
    pub client_ms: Option<i64>,
    /// What the participant did on a behaviour comparison (at most [`MAX_EVENTS`]); other steps
    /// leave them unused.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(max_items = 2000)]
    pub events: Option<Vec<BehaviourEventBody>>,
    /// The step's `at` as `GET /api/session/step` gave it. With it, a repeat of a completion that
    /// was already stored (a retry after a lost response) is acknowledged again instead of being
    /// taken for the next step of the same kind (the next model's Likert page, say).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub at: Option<StepKey>,
}

impl Completion {
    /// The completion the body says, with the fields its kind takes (400 naming the one missing);
    /// whether it fits the current step is [`attune_study::completion::complete`]'s to say.
    fn parsed(&self) -> Result<attune_study::completion::Completion, AppError> {
        use attune_study::completion::Completion as Given;
        let values =
            || self.values.clone().ok_or_else(|| AppError::BadRequest("values: required for this step".into()));
        Ok(match self.kind {
            StepKind::Consent => Given::Consent,
            StepKind::Instructions => Given::Instructions,
            StepKind::Comprehension => Given::Comprehension { values: values()? },
            StepKind::AttentionCheck => Given::AttentionCheck {
                answer: self
                    .answer
                    .ok_or_else(|| AppError::BadRequest("answer: required for an attention check".into()))?,
            },
            StepKind::Preference => Given::Preference { text: self.text.clone().unwrap_or_default() },
            StepKind::Questionnaire => Given::Questionnaire { values: values()? },
            StepKind::Likert => Given::Likert { values: values()? },
            StepKind::Behaviour => Given::Behaviour {
                answer: self.answer.ok_or_else(|| {
                    AppError::BadRequest(
                        "answer: required for a behaviour comparison (state1: Behaviour 1, state2: Behaviour 2, equal)"
                            .into(),
                    )
                })?,
                values: values()?,
                client_ms: self.client_ms,
                events: behaviour_events(self.events.as_deref().unwrap_or_default(), self.client_ms)
                    .map_err(AppError::BadRequest)?,
            },
            StepKind::Ranking => Given::Ranking { values: values()? },
            kind @ (StepKind::Query
            | StepKind::Break
            | StepKind::RewardQuery
            | StepKind::RewardBreak
            | StepKind::Done) => {
                return Err(AppError::Conflict(CompletionError::NotCurrent(kind).to_string()));
            }
        })
    }
}

/// One thing a participant did on a behaviour comparison, as the page sends it (whole numbers
/// as JSON Schema counts them, `2.0` too).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct BehaviourEventBody {
    /// What they did.
    pub kind: attune_study::step_payload::BehaviourAction,
    /// To which behaviour, as shown: 1 or 2.
    #[serde(deserialize_with = "crate::json_integer::index")]
    #[schema(minimum = 1, maximum = 2)]
    pub which: usize,
    /// At which frame (0-based, below the screen's `frames`).
    #[serde(deserialize_with = "crate::json_integer::index")]
    #[schema(minimum = 0, maximum = 35)]
    pub frame: usize,
    /// When, from the comparison drawn (ms, within a day).
    #[serde(deserialize_with = "crate::json_integer::whole")]
    #[schema(minimum = 0, maximum = 86_400_000)]
    pub t_ms: i64,
}

/// Longest written preference accepted (characters).
pub use attune_study::completion::MAX_TEXT;

/// The acknowledgement of a step completion.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct CompletionAck {
    /// Always true: the completion is stored.
    pub acknowledged: bool,
    /// True when the completion had been stored before (a retry).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub repeat: bool,
    /// The step after it.
    pub step: StepView,
}

/// Complete the current step (consent, an instruction page, a try at the comprehension quiz, an
/// attention check, the written preference, a questionnaire, a Likert page, the ranking, a
/// behaviour comparison).
#[utoipa::path(post, path = "/api/session/steps", tag = "participant", security(("session" = [])),
    request_body = Completion, responses((status = OK, description = "The completion is stored", body = CompletionAck)))]
async fn complete(
    State(app): State<AppState>,
    ParticipantSession(s): ParticipantSession,
    Json(c): Json<Completion>,
) -> Result<Json<CompletionAck>, AppError> {
    let protocol = &s.study.protocol;
    let progress = app.progress(&s).await?;
    let current = current_step(protocol, &s.condition, &progress);
    ended_or_out_of_time(&app, &s, &current).await?;
    let current_key = StepKey::of(protocol, &current);
    if let Some(at) = &c.at
        && current_key.as_ref() != Some(at)
    {
        let done = app.store.completed_steps(s.participant.id).await?;
        if done.iter().any(|(k, _)| k == at) {
            return Ok(Json(CompletionAck { acknowledged: true, repeat: true, step: step_view(&app, &s).await? }));
        }
        return Err(AppError::Conflict(format!(
            "at: `{at}` is not the current step; GET /api/session/step says what it is"
        )));
    }
    if c.kind != current.kind() {
        return Err(AppError::Conflict(CompletionError::NotCurrent(c.kind).to_string()));
    }
    let payload = attune_study::completion::complete(protocol, &s.condition, &progress, &current, c.parsed()?)
        .map_err(|e| match e {
            CompletionError::NotCurrent(_) => AppError::Conflict(e.to_string()),
            CompletionError::Invalid(m) => AppError::BadRequest(m),
            CompletionError::Inconsistent(m) => AppError::Internal(m),
        })?;
    let key = current_key.ok_or_else(|| AppError::Internal("a completed step without a key".into()))?;
    if current == Step::Consent {
        let s = start(&app, &s, &payload).await?;
        return Ok(Json(CompletionAck { acknowledged: true, repeat: false, step: step_view(&app, &s).await? }));
    }
    app.store.complete_step(s.participant.id, &key, &payload).await?;
    Ok(Json(CompletionAck { acknowledged: true, repeat: false, step: step_view(&app, &s).await? }))
}

/// Consent given: the participant takes a place and their condition now (not at the join, so a
/// crowd that joins and never consents keeps no one out), or is told the study filled since
/// they joined (403 `study_full`, and nothing else changes). Returns their session as it is now.
async fn start(app: &AppState, s: &Session, consent: &StepPayload) -> Result<Session, AppError> {
    let protocol = &s.study.protocol;
    let max_participants = match protocol.enrolment {
        Enrolment::Open { max_participants } => max_participants.map(i64::from),
        // Closed after they joined: those who joined may still start, as those who started go on.
        Enrolment::Closed => None,
    };
    let idle_after_ms = protocol.idle_after.as_millis() as i64;
    let condition = |number: i64| condition_names(protocol, number);
    match app.store.start_participant(&s.participant, max_participants, idle_after_ms, consent, &condition).await? {
        attune_store::Start::Full => {
            app.store.record_screening(s.study.id, attune_store::Screening::Full).await?;
            return Err(AppError::StudyFull(
                "this study has filled while you read the consent page: thank you, nothing about you has been \
                 recorded beyond your visit"
                    .into(),
            ));
        }
        attune_store::Start::Started { .. } | attune_store::Start::AlreadyStarted => {}
    }
    app.forget_sessions_of(s.participant.id);
    let participant = app
        .store
        .participant_by_id(s.participant.id)
        .await?
        .ok_or_else(|| AppError::Internal("a participant who just started is gone".into()))?;
    let condition = attune_study::counterbalance::Condition::assign(protocol, participant.condition_number as u32);
    Ok(Session { participant, study: s.study.clone(), condition })
}
