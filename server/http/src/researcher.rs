//! The researcher API, behind a researcher token (created with `attune researcher-token`, never
//! shown to participants): studies, participants and their progress, answers with response
//! times, response-time statistics, training jobs, and exports (CSV and JSON Lines of every
//! participant's answers).

use crate::AppState;
use crate::auth::{Own, Read, Researcher, ResearcherStudy};
use crate::error::AppError;
use crate::export::{self, Format};
use crate::extract::{Json, Path, Query};
use crate::limits::ClientAddress;
use attune_service::console::Seen;
use attune_service::enrolment::ConditionNames;
use attune_sim::SceneObject;
use attune_store::JobStatus;
use attune_store::{AnswerRecord, AuditAction, AuditEntry, ParticipantTally};
use attune_study::counterbalance::Condition;
use attune_study::flow::StepSummary;
use attune_study::flow::current_step;
use attune_study::outcome::Outcome;
use attune_study::protocol::ModelVariant;
use attune_study::protocol::{RoundId, StudySlug};
use attune_study::results::{Analysis, ParticipantSteps, analyze};
use attune_study::screen::RoundDescription;
use attune_study::stats::Summary;
use axum::extract::State;
use axum::http::header;
use axum::response::IntoResponse;
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use utoipa::ToSchema;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

/// The researcher routes, each registered with its OpenAPI operation.
pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(studies))
        .routes(routes!(participants))
        .routes(routes!(answers))
        .routes(routes!(response_times))
        .routes(routes!(jobs))
        .routes(routes!(models))
        .routes(routes!(export))
        .routes(routes!(plot))
        .routes(routes!(analysis))
        .routes(routes!(balance))
        .routes(routes!(audit))
        .routes(routes!(new_resume_code))
        .routes(routes!(erase))
        .routes(routes!(open_pilot, erase_pilots))
        .routes(routes!(server_load))
        .routes(routes!(warm_start))
        .routes(routes!(rewards))
}

/// What this server process is doing for everyone's views: the render thread's load, the frame
/// cache, the open render streams. Counters run from the process's start; the console shows
/// rates from the difference between two polls.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct ServerLoad {
    /// Milliseconds since this process began serving, when these figures were read.
    pub uptime_ms: u64,
    /// The render thread.
    pub render: attune_service::rendering::RenderLoad,
    /// The frames drawn once and sent to every viewer of them.
    pub frame_cache: attune_service::frame_cache::FrameCacheStats,
    /// Render streams open now, and the most this server holds.
    pub render_streams: usize,
    /// The most render streams this server holds.
    pub max_render_streams: usize,
    /// From this many views waiting, live views are drawn smaller (0: never).
    pub overload_backlog: usize,
}

/// The render load of this server process (the researcher's console shows it during a launch).
/// Any researcher token may read it: it says how busy the server is, nothing of any study's
/// participants, and costs two locks and a few counters.
#[utoipa::path(get, path = "/api/researcher/server", tag = "researcher", security(("researcher" = [])),
    responses((status = OK, description = "The render load, the frame cache and the open streams", body = ServerLoad)))]
async fn server_load(State(app): State<AppState>, _researcher: Researcher) -> Json<ServerLoad> {
    Json(ServerLoad {
        uptime_ms: app.started.elapsed().as_millis() as u64,
        render: app.rendering.load(),
        frame_cache: app.frames.stats(),
        render_streams: app.streams.open(crate::limits::StreamKind::Render),
        max_render_streams: app.limits.max_streams,
        overload_backlog: app.limits.overload_backlog,
    })
}

/// The studies this server runs, and what the asking token may do in them.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct Studies {
    /// The researcher token asking (the console shows only what it may use).
    pub token: TokenView,
    /// By slug.
    pub studies: Vec<StudyOverview>,
}

/// A researcher token as its holder sees it: never the token itself.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct TokenView {
    /// Its id (`attune researcher-token list`).
    pub id: i64,
    /// Its label.
    pub label: String,
    /// What it may do.
    pub role: attune_store::Role,
    /// Which external ids it sees.
    pub external_ids: attune_store::ExternalIds,
    /// The one study it reaches; `null`: every study.
    pub study: Option<String>,
}

/// A study with its participant counts.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct StudyOverview {
    /// The slug.
    pub slug: String,
    /// The title.
    pub title: String,
    /// The protocol's seed (query pairs, reference states, counterbalancing).
    pub seed: u64,
    /// Participants who joined.
    pub participants: usize,
    /// Participants who finished.
    pub finished: usize,
    /// The rounds, in protocol order.
    pub rounds: Vec<RoundOverview>,
}

/// A round of a protocol.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct RoundOverview {
    /// What the round is.
    #[serde(flatten)]
    pub round: RoundDescription,
    /// Queries asked.
    pub queries: usize,
    /// The rounds sharing its state pairs name this set; `null`: pairs of its own.
    pub shared_pairs: Option<String>,
    /// Scene objects not drawn in its views.
    pub hidden: Vec<SceneObject>,
    /// The reference states its models are shown over.
    pub reference_states: usize,
    /// Models are trained after this many answers.
    pub models_after: Vec<usize>,
}

/// Studies with participant counts.
#[utoipa::path(get, path = "/api/researcher/studies", tag = "researcher", security(("researcher" = [])),
    responses((status = OK, description = "The studies", body = Studies)))]
