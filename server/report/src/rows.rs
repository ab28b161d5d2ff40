//! Every exported table as a row type: its columns in order with their meanings (the data
//! dictionary is built from [`Row::COLUMNS`]), written by the server and read back by the same
//! struct, so the table's schema lives in one place.
//!
//! A row is written as its fields in declaration order ([`cells`]), which must be the columns'
//! order: a row whose fields are not its columns is refused ([`RowError`]), never written
//! misaligned. Cells that hold JSON (a condition, events, a model) are nested in JSON Lines and
//! JSON text in CSV; [`json_cell`] reads either back.

#![allow(missing_docs)] // a row's fields are its columns: their meanings are in `Row::COLUMNS`

use attune_sim::Answer;
use attune_study::protocol::RoundId;
use attune_study::step_key::StepKey;
use attune_study::step_payload::{BehaviourChoice, BehaviourEvent, StepPayload};
use serde::de::DeserializeOwned;
use serde::ser::{Impossible, SerializeStruct};
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use serde_json::Value;
use std::collections::BTreeMap;

/// A table's columns: (name, meaning), in the order they are written.
pub type Columns = &'static [(&'static str, &'static str)];

/// The names of the exportable tables, in the bundle's order (`audit` for owners only).
pub const TABLES: &[&str] = &[
    "participants",
    "answers",
    "steps",
    "checks",
    "jobs",
    "models",
    "pairs",
    "quality",
    "choices",
    "priors",
    "rewards",
    "behaviours",
    "comparisons",
    "trajectories",
    "audit",
];

/// The columns of a table by name.
pub fn columns(table: &str) -> Option<Columns> {
    Some(match table {
        "participants" => ParticipantRow::COLUMNS,
        "answers" => AnswerRow::COLUMNS,
        "steps" => StepRow::COLUMNS,
        "checks" => CheckRow::COLUMNS,
        "jobs" => JobRow::COLUMNS,
        "models" => ModelRow::COLUMNS,
        "pairs" => PairRow::COLUMNS,
        "quality" => QualityRow::COLUMNS,
        "choices" => ChoiceRow::COLUMNS,
        "priors" => PriorRow::COLUMNS,
        "rewards" => RewardRow::COLUMNS,
        "behaviours" => BehaviourRow::COLUMNS,
        "comparisons" => ComparisonRow::COLUMNS,
        "trajectories" => TrajectoryRow::COLUMNS,
        "audit" => AuditRow::COLUMNS,
        _ => return None,
    })
}

/// One row of an exported table.
pub trait Row: Serialize + DeserializeOwned {
    /// The table's name: its file is `TABLE.csv` (or `.jsonl`).
    const TABLE: &'static str;
    /// The columns, in the order the row's fields are declared, with what each means.
    const COLUMNS: Columns;
}

/// A row whose fields are not its table's columns (a programming error, caught before anything
/// is written), or a field that does not serialize.
#[derive(Debug, thiserror::Error)]
#[error("a row of `{table}`: {problem}")]
pub struct RowError {
    /// The table (or what the document is, for one that is not an export's).
    pub table: String,
    /// What is wrong.
    pub problem: String,
}

/// A row's cells in column order, checked against [`Row::COLUMNS`].
pub fn cells<R: Row>(row: &R) -> Result<Vec<Value>, RowError> {
    let error = |problem: String| RowError { table: R::TABLE.to_string(), problem };
    let fields = row.serialize(Fields).map_err(|e| error(e.to_string()))?;
    if fields.len() != R::COLUMNS.len() {
        return Err(error(format!("{} fields for {} columns", fields.len(), R::COLUMNS.len())));
    }
    let mut out = Vec::with_capacity(fields.len());
    for ((name, value), (column, _)) in fields.into_iter().zip(R::COLUMNS) {
        if name != *column {
            return Err(error(format!("field `{name}` where column `{column}` is")));
        }
        out.push(value);
    }
    Ok(out)
}

/// A row that does not read back: where (file and line), and what is wrong there.
#[derive(Debug, thiserror::Error)]
#[error("{at}: {problem}")]
pub struct ReadError {
    /// The file and line (`answers.csv line 3`), with the column where one is to blame.
    pub at: String,
    /// What is wrong there.
    pub problem: String,
}

/// Reads a CSV document of `R` rows (header first; columns by name).
pub fn read_csv<R: Row>(text: &str) -> Result<Vec<R>, ReadError> {
    let mut reader = csv::Reader::from_reader(text.as_bytes());
    let header = reader.headers().cloned().unwrap_or_default();
    let mut rows = Vec::new();
    for (i, row) in reader.deserialize().enumerate() {
        let at = format!("{}.csv line {}", R::TABLE, i + 2);
        rows.push(row.map_err(|e: csv::Error| match e.kind() {
            csv::ErrorKind::Deserialize { err, .. } => {
                let column = err.field().and_then(|f| header.get(f as usize));
                let at = match column {
                    Some(c) => format!("{at}, column `{c}`"),
                    None => at.clone(),
                };
                ReadError { at, problem: err.kind().to_string() }
            }
            _ => ReadError { at: at.clone(), problem: e.to_string() },
        })?);
    }
    Ok(rows)
}

/// Reads a JSON Lines document of `R` rows (each line one object; its `study` is ignored).
pub fn read_jsonl<R: Row>(text: &str) -> Result<Vec<R>, ReadError> {
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            serde_json::from_str(l)
                .map_err(|e| ReadError { at: format!("{}.jsonl line {}", R::TABLE, i + 1), problem: e.to_string() })
        })
        .collect()
}

