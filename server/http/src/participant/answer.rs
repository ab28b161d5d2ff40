//! The queries a participant answers and their answers: the current query's pair (chosen in the
//! background in an active round), a reward round's query, and the answer checked against the
//! study's rules (`attune_study::completion`) and stored durably before it is acknowledged.

use super::*;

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
pub(super) async fn query(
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
    let served = app.store.mark_served(s.participant.id, &r.id, index as i64, app.store.now_ms()).await?;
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
pub(super) async fn reward_query(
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
    let served = app.store.mark_served(s.participant.id, &r.id, index as i64, app.store.now_ms()).await?;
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
    /// What the participant did on the query screen (states shown, the view turned); at most
    /// [`MAX_EVENTS`] of them and [`MAX_EVENT_BYTES`] as JSON (413 beyond).
    #[serde(default)]
    #[schema(max_items = 2000)]
    pub events: Vec<attune_study::interaction::InteractionEvent>,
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
pub(super) async fn answer(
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
    let bytes = serde_json::to_string(&a.events).map_err(|e| AppError::Internal(e.to_string()))?.len();
    if bytes > MAX_EVENT_BYTES {
        return Err(AppError::Rejected(
            StatusCode::PAYLOAD_TOO_LARGE,
            format!("events: {bytes} bytes as JSON, at most {MAX_EVENT_BYTES} per answer"),
        ));
    }
    let protocol = &s.study.protocol;
    if let Some(k) = attune_service::reward_round::reward_round(protocol, &a.round) {
        return answer_reward(&app, &s, k, a).await;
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
    store_answer(&app, &s, &protocol.rounds[round].id, &a, &turn.jobs).await
}

/// A behaviour comparison's log, checked: at most [`MAX_EVENTS`] events, each of behaviour 1 or
/// 2 at a frame of the animation, at a time within a day, as is `client_ms`.
pub(super) fn behaviour_events(
    events: &[BehaviourEventBody],
    client_ms: Option<i64>,
) -> Result<Vec<BehaviourEvent>, AppError> {
    let day = 0..=86_400_000;
    if client_ms.is_some_and(|ms| !day.contains(&ms)) {
        return Err(AppError::BadRequest("client_ms: must be between 0 and 86400000".into()));
    }
    if events.len() > MAX_EVENTS {
        return Err(AppError::BadRequest(format!("events: at most {MAX_EVENTS} events per comparison")));
    }
    let frames = attune_study::protocol::BEHAVIOUR_FRAMES;
    events
        .iter()
        .enumerate()
        .map(|(i, e)| match u8::try_from(e.which) {
            Ok(which @ 1..=2) if e.frame < frames && day.contains(&e.t_ms) => {
                Ok(BehaviourEvent { kind: e.kind, which, frame: e.frame, t_ms: e.t_ms })
            }
            _ => Err(AppError::BadRequest(format!(
                "events[{i}]: `which` is 1 or 2, `frame` below {frames}, `t_ms` within a day"
            ))),
        })
        .collect()
}

/// Stores answer `a` to query `a.index` of round `round` with its response time from the query's
/// first serving, and queues `jobs` (answer counts to train at) in the same transaction; stored
/// (and synced) before the acknowledgement, and a repeat returns the first record.
pub(super) async fn store_answer(
    app: &AppState,
    s: &Session,
    round: &RoundId,
    a: &AnswerBody,
    jobs: &[i64],
) -> Result<Json<AnswerAck>, AppError> {
    let served = app.store.mark_served(s.participant.id, round, a.index as i64, app.store.now_ms()).await?;
    let record = NewAnswer {
        participant: s.participant.id,
        round: round.clone(),
        query_index: a.index as i64,
        answer: a.answer,
        server_ms: (app.store.now_ms() - served).max(0),
        client_ms: a.client_ms,
        events: a.events.clone(),
    };
    let ack = app.store.record_answer(&record, jobs).await?;
    if !jobs.is_empty() {
        app.jobs_queued.notify_waiters();
    }
    Ok(Json(AnswerAck { acknowledged: true, answer: ack, step: step_view(app, s).await? }))
}

/// Stores the answer to query `a.index` of reward round `k`; its last answer queues the round's
/// reward job in the same transaction.
pub(super) async fn answer_reward(
    app: &AppState,
    s: &Session,
    k: usize,
    a: AnswerBody,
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
    store_answer(app, s, &r.id, &a, &jobs).await
}