async fn studies(State(app): State<AppState>, researcher: Researcher) -> Result<Json<Studies>, AppError> {
    let mut out = Vec::new();
    // A token for one study lists that study only.
    let mut slugs: Vec<&StudySlug> = app.studies.keys().filter(|s| researcher.may_open(s.as_str()).is_ok()).collect();
    slugs.sort();
    for slug in slugs {
        let s = &app.studies[slug];
        let (participants, finished) = app.store.participant_counts(s.id).await?;
        let rounds = s
            .protocol
            .rounds
            .iter()
            .map(|r| RoundOverview {
                round: RoundDescription::of(r),
                queries: r.queries,
                shared_pairs: r.pairs.shared.clone(),
                hidden: r.hidden.clone(),
                reference_states: r.reference_states,
                models_after: r.models_after.clone(),
            })
            .collect();
        out.push(StudyOverview {
            slug: slug.to_string(),
            title: s.protocol.title.clone(),
            seed: s.protocol.seed,
            participants: participants as usize,
            finished: finished as usize,
            rounds,
        });
    }
    let token = TokenView {
        id: researcher.token_id,
        label: researcher.label,
        role: researcher.role,
        external_ids: researcher.external_ids,
        study: researcher.study,
    };
    Ok(Json(Studies { token, studies: out }))
}

/// A study's participants.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct Participants {
    /// The study's slug.
    pub study: String,
    /// In the order they joined.
    pub participants: Vec<ParticipantOverview>,
    /// How many participants ended each way (every outcome, zeros included; pilots apart).
    pub outcomes: Vec<OutcomeCount>,
    /// How many were turned away before joining, by reason (nothing else is kept of them).
    pub screened_out: Vec<ScreeningCount>,
    /// The study's joins a minute on this server since it started: bursts beyond the
    /// protocol's `joins_per_minute` were refused (the join page retries by itself).
    pub joins: attune_service::joins::JoinBursts,
}

/// Participants who ended one way.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct OutcomeCount {
    /// The outcome.
    pub outcome: Outcome,
    /// How many (pilots apart).
    pub participants: usize,
}

/// People turned away before joining for one reason.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct ScreeningCount {
    /// `device` (not accepted), `full` or `closed`.
    pub reason: String,
    /// How many refused joins.
    pub joins: i64,
}

/// A participant, their condition and progress.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct ParticipantOverview {
    /// Their number in the study.
    pub number: i64,
    /// The recruiting platform's id, if the join link carried one: for an analyst its keyed
    /// pseudonym (unless their token shows ids), for a viewer null.
    pub external_id: Option<String>,
    /// Their counterbalanced condition (null before they have one).
    pub condition: Option<ConditionNames>,
    /// When they joined (ms since the epoch).
    pub joined_ms: i64,
    /// When they finished.
    pub finished_ms: Option<i64>,
    /// How their part ended, once it has.
    pub outcome: Option<Outcome>,
    /// When it ended (ms since the epoch).
    pub outcome_ms: Option<i64>,
    /// A researcher's pilot session: left out of every count, the analysis and the exports.
    pub pilot: bool,
    /// The kind of device they joined from.
    pub device: Option<attune_study::devices::Device>,
    /// Their screen, `WIDTHxHEIGHT@DENSITY`.
    pub screen: Option<String>,
    /// The number their counterbalanced condition comes from (see `GET .../balance`).
    pub condition_number: i64,
    /// When they last did anything the server saw (ms since the epoch).
    pub last_active_ms: i64,
    /// Unfinished and idle past the protocol's `idle_minutes`: their condition number has been
    /// given back for the next participant to join.
    pub idle: bool,
    /// Their current step.
    pub step: StepSummary,
    /// Answers given per round.
    pub answered: Vec<RoundAnswered>,
    /// Models they skip because training failed after its last try, with the error.
    pub skipped_models: Vec<SkippedModel>,
    /// Whether to trust their answers: repeats, held-out fit and fast answers per round, and
    /// the flag with its reasons.
    pub quality: attune_study::quality::ParticipantQuality,
}

/// A model a participant does not inspect: its training failed for good.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct SkippedModel {
    /// The round's id.
    pub round: String,
    /// The model, e.g. `trained_50`.
    pub model: ModelVariant,
    /// Why training failed, as the last try said.
    pub error: String,
}

/// Whether a participant is idle by the rule the store's enrolment gives conditions back by:
/// unfinished and quiet for longer than the protocol's idle time.
fn idle_since_ms(app: &AppState, s: &crate::StudyRuntime) -> i64 {
    app.store.now_ms() - s.protocol.idle_after.as_millis() as i64
}

fn is_idle(p: &attune_store::Participant, tally: &ParticipantTally, idle_since_ms: i64) -> bool {
    p.finished_ms.is_none() && p.ending.is_none() && tally.last_active_ms <= idle_since_ms
}

/// Answers given in one round.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct RoundAnswered {
    /// The round's id.
    pub round: RoundId,
    /// Answers given.
    pub answered: usize,
    /// Queries in the round.
    pub of: usize,
}