/// A cell that holds JSON: nested in JSON Lines, JSON text in CSV. Text that parses as JSON is
/// read as what it says; anything else as the value itself (a stored text that was not JSON
/// was exported as that text).
pub fn json_cell<'de, D: Deserializer<'de>, T: DeserializeOwned>(d: D) -> Result<T, D::Error> {
    let value = Value::deserialize(d)?;
    if let Value::String(text) = &value
        && let Ok(parsed) = serde_json::from_str::<T>(text)
    {
        return Ok(parsed);
    }
    T::deserialize(value).map_err(serde::de::Error::custom)
}

/// As [`json_cell`], with an empty cell (or null) read as `None`.
pub fn json_cell_or_none<'de, D: Deserializer<'de>, T: DeserializeOwned>(d: D) -> Result<Option<T>, D::Error> {
    let value = Option::<Value>::deserialize(d)?;
    match value {
        None | Some(Value::Null) => Ok(None),
        Some(Value::String(s)) if s.is_empty() => Ok(None),
        Some(v) => json_cell(v).map(Some).map_err(serde::de::Error::custom),
    }
}

/// The kind of check a [`CheckRow`] records.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CheckKind {
    /// An attention check: a query with a right answer.
    Attention,
    /// A try at the comprehension quiz.
    Comprehension,
}

/// What a check expected or was given: an attention check's answer, or the quiz's options
/// (one per question, 0-based).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum CheckAnswer {
    /// An attention check's.
    Answer(Answer),
    /// The comprehension quiz's.
    Options(Vec<usize>),
}

/// Which feature a reward read, from which round's model (a [`RewardRow`]'s `reads`).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct FeatureRead {
    /// The environment feature's name.
    pub feature: Option<String>,
    /// The round whose model it read.
    pub round: String,
    /// The answers that model was trained on; none: the base feature.
    pub n_answers: Option<i64>,
}

/// A row of `participants`: one participant.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ParticipantRow {
    pub participant: i64,
    pub condition_number: Option<i64>,
    pub external_id: Option<String>,
    #[serde(deserialize_with = "json_cell")]
    pub condition: Value,
    pub completion_code: Option<String>,
    pub joined_ms: i64,
    pub finished_ms: Option<i64>,
    pub device: Option<String>,
    pub screen: Option<String>,
    pub flagged: bool,
    pub flag_reasons: Option<String>,
    pub study_id: Option<String>,
    pub session_id: Option<String>,
    pub pilot: bool,
    pub outcome: Option<String>,
    pub outcome_ms: Option<i64>,
    pub earlier_completed: Option<i64>,
}

impl Row for ParticipantRow {
    const TABLE: &'static str = "participants";
    const COLUMNS: Columns = &[
        ("participant", "join order within the study, 0-based"),
        (
            "condition_number",
            "what the counterbalanced condition was assigned from: the smallest number not held by a participant who completed or was active when they started (gave consent); empty for one who never started",
        ),
        (
            "external_id",
            "the id given in the join link (e.g. a Prolific id), empty if none; in an analyst's export `ps-` and 16 hex digits, the study's keyed pseudonym of it (the same in every table and every export of the study)",
        ),
        ("condition", "JSON: the round order and, per round, the order the unlabeled models were shown in"),
        (
            "completion_code",
            "the code their end page showed for their outcome ([completion.codes] of the protocol), empty if it gave none or they have not ended",
        ),
        ("joined_ms", "join time, Unix milliseconds"),
        ("finished_ms", "time the finish page was first shown, Unix milliseconds, empty if not finished"),
        ("device", "the kind of device joined from (desktop, tablet, phone) as the page decided it, empty if not said"),
        (
            "screen",
            "the device's screen as WIDTHxHEIGHT@DENSITY (CSS pixels, device pixels per CSS pixel), empty if not said",
        ),
        (
            "flagged",
            "true if their answers are flagged as untrustworthy (repeats, held-out fit or fast answers over the protocol's [quality] rules; see quality.csv); nothing is left out of this bundle",
        ),
        ("flag_reasons", "why they are flagged, in words, separated by `; `; empty if not flagged"),
        (
            "study_id",
            "the recruiting platform's id of the study as the join link gave it (Prolific's STUDY_ID), empty if none",
        ),
        (
            "session_id",
            "the recruiting platform's id of the submission (Prolific's SESSION_ID), empty if none; in an analyst's export its keyed pseudonym, as for external_id",
        ),
        ("pilot", "true for a researcher's pilot session (in an export only when asked for with include_pilots)"),
        (
            "outcome",
            "how their part ended: completed, declined, screened_out (the comprehension quiz failed on every try), timed_out, failed_checks or withdrawn; empty while they are still taking part",
        ),
        ("outcome_ms", "when it ended, Unix milliseconds, empty while they are still taking part"),
        (
            "earlier_completed",
            "how many participants (pilots not counted) had completed the study when they joined: a round with warm_start starts them from the crowd when it is at least the round's warm_start_minimum; empty for those who joined before attune recorded it",
        ),
    ];
}

/// A row of `priors`: one population prior.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PriorRow {
    pub version: String,
    pub round: String,
    pub kind: String,
    #[serde(deserialize_with = "json_cell")]
    pub participants: Vec<String>,
    pub answers: i64,
    pub created_ms: i64,
    #[serde(default, deserialize_with = "json_cell_or_none")]
    pub prior: Option<Value>,
}

