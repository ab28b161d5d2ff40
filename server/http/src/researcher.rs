//! The researcher API, behind a researcher token (created with `attune researcher-token`, never
//! shown to participants): studies, participants and their progress, answers with response
//! times, response-time statistics, training jobs, and exports (CSV and JSON Lines of every
//! participant's answers).

use crate::auth::{Researcher, ResearcherStudy};
use crate::error::AppError;
use crate::export::{self, Format};
use crate::extract::{Json, Path, Query};
use crate::participant::{ConditionNames, RoundDescription, StepPayload};
use crate::{AppState, Session};
use attune_sim::SceneObject;
use attune_store::AnswerRecord;
use attune_store::JobStatus;
use attune_study::analysis::RmAnova;
use attune_study::counterbalance::Condition;
use attune_study::flow::StepSummary;
use attune_study::flow::current_step;
use attune_study::protocol::{ModelVariant, Questionnaire};
use attune_study::stats::Summary;
use attune_study::step_key::StepKey;
use axum::extract::State;
use axum::http::header;
use axum::response::IntoResponse;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::collections::BTreeMap;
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
}

/// The studies this server runs.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct Studies {
    /// By slug.
    pub studies: Vec<StudyOverview>,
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
    let mut slugs: Vec<&String> = app.studies.keys().filter(|s| researcher.may_open(s).is_ok()).collect();
    slugs.sort();
    for slug in slugs {
        let s = &app.studies[slug];
        let people = app.store.participants(s.id).await?;
        let finished = people.iter().filter(|p| p.finished_ms.is_some()).count();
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
            slug: slug.clone(),
            title: s.protocol.title.clone(),
            seed: s.protocol.seed,
            participants: people.len(),
            finished,
            rounds,
        });
    }
    Ok(Json(Studies { studies: out }))
}

/// A study's participants.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct Participants {
    /// The study's slug.
    pub study: String,
    /// In the order they joined.
    pub participants: Vec<ParticipantOverview>,
}

/// A participant, their condition and progress.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct ParticipantOverview {
    /// Their number in the study.
    pub number: i64,
    /// The recruiting platform's id, if the join link carried one.
    pub external_id: Option<String>,
    /// Their counterbalanced condition (null if it could not be read).
    pub condition: Option<ConditionNames>,
    /// When they joined (ms since the epoch).
    pub joined_ms: i64,
    /// When they finished.
    pub finished_ms: Option<i64>,
    /// The kind of device they joined from.
    pub device: Option<String>,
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
    pub model: attune_study::protocol::ModelVariant,
    /// Why training failed, as the last try said.
    pub error: String,
}

/// When each participant of a study last did anything, and whether that makes them idle: the
/// rule the store's enrolment gives conditions back by, for the console's views of it.
struct Activity {
    last: std::collections::HashMap<i64, i64>,
    idle_since_ms: i64,
}

impl Activity {
    async fn of(app: &AppState, s: &crate::StudyRuntime) -> Result<Activity, AppError> {
        let idle_since_ms = attune_store::now_ms() - s.protocol.idle_after.as_millis() as i64;
        Ok(Activity { last: app.store.last_active(s.id).await?, idle_since_ms })
    }

    fn last(&self, p: &attune_store::Participant) -> i64 {
        self.last.get(&p.id).copied().unwrap_or(p.joined_ms)
    }

    /// Unfinished and quiet for longer than the protocol's idle time.
    fn idle(&self, p: &attune_store::Participant) -> bool {
        p.finished_ms.is_none() && self.last(p) <= self.idle_since_ms
    }
}