/// Participants, conditions and progress.
#[utoipa::path(get, path = "/api/researcher/studies/{slug}/participants", tag = "researcher",
    security(("researcher" = [])), params(("slug" = String, Path, description = "The study's slug", example = "demo")),
    responses((status = OK, description = "The participants", body = Participants)))]
async fn participants(
    State(app): State<AppState>,
    ResearcherStudy { slug, study: s, researcher, .. }: ResearcherStudy,
) -> Result<Json<Participants>, AppError> {
    let idle_since = idle_since_ms(&app, &s);
    let mut out = Vec::new();
    for Seen { participant: p, tally, digest } in s.console.participants(&app, &s).await? {
        let condition = Condition::assign(&s.protocol, p.condition_number as u32);
        let step = current_step(&s.protocol, &condition, &digest.progress);
        let skipped_models = digest
            .skipped()
            .map(|(round, model, error)| SkippedModel { round: round.to_string(), model, error: error.to_string() })
            .collect();
        let answered = s
            .protocol
            .rounds
            .iter()
            .zip(&digest.progress.rounds)
            .map(|(r, rp)| RoundAnswered { round: r.id.clone(), answered: rp.answered, of: r.as_done(rp.warm).asked() })
            .collect();
        out.push(ParticipantOverview {
            number: p.number,
            external_id: researcher.external_id(
                &s,
                attune_service::pseudonym::IdKind::Participant,
                p.external_id.as_deref(),
            ),
            condition: p.condition.clone(),
            joined_ms: p.joined_ms,
            finished_ms: p.finished_ms,
            outcome: p.ending.as_ref().map(|e| e.outcome),
            outcome_ms: p.ending.as_ref().map(|e| e.at_ms),
            pilot: p.pilot,
            idle: is_idle(&p, &tally, idle_since),
            last_active_ms: tally.last_active_ms,
            device: p.device,
            screen: p.screen,
            condition_number: p.condition_number,
            step: step.summary(&s.protocol),
            answered,
            skipped_models,
            quality: digest.quality.clone(),
        });
    }
    let outcomes = Outcome::ALL
        .into_iter()
        .map(|outcome| OutcomeCount {
            outcome,
            participants: out.iter().filter(|p| !p.pilot && p.outcome == Some(outcome)).count(),
        })
        .collect();
    let screened_out = app
        .store
        .screenings(s.id)
        .await?
        .into_iter()
        .map(|(why, joins)| ScreeningCount { reason: why.name().to_string(), joins })
        .collect();
    let joins = s.joins.bursts(s.protocol.joins_per_minute);
    Ok(Json(Participants { study: slug, participants: out, outcomes, screened_out, joins }))
}

/// The participant of a study with this number, or 404 naming the study and the number.
async fn numbered(app: &AppState, s: &crate::StudyRuntime, number: i64) -> Result<attune_store::Participant, AppError> {
    app.store
        .participant_by_number(s.id, number)
        .await?
        .ok_or_else(|| AppError::NotFound(format!("study `{}` has no participant {number}", s.protocol.slug)))
}

async fn participant_answers(
    app: &AppState,
    s: &crate::StudyRuntime,
    number: i64,
) -> Result<(attune_store::Participant, Vec<AnswerRecord>), AppError> {
    let p = numbered(app, s, number).await?;
    let answers = app.store.answers(p.id).await?;
    Ok((p, answers))
}

/// A participant's answers.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct ParticipantAnswers {
    /// The study's slug.
    pub study: String,
    /// The participant's number.
    pub participant: i64,
    /// Their recruiting platform id (an analyst's token: its pseudonym, unless it shows ids).
    pub external_id: Option<String>,
    /// Their answers, in the order given.
    pub answers: Vec<AnswerRecord>,
}

/// A participant's answers with response times.
#[utoipa::path(get, path = "/api/researcher/studies/{slug}/participants/{number}/answers", tag = "researcher",
    security(("researcher" = [])),
    params(("slug" = String, Path, description = "The study's slug", example = "demo"),
           ("number" = i64, Path, description = "The participant's number", example = 0)),
    responses((status = OK, description = "The participant's answers", body = ParticipantAnswers)))]
async fn answers(
    State(app): State<AppState>,
    ResearcherStudy { slug, study: s, researcher, .. }: ResearcherStudy<Read>,
    Path((_, number)): Path<(String, i64)>,
) -> Result<Json<ParticipantAnswers>, AppError> {
    let (p, answers) = participant_answers(&app, &s, number).await?;
    let external_id =
        researcher.external_id(&s, attune_service::pseudonym::IdKind::Participant, p.external_id.as_deref());
    Ok(Json(ParticipantAnswers { study: slug, participant: p.number, external_id, answers }))
}

/// Response times of a study, per round.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct ResponseTimes {
    /// The study's slug.
    pub study: String,
    /// In protocol order.
    pub rounds: Vec<RoundTimes>,
}

/// Response times of one round (null where there are none), defined as in the plots.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct RoundTimes {
    /// The round's id.
    pub round: RoundId,
    /// Measured by the server, from serving a query to storing its answer (ms).
    pub server_ms: Option<Summary>,
    /// Measured by the browser (ms).
    pub client_ms: Option<Summary>,
}

/// Response-time statistics per round.
#[utoipa::path(get, path = "/api/researcher/studies/{slug}/response-times", tag = "researcher",
    security(("researcher" = [])), params(("slug" = String, Path, description = "The study's slug", example = "demo")),
    responses((status = OK, description = "Response times per round", body = ResponseTimes)))]
