//! Joining a study and leaving it: the join (who is let in is `attune_service::enrolment`'s
//! to decide), declining at consent, being screened out before joining, withdrawing; and a
//! researcher's pilot session.

use super::*;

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
pub(super) async fn join(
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
pub(super) fn refused(app: &AppState, address: std::net::IpAddr, e: JoinRefused) -> AppError {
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
pub(super) async fn screened_out(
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
pub(super) async fn decline(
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

impl ToSchema for Confirmed {}

/// Withdraw from the study: everything the participant gave in it is erased (answers, steps and
/// texts, jobs, models) and their part ends with `withdrawn`; a tombstone without any id stays
/// (their number, condition and the outcome), on the audit log by number. From any step, the
/// end page of those who completed or timed out included; a repeat returns the same end page.
#[utoipa::path(post, path = "/api/session/withdraw", tag = "participant", security(("session" = [])),
    request_body = Withdrawal,
    responses((status = OK, description = "Withdrawn and erased: the end page", body = CompletionAck)))]
pub(super) async fn withdraw(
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
    let code = ending::outcome_code(&s.study.protocol, Outcome::Withdrawn, &s.participant);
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

/// The ids a join link carries (the participant's and the recruiter's study and submission ids),
/// as a join and the screened-out page take them: 1-200 characters, none a control character.
pub(super) fn recruiter_ids_are_printable(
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