/// Answers given in one round.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct RoundAnswered {
    /// The round's id.
    pub round: String,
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
    ResearcherStudy { slug, study: s, .. }: ResearcherStudy,
) -> Result<Json<Participants>, AppError> {
    let mut out = Vec::new();
    let activity = Activity::of(&app, &s).await?;
    for p in app.store.participants(s.id).await? {
        let condition = Condition::assign(&s.protocol, p.condition_number as u32);
        let session = Session { participant: p.clone(), study: s.clone(), condition };
        let progress = app.progress(&session).await?;
        let (last_active_ms, idle) = (activity.last(&p), activity.idle(&p));
        let skipped_models = app
            .store
            .jobs(p.id)
            .await?
            .into_iter()
            .filter(|j| j.status == JobStatus::Failed)
            .map(|j| SkippedModel {
                model: attune_study::protocol::ModelVariant::Trained(j.n_answers as usize),
                round: j.round,
                error: j.error.unwrap_or_default(),
            })
            .collect();
        let step = current_step(&s.protocol, &session.condition, &progress);
        let quality = crate::quality::participant_quality(&app.store, &s, &p).await?;
        let answered = s
            .protocol
            .rounds
            .iter()
            .zip(&progress.rounds)
            .map(|(r, rp)| RoundAnswered { round: r.id.clone(), answered: rp.answered, of: r.asked() })
            .collect();
        out.push(ParticipantOverview {
            number: p.number,
            external_id: p.external_id,
            condition: serde_json::from_str(&p.condition).ok(),
            joined_ms: p.joined_ms,
            finished_ms: p.finished_ms,
            device: p.device,
            screen: p.screen,
            condition_number: p.condition_number,
            last_active_ms,
            idle,
            step: step.summary(&s.protocol),
            answered,
            skipped_models,
            quality,
        });
    }
    Ok(Json(Participants { study: slug, participants: out }))
}

async fn participant_answers(
    app: &AppState,
    s: &crate::StudyRuntime,
    number: i64,
) -> Result<(attune_store::Participant, Vec<AnswerRecord>), AppError> {
    let p = app
        .store
        .participant_by_number(s.id, number)
        .await?
        .ok_or_else(|| AppError::NotFound(format!("study `{}` has no participant {number}", s.protocol.slug)))?;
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
    /// Their recruiting platform id.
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
    ResearcherStudy { slug, study: s, .. }: ResearcherStudy,
    Path((_, number)): Path<(String, i64)>,
) -> Result<Json<ParticipantAnswers>, AppError> {
    let (p, answers) = participant_answers(&app, &s, number).await?;
    Ok(Json(ParticipantAnswers { study: slug, participant: p.number, external_id: p.external_id, answers }))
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
    pub round: String,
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
    ResearcherStudy { slug, study: s, .. }: ResearcherStudy,
) -> Result<Json<ResponseTimes>, AppError> {
    let all: Vec<AnswerRecord> = all_answers(&app, &s).await?.into_iter().map(|(_, a)| a).collect();
    let rounds = s
        .protocol
        .rounds
        .iter()
        .map(|r| {
            let of_round: Vec<&AnswerRecord> = all.iter().filter(|a| a.round == r.id).collect();
            let server: Vec<f64> = of_round.iter().map(|a| a.server_ms as f64).collect();
            let client: Vec<f64> = of_round.iter().filter_map(|a| a.client_ms.map(|c| c as f64)).collect();
            RoundTimes { round: r.id.clone(), server_ms: Summary::of(&server), client_ms: Summary::of(&client) }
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
    for p in app.store.participants(s.id).await? {
        for j in app.store.jobs(p.id).await? {
            out.push(JobView {
                participant: p.number,
                round: j.round,
                n_answers: j.n_answers,
                status: j.status,
                attempts: j.attempts,
                error: j.error,
            });
        }
    }
    Ok(Json(Jobs { study: slug, jobs: out }))
}

/// Every answer of every participant of a study, with who gave it.
async fn all_answers(
    app: &AppState,
    s: &crate::StudyRuntime,
) -> Result<Vec<(attune_store::Participant, AnswerRecord)>, AppError> {
    let mut out = Vec::new();
    for p in app.store.participants(s.id).await? {
        for a in app.store.answers(p.id).await? {
            out.push((p.clone(), a));
        }
    }
    Ok(out)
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
    pub model: Value,
}

/// A participant's learned calibrated features (round, n_answers, the model as JSON).
#[utoipa::path(get, path = "/api/researcher/studies/{slug}/participants/{number}/models", tag = "researcher",
    security(("researcher" = [])),
    params(("slug" = String, Path, description = "The study's slug", example = "demo"),
           ("number" = i64, Path, description = "The participant's number", example = 0)),
    responses((status = OK, description = "The participant's models", body = Models)))]