async fn response_times(
    State(app): State<AppState>,
    ResearcherStudy { slug, study: s, .. }: ResearcherStudy<Read>,
) -> Result<Json<ResponseTimes>, AppError> {
    let summaries = s.console.response_times(&app, &s).await?;
    let rounds = s
        .protocol
        .rounds
        .iter()
        .map(|r| {
            let (server_ms, client_ms) = summaries.get(r.id.as_str()).copied().unwrap_or((None, None));
            RoundTimes { round: r.id.clone(), server_ms, client_ms }
        })
        .collect();
    Ok(Json(ResponseTimes { study: slug, rounds }))
}

/// A study's training jobs.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct Jobs {
    /// The study's slug.
    pub study: String,
    /// By participant, in the order queued.
    pub jobs: Vec<JobView>,
}

/// One training job.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct JobView {
    /// The participant's number.
    pub participant: i64,
    /// The round's id.
    pub round: String,
    /// Trains on the round's first this many answers.
    pub n_answers: i64,
    /// Where it stands.
    pub status: JobStatus,
    /// Times a trainer has started it.
    pub attempts: i64,
    /// The last failed try's error: with `queued`, a retry is waiting; with `failed`, the
    /// participant skips this model.
    pub error: Option<String>,
}

/// Training jobs.
#[utoipa::path(get, path = "/api/researcher/studies/{slug}/jobs", tag = "researcher",
    security(("researcher" = [])), params(("slug" = String, Path, description = "The study's slug", example = "demo")),
    responses((status = OK, description = "The training jobs", body = Jobs)))]
async fn jobs(
    State(app): State<AppState>,
    ResearcherStudy { slug, study: s, .. }: ResearcherStudy,
) -> Result<Json<Jobs>, AppError> {
    let mut out = Vec::new();
    for Seen { participant, digest, .. } in s.console.participants(&app, &s).await? {
        out.extend(digest.jobs.iter().map(|j| JobView {
            participant: participant.number,
            round: j.round.to_string(),
            n_answers: j.n_answers,
            status: j.status,
            attempts: j.attempts,
            error: j.error.clone(),
        }));
    }
    Ok(Json(Jobs { study: slug, jobs: out }))
}

/// A participant's learned calibrated features.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct Models {
    /// The study's slug.
    pub study: String,
    /// The participant's number.
    pub participant: i64,
    /// By round and number of answers trained on.
    pub models: Vec<ModelView>,
}

/// One learned calibrated feature.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct ModelView {
    /// The round's id.
    pub round: String,
    /// Trained on the round's first this many answers.
    pub n_answers: i64,
    /// The model as attune-learn serialises it (network weights, scaling, normalisation).
    #[schema(value_type = Object)]
    pub model: attune_learn::CalibratedFeature,
}

/// A participant's learned calibrated features (round, n_answers, the model as JSON).
#[utoipa::path(get, path = "/api/researcher/studies/{slug}/participants/{number}/models", tag = "researcher",
    security(("researcher" = [])),
    params(("slug" = String, Path, description = "The study's slug", example = "demo"),
           ("number" = i64, Path, description = "The participant's number", example = 0)),
    responses((status = OK, description = "The participant's models", body = Models)))]
async fn models(
    State(app): State<AppState>,
    ResearcherStudy { slug, study: s, .. }: ResearcherStudy<Read>,
    Path((_, number)): Path<(String, i64)>,
) -> Result<Json<Models>, AppError> {
    let (p, _) = participant_answers(&app, &s, number).await?;
    let models = app
        .store
        .models(p.id)
        .await?
        .into_iter()
        .map(|(round, n_answers, model)| ModelView { round: round.to_string(), n_answers, model })
        .collect();
    Ok(Json(Models { study: slug, participant: p.number, models }))
}

/// A participant's reward rounds: what they taught the robot, how it moved, what they chose.
#[utoipa::path(get, path = "/api/researcher/studies/{slug}/participants/{number}/rewards", tag = "researcher",
    security(("researcher" = [])),
    params(("slug" = String, Path, description = "The study's slug", example = "demo"),
           ("number" = i64, Path, description = "The participant's number", example = 0)),
    responses((status = OK, description = "The participant's reward rounds", body = attune_service::reward_round::ParticipantRewards)))]
async fn rewards(
    State(app): State<AppState>,
    ResearcherStudy { slug, study: s, .. }: ResearcherStudy<Read>,
    Path((_, number)): Path<(String, i64)>,
) -> Result<Json<attune_service::reward_round::ParticipantRewards>, AppError> {
    let p = numbered(&app, &s, number).await?;
    Ok(Json(attune_service::reward_round::participant_rewards(&app, &s, slug, &p).await?))
}

/// The population priors of a study's warm-started rounds and how far each warm-started
/// participant's features moved from theirs.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct WarmStartView {
    /// The study's slug.
    pub study: String,
    /// Every prior kept, newest first.
    pub priors: Vec<PriorView>,
    /// Every model trained from one, by participant, round and answers.
    pub models: Vec<WarmModelView>,
}

