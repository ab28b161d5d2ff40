//! A completed step: the completion as the page sends it, checked against the current step by
//! `attune_study::completion`, stored, and acknowledged; consent starts the participant's part.

use super::*;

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
                events: behaviour_events(self.events.as_deref().unwrap_or_default(), self.client_ms)?,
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
pub(super) async fn complete(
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
pub(super) async fn start(app: &AppState, s: &Session, consent: &StepPayload) -> Result<Session, AppError> {
    let protocol = &s.study.protocol;
    let max_participants = match protocol.enrolment {
        Enrolment::Open { max_participants } => max_participants.map(i64::from),
        // Closed after they joined: those who joined may still start, as those who started go on.
        Enrolment::Closed => None,
    };
    let idle_after_ms = protocol.idle_after.as_millis() as i64;
    let condition = |number: i64| enrolment::condition_names(protocol, number);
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