async fn models(
    State(app): State<AppState>,
    ResearcherStudy { slug, study: s, .. }: ResearcherStudy,
    Path((_, number)): Path<(String, i64)>,
) -> Result<Json<Models>, AppError> {
    let (p, _) = participant_answers(&app, &s, number).await?;
    let models = app
        .store
        .models(p.id)
        .await?
        .into_iter()
        .map(|(round, n_answers, model)| {
            // Only the trainer writes models; one that does not read back is a corrupted record.
            let model = serde_json::from_str(&model)
                .map_err(|e| AppError::Internal(format!("participant {}: stored model: {e}", p.number)))?;
            Ok(ModelView { round, n_answers, model })
        })
        .collect::<Result<Vec<_>, AppError>>()?;
    Ok(Json(Models { study: slug, participant: p.number, models }))
}

/// Exports of every participant: `bundle.zip` (all tables, the protocol, a manifest with the
/// data dictionary), or `TABLE.csv` / `TABLE.jsonl` for TABLE in participants, answers, steps,
/// jobs, models.
#[utoipa::path(get, path = "/api/researcher/studies/{slug}/export/{file}", tag = "researcher",
    security(("researcher" = [])),
    params(("slug" = String, Path, description = "The study's slug", example = "demo"),
           ("file" = String, Path, description = "bundle.zip, or TABLE.csv / TABLE.jsonl", example = "answers.csv")),
    responses((status = OK, description = "The file, as an attachment",
        content((Vec<u8> = "application/zip"), (String = "text/csv"), (String = "application/x-ndjson")))))]
async fn export(
    State(app): State<AppState>,
    ResearcherStudy { slug, study: s, .. }: ResearcherStudy,
    Path((_, file)): Path<(String, String)>,
) -> Result<impl IntoResponse, AppError> {
    let unknown = || {
        AppError::NotFound(format!(
            "no export `{file}`: ask for bundle.zip or TABLE.csv / TABLE.jsonl with TABLE one of {}",
            export::TABLES.join(", ")
        ))
    };
    let (stem, ext) = file.rsplit_once('.').ok_or_else(unknown)?;
    if file == "bundle.zip" {
        let tables = export::tables(&app.store, &s).await?;
        let zip = export::bundle(&s, &tables)?;
        let disposition = format!("attachment; filename=\"{slug}-bundle.zip\"");
        return Ok((
            [(header::CONTENT_TYPE, "application/zip".to_string()), (header::CONTENT_DISPOSITION, disposition)],
            zip,
        ));
    }
    let format = Format::from_extension(ext).ok_or_else(unknown)?;
    if !export::TABLES.contains(&stem) {
        return Err(unknown());
    }
    let tables = export::tables(&app.store, &s).await?;
    let table = tables.iter().find(|t| t.name == stem).ok_or_else(unknown)?;
    let disposition = format!("attachment; filename=\"{slug}-{file}\"");
    Ok((
        [(header::CONTENT_TYPE, format.content_type().to_string()), (header::CONTENT_DISPOSITION, disposition)],
        table.render(format, &slug).into_bytes(),
    ))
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
    ResearcherStudy { study: s, .. }: ResearcherStudy,
    Path((_, file)): Path<(String, String)>,
) -> Result<impl IntoResponse, AppError> {
    let name = file.strip_suffix(".svg").ok_or_else(|| {
        let names: Vec<String> = crate::plots::PLOTS.iter().map(|p| format!("{p}.svg")).collect();
        AppError::NotFound(format!("no plot `{file}`: plots are {}", names.join(", ")))
    })?;
    let svg = crate::plots::plot(&app.store, &s, name).await?;
    Ok(([(header::CONTENT_TYPE, "image/svg+xml")], svg))
}

/// A sample's size, mean and SD (mean and SD absent when it is empty).
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct Sample {
    /// How many values.
    pub n: usize,
    /// Their mean.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mean: Option<f64>,
    /// Their sample SD.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sd: Option<f64>,
}

impl Sample {
    fn of(v: &[f64]) -> Sample {
        let stats = attune_study::stats::mean_sd(v);
        Sample { n: v.len(), mean: stats.map(|s| s.0), sd: stats.map(|s| s.1) }
    }
}

/// A questionnaire's scores in one round.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct Scores {
    /// Over participants.
    pub summary: Sample,
    /// Each participant's score.
    pub by_participant: Vec<ParticipantScore>,
}

/// One participant's score.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct ParticipantScore {
    /// The participant's number.
    pub participant: i64,
    /// Their score.
    pub score: f64,
}