/// One population prior: which answers made it.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct PriorView {
    /// Its version (SHA-256 of the answers, dataset, seed and optimiser that made it).
    pub version: String,
    /// The round.
    pub round: String,
    /// How participants start from it (`pretrained`, `meta`, `outputs`).
    pub kind: String,
    /// The participant numbers whose answers it pools.
    pub participants: Vec<String>,
    /// Their answers in all.
    pub answers: i64,
    /// When it was trained (ms since the epoch).
    pub created_ms: i64,
}

/// A warm-started model and how far it moved from its prior.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct WarmModelView {
    /// The participant's number.
    pub participant: i64,
    /// The round.
    pub round: String,
    /// Answers of theirs it was trained on.
    pub n_answers: i64,
    /// The version of the prior it started from.
    pub prior: String,
    /// Mean absolute difference between its calibrated values and the prior's over the round's
    /// reference states (0: the prior itself; `null` when that prior was erased since).
    pub moved: Option<f64>,
}

/// The priors of the study's warm-started rounds and each warm-started model's distance from
/// its prior: whether the crowd decided a participant's feature or their answers did.
#[utoipa::path(get, path = "/api/researcher/studies/{slug}/warm-start", tag = "researcher",
    security(("researcher" = [])), params(("slug" = String, Path, description = "The study's slug", example = "demo")),
    responses((status = OK, description = "Priors and warm-started models", body = WarmStartView)))]
async fn warm_start(
    State(app): State<AppState>,
    ResearcherStudy { slug, study: s, .. }: ResearcherStudy<Read>,
) -> Result<Json<WarmStartView>, AppError> {
    let priors = app.store.priors(s.id).await?;
    let mut loaded: std::collections::HashMap<String, Option<attune_learn::CalibratedFeature>> =
        std::collections::HashMap::new();
    let mut models = Vec::new();
    for p in app.store.participants(s.id).await?.iter().filter(|p| !p.pilot) {
        for (round, n_answers, cf) in app.store.models(p.id).await? {
            let Some(version) = cf.provenance.warm_start.clone() else { continue };
            if !loaded.contains_key(&version) {
                let prior = app.store.prior(&version).await?.map(|p| p.feature);
                loaded.insert(version.clone(), prior);
            }
            let k = s.protocol.rounds.iter().position(|r| r.id == round);
            let moved = match (loaded.get(&version).and_then(Option::as_ref), k) {
                (Some(prior), Some(k)) => {
                    let states: Vec<attune_sim::State> = s.references[k].states.iter().map(|x| x.state).collect();
                    Some(attune_service::warm_start::moved(&cf, prior, &states))
                }
                _ => None,
            };
            models.push(WarmModelView {
                participant: p.number,
                round: round.to_string(),
                n_answers,
                prior: version,
                moved,
            });
        }
    }
    let priors = priors
        .into_iter()
        .map(|r| PriorView {
            version: r.version,
            round: r.round.to_string(),
            kind: r.kind.name().to_string(),
            participants: r.participants,
            answers: r.answers,
            created_ms: r.created_ms,
        })
        .collect();
    Ok(Json(WarmStartView { study: slug.to_string(), priors, models }))
}

/// Query of an export.
#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct ExportScope {
    /// Include the researchers' pilot sessions (marked `pilot` in participants.csv); left out by
    /// default.
    pub include_pilots: Option<bool>,
}

/// Exports of every participant: `bundle.zip` (all tables, the protocol, a manifest with the
/// data dictionary), or `TABLE.csv` / `TABLE.jsonl` for TABLE in participants, answers, steps,
/// jobs, models.
#[utoipa::path(get, path = "/api/researcher/studies/{slug}/export/{file}", tag = "researcher",
    security(("researcher" = [])),
    params(("slug" = String, Path, description = "The study's slug", example = "demo"),
           ("file" = String, Path, description = "bundle.zip, or TABLE.csv / TABLE.jsonl", example = "answers.csv"), ExportScope),
    responses((status = OK, description = "The file, as an attachment",
        content((Vec<u8> = "application/zip"), (String = "text/csv"), (String = "application/x-ndjson")))))]
async fn export(
    State(app): State<AppState>,
    from: ClientAddress,
    ResearcherStudy { slug, study: s, researcher, .. }: ResearcherStudy<Read>,
    Path((_, file)): Path<(String, String)>,
    Query(scope): Query<ExportScope>,
) -> Result<impl IntoResponse, AppError> {
    let include_pilots = scope.include_pilots.unwrap_or(false);
    let unknown = || {
        AppError::NotFound(format!(
            "no export `{file}`: ask for bundle.zip or TABLE.csv / TABLE.jsonl with TABLE one of {}",
            export::TABLES.join(", ")
        ))
    };
    let (stem, ext) = file.rsplit_once('.').ok_or_else(unknown)?;
    let format = match file.as_str() {
        "bundle.zip" => None,
        _ if export::TABLES.contains(&stem) => Some(Format::from_extension(ext).ok_or_else(unknown)?),
        _ => return Err(unknown()),
    };
    if stem == "audit" {
        researcher.may::<Own>()?;
    }
    // Written before anything is read: no data leave without their line.
    let ids = match researcher.external_ids {
        attune_store::ExternalIds::Real => "real external ids",
        attune_store::ExternalIds::Pseudonymised => "pseudonymised external ids",
        attune_store::ExternalIds::Hidden => "no external ids",
    };
    let detail = format!("{file} ({ids}{})", if include_pilots { ", pilots included" } else { "" });
    app.store.audit(&researcher.actor(&from), Some(&slug), AuditAction::Export, &detail).await?;
    let (export, content_type, disposition) = match format {
        None => (export::Export::Bundle, "application/zip", format!("attachment; filename=\"{slug}-bundle.zip\"")),
        Some(format) => {
            let name = export::TABLES.iter().copied().find(|t| *t == stem).ok_or_else(unknown)?;
            (
                export::Export::Table(name, format),
                format.content_type(),
                format!("attachment; filename=\"{slug}-{file}\""),
            )
        }
    };
    let body = export::stream(app.clone(), Arc::clone(&s), researcher, export, include_pilots);
    Ok(([(header::CONTENT_TYPE, content_type.to_string()), (header::CONTENT_DISPOSITION, disposition)], body))
}