impl Row for PriorRow {
    const TABLE: &'static str = "priors";
    const COLUMNS: Columns = &[
        (
            "version",
            "SHA-256 of exactly which participants' answers, dataset, seed and optimiser made the prior; a warm-started model's provenance.warm_start in models.csv names it",
        ),
        ("round", "round id"),
        ("kind", "how participants start from it: pretrained, meta or outputs (the protocol's warm_start_prior)"),
        (
            "participants",
            "JSON array of the participant numbers whose answers it pools (never the participant it starts)",
        ),
        ("answers", "their answers in all"),
        ("created_ms", "when it was trained, Unix milliseconds"),
        (
            "prior",
            "JSON: the population feature (its network and provenance, with every pooled answer as a pair of rows) and the network persons start from",
        ),
    ];
}

/// A row of `choices`: one query chosen by active selection.
///
/// Active selection: the pair chosen for each of a participant's queries after the warm-up.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ChoiceRow {
    pub participant: i64,
    pub round: String,
    pub query: i64,
    pub first_state: i64,
    pub second_state: i64,
    pub strategy: String,
    pub score: Option<f64>,
    pub fallback: bool,
    pub chosen_ms: i64,
}

impl Row for ChoiceRow {
    const TABLE: &'static str = "choices";
    const COLUMNS: Columns = &[
        ("participant", "join order within the study"),
        ("round", "round id (a round with selection = \"active\")"),
        ("query", "the new query (0-based among the round's new queries; answers.csv `pair_index` is empty for it)"),
        (
            "first_state",
            "state 1 as an index into the round's candidate states: pairs.csv query_index = first_state / 2, state = 1 + first_state % 2",
        ),
        ("second_state", "state 2, the same way"),
        (
            "strategy",
            "what chose it: the round's strategy (docs/active.md), or uniform for a fallback or a mixture's uniform share",
        ),
        ("score", "its score under the strategy (empty for a uniform draw)"),
        ("fallback", "true if the strategy had not chosen when the query was served and a uniform draw stood in"),
        ("chosen_ms", "when it was stored, Unix milliseconds"),
    ];
}

/// A row of `quality`: one participant's quality in one round.
///
/// Per participant and round: the three signs of answer quality the flag comes from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct QualityRow {
    pub participant: i64,
    pub round: RoundId,
    pub repeats: usize,
    pub repeats_agreed: usize,
    pub held_out: usize,
    pub held_out_agreed: usize,
    pub answers: usize,
    pub fast: usize,
}

impl Row for QualityRow {
    const TABLE: &'static str = "quality";
    const COLUMNS: Columns = &[
        ("participant", "join order within the study"),
        ("round", "round id"),
        ("repeats", "repeats answered (earlier queries asked again, sides swapped)"),
        ("repeats_agreed", "of them, answered as the original was (sides swapped back)"),
        ("held_out", "answers other than equal after the round's second-to-last model's answer count (empty model: 0)"),
        (
            "held_out_agreed",
            "of them, ordered as that model (trained on the participant's earlier answers) orders the pair",
        ),
        ("answers", "answers given in the round"),
        ("fast", "of them, faster than the protocol's min_answer_ms (the browser's time, else the server's)"),
    ];
}

/// A row of `answers`: one answer to a query.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AnswerRow {
    pub participant: i64,
    pub external_id: Option<String>,
    pub round: String,
    pub query_index: i64,
    pub pair_index: Option<i64>,
    pub repeat: Option<bool>,
    pub answer: Answer,
    pub server_ms: i64,
    pub client_ms: Option<i64>,
    pub answered_ms: i64,
    #[serde(deserialize_with = "json_cell")]
    pub events: Value,
}

impl Row for AnswerRow {
    const TABLE: &'static str = "answers";
    const COLUMNS: Columns = &[
        ("participant", "join order within the study"),
        ("external_id", "as in participants.csv: the id given in the join link or its pseudonym, empty if none"),
        ("round", "round id of the protocol"),
        ("query_index", "0-based position of the query in the round's sequence (new queries and repeats)"),
        (
            "pair_index",
            "which of the round's state pairs it asked (query_index in pairs.csv); for an active round's query after the warm-up empty: the participant's pair is in choices.csv",
        ),
        (
            "repeat",
            "true if it asked that pair again, state 1 and state 2 swapped (an answer-quality check, not trained on)",
        ),
        ("answer", "state1, state2 or equal"),
        ("server_ms", "response time measured by the server: first serving of the query to the stored answer"),
        ("client_ms", "response time reported by the browser, empty if none"),
        ("answered_ms", "time the answer was stored, Unix milliseconds"),
        ("events", "JSON array of interaction events (state switches, camera moves) as the browser sent them"),
    ];
}

/// A row of `steps`: one completed step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepRow {
    pub participant: i64,
    pub step: StepKey,
    #[serde(deserialize_with = "json_cell")]
    pub payload: StepPayload,
}

impl Row for StepRow {
    const TABLE: &'static str = "steps";
    const COLUMNS: Columns = &[
        ("participant", "join order within the study"),
        (
            "step",
            "consent, instructions:PAGE, comprehension:TRY, attention:ROUND:CHECK, preference:ROUND, questionnaire:ROUND:NAME, likert:ROUND:POSITION, ranking:ROUND, behaviour:ROUND:CONTEXT",
        ),
        (
            "payload",
            "JSON as submitted: {text} for preferences, {values} for questionnaires (SUS 1-5, NASA-TLX 0-20), {model, values} for Likert (1-7, S2 negatively worded, stored as given), {ranks} for rankings, {chosen, wrong} for a try at the quiz, {answer, expected} for an attention check (checks.csv has them as rows), {shown_first, preferred, calibrated_rating, comparison_rating} for a behaviour comparison (comparisons.csv has them as rows)",
        ),
    ];
}

