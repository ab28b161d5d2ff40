//! A completed step: the completion as the page sends it, checked against the current step by
//! `attune_study::completion`, stored, and acknowledged; consent starts the participant's part.

use super::*;
use utoipa::openapi::schema::{Discriminator, OneOfBuilder, Schema};
use utoipa::openapi::{Ref, RefOr};

/// Body of a step completion: the step's `kind` and the fields that kind takes, as a JSON object
/// (`{"kind": "likert", "values": [4, 5, 6, 4, 5, 6, 4], "at": "likert:stove:0"}`).
///
/// Not [`attune_study::completion::Completion`] itself: every kind also carries `at`, the step's
/// key that makes a retry recognisable, and a comparison's events arrive as the page writes
/// them, to be checked against the comparison's time (`Completion::given` makes the study's
/// completion of it).
///
/// In the OpenAPI document it is a `oneOf` of one schema per kind (`ConsentCompletion`, ...,
/// `RankingCompletion`) told apart by the `kind` discriminator. It is read kind first, then the
/// fields that kind takes, so that a refusal names both (``kind `likert`: values[2]: invalid
/// type: string "x", expected a whole number``): serde's own tagged enums buffer the fields
/// before they read them, and their errors name neither the kind nor the field.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Completion {
    /// Consent given.
    Consent(Seen),
    /// An instruction page read.
    Instructions(Seen),
    /// A try at the comprehension quiz: per question, the index of the option chosen.
    Comprehension(Values),
    /// An attention check answered.
    AttentionCheck(Checked),
    /// The written preference.
    Preference(Written),
    /// A questionnaire: one value per item.
    Questionnaire(Values),
    /// A Likert page: one value per item (1-7), for the model it shows.
    Likert(Values),
    /// A behaviour comparison.
    Behaviour(Compared),
    /// The ranking of a round's models: a rank per model, in the order shown (1 = best).
    Ranking(Values),
}

/// The kinds of step a completion completes, with the names of their schemas in the OpenAPI
/// document (queries are answered with `POST /api/session/answer`, breaks waited through).
const COMPLETED: [(StepKind, &str); 9] = [
    (StepKind::Consent, "ConsentCompletion"),
    (StepKind::Instructions, "InstructionsCompletion"),
    (StepKind::Comprehension, "ComprehensionCompletion"),
    (StepKind::AttentionCheck, "AttentionCheckCompletion"),
    (StepKind::Preference, "PreferenceCompletion"),
    (StepKind::Questionnaire, "QuestionnaireCompletion"),
    (StepKind::Likert, "LikertCompletion"),
    (StepKind::Behaviour, "BehaviourCompletion"),
    (StepKind::Ranking, "RankingCompletion"),
];

/// The completion of a step that takes nothing but having been seen (consent, an instruction
/// page).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Seen {
    /// The step's `at` as `GET /api/session/step` gave it. With it, a repeat of a completion that
    /// was already stored (a retry after a lost response) is acknowledged again instead of being
    /// taken for the next step of the same kind (the next model's Likert page, say).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub at: Option<StepKey>,
}

/// The completion of a page of values: the options chosen in a quiz, a questionnaire's or a Likert
/// page's items, the ranks of a round's models.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Values {
    /// The values, in the order the page shows them.
    #[serde(deserialize_with = "crate::json_integer::list")]
    pub values: Vec<i64>,
    /// The step's `at` as `GET /api/session/step` gave it, as on every kind: a retry's mark.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub at: Option<StepKey>,
}

/// The answer to an attention check.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Checked {
    /// `state1`, `state2` or `equal`.
    pub answer: Answer,
    /// The step's `at` as `GET /api/session/step` gave it, as on every kind: a retry's mark.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub at: Option<StepKey>,
}

/// The written preference.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Written {
    /// What they wrote (1 to [`MAX_TEXT`] characters, not all spaces).
    pub text: String,
    /// The step's `at` as `GET /api/session/step` gave it, as on every kind: a retry's mark.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub at: Option<StepKey>,
}

