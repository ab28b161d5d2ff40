//! A study's data as tables: every participant's rows from the store, each table exportable as
//! CSV or JSON Lines, and all of them in one zip bundle with a manifest (the documents
//! themselves are `attune-report`'s), streamed to the client as they are read.
//!
//! Each table's columns carry their meaning, so the bundle's data dictionary is built from the
//! same list the rows are written by and cannot drift from it.

use crate::auth::Researcher;
use crate::error::AppError;
use crate::{AppState, StudyRuntime};
pub use attune_report::Format;
use attune_report::rows::{
    AnswerRow, AuditRow, BehaviourRow, CheckAnswer, CheckKind, CheckRow, ChoiceRow, ComparisonRow, FeatureRead, JobRow,
    ModelRow, PairRow, ParticipantRow, PriorRow, QualityRow, RewardRow, Row, StepRow, TrajectoryRow, columns,
};
use attune_report::{BundleWriter, RowEncoder};
use attune_service::console::Seen;
use attune_service::pseudonym::IdKind;
use attune_store::{Role, Store};
use attune_study::protocol::QuerySlot;
use attune_study::step_key::StepKey;
use attune_study::step_payload::StepPayload;
use axum::body::Bytes;
use serde_json::Value;
use std::io::Write;
use std::sync::{Arc, Mutex, PoisonError};
use tokio::sync::mpsc;

pub use attune_report::rows::TABLES;

/// A JSON text stored by the server, parsed back for export (stored text that is not JSON is
/// exported as the text itself rather than lost).
fn stored_json(text: &str) -> Value {
    serde_json::from_str(text).unwrap_or_else(|_| Value::String(text.to_string()))
}