/// A study's audit log.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct AuditLog {
    /// The study's slug.
    pub study: String,
    /// Oldest first: the study's own lines and those of tokens that reach every study.
    pub entries: Vec<AuditEntry>,
}

/// The audit log (owners): every export, token change, study registration or change and
/// resume-code reset, with who (token id and label), when and from which address. attune never
/// changes or deletes a line.
#[utoipa::path(get, path = "/api/researcher/studies/{slug}/audit", tag = "researcher",
    security(("researcher" = [])), params(("slug" = String, Path, description = "The study's slug", example = "demo")),
    responses((status = OK, description = "The audit log", body = AuditLog),
        (status = FORBIDDEN, description = "The token is not an owner's", body = crate::error::ErrorBody)))]
async fn audit(
    State(app): State<AppState>,
    ResearcherStudy { slug, .. }: ResearcherStudy<Own>,
) -> Result<Json<AuditLog>, AppError> {
    let entries = app.store.audit_log(&slug).await?;
    Ok(Json(AuditLog { study: slug, entries }))
}

/// A participant's new resume code.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct NewResumeCode {
    /// The study's slug.
    pub study: String,
    /// The participant's number.
    pub participant: i64,
    /// The code to give them (by the recruiter's messages, say): their old one no longer works,
    /// and they have all their tries again.
    pub resume_code: String,
}

/// Gives a participant who lost their resume code, or locked it with wrong tries, a new one
/// (owners; on the audit log). Their own browser goes on as before.
#[utoipa::path(post, path = "/api/researcher/studies/{slug}/participants/{number}/resume-code", tag = "researcher",
    security(("researcher" = [])),
    params(("slug" = String, Path, description = "The study's slug", example = "demo"),
           ("number" = i64, Path, description = "The participant's number", example = 0)),
    responses((status = OK, description = "The new code", body = NewResumeCode),
        (status = CONFLICT, description = "The participant has finished: there is nothing to resume",
         body = crate::error::ErrorBody)))]
async fn new_resume_code(
    State(app): State<AppState>,
    from: ClientAddress,
    ResearcherStudy { slug, study: s, researcher, .. }: ResearcherStudy<Own>,
    Path((_, number)): Path<(String, i64)>,
) -> Result<Json<NewResumeCode>, AppError> {
    let p = numbered(&app, &s, number).await?;
    if p.finished_ms.is_some() {
        return Err(AppError::Conflict(format!(
            "participant {number} has finished: there is nothing to resume, and their completion code is shown \
             only in the browser they used"
        )));
    }
    let code = app.store.reset_resume_code(&slug, &p, &researcher.actor(&from)).await?;
    Ok(Json(NewResumeCode { study: slug, participant: number, resume_code: code }))
}

/// What an erasure did.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct ErasedParticipant {
    /// The study's slug.
    pub study: String,
    /// The participant's number, which their tombstone keeps.
    pub participant: i64,
    /// Rows deleted, over every table of their data.
    pub rows: u64,
    /// On SQLite, whether the write-ahead log was emptied at once (otherwise the erased rows'
    /// old copies leave it at the next checkpoint).
    pub log_emptied: bool,
}

/// Erases a participant on request (owners; on the audit log): every answer, step and text,
/// serving time, query choice, job and model of theirs is deleted, their ids, device and screen
/// cleared; a tombstone stays (number, condition, outcome `withdrawn`, time) so that counts and
/// counterbalancing stay right. The participant's browser shows the withdrawn end page (without
/// a code: they are not on the page). 409 for one erased already.
#[utoipa::path(delete, path = "/api/researcher/studies/{slug}/participants/{number}", tag = "researcher",
    security(("researcher" = [])),
    params(("slug" = String, Path, description = "The study's slug", example = "demo"),
           ("number" = i64, Path, description = "The participant's number", example = 0)),
    responses((status = OK, description = "Erased", body = ErasedParticipant),
        (status = CONFLICT, description = "The participant was erased already", body = crate::error::ErrorBody)))]