/// A behaviour comparison: which behaviour, as shown, the two ratings, and what the page logged.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Compared {
    /// The behaviour chosen: `state1`: Behaviour 1, `state2`: Behaviour 2, `equal`.
    pub answer: Answer,
    /// The two ratings (1-7), in the order shown.
    #[serde(deserialize_with = "crate::json_integer::list")]
    pub values: Vec<i64>,
    /// The time from drawn to submitted, as the browser measured it (ms, at most a day).
    #[serde(default, skip_serializing_if = "Option::is_none", deserialize_with = "crate::json_integer::optional")]
    #[schema(minimum = 0, maximum = 86_400_000)]
    pub client_ms: Option<i64>,
    /// What the participant did while comparing (at most [`MAX_EVENTS`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(max_items = 2000)]
    pub events: Option<Vec<BehaviourEventBody>>,
    /// The step's `at` as `GET /api/session/step` gave it, as on every kind: a retry's mark.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub at: Option<StepKey>,
}

impl Completion {
    /// The kind of step it completes.
    pub fn kind(&self) -> StepKind {
        match self {
            Completion::Consent(_) => StepKind::Consent,
            Completion::Instructions(_) => StepKind::Instructions,
            Completion::Comprehension(_) => StepKind::Comprehension,
            Completion::AttentionCheck(_) => StepKind::AttentionCheck,
            Completion::Preference(_) => StepKind::Preference,
            Completion::Questionnaire(_) => StepKind::Questionnaire,
            Completion::Likert(_) => StepKind::Likert,
            Completion::Behaviour(_) => StepKind::Behaviour,
            Completion::Ranking(_) => StepKind::Ranking,
        }
    }

    /// The step's key the page sent with it, if any.
    pub fn at(&self) -> Option<&StepKey> {
        match self {
            Completion::Consent(c) | Completion::Instructions(c) => c.at.as_ref(),
            Completion::Comprehension(c)
            | Completion::Questionnaire(c)
            | Completion::Likert(c)
            | Completion::Ranking(c) => c.at.as_ref(),
            Completion::AttentionCheck(c) => c.at.as_ref(),
            Completion::Preference(c) => c.at.as_ref(),
            Completion::Behaviour(c) => c.at.as_ref(),
        }
    }

    /// The study's completion of it: what [`attune_study::completion::complete`] checks against
    /// the current step. A comparison's events are checked here (400 naming the one at fault).
    fn given(self) -> Result<attune_study::completion::Completion, AppError> {
        use attune_study::completion::Completion as Given;
        Ok(match self {
            Completion::Consent(_) => Given::Consent,
            Completion::Instructions(_) => Given::Instructions,
            Completion::Comprehension(c) => Given::Comprehension { values: c.values },
            Completion::AttentionCheck(c) => Given::AttentionCheck { answer: c.answer },
            Completion::Preference(c) => Given::Preference { text: c.text },
            Completion::Questionnaire(c) => Given::Questionnaire { values: c.values },
            Completion::Likert(c) => Given::Likert { values: c.values },
            Completion::Behaviour(c) => Given::Behaviour {
                events: behaviour_events(c.events.as_deref().unwrap_or_default(), c.client_ms)?,
                answer: c.answer,
                values: c.values,
                client_ms: c.client_ms,
            },
            Completion::Ranking(c) => Given::Ranking { values: c.values },
        })
    }