/// One Likert item across a round's models.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct LikertItem {
    /// `S1` .. `S4`.
    pub item: String,
    /// The statement rated.
    pub text: String,
    /// Ratings by model name.
    pub by_model: BTreeMap<ModelVariant, Sample>,
    /// Across models, over the participants who rated every model; null below two such
    /// participants or two models.
    pub anova: Option<RmAnova>,
}

/// The analysis of one round.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct RoundAnalysis {
    /// The round's id.
    pub round: String,
    /// The models shown, by name.
    pub models: Vec<ModelVariant>,
    /// System Usability Scale, 0-100.
    pub sus: Scores,
    /// Raw NASA-TLX, 0-100.
    pub nasa_tlx_raw: Scores,
    /// The Likert items.
    pub likert: Vec<LikertItem>,
    /// Ranks by model name (1 = best).
    pub ranking: BTreeMap<ModelVariant, Sample>,
    /// The composite Likert score (the four items' mean, S2 reversed; 1-7) by model name.
    pub composite: BTreeMap<ModelVariant, Sample>,
    /// NASA-TLX per subscale (0-20), by its name (`Mental demand`, ...).
    pub nasa_tlx_subscales: BTreeMap<String, Sample>,
}

/// A running sum of SUS scores and their count.
#[derive(Clone, Copy, Default)]
struct SusSum(f64, u32);

impl std::ops::AddAssign<(f64, u32)> for SusSum {
    fn add_assign(&mut self, (score, n): (f64, u32)) {
        self.0 += score;
        self.1 += n;
    }
}

/// A study's analysis over every participant so far.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct Analysis {
    /// The study's slug.
    pub study: String,
    /// Participants who joined.
    pub participants: usize,
    /// How to read the numbers.
    pub notes: String,
    /// In protocol order.
    pub rounds: Vec<RoundAnalysis>,
    /// Each participant's SUS averaged over the rounds they scored (0-100).
    pub sus_averaged: Sample,
    /// The paper's test: the composite score over the experimental rounds (those that show the
    /// study's largest set of models, when there are two or more), feature (round) x query count
    /// (model), over the participants who rated every model of every such round; null otherwise.
    pub two_way_anova: Option<attune_study::analysis::TwoWayRmAnova>,
    /// Paired t-tests between the query counts (each participant's composite averaged over the
    /// experimental rounds), Bonferroni-corrected.
    pub posthoc: Vec<attune_study::analysis::PostHoc>,
    /// Participants whose answers are flagged (see `GET .../participants`, `quality`), by number.
    pub flagged: Vec<i64>,
    /// Participants left out of these numbers (`?without_flagged=true`: the flagged ones).
    pub left_out: Vec<i64>,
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
    ResearcherStudy { study: s, .. }: ResearcherStudy,
    Query(scope): Query<AnalysisScope>,
) -> Result<Json<Analysis>, AppError> {
    Ok(Json(study_analysis(&app.store, &s, scope.without_flagged.unwrap_or(false)).await?))
}

/// The analysis of a study over every participant in the store so far, or over those whose
/// answers are not flagged.
pub(crate) async fn study_analysis(
    store: &attune_store::Store,
    s: &crate::StudyRuntime,
    without_flagged: bool,
) -> Result<Analysis, AppError> {
    use std::collections::HashMap;
    let people = store.participants(s.id).await?;
    let mut flagged = Vec::new();
    for p in &people {
        if crate::quality::participant_quality(store, s, p).await?.flagged {
            flagged.push(p.number);
        }
    }
    let left_out = if without_flagged { flagged.clone() } else { Vec::new() };
    // per participant: their completed steps' payloads by key
    let mut steps: Vec<(i64, HashMap<StepKey, StepPayload>)> = Vec::new();
    for p in people.iter().filter(|p| !left_out.contains(&p.number)) {
        let done = store.completed_steps(p.id).await?;
        let mut map = HashMap::new();
        for (k, v) in done {
            // Only this server writes steps; one that does not read back is a corrupted record.
            let corrupted = |e: String| AppError::Internal(format!("participant {}: stored {e}", p.number));
            let key = k.parse::<StepKey>().map_err(|e| corrupted(e.to_string()))?;
            let payload = serde_json::from_str(&v).map_err(|e| corrupted(format!("step `{k}`: {e}")))?;
            map.insert(key, payload);
        }
        steps.push((p.number, map));
    }
    let analysis = analyze(&s.protocol, people.len() - left_out.len(), &steps);
    Ok(Analysis { flagged, left_out, ..analysis })
}