/// What to export: the bundle, or one table in one format.
#[derive(Clone, Copy, Debug)]
pub enum Export {
    /// `bundle.zip`: every table `reader` may see, the protocol and the manifest.
    Bundle,
    /// One table (a name of [`TABLES`]) as CSV or JSON Lines.
    Table(&'static str, Format),
}

/// How many bytes an export gathers before sending them on: big enough for few, large writes,
/// small enough that a study's size never shows in the server's memory.
const CHUNK_BYTES: usize = 256 * 1024;

/// Chunks in flight to a slow client before the export waits for it.
const CHUNKS_IN_FLIGHT: usize = 4;

/// How long a client may take no bytes at all before its export is given up.
const STALLED_AFTER: std::time::Duration = std::time::Duration::from_secs(60);

/// The bytes an export has made and not yet sent (the zip writer writes here).
#[derive(Clone, Default)]
struct Spool(Arc<Mutex<Vec<u8>>>);

impl Spool {
    fn lock(&self) -> std::sync::MutexGuard<'_, Vec<u8>> {
        self.0.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

impl Write for Spool {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.lock().extend_from_slice(buf);
        Ok(buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// Why an export stopped before its end.
enum Stopped {
    /// The client went away: nothing more to do.
    ClientGone,
    /// Reading or writing failed: the response is cut short, so the client sees an incomplete
    /// download rather than a file that looks whole.
    Failed(String),
}

impl From<AppError> for Stopped {
    fn from(e: AppError) -> Stopped {
        Stopped::Failed(e.to_string())
    }
}

impl From<attune_service::ServiceError> for Stopped {
    fn from(e: attune_service::ServiceError) -> Stopped {
        Stopped::Failed(e.to_string())
    }
}

impl From<attune_report::RowError> for Stopped {
    fn from(e: attune_report::RowError) -> Stopped {
        Stopped::Failed(e.to_string())
    }
}

impl From<attune_report::BundleError> for Stopped {
    fn from(e: attune_report::BundleError) -> Stopped {
        Stopped::Failed(e.to_string())
    }
}

/// Where rows go: into the bundle's archive, or straight into one table's document.
enum Sink {
    // Boxed: the zip writer's state is some kilobytes, the encoder's some hundred bytes.
    Bundle(Box<BundleWriter<Spool>>),
    Table(Box<RowEncoder>),
}

/// An export on its way to the client: rows are encoded into the spool and sent on in chunks
/// through a bounded channel, so the export waits for a slow client instead of piling up.
struct Outgoing {
    sink: Sink,
    spool: Spool,
    tx: mpsc::Sender<Result<Bytes, std::io::Error>>,
}

impl Outgoing {
    fn row<R: Row>(&mut self, row: &R) -> Result<(), Stopped> {
        match &mut self.sink {
            Sink::Bundle(bundle) => bundle.typed(row)?,
            Sink::Table(encoder) => encoder.typed(row, &mut self.spool.lock())?,
        }
        Ok(())
    }

    /// Sends what has gathered, once there is a chunk's worth (or anything, with `all`).
    async fn send(&self, all: bool) -> Result<(), Stopped> {
        let chunk = {
            let mut spool = self.spool.lock();
            if spool.is_empty() || (!all && spool.len() < CHUNK_BYTES) {
                return Ok(());
            }
            std::mem::take(&mut *spool)
        };
        match tokio::time::timeout(STALLED_AFTER, self.tx.send(Ok(Bytes::from(chunk)))).await {
            Ok(Ok(())) => Ok(()),
            // Gone, or taking nothing for so long that the export would be held open for it alone.
            Ok(Err(_)) | Err(_) => Err(Stopped::ClientGone),
        }
    }
}

/// An export as a streamed response body: rows are read participant by participant and
/// written as they are read, so the server's memory holds one participant's rows and a few
/// chunks, whatever the study's size. A failure part-way cuts the body short (logged).
pub fn stream(
    app: AppState,
    study: Arc<StudyRuntime>,
    reader: Researcher,
    export: Export,
    include_pilots: bool,
) -> axum::body::Body {
    let (tx, mut rx) = mpsc::channel(CHUNKS_IN_FLIGHT);
    let spool = Spool::default();
    let slug = study.protocol.slug.to_string();
    let sink = match export {
        Export::Bundle => Sink::Bundle(Box::new(BundleWriter::new(spool.clone(), &slug))),
        Export::Table(name, format) => {
            let mut encoder = RowEncoder::new(format, columns(name).unwrap_or_default(), &slug);
            encoder.header(&mut spool.lock());
            Sink::Table(Box::new(encoder))
        }
    };
    let mut out = Outgoing { sink, spool, tx };
    tokio::spawn(async move {
        match produce(&app, &study, &reader, export, include_pilots, &mut out).await {
            Ok(()) | Err(Stopped::ClientGone) => {}
            Err(Stopped::Failed(e)) => {
                tracing::error!(study = %slug, ?export, error = %e, "export failed part-way; the download is cut short");
                let _ = out.tx.send(Err(std::io::Error::other(e))).await;
            }
        }
    });
    // poll_fn, not unfold: a body may be polled again after its end (the compression layer
    // does), and the receiver answers that with its end again.
    let chunks = futures_util::stream::poll_fn(move |cx| rx.poll_recv(cx));
    axum::body::Body::from_stream(chunks)
}

async fn produce(
    app: &AppState,
    study: &Arc<StudyRuntime>,
    reader: &Researcher,
    export: Export,
    include_pilots: bool,
    out: &mut Outgoing,
) -> Result<(), Stopped> {
    // Pilots are the researchers' own tries: in an export only when asked for.
    let mut people = study.console.participants(app, study).await?;
    people.retain(|seen| include_pilots || !seen.participant.pilot);
    match export {
        Export::Table(name, _) => write_table(app, study, reader, name, &people, out).await?,
        Export::Bundle => {
            let mut names: Vec<(&str, Format)> = TABLES
                .iter()
                .filter(|&&t| t != "audit" || reader.role == Role::Owner)
                .map(|&t| (t, Format::Csv))
                .collect();
            names.push(("models", Format::JsonLines));
            for (name, format) in names {
                if let Sink::Bundle(bundle) = &mut out.sink {
                    bundle.table(name, columns(name).unwrap_or_default(), format)?;
                }
                write_table(app, study, reader, name, &people, out).await?;
            }
            let Sink::Bundle(bundle) =
                std::mem::replace(&mut out.sink, Sink::Table(Box::new(RowEncoder::new(Format::Csv, &[], ""))))
            else {
                return Err(Stopped::Failed("the bundle's writer went missing".into()));
            };
            bundle.finish(&study.protocol, attune_store::now_ms())?;
        }
    }
    out.send(true).await
}

/// Every row of one table, in join order, as `reader` may see them: external ids as its role
/// shows them, the audit log for owners only.
async fn write_table(
    app: &AppState,
    study: &StudyRuntime,
    reader: &Researcher,
    name: &str,
    people: &[Seen],
    out: &mut Outgoing,
) -> Result<(), Stopped> {
    let store = &app.store;
    match name {
        "pairs" => {
            for row in pairs(study) {
                out.row(&row)?;
                out.send(false).await?;
            }
        }
        "trajectories" => {
            for row in trajectories(study) {
                out.row(&row)?;
                out.send(false).await?;
            }
        }
        "priors" => {
            for r in store.priors(study.id).await.map_err(AppError::from)? {
                let prior = store.prior(&r.version).await.map_err(AppError::from)?;
                out.row(&PriorRow {
                    version: r.version,
                    round: r.round,
                    kind: r.kind,
                    participants: r.participants,
                    answers: r.answers,
                    created_ms: r.created_ms,
                    prior: prior.as_deref().map(stored_json),
                })?;
                out.send(false).await?;
            }
        }
        "audit" => {
            if reader.role != Role::Owner {
                return Err(Stopped::Failed("the audit log is for owners".into()));
            }
            for e in store.audit_log(study.protocol.slug.as_str()).await.map_err(AppError::from)? {
                out.row(&AuditRow {
                    id: e.id,
                    at_ms: e.at_ms,
                    token_id: e.token_id,
                    who: e.who,
                    action: e.action.name().to_string(),
                    detail: e.detail,
                    address: e.address,
                })?;
                out.send(false).await?;
            }
        }
        _ => {
            for seen in people {
                participant_rows(store, study, reader, name, seen, out).await?;
                out.send(false).await?;
            }
        }
    }
    Ok(())
}

/// One participant's rows of a table (one of the per-participant ones), written to `out`.
async fn participant_rows(
    store: &Store,
    study: &StudyRuntime,
    reader: &Researcher,
    name: &str,
    seen: &Seen,
    out: &mut Outgoing,
) -> Result<(), Stopped> {
    let p = &seen.participant;
    let q = &seen.digest.quality;
    let number = p.number;
    let external = reader.external_id(study, IdKind::Participant, p.external_id.as_deref());
    match name {
        "participants" => out.row(&ParticipantRow {
            participant: number,
            // Consent gives the number: before it, a participant holds none.
            condition_number: p.started_ms.map(|_| p.condition_number),
            external_id: external,
            condition: stored_json(&p.condition),
            completion_code: p.ending.as_ref().and_then(|e| e.code.clone()),
            joined_ms: p.joined_ms,
            finished_ms: p.finished_ms,
            device: p.device.clone(),
            screen: p.screen.clone(),
            flagged: q.flagged,
            flag_reasons: (!q.reasons.is_empty()).then(|| q.reasons.join("; ")),
            study_id: p.recruiter_study.clone(),
            session_id: reader.external_id(study, IdKind::Submission, p.recruiter_session.as_deref()),
            pilot: p.pilot,
            outcome: p.ending.as_ref().map(|e| e.outcome.name().to_string()),
            outcome_ms: p.ending.as_ref().map(|e| e.at_ms),
            earlier_completed: p.earlier_completed,
        })?,
        "quality" => {
            for r in &q.rounds {
                out.row(&QualityRow {
                    participant: number,
                    round: r.round.clone(),
                    repeats: r.repeats.of,
                    repeats_agreed: r.repeats.hits,
                    held_out: r.held_out.of,
                    held_out_agreed: r.held_out.hits,
                    answers: r.fast.of,
                    fast: r.fast.hits,
                })?;
            }
        }
        "choices" => {
            for c in store.choices(p.id).await.map_err(AppError::from)? {
                out.row(&ChoiceRow {
                    participant: number,
                    round: c.round,
                    query: c.query,
                    first_state: c.states.0,
                    second_state: c.states.1,
                    strategy: c.strategy,
                    score: c.score,
                    fallback: c.fallback,
                    chosen_ms: c.chosen_ms,
                })?;
            }
        }
        "answers" => {
            for (a, events) in store.answers_with_events(p.id).await.map_err(AppError::from)? {
                let (pair_index, repeat) = answer_pair(study, &a);
                out.row(&AnswerRow {
                    participant: number,
                    external_id: external.clone(),
                    round: a.round,
                    query_index: a.query_index,
                    pair_index,
                    repeat,
                    answer: a.answer,
                    server_ms: a.server_ms,
                    client_ms: a.client_ms,
                    answered_ms: a.answered_ms,
                    events: stored_json(&events),
                })?;
            }
        }
        "steps" => {
            for (step, payload) in &seen.digest.steps {
                out.row(&StepRow { participant: number, step: step.clone(), payload: payload.clone() })?;
            }
        }
        "checks" => {
            for (step, payload) in &seen.digest.steps {
                if let Some(row) = check_row(study, number, step, payload) {
                    out.row(&row)?;
                }
            }
        }
        "jobs" => {
            for j in &seen.digest.jobs {
                out.row(&JobRow {
                    participant: number,
                    round: j.round.clone(),
                    n_answers: j.n_answers,
                    status: j.status.name().to_string(),
                    attempts: j.attempts,
                    error: j.error.clone(),
                })?;
            }
        }
        "models" => {
            for (round, n_answers, model) in store.models(p.id).await.map_err(AppError::from)? {
                out.row(&ModelRow { participant: number, round, n_answers, model: stored_json(&model) })?;
            }
        }
        "rewards" | "behaviours" => {
            for (round, json) in store.rewards(p.id).await.map_err(AppError::from)? {
                let Some(k) = attune_service::reward_round::reward_round(&study.protocol, &round) else { continue };
                let learned: attune_learn::reward_round::RoundRewards = serde_json::from_str(&json)
                    .map_err(|e| Stopped::Failed(format!("participant {number}: stored rewards: {e}")))?;
                if name == "rewards" {
                    for row in reward_rows(study, k, number, &learned) {
                        out.row(&row)?;
                    }
                } else {
                    for row in behaviour_rows(study, k, number, &learned) {
                        out.row(&row)?;
                    }
                }
            }
        }
        "comparisons" => {
            for (step, payload) in &seen.digest.steps {
                if let Some(row) = comparison_row(number, step, payload) {
                    out.row(&row)?;
                }
            }
        }
        other => return Err(Stopped::Failed(format!("no table `{other}` per participant"))),
    }
    Ok(())
}

/// Which of the round's shared pairs an answer asked (`None` for an active round's chosen pair),
/// and whether it was a repeat (`None` for an answer of no round in the protocol).
fn answer_pair(study: &StudyRuntime, a: &attune_store::AnswerRecord) -> (Option<i64>, Option<bool>) {
    let round = study.protocol.rounds.iter().find(|r| r.id == a.round);
    let slot = round.and_then(|r| r.slot(a.query_index as usize));
    let shared = |j: usize| round.and_then(|r| r.selection).is_none_or(|sel| j < sel.warmup);
    let reward = attune_service::reward_round::reward_round(&study.protocol, &a.round).is_some();
    match slot {
        Some(QuerySlot::New(j)) => (shared(j).then_some(j as i64), Some(false)),
        Some(QuerySlot::Repeat(j)) => (shared(j).then_some(j as i64), Some(true)),
        // A reward query asks the round's pair of its own index.
        None if reward => (Some(a.query_index), Some(false)),
        None => (None, None),
    }
}

/// A completed step's row of `checks`, if it is a check.
fn check_row(study: &StudyRuntime, number: i64, step: &StepKey, payload: &StepPayload) -> Option<CheckRow> {
    let protocol = &study.protocol;
    let passed = !payload.failed_check();
    match (step, payload) {
        (StepKey::AttentionCheck { round, check }, StepPayload::Check { answer, expected }) => {
            let after = protocol.rounds.iter().find(|r| r.id == *round).and_then(|r| r.attention_checks.get(*check));
            Some(CheckRow {
                participant: number,
                check: CheckKind::Attention,
                round: Some(round.to_string()),
                index: *check,
                after: after.map(|c| c.after),
                expected: Some(CheckAnswer::Answer(*expected)),
                given: CheckAnswer::Answer(*answer),
                passed,
            })
        }
        (StepKey::Comprehension { attempt }, StepPayload::Quiz { chosen, .. }) => {
            let right = protocol.comprehension.as_ref().map(|q| q.questions.iter().map(|q| q.correct).collect());
            Some(CheckRow {
                participant: number,
                check: CheckKind::Comprehension,
                round: None,
                index: *attempt,
                after: None,
                expected: right.map(CheckAnswer::Options),
                given: CheckAnswer::Options(chosen.clone()),
                passed,
            })
        }
        _ => None,
    }
}

/// A completed step's row of `comparisons`, if it compared a reward round's behaviours.
fn comparison_row(number: i64, step: &StepKey, payload: &StepPayload) -> Option<ComparisonRow> {
    match (step, payload) {
        (
            StepKey::Behaviour { round, context },
            StepPayload::Behaviour { shown_first, preferred, calibrated_rating, comparison_rating, client_ms, events },
        ) => Some(ComparisonRow {
            participant: number,
            round: round.clone(),
            context: *context,
            shown_first: shown_first.name().to_string(),
            preferred: *preferred,
            calibrated_rating: *calibrated_rating,
            comparison_rating: *comparison_rating,
            client_ms: *client_ms,
            events: events.clone(),
        }),
        _ => None,
    }
}

/// The `rewards` rows of one participant's reward round `k`: the calibrated reward and the
/// round's comparison.
fn reward_rows(
    study: &StudyRuntime,
    k: usize,
    number: i64,
    learned: &attune_learn::reward_round::RoundRewards,
) -> Vec<RewardRow> {
    let r = &study.protocol.reward_rounds[k];
    let names = r.environment.features();
    [
        ("calibrated", &learned.calibrated, &learned.calibrated_features),
        ("comparison", &learned.comparison, &learned.comparison_features),
    ]
    .into_iter()
    .map(|(which, reward, reads)| RewardRow {
        participant: number,
        round: r.id.to_string(),
        reward: which.to_string(),
        weights: names.iter().zip(reward.weights).map(|(f, w)| (f.name().to_string(), w)).collect(),
        bias: reward.bias,
        reads: reads
            .iter()
            .map(|s| FeatureRead {
                feature: names.get(s.feature).map(|f| f.name().to_string()),
                round: s.round.clone(),
                n_answers: s.n_answers,
            })
            .collect(),
        pairs: reward.pairs.len(),
        seed: reward.seed,
    })
    .collect()
}

/// The `behaviours` rows of one participant's reward round `k`.
fn behaviour_rows(
    study: &StudyRuntime,
    k: usize,
    number: i64,
    learned: &attune_learn::reward_round::RoundRewards,
) -> Vec<BehaviourRow> {
    let r = &study.protocol.reward_rounds[k];
    let mut rows = Vec::new();
    for (c, b) in learned.behaviours.iter().enumerate() {
        for (which, t) in [("calibrated", &b.calibrated), ("comparison", &b.comparison)] {
            rows.push(BehaviourRow {
                participant: number,
                round: r.id.to_string(),
                context: c,
                context_1: b.context[0],
                context_2: b.context[1],
                reward: which.to_string(),
                trajectory: t.chosen,
                learned_return: t.returns.get(t.chosen).copied(),
                returns: t.returns.clone(),
            });
        }
    }
    rows
}

/// The `trajectories` rows: per reward round and context, every trajectory of its set.
fn trajectories(study: &StudyRuntime) -> Vec<TrajectoryRow> {
    let mut rows = Vec::new();
    for (r, rt) in study.protocol.reward_rounds.iter().zip(&study.rewards) {
        for (c, set) in rt.inspections.iter().enumerate() {
            for (i, t) in set.trajectories.iter().enumerate() {
                rows.push(TrajectoryRow {
                    round: r.id.to_string(),
                    context: c,
                    trajectory: i,
                    waypoints: t.iter().map(|w| w.to_array().to_vec()).collect(),
                    joints: set
                        .frames(&study.references[rt.source], i, t.len())
                        .map(|f| f.iter().map(|s| s.joints.0.to_vec()).collect())
                        .unwrap_or_default(),
                });
            }
        }
    }
    rows
}

/// The `pairs` rows: per round and query, state 1 then state 2; then each reward round's.
fn pairs(study: &StudyRuntime) -> Vec<PairRow> {
    let mut rows = Vec::new();
    let feature = study.protocol.rounds.iter().map(|r| (&r.id, r.environment)).zip(study.pairs.iter());
    let reward = study
        .protocol
        .reward_rounds
        .iter()
        .map(|r| (&r.id, r.environment))
        .zip(study.rewards.iter().map(|rt| &rt.pairs));
    for ((id, environment), pairs) in feature.chain(reward) {
        for (index, (first, second)) in pairs.iter().enumerate() {
            for (which, s) in [(1, first), (2, second)] {
                rows.push(PairRow::new(id, index, which, environment.name(), s.state.to_array(), s.joints.0));
            }
        }
    }
    rows
}