    /// The completion a body's fields say, or what is wrong with them in words that name the kind
    /// and the field.
    fn read<E: serde::de::Error>(mut body: serde_json::Map<String, Value>) -> Result<Completion, E> {
        let kind = body.remove("kind").ok_or_else(|| E::missing_field("kind"))?;
        let kind = String::deserialize(kind).map_err(|e| E::custom(format!("kind: {e}")))?;
        let Some(&(kind, _)) = COMPLETED.iter().find(|(k, _)| k.name() == kind) else {
            let kinds: Vec<String> = COMPLETED.iter().map(|(k, _)| format!("`{k}`")).collect();
            return Err(E::custom(format!(
                "kind: unknown variant `{kind}`, expected one of {} (a query is answered with POST \
                 /api/session/answer, a break waited through)",
                kinds.join(", ")
            )));
        };
        fn fields<T: serde::de::DeserializeOwned, E: serde::de::Error>(
            kind: StepKind,
            body: serde_json::Map<String, Value>,
        ) -> Result<T, E> {
            serde_path_to_error::deserialize(Value::Object(body)).map_err(|e| match e.path().iter().next() {
                None => E::custom(format!("kind `{kind}`: {}", e.inner())),
                Some(_) => E::custom(format!("kind `{kind}`: {}: {}", e.path(), e.inner())),
            })
        }
        Ok(match kind {
            StepKind::Consent => Completion::Consent(fields(kind, body)?),
            StepKind::Instructions => Completion::Instructions(fields(kind, body)?),
            StepKind::Comprehension => Completion::Comprehension(fields(kind, body)?),
            StepKind::AttentionCheck => Completion::AttentionCheck(fields(kind, body)?),
            StepKind::Preference => Completion::Preference(fields(kind, body)?),
            StepKind::Questionnaire => Completion::Questionnaire(fields(kind, body)?),
            StepKind::Likert => Completion::Likert(fields(kind, body)?),
            StepKind::Behaviour => Completion::Behaviour(fields(kind, body)?),
            StepKind::Ranking => Completion::Ranking(fields(kind, body)?),
            other @ (StepKind::Query
            | StepKind::Break
            | StepKind::RewardQuery
            | StepKind::RewardBreak
            | StepKind::Done) => {
                // COMPLETED lists none of these; kept apart so that a new kind must be placed.
                return Err(E::custom(format!("kind `{other}`: not a step that is completed")));
            }
        })
    }

    /// The schema of kind `kind`'s completion: its fields' object with `kind` added.
    fn schema_of(kind: StepKind) -> RefOr<Schema> {
        use utoipa::PartialSchema;
        let fields = match kind {
            StepKind::AttentionCheck => Checked::schema(),
            StepKind::Preference => Written::schema(),
            StepKind::Behaviour => Compared::schema(),
            StepKind::Comprehension | StepKind::Questionnaire | StepKind::Likert | StepKind::Ranking => {
                Values::schema()
            }
            _ => Seen::schema(),
        };
        crate::openapi::tagged(fields, "kind", kind.name())
    }
}

impl<'de> Deserialize<'de> for Completion {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Completion, D::Error> {
        let body = serde_json::Map::<String, Value>::deserialize(d)?;
        Completion::read(body)
    }
}

impl utoipa::PartialSchema for Completion {
    fn schema() -> RefOr<Schema> {
        let mapping = COMPLETED.iter().map(|(k, name)| (k.name(), format!("#/components/schemas/{name}")));
        let mut one_of = OneOfBuilder::new()
            .description(Some(
                "Body of a step completion: the step's `kind` and the fields that kind takes; `at`, the step's key \
                 as `GET /api/session/step` gave it, on every kind.",
            ))
            .discriminator(Some(Discriminator::with_mapping("kind", mapping)));
        for (_, name) in COMPLETED {
            one_of = one_of.item(Ref::from_schema_name(name));
        }
        RefOr::T(Schema::OneOf(one_of.build()))
    }
}

impl ToSchema for Completion {
    fn schemas(schemas: &mut Vec<(String, RefOr<Schema>)>) {
        for (kind, name) in COMPLETED {
            schemas.push((name.to_string(), Completion::schema_of(kind)));
        }
        <Seen as ToSchema>::schemas(schemas);
        <Values as ToSchema>::schemas(schemas);
        <Checked as ToSchema>::schemas(schemas);
        <Written as ToSchema>::schemas(schemas);
        <Compared as ToSchema>::schemas(schemas);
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
    if let Some(at) = c.at()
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
    if c.kind() != current.kind() {
        return Err(AppError::Conflict(CompletionError::NotCurrent(c.kind()).to_string()));
    }
    let payload = attune_study::completion::complete(protocol, &s.condition, &progress, &current, c.given()?).map_err(
        |e| match e {
            CompletionError::NotCurrent(_) => AppError::Conflict(e.to_string()),
            CompletionError::Invalid(m) => AppError::BadRequest(m),
            CompletionError::Inconsistent(m) => AppError::Internal(m),
        },
    )?;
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