/// A row of `jobs`: one training job.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JobRow {
    pub participant: i64,
    pub round: String,
    pub n_answers: i64,
    pub status: String,
    pub attempts: i64,
    pub error: Option<String>,
}

impl Row for JobRow {
    const TABLE: &'static str = "jobs";
    const COLUMNS: Columns = &[
        ("participant", "join order within the study"),
        ("round", "round id"),
        ("n_answers", "the model is trained on the round's first n answers"),
        ("status", "queued, running, done or failed"),
        ("attempts", "how many times a worker claimed it"),
        (
            "error",
            "the last failed try's error, empty if none; with status failed the participant skipped this model's inspection",
        ),
    ];
}

/// A row of `models`: one stored model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelRow {
    pub participant: i64,
    pub round: String,
    pub n_answers: i64,
    #[serde(deserialize_with = "json_cell")]
    pub model: Value,
}

impl Row for ModelRow {
    const TABLE: &'static str = "models";
    const COLUMNS: Columns = &[
        ("participant", "join order within the study"),
        ("round", "round id"),
        ("n_answers", "trained on the round's first n answers"),
        ("model", "JSON: the calibrated feature's network, normalisation and provenance (pairs, seed, config)"),
    ];
}

/// A row of `checks`: one attention check or try at the comprehension quiz.
///
/// Every attention check and every try at the comprehension quiz, passed or failed: what a
/// researcher approves or rejects a paid submission by.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CheckRow {
    pub participant: i64,
    pub check: CheckKind,
    pub round: Option<String>,
    pub index: usize,
    pub after: Option<usize>,
    #[serde(default, deserialize_with = "json_cell_or_none")]
    pub expected: Option<CheckAnswer>,
    #[serde(deserialize_with = "json_cell")]
    pub given: CheckAnswer,
    pub passed: bool,
}

impl Row for CheckRow {
    const TABLE: &'static str = "checks";
    const COLUMNS: Columns = &[
        ("participant", "join order within the study"),
        (
            "check",
            "attention (an instructed-response check among a round's queries) or comprehension (a try at the quiz after the instructions)",
        ),
        ("round", "round id of an attention check; empty for the quiz"),
        ("index", "which of the round's attention_checks (0-based), or which try at the quiz (0-based)"),
        ("after", "the round's answers given before the attention check; empty for the quiz"),
        (
            "expected",
            "the answer the check's question asked for (state1, state2, equal), or the quiz's right options as a JSON list of 0-based indices, one per question",
        ),
        ("given", "the answer given, or the options chosen (a JSON list, one per question)"),
        ("passed", "true if given is what was expected"),
    ];
}

/// A row of `rewards`: one learned reward.
///
/// What each participant's reward round learned: one row per reward (the calibrated one and the
/// round's comparison).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RewardRow {
    pub participant: i64,
    pub round: String,
    pub reward: String,
    #[serde(deserialize_with = "json_cell")]
    pub weights: BTreeMap<String, f32>,
    pub bias: f32,
    #[serde(deserialize_with = "json_cell")]
    pub reads: Vec<FeatureRead>,
    pub pairs: usize,
    pub seed: u64,
}

impl Row for RewardRow {
    const TABLE: &'static str = "rewards";
    const COLUMNS: Columns = &[
        ("participant", "join order within the study"),
        ("round", "reward round id"),
        (
            "reward",
            "calibrated (over the participant's calibrated features) or comparison (the round's: base features, or models_after N)",
        ),
        ("weights", "JSON object: the reward's weight on each feature of the environment, by feature name"),
        ("bias", "the reward's bias (it orders nothing)"),
        (
            "reads",
            "JSON list: per taught feature the round and answer count of the model it read ({feature, round, n_answers}; n_answers null: no model was stored, the base feature was read); empty for a base-feature reward",
        ),
        ("pairs", "reward answers it learned from (equal answers are left out)"),
        ("seed", "the seed of its initial weights and minibatch order"),
    ];
}

/// A row of `behaviours`: one behaviour under one reward in one context.
///
/// The robot's behaviour under each reward in each inspection context.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BehaviourRow {
    pub participant: i64,
    pub round: String,
    pub context: usize,
    pub context_1: f32,
    pub context_2: f32,
    pub reward: String,
    pub trajectory: usize,
    pub learned_return: Option<f64>,
    #[serde(deserialize_with = "json_cell")]
    pub returns: Vec<f64>,
}

impl Row for BehaviourRow {
    const TABLE: &'static str = "behaviours";
    const COLUMNS: Columns = &[
        ("participant", "join order within the study"),
        ("round", "reward round id"),
        ("context", "0-based index of the round's inspection context"),
        ("context_1", "the context's first element (heat), in [0, 1]"),
        ("context_2", "the second (weight, fullness or sharpness), in [0, 1]"),
        ("reward", "calibrated or comparison"),
        (
            "trajectory",
            "which trajectory of the context's set (trajectories.csv) the reward ranks first: the behaviour played",
        ),
        ("learned_return", "that trajectory's return under the reward (sum over its waypoints)"),
        ("returns", "JSON list: the learned return of every trajectory of the set, in the set's order"),
    ];
}