async fn erase(
    State(app): State<AppState>,
    from: ClientAddress,
    ResearcherStudy { slug, study: s, researcher, .. }: ResearcherStudy<Own>,
    Path((_, number)): Path<(String, i64)>,
) -> Result<Json<ErasedParticipant>, AppError> {
    let p = numbered(&app, &s, number).await?;
    if p.ending.as_ref().is_some_and(|e| e.outcome == Outcome::Withdrawn) {
        return Err(AppError::Conflict(format!("participant {number} was erased already")));
    }
    let erased = app.store.erase_participant(&slug, &p, &researcher.actor(&from)).await?;
    app.forget_sessions_of(p.id);
    Ok(Json(ErasedParticipant { study: slug, participant: number, rows: erased.rows, log_emptied: erased.log_emptied }))
}

/// A pilot session, opened for the researcher.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct PilotSession {
    /// The study's slug.
    pub study: String,
    /// The pilot's participant number.
    pub participant: i64,
    /// Its session token (as a join gives one).
    pub token: String,
    /// The page that opens it: the study's join page with the token after `#` (a fragment,
    /// which the browser never sends to any server or writes to a log).
    pub url: String,
}

/// Opens a pilot session (owners): a participant marked `pilot` who walks the real flow but takes
/// no condition number or place of the participants' (pilots are given the conditions in turn
/// among themselves), and is left out of the balance, the analysis, the plots and the exports
/// (unless `include_pilots`). Open `url` in a browser to take it. Each is on the audit log: it
/// mints a session token.
#[utoipa::path(post, path = "/api/researcher/studies/{slug}/pilots", tag = "researcher",
    security(("researcher" = [])),
    params(("slug" = String, Path, description = "The study's slug", example = "demo")),
    responses((status = CREATED, description = "The pilot session", body = PilotSession)))]
async fn open_pilot(
    State(app): State<AppState>,
    from: ClientAddress,
    ResearcherStudy { slug, study: s, researcher, .. }: ResearcherStudy<Own>,
) -> Result<(axum::http::StatusCode, Json<PilotSession>), AppError> {
    let p = attune_service::enrolment::enrol_pilot(&app.store, &s).await?;
    // Logged before the token is handed out: a session nobody logged is a session nobody got.
    let detail = format!("pilot participant {}", p.0);
    app.store.audit(&researcher.actor(&from), Some(&slug), AuditAction::PilotOpened, &detail).await?;
    let url = format!("/join/{slug}#pilot={}", p.1);
    Ok((axum::http::StatusCode::CREATED, Json(PilotSession { study: slug, participant: p.0, token: p.1, url })))
}

/// Pilots erased.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct ErasedPilots {
    /// The study's slug.
    pub study: String,
    /// How many pilot sessions were erased.
    pub erased: usize,
}

/// Erases every pilot session of a study in one action (owners; each on the audit log): their
/// data goes as a participant's does when erased.
#[utoipa::path(delete, path = "/api/researcher/studies/{slug}/pilots", tag = "researcher",
    security(("researcher" = [])),
    params(("slug" = String, Path, description = "The study's slug", example = "demo")),
    responses((status = OK, description = "Erased", body = ErasedPilots)))]
async fn erase_pilots(
    State(app): State<AppState>,
    from: ClientAddress,
    ResearcherStudy { slug, study: s, researcher, .. }: ResearcherStudy<Own>,
) -> Result<Json<ErasedPilots>, AppError> {
    let mut erased = 0;
    for p in app.store.participants(s.id).await? {
        if !p.pilot || p.ending.as_ref().is_some_and(|e| e.outcome == Outcome::Withdrawn) {
            continue;
        }
        app.store.erase_participant(&slug, &p, &researcher.actor(&from)).await?;
        app.forget_sessions_of(p.id);
        erased += 1;
    }
    Ok(Json(ErasedPilots { study: slug, erased }))
}

/// The study's plots as SVG: response-times.svg, likert.svg (Likert items by model),
/// ranking.svg (mean rank by model).
#[utoipa::path(get, path = "/api/researcher/studies/{slug}/plots/{file}", tag = "researcher",
    security(("researcher" = [])),
    params(("slug" = String, Path, description = "The study's slug", example = "demo"),
           ("file" = String, Path, description = "response-times.svg, likert.svg or ranking.svg", example = "likert.svg")),
    responses((status = OK, description = "The plot", content_type = "image/svg+xml", body = String)))]
async fn plot(
    State(app): State<AppState>,
    ResearcherStudy { study: s, .. }: ResearcherStudy<Read>,
    Path((_, file)): Path<(String, String)>,
) -> Result<impl IntoResponse, AppError> {
    let name = file.strip_suffix(".svg").ok_or_else(|| {
        let names: Vec<String> = crate::plots::PLOTS.iter().map(|p| format!("{p}.svg")).collect();
        AppError::NotFound(format!("no plot `{file}`: plots are {}", names.join(", ")))
    })?;
    let svg = crate::plots::plot(&app, &s, name).await?;
    Ok(([(header::CONTENT_TYPE, "image/svg+xml")], svg))
}

/// Which participants an analysis covers.
#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub struct AnalysisScope {
    /// Leave out the participants whose answers are flagged (default: everyone is analysed).
    pub without_flagged: Option<bool>,
}

/// Per round: SUS and raw NASA-TLX scores, Likert items by model with a repeated-measures ANOVA
/// across models, mean ranks.
#[utoipa::path(get, path = "/api/researcher/studies/{slug}/analysis", tag = "researcher",
    security(("researcher" = [])), params(("slug" = String, Path, description = "The study's slug", example = "demo"), AnalysisScope),
    responses((status = OK, description = "The analysis", body = Analysis)))]