/// The analysis of a study from its participants' completed steps (participant number, payload
/// by step key): what `GET .../analysis` answers and `attune analyze BUNDLE.zip` prints, from the
/// database or from an exported bundle alone.
pub fn analyze(
    protocol: &attune_study::protocol::Protocol,
    participants: usize,
    steps: &[(i64, std::collections::HashMap<StepKey, StepPayload>)],
) -> Analysis {
    use attune_study::analysis::{rm_anova, sus_score, tlx_raw};
    use attune_study::questionnaires::LIKERT_ITEMS;
    use std::collections::HashMap;
    let values = |v: &StepPayload| -> Vec<i64> {
        match v {
            StepPayload::Values { values } | StepPayload::Rating { values, .. } => values.clone(),
            _ => Vec::new(),
        }
    };
    let mut rounds = Vec::new();
    // per round: participant number -> model -> composite score
    // In participant order, whatever order the caller gathered them in: every sum below then
    // adds the same numbers in the same order, so the analysis is the same to the last digit
    // from the database and from a bundle, run after run.
    let mut sorted: Vec<&(i64, HashMap<StepKey, StepPayload>)> = steps.iter().collect();
    sorted.sort_by_key(|(number, _)| *number);
    let steps = &sorted[..];
    let mut composites: Vec<std::collections::BTreeMap<i64, HashMap<ModelVariant, f64>>> = Vec::new();
    // per participant: the sum and count of their SUS scores over the rounds
    let mut sus_of: std::collections::BTreeMap<i64, SusSum> = Default::default();
    for r in &protocol.rounds {
        let mut sus = Vec::new();
        let mut tlx = Vec::new();
        let mut subscales: Vec<Vec<f64>> = vec![Vec::new(); attune_study::questionnaires::NASA_TLX_ITEMS.len()];
        for (number, map) in steps {
            let questionnaire = |q| map.get(&StepKey::Questionnaire { round: r.id.clone(), questionnaire: q });
            if let Some(score) = questionnaire(Questionnaire::Sus).and_then(|v| sus_score(&values(v))) {
                sus.push((*number, score));
                *sus_of.entry(*number).or_default() += (score, 1);
            }
            if let Some(given) = questionnaire(Questionnaire::NasaTlx).map(values)
                && let Some(score) = tlx_raw(&given)
            {
                tlx.push((*number, score));
                for (sub, v) in subscales.iter_mut().zip(&given) {
                    sub.push(*v as f64);
                }
            }
        }
        let nasa_tlx_subscales = attune_study::questionnaires::NASA_TLX_ITEMS
            .iter()
            .zip(&subscales)
            .map(|(item, v)| {
                let name = item.split(':').next().unwrap_or(item).to_string();
                (name, Sample::of(v))
            })
            .collect();
        let models: Vec<ModelVariant> = r.models();
        // participant -> model -> Likert values, from the pages of this round
        let mut composite_of: std::collections::BTreeMap<i64, HashMap<ModelVariant, f64>> = Default::default();
        for (number, map) in steps {
            for (k, v) in map {
                if let (StepKey::Likert { round, .. }, StepPayload::Rating { model, values }) = (k, v)
                    && *round == r.id
                    && let Some(score) = attune_study::analysis::likert_composite(values)
                {
                    composite_of.entry(*number).or_default().insert(*model, score);
                }
            }
        }
        let composite = models
            .iter()
            .map(|m| {
                let v: Vec<f64> = composite_of.values().filter_map(|p| p.get(m).copied()).collect();
                (*m, Sample::of(&v))
            })
            .collect();
        composites.push(composite_of);
        let ratings: Vec<HashMap<ModelVariant, &[i64]>> = steps
            .iter()
            .map(|(_, map)| {
                map.iter()
                    .filter(|(k, _)| matches!(k, StepKey::Likert { round, .. } if *round == r.id))
                    .filter_map(|(_, v)| match v {
                        StepPayload::Rating { model, values } => Some((*model, values.as_slice())),
                        _ => None,
                    })
                    .collect()
            })
            .collect();
        let likert = LIKERT_ITEMS
            .iter()
            .enumerate()
            .map(|(i, text)| {
                let by_model = models
                    .iter()
                    .map(|m| {
                        let v: Vec<f64> = ratings.iter().filter_map(|p| p.get(m)?.get(i).map(|&x| x as f64)).collect();
                        (*m, Sample::of(&v))
                    })
                    .collect();
                // subjects who rated every model on this item
                let rows: Vec<Vec<f64>> = ratings
                    .iter()
                    .filter_map(|p| models.iter().map(|m| p.get(m)?.get(i).map(|&x| x as f64)).collect())
                    .collect();
                LikertItem { item: format!("S{}", i + 1), text: text.to_string(), by_model, anova: rm_anova(&rows) }
            })
            .collect();
        let mut ranks: HashMap<ModelVariant, Vec<f64>> = HashMap::new();
        for (_, map) in steps {
            if let Some(StepPayload::Ranks { ranks: given }) = map.get(&StepKey::Ranking { round: r.id.clone() }) {
                for e in given {
                    ranks.entry(e.model).or_default().push(e.rank as f64);
                }
            }
        }
        let ranking = models.iter().map(|m| (*m, Sample::of(ranks.get(m).map(Vec::as_slice).unwrap_or(&[])))).collect();
        let scores = |v: &[(i64, f64)]| {
            let only: Vec<f64> = v.iter().map(|x| x.1).collect();
            Scores {
                summary: Sample::of(&only),
                by_participant: v.iter().map(|&(participant, score)| ParticipantScore { participant, score }).collect(),
            }
        };
        rounds.push(RoundAnalysis {
            round: r.id.clone(),
            models,
            sus: scores(&sus),
            nasa_tlx_raw: scores(&tlx),
            likert,
            ranking,
            composite,
            nasa_tlx_subscales,
        });
    }
    // The experimental rounds: those showing the largest set of models (the paper's two test
    // features; its familiarization round shows one model fewer).
    let most = protocol.rounds.iter().map(|r| r.models().len()).max().unwrap_or(0);
    let experimental: Vec<usize> = (0..protocol.rounds.len())
        .filter(|&k| protocol.rounds[k].likert && protocol.rounds[k].models().len() == most)
        .collect();
    let (mut two_way_anova, mut posthoc) = (None, Vec::new());
    if experimental.len() >= 2 && most >= 2 {
        let models = protocol.rounds[experimental[0]].models();
        if experimental.iter().all(|&k| protocol.rounds[k].models() == models) {
            let mut y = Vec::new();
            for (number, _) in steps {
                let cells: Option<Vec<Vec<f64>>> = experimental
                    .iter()
                    .map(|&k| models.iter().map(|m| composites[k].get(number)?.get(m).copied()).collect())
                    .collect();
                if let Some(cells) = cells {
                    y.push(cells);
                }
            }
            two_way_anova =
                attune_study::analysis::two_way_rm_anova(&y, ["feature", "query_count", "feature:query_count"]);
            let by_count: Vec<Vec<f64>> = y
                .iter()
                .map(|s| (0..models.len()).map(|c| s.iter().map(|r| r[c]).sum::<f64>() / s.len() as f64).collect())
                .collect();
            let names: Vec<String> = models.iter().map(ModelVariant::name).collect();
            let names: Vec<&str> = names.iter().map(String::as_str).collect();
            posthoc = attune_study::analysis::paired_posthoc(&by_count, &names);
        }
    }
    let sus_averaged: Vec<f64> = sus_of.values().map(|s| s.0 / f64::from(s.1)).collect();
    Analysis {
        study: protocol.slug.as_str().to_string(),
        participants,
        sus_averaged: Sample::of(&sus_averaged),
        notes: "SUS 0-100; raw NASA-TLX 0-100 (mean subscale x 5); Likert 1-7 as given (S2 is negatively worded); one-way repeated-measures ANOVA across models per item, participants who rated every model, no sphericity correction; ranks 1 = best; composite = mean of the four items with S2 reversed (8 - v); two_way_anova: feature x query count on the composite over the experimental rounds, with Mauchly's test and Greenhouse-Geisser p (p_gg); posthoc: paired t-tests between query counts, Bonferroni-corrected".into(),
        rounds,
        two_way_anova,
        posthoc,
        flagged: Vec::new(),
        left_out: Vec::new(),
    }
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
    pub round_order: Vec<String>,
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
    let activity = Activity::of(&app, &s).await?;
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
    for p in app.store.participants(s.id).await? {
        let c = Condition::assign(protocol, p.condition_number as u32);
        let idle = activity.idle(&p);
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