/// A row of `comparisons`: what one participant said of one context's two behaviours.
///
/// What each participant said of the two behaviours in each context.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ComparisonRow {
    pub participant: i64,
    pub round: RoundId,
    pub context: usize,
    pub shown_first: String,
    pub preferred: BehaviourChoice,
    pub calibrated_rating: i64,
    pub comparison_rating: i64,
    pub client_ms: Option<i64>,
    #[serde(deserialize_with = "json_cell")]
    pub events: Vec<BehaviourEvent>,
}

impl Row for ComparisonRow {
    const TABLE: &'static str = "comparisons";
    const COLUMNS: Columns = &[
        ("participant", "join order within the study"),
        ("round", "reward round id"),
        ("context", "0-based index of the round's inspection context"),
        (
            "shown_first",
            "calibrated or comparison: whose behaviour was shown as Behaviour 1 (counterbalanced by participant and context)",
        ),
        ("preferred", "calibrated, comparison or equal: which moved as the participant wanted"),
        ("calibrated_rating", "1-7: how well the calibrated reward's behaviour moved as wanted"),
        ("comparison_rating", "1-7: how well the comparison's did"),
        ("client_ms", "time from the comparison drawn to its submission, as the browser measured it; empty if none"),
        (
            "events",
            "JSON list of what the participant did, each {kind (select, play, pause, seek, orbit, end), which (1 or 2, as shown), frame, t_ms}",
        ),
    ];
}

/// A row of `trajectories`: one trajectory a reward round's robot chose among.
///
/// Every trajectory the robot chose among, per reward round and context: the same for every
/// participant (the round's seeded task), so a behaviour is named by its index here.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryRow {
    pub round: String,
    pub context: usize,
    pub trajectory: usize,
    #[serde(deserialize_with = "json_cell")]
    pub waypoints: Vec<Vec<f32>>,
    #[serde(deserialize_with = "json_cell")]
    pub joints: Vec<Vec<f64>>,
}

impl Row for TrajectoryRow {
    const TABLE: &'static str = "trajectories";
    const COLUMNS: Columns = &[
        ("round", "reward round id"),
        ("context", "0-based index of the round's inspection context"),
        ("trajectory", "0-based index in the context's set (the first is the straight path)"),
        ("waypoints", "JSON list of states, each the 23 values in the order pairs.csv gives them, start to goal"),
        ("joints", "JSON list of the Jaco's 7 joint angles (rad) at each waypoint: the arm as it is drawn"),
    ];
}

/// A row of `audit`: one entry of the audit log.
///
/// The audit log, in an owner's exports only.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AuditRow {
    pub id: i64,
    pub at_ms: i64,
    pub token_id: Option<i64>,
    pub who: String,
    pub action: String,
    pub detail: String,
    pub address: Option<String>,
}

impl Row for AuditRow {
    const TABLE: &'static str = "audit";
    const COLUMNS: Columns = &[
        ("id", "the line's number, in the order written"),
        ("at_ms", "when, Unix milliseconds"),
        (
            "token_id",
            "the researcher token used (`attune researcher-token list`), empty for the command line or the server",
        ),
        ("who", "the token's label, `command line (USER)`, or `server`"),
        (
            "action",
            "export, token_created, token_revoked, study_registered, study_changed, resume_code_reset, participant_erased or pilot_opened",
        ),
        ("detail", "what it was done to: the file and the external ids in it, the token, the participant's number"),
        ("address", "the address the request came from, empty on the server's own machine"),
    ];
}

/// A row of `pairs`: one state of one query.
///
/// Every query's two states, so that a study can be re-analysed or re-trained without attune:
/// the 23 state values in the order `attune states` documents, and the joint angles drawn.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PairRow {
    pub round: String,
    pub query_index: usize,
    pub state: u8,
    pub environment: String,
    pub ee_x: f32,
    pub ee_y: f32,
    pub ee_z: f32,
    pub r00: f32,
    pub r01: f32,
    pub r02: f32,
    pub r10: f32,
    pub r11: f32,
    pub r12: f32,
    pub r20: f32,
    pub r21: f32,
    pub r22: f32,
    pub laptop_x: f32,
    pub laptop_y: f32,
    pub laptop_z: f32,
    pub stove_x: f32,
    pub stove_y: f32,
    pub stove_z: f32,
    pub human_x: f32,
    pub human_y: f32,
    pub human_z: f32,
    pub context_1: f32,
    pub context_2: f32,
    pub q1: f64,
    pub q2: f64,
    pub q3: f64,
    pub q4: f64,
    pub q5: f64,
    pub q6: f64,
    pub q7: f64,
}

impl PairRow {
    /// State `state` (1 or 2) of query `query_index` of a round: its 23 values and the joint
    /// angles drawn.
    pub fn new(
        round: &str,
        query_index: usize,
        state: u8,
        environment: &str,
        values: [f32; attune_sim::STATE_DIM],
        joints: [f64; 7],
    ) -> PairRow {
        let [
            ee_x,
            ee_y,
            ee_z,
            r00,
            r01,
            r02,
            r10,
            r11,
            r12,
            r20,
            r21,
            r22,
            laptop_x,
            laptop_y,
            laptop_z,
            stove_x,
            stove_y,
            stove_z,
            human_x,
            human_y,
            human_z,
            context_1,
            context_2,
        ] = values;
        let [q1, q2, q3, q4, q5, q6, q7] = joints;
        PairRow {
            round: round.to_string(),
            query_index,
            state,
            environment: environment.to_string(),
            ee_x,
            ee_y,
            ee_z,
            r00,
            r01,
            r02,
            r10,
            r11,
            r12,
            r20,
            r21,
            r22,
            laptop_x,
            laptop_y,
            laptop_z,
            stove_x,
            stove_y,
            stove_z,
            human_x,
            human_y,
            human_z,
            context_1,
            context_2,
            q1,
            q2,
            q3,
            q4,
            q5,
            q6,
            q7,
        }
    }
}