async fn analysis(
    State(app): State<AppState>,
    ResearcherStudy { study: s, .. }: ResearcherStudy<Read>,
    Query(scope): Query<AnalysisScope>,
) -> Result<Json<Analysis>, AppError> {
    Ok(Json(study_analysis(&app, &s, scope.without_flagged.unwrap_or(false)).await?))
}

/// The analysis of a study over every participant in the store so far, or over those whose
/// answers are not flagged.
pub(crate) async fn study_analysis(
    app: &AppState,
    s: &Arc<crate::StudyRuntime>,
    without_flagged: bool,
) -> Result<Analysis, AppError> {
    let mut people = s.console.participants(app, s).await?;
    // Pilots are never analysed.
    people.retain(|seen| !seen.participant.pilot);
    let flagged: Vec<i64> =
        people.iter().filter(|seen| seen.digest.quality.flagged).map(|seen| seen.participant.number).collect();
    let left_out = if without_flagged { flagged.clone() } else { Vec::new() };
    let mut steps: Vec<ParticipantSteps> = Vec::new();
    let mut spans = Vec::new();
    for seen in people.iter().filter(|seen| !left_out.contains(&seen.participant.number)) {
        steps.push((seen.participant.number, seen.digest.steps.iter().cloned().collect()));
        spans.extend(seen.digest.spans.iter().cloned());
    }
    let analysis = analyze(&s.protocol, people.len() - left_out.len(), &steps, &spans);
    Ok(Analysis { flagged, left_out, ..analysis })
}

/// How a study's participants spread over its counterbalanced conditions.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct Balance {
    /// The study's slug.
    pub study: String,
    /// Minutes without a request after which a participant's condition is given back.
    pub idle_minutes: u64,
    /// Participants per round order (the paper's between-subjects factor).
    pub round_orders: Vec<ConditionCount>,
    /// Participants per condition number, in order: a balanced study has every number below
    /// the count of finishers finished once.
    pub conditions: Vec<ConditionCount>,
}

/// Participants of one condition (or round order), by where they stand.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct ConditionCount {
    /// The condition number (absent for a round order).
    pub condition_number: Option<i64>,
    /// The round order, by round id.
    pub round_order: Vec<RoundId>,
    /// Finished.
    pub finished: usize,
    /// Not finished and active within the idle time: their condition is held for them.
    pub active: usize,
    /// Not finished and idle past it: their condition was given back.
    pub idle: usize,
}

/// The balance of conditions: per round order and per condition number, how many participants
/// finished, are active, or went idle (and gave their condition back).
#[utoipa::path(get, path = "/api/researcher/studies/{slug}/balance", tag = "researcher",
    security(("researcher" = [])), params(("slug" = String, Path, description = "The study's slug", example = "demo")),
    responses((status = OK, description = "Participants per condition", body = Balance)))]
async fn balance(
    State(app): State<AppState>,
    ResearcherStudy { slug, study: s, .. }: ResearcherStudy,
) -> Result<Json<Balance>, AppError> {
    let protocol = &s.protocol;
    let idle_since = idle_since_ms(&app, &s);
    let tallies: std::collections::HashMap<attune_store::ParticipantId, ParticipantTally> =
        app.store.tallies(s.id).await?.into_iter().map(|t| (t.participant, t)).collect();
    let order_names =
        |index: usize| protocol.round_orders[index].iter().map(|&r| protocol.rounds[r].id.clone()).collect();
    let mut round_orders: Vec<ConditionCount> = (0..protocol.round_orders.len())
        .map(|i| ConditionCount {
            condition_number: None,
            round_order: order_names(i),
            finished: 0,
            active: 0,
            idle: 0,
        })
        .collect();
    let mut conditions: std::collections::BTreeMap<i64, ConditionCount> = Default::default();
    // Pilots hold no condition number of the participants', nor do those who have not started
    // (consent gives the number), nor those who ended without completing: theirs went to the
    // next to start.
    let holds = |p: &attune_store::Participant| {
        !p.pilot && p.started_ms.is_some() && p.ending.as_ref().is_none_or(|e| e.outcome == Outcome::Completed)
    };
    for p in app.store.participants(s.id).await?.into_iter().filter(holds) {
        let c = Condition::assign(protocol, p.condition_number as u32);
        // One who joined between the two queries has done nothing yet: active.
        let idle = tallies.get(&p.id).is_some_and(|t| is_idle(&p, t, idle_since));
        let tally = |count: &mut ConditionCount| match (p.finished_ms.is_some(), idle) {
            (true, _) => count.finished += 1,
            (false, false) => count.active += 1,
            (false, true) => count.idle += 1,
        };
        if let Some(count) = round_orders.get_mut(c.round_order_index) {
            tally(count);
        }
        tally(conditions.entry(p.condition_number).or_insert_with(|| ConditionCount {
            condition_number: Some(p.condition_number),
            round_order: order_names(c.round_order_index),
            finished: 0,
            active: 0,
            idle: 0,
        }));
    }
    Ok(Json(Balance {
        study: slug,
        idle_minutes: protocol.idle_after.as_secs() / 60,
        round_orders,
        conditions: conditions.into_values().collect(),
    }))
}