impl Row for PairRow {
    const TABLE: &'static str = "pairs";
    const COLUMNS: Columns = &[
        ("round", "round id of the protocol"),
        ("query_index", "0-based index of the query in the round: the same state pair for every participant"),
        ("state", "1 or 2: which of the query's two states (as shown: state 1 on the left or first)"),
        ("environment", "block, cup or utensil"),
        ("ee_x", "end-effector (link-7 frame) origin x, m, world frame"),
        ("ee_y", "end-effector (link-7 frame) origin y, m, world frame"),
        ("ee_z", "end-effector (link-7 frame) origin z, m, world frame"),
        ("r00", "end-effector rotation, row 0 column 0"),
        ("r01", "end-effector rotation, row 0 column 1"),
        ("r02", "end-effector rotation, row 0 column 2"),
        ("r10", "end-effector rotation, row 1 column 0"),
        ("r11", "end-effector rotation, row 1 column 1"),
        ("r12", "end-effector rotation, row 1 column 2"),
        ("r20", "end-effector rotation, row 2 column 0"),
        ("r21", "end-effector rotation, row 2 column 1"),
        ("r22", "end-effector rotation, row 2 column 2"),
        ("laptop_x", "laptop position x, m"),
        ("laptop_y", "laptop position y, m"),
        ("laptop_z", "laptop position z, m"),
        ("stove_x", "stove position x, m"),
        ("stove_y", "stove position y, m"),
        ("stove_z", "stove position z, m"),
        ("human_x", "human position x, m"),
        ("human_y", "human position y, m"),
        ("human_z", "human position z, m"),
        ("context_1", "the environment's first context element in [0, 1]: heat in every environment"),
        ("context_2", "the second: weight (block), fullness (cup) or sharpness (utensil), in [0, 1]"),
        ("q1", "Jaco joint 1 angle of the collision-free configuration shown, rad"),
        ("q2", "Jaco joint 2 angle of the collision-free configuration shown, rad"),
        ("q3", "Jaco joint 3 angle of the collision-free configuration shown, rad"),
        ("q4", "Jaco joint 4 angle of the collision-free configuration shown, rad"),
        ("q5", "Jaco joint 5 angle of the collision-free configuration shown, rad"),
        ("q6", "Jaco joint 6 angle of the collision-free configuration shown, rad"),
        ("q7", "Jaco joint 7 angle of the collision-free configuration shown, rad"),
    ];
}

/// The serializer [`cells`] runs a row through: a struct's fields, in order, each as JSON.
struct Fields;

fn not_a_row<T>() -> Result<T, serde_json::Error> {
    Err(serde::ser::Error::custom("a row is a struct of named fields"))
}

macro_rules! refuse {
    ($($method:ident($($t:ty),*)),* $(,)?) => {
        $(fn $method(self, $(_: $t),*) -> Result<Self::Ok, Self::Error> { not_a_row() })*
    };
}

impl Serializer for Fields {
    type Ok = Vec<(&'static str, Value)>;
    type Error = serde_json::Error;
    type SerializeSeq = Impossible<Self::Ok, Self::Error>;
    type SerializeTuple = Impossible<Self::Ok, Self::Error>;
    type SerializeTupleStruct = Impossible<Self::Ok, Self::Error>;
    type SerializeTupleVariant = Impossible<Self::Ok, Self::Error>;
    type SerializeMap = Impossible<Self::Ok, Self::Error>;
    type SerializeStruct = FieldsOf;
    type SerializeStructVariant = Impossible<Self::Ok, Self::Error>;

    refuse!(
        serialize_bool(bool),
        serialize_i8(i8),
        serialize_i16(i16),
        serialize_i32(i32),
        serialize_i64(i64),
        serialize_u8(u8),
        serialize_u16(u16),
        serialize_u32(u32),
        serialize_u64(u64),
        serialize_f32(f32),
        serialize_f64(f64),
        serialize_char(char),
        serialize_str(&str),
        serialize_bytes(&[u8]),
        serialize_none(),
        serialize_unit(),
        serialize_unit_struct(&'static str),
        serialize_unit_variant(&'static str, u32, &'static str),
    );

    fn serialize_some<T: ?Sized + Serialize>(self, _: &T) -> Result<Self::Ok, Self::Error> {
        not_a_row()
    }
    fn serialize_newtype_struct<T: ?Sized + Serialize>(self, _: &'static str, _: &T) -> Result<Self::Ok, Self::Error> {
        not_a_row()
    }
    fn serialize_newtype_variant<T: ?Sized + Serialize>(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: &T,
    ) -> Result<Self::Ok, Self::Error> {
        not_a_row()
    }
    fn serialize_seq(self, _: Option<usize>) -> Result<Self::SerializeSeq, Self::Error> {
        not_a_row()
    }
    fn serialize_tuple(self, _: usize) -> Result<Self::SerializeTuple, Self::Error> {
        not_a_row()
    }
    fn serialize_tuple_struct(self, _: &'static str, _: usize) -> Result<Self::SerializeTupleStruct, Self::Error> {
        not_a_row()
    }
    fn serialize_tuple_variant(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: usize,
    ) -> Result<Self::SerializeTupleVariant, Self::Error> {
        not_a_row()
    }
    fn serialize_map(self, _: Option<usize>) -> Result<Self::SerializeMap, Self::Error> {
        not_a_row()
    }
    fn serialize_struct(self, _: &'static str, len: usize) -> Result<Self::SerializeStruct, Self::Error> {
        Ok(FieldsOf(Vec::with_capacity(len)))
    }
    fn serialize_struct_variant(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: usize,
    ) -> Result<Self::SerializeStructVariant, Self::Error> {
        not_a_row()
    }
}

/// A struct's fields so far.
struct FieldsOf(Vec<(&'static str, Value)>);

impl SerializeStruct for FieldsOf {
    type Ok = Vec<(&'static str, Value)>;
    type Error = serde_json::Error;

    fn serialize_field<T: ?Sized + Serialize>(&mut self, key: &'static str, value: &T) -> Result<(), Self::Error> {
        self.0.push((key, serde_json::to_value(value)?));
        Ok(())
    }

    fn end(self) -> Result<Self::Ok, Self::Error> {
        Ok(self.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tables::{Format, RowEncoder};

    /// Writes `rows` as the export does, in both formats, and reads them back.
    fn round_trip<R: Row + std::fmt::Debug + PartialEq>(rows: &[R]) {
        for format in [Format::Csv, Format::JsonLines] {
            let mut out = Vec::new();
            let mut encoder = RowEncoder::new(format, R::COLUMNS, "demo");
            encoder.header(&mut out);
            for r in rows {
                encoder.typed(r, &mut out).unwrap();
            }
            let text = String::from_utf8(out).unwrap();
            let back: Vec<R> = match format {
                Format::Csv => read_csv(&text),
                Format::JsonLines => read_jsonl(&text),
            }
            .unwrap_or_else(|e| panic!("{} as {format:?}: {e}\n{text}", R::TABLE));
            assert_eq!(back, rows, "{} as {format:?}:\n{text}", R::TABLE);
        }
    }

    fn state_values() -> [f32; attune_sim::STATE_DIM] {
        std::array::from_fn(|i| i as f32 * 0.25 - 1.0)
    }

    #[test]
    fn every_table_reads_back_what_it_wrote_in_both_formats() {
        let condition = serde_json::json!({ "order": ["stove", "laptop"], "models": [[1, 0]] });
        round_trip(&[
            ParticipantRow {
                participant: 0,
                condition_number: Some(3),
                external_id: Some("5f3a, \"x\"".into()),
                condition: condition.clone(),
                completion_code: Some("C1A2".into()),
                joined_ms: 1_700_000_000_000,
                finished_ms: None,
                device: Some("desktop".into()),
                screen: Some("1920x1080@2".into()),
                flagged: true,
                flag_reasons: Some("repeats; fast".into()),
                study_id: None,
                session_id: Some("ps-0123456789abcdef".into()),
                pilot: false,
                outcome: Some("completed".into()),
                outcome_ms: Some(1_700_000_100_000),
                earlier_completed: None,
            },
            ParticipantRow {
                participant: 1,
                condition_number: None,
                external_id: None,
                condition,
                completion_code: None,
                joined_ms: 5,
                finished_ms: Some(6),
                device: None,
                screen: None,
                flagged: false,
                flag_reasons: None,
                study_id: Some("s".into()),
                session_id: None,
                pilot: true,
                outcome: None,
                outcome_ms: None,
                earlier_completed: Some(12),
            },
        ]);
        round_trip(&[PriorRow {
            version: "v1".into(),
            round: "stove".into(),
            kind: "mean".into(),
            participants: vec!["ps-1".into(), "ps-2".into()],
            answers: 40,
            created_ms: 9,
            prior: Some(serde_json::json!({ "weights": [0.5, -1.25] })),
        }]);
        round_trip(&[ChoiceRow {
            participant: 2,
            round: "stove".into(),
            query: 11,
            first_state: 40,
            second_state: 7,
            strategy: "information".into(),
            score: Some(0.125),
            fallback: false,
            chosen_ms: 77,
        }]);
        round_trip(&[QualityRow {
            participant: 2,
            round: "stove".parse().unwrap(),
            repeats: 3,
            repeats_agreed: 2,
            held_out: 5,
            held_out_agreed: 4,
            answers: 25,
            fast: 1,
        }]);
        round_trip(&[
            AnswerRow {
                participant: 0,
                external_id: Some("p0".into()),
                round: "stove".into(),
                query_index: 4,
                pair_index: Some(4),
                repeat: Some(false),
                answer: Answer::State2,
                server_ms: 10,
                client_ms: Some(2_400),
                answered_ms: 11,
                events: serde_json::json!([{ "t": 3, "kind": "orbit" }]),
            },
            AnswerRow {
                participant: 0,
                external_id: None,
                round: "reward".into(),
                query_index: 0,
                pair_index: None,
                repeat: None,
                answer: Answer::Equal,
                server_ms: 12,
                client_ms: None,
                answered_ms: 13,
                events: serde_json::json!([]),
            },
        ]);
        round_trip(&[
            StepRow { participant: 0, step: StepKey::Consent, payload: StepPayload::Seen {} },
            StepRow {
                participant: 1,
                step: "comprehension:1".parse().unwrap(),
                payload: StepPayload::Quiz { chosen: vec![0, 2], wrong: vec![1] },
            },
        ]);
        round_trip(&[JobRow {
            participant: 0,
            round: "stove".into(),
            n_answers: 25,
            status: "failed".into(),
            attempts: 4,
            error: Some("training diverged".into()),
        }]);
        round_trip(&[ModelRow {
            participant: 0,
            round: "stove".into(),
            n_answers: 25,
            model: serde_json::json!({ "layers": [[1.5, -2.0]], "bias": 0.25 }),
        }]);
        round_trip(&[PairRow::new("stove", 3, 2, "utensil", state_values(), [0.5, -0.5, 1.0, -1.0, 1.5, -1.5, 2.0])]);
        round_trip(&[
            CheckRow {
                participant: 0,
                check: CheckKind::Attention,
                round: Some("stove".into()),
                index: 0,
                after: Some(5),
                expected: Some(CheckAnswer::Answer(Answer::State1)),
                given: CheckAnswer::Answer(Answer::State2),
                passed: false,
            },
            CheckRow {
                participant: 0,
                check: CheckKind::Comprehension,
                round: None,
                index: 1,
                after: None,
                expected: Some(CheckAnswer::Options(vec![1, 0])),
                given: CheckAnswer::Options(vec![1, 2]),
                passed: false,
            },
        ]);
        round_trip(&[RewardRow {
            participant: 0,
            round: "reward".into(),
            reward: "calibrated".into(),
            weights: BTreeMap::from([("stove".to_string(), 0.5), ("laptop".to_string(), -0.25)]),
            bias: 0.125,
            reads: vec![FeatureRead { feature: Some("stove".into()), round: "stove".into(), n_answers: None }],
            pairs: 20,
            seed: 7,
        }]);
        round_trip(&[BehaviourRow {
            participant: 0,
            round: "reward".into(),
            context: 2,
            context_1: 0.5,
            context_2: 0.25,
            reward: "comparison".into(),
            trajectory: 3,
            learned_return: Some(-1.5),
            returns: vec![0.5, -1.5, 2.0],
        }]);
        round_trip(&[ComparisonRow {
            participant: 0,
            round: "reward".parse().unwrap(),
            context: 1,
            shown_first: "calibrated".into(),
            preferred: BehaviourChoice::Calibrated,
            calibrated_rating: 6,
            comparison_rating: 2,
            client_ms: Some(9_000),
            events: Vec::new(),
        }]);
        round_trip(&[TrajectoryRow {
            round: "reward".into(),
            context: 0,
            trajectory: 1,
            waypoints: vec![vec![0.5, 0.25, 1.0]],
            joints: vec![vec![0.5; 7]],
        }]);
        round_trip(&[AuditRow {
            id: 1,
            at_ms: 2,
            token_id: None,
            who: "command line (lab)".into(),
            action: "export".into(),
            detail: "answers.csv".into(),
            address: Some("127.0.0.1".into()),
        }]);
    }

    #[derive(Serialize, Deserialize)]
    struct Misnamed {
        participant: i64,
        steps: String,
        payload: String,
    }

    impl Row for Misnamed {
        const TABLE: &'static str = "steps";
        const COLUMNS: Columns = StepRow::COLUMNS;
    }

    #[derive(Serialize, Deserialize)]
    struct Short {
        participant: i64,
    }

    impl Row for Short {
        const TABLE: &'static str = "steps";
        const COLUMNS: Columns = StepRow::COLUMNS;
    }

    #[test]
    fn a_row_that_is_not_its_columns_is_refused_before_a_byte_is_written() {
        let wrong = cells(&Misnamed { participant: 0, steps: "consent".into(), payload: "{}".into() }).unwrap_err();
        assert_eq!(wrong.to_string(), "a row of `steps`: field `steps` where column `step` is");
        let short = cells(&Short { participant: 0 }).unwrap_err();
        assert_eq!(short.to_string(), "a row of `steps`: 1 fields for 3 columns");
        let mut out = Vec::new();
        let mut encoder = RowEncoder::new(Format::Csv, StepRow::COLUMNS, "demo");
        assert!(encoder.row(&[Value::from(0)], &mut out).is_err(), "a row of the wrong width");
        assert!(out.is_empty(), "nothing of it written");
        let document = crate::csv_document(&["a", "b"], [vec!["1".to_string()]].into_iter()).unwrap_err();
        assert!(document.to_string().contains("row 1 has 1 cells for 2 columns"), "{document}");
    }

    #[test]
    fn every_tables_fields_are_its_columns() {
        // The data dictionary is COLUMNS; a field added without its column (or the other way)
        // fails here, before any export.
        fn names<R: Row>(row: &R) -> Vec<&'static str> {
            row.serialize(Fields).unwrap().into_iter().map(|(n, _)| n).collect()
        }
        fn columns<R: Row>() -> Vec<&'static str> {
            R::COLUMNS.iter().map(|(c, _)| *c).collect()
        }
        let pair = PairRow::new("r", 0, 1, "cup", state_values(), [0.0; 7]);
        assert_eq!(names(&pair), columns::<PairRow>());
        let names_of_pair_states: Vec<&str> = names(&pair)[4..4 + attune_sim::STATE_DIM].to_vec();
        let layout: Vec<&str> = attune_sim::STATE_LAYOUT.to_vec();
        assert_eq!(names_of_pair_states.len(), layout.len(), "pairs has a column per state value");
        let step = StepRow { participant: 0, step: StepKey::Consent, payload: StepPayload::Seen {} };
        assert_eq!(names(&step), columns::<StepRow>());
    }
}
