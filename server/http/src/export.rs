//! A study's data as tables: every participant's rows from the store, each table exportable as
//! CSV or JSON Lines, and all of them in one zip bundle with a manifest (the documents
//! themselves are `attune-report`'s).
//!
//! Each table's columns carry their meaning, so the bundle's data dictionary is built from the
//! same list the rows are written by and cannot drift from it.

use crate::StudyRuntime;
use crate::auth::Researcher;
use crate::error::AppError;
pub use attune_report::{Format, Table};
use attune_store::{Role, Store};
use attune_study::protocol::QuerySlot;
use serde_json::{Value, json};

const PARTICIPANTS: &[(&str, &str)] = &[
    ("participant", "join order within the study, 0-based"),
    (
        "condition_number",
        "what the counterbalanced condition was assigned from: the smallest number not held by a participant who finished or was active when they joined",
    ),
    (
        "external_id",
        "the id given in the join link (e.g. a Prolific id), empty if none; in an analyst's export `ps-` and 16 hex digits, the study's keyed pseudonym of it (the same in every table and every export of the study)",
    ),
    ("condition", "JSON: the round order and, per round, the order the unlabeled models were shown in"),
    ("completion_code", "the code shown on the finish page"),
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
];

/// Active selection: the pair chosen for each of a participant's queries after the warm-up.
const CHOICES: &[(&str, &str)] = &[
    ("participant", "join order within the study"),
    ("round", "round id (a round with selection = \"active\")"),
    ("query", "the new query (0-based among the round's new queries; answers.csv `pair_index` is empty for it)"),
    (
        "first_state",
        "state 1 as an index into the round's candidate states: pairs.csv query_index = first_state / 2, state = 1 + first_state % 2",
    ),
    ("second_state", "state 2, the same way"),
    ("strategy", "what chose it: disagreement, information, or uniform for a fallback"),
    ("score", "its score under the strategy (empty for a uniform draw)"),
    ("fallback", "true if the strategy had not chosen when the query was served and a uniform draw stood in"),
    ("chosen_ms", "when it was stored, Unix milliseconds"),
];

/// Per participant and round: the three signs of answer quality the flag comes from.
const QUALITY: &[(&str, &str)] = &[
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

const ANSWERS: &[(&str, &str)] = &[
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

const STEPS: &[(&str, &str)] = &[
    ("participant", "join order within the study"),
    (
        "step",
        "consent, instructions:PAGE, preference:ROUND, questionnaire:ROUND:NAME, likert:ROUND:POSITION, ranking:ROUND",
    ),
    (
        "payload",
        "JSON as submitted: {text} for preferences, {values} for questionnaires (SUS 1-5, NASA-TLX 0-20), {model, values} for Likert (1-7, S2 negatively worded, stored as given), {ranks} for rankings",
    ),
];

const JOBS: &[(&str, &str)] = &[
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

const MODELS: &[(&str, &str)] = &[
    ("participant", "join order within the study"),
    ("round", "round id"),
    ("n_answers", "trained on the round's first n answers"),
    ("model", "JSON: the calibrated feature's network, normalisation and provenance (pairs, seed, config)"),
];

/// Every query's two states, so that a study can be re-analysed or re-trained without attune:
/// the 23 state values in the order `attune states` documents, and the joint angles drawn.
const PAIRS: &[(&str, &str)] = &[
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

/// The audit log, in an owner's exports only.
const AUDIT: &[(&str, &str)] = &[
    ("id", "the line's number, in the order written"),
    ("at_ms", "when, Unix milliseconds"),
    (
        "token_id",
        "the researcher token used (`attune researcher-token list`), empty for the command line or the server",
    ),
    ("who", "the token's label, `command line (USER)`, or `server`"),
    ("action", "export, token_created, token_revoked, study_registered, study_changed or resume_code_reset"),
    ("detail", "what it was done to: the file and the external ids in it, the token, the participant's number"),
    ("address", "the address the request came from, empty on the server's own machine"),
];

/// The names of the exportable tables (`audit` for owners only).
pub const TABLES: &[&str] =
    &["participants", "answers", "steps", "jobs", "models", "pairs", "quality", "choices", "audit"];

/// A JSON text stored by the server, parsed back for export (stored text that is not JSON is
/// exported as the text itself rather than lost).
fn stored_json(text: &str) -> Value {
    serde_json::from_str(text).unwrap_or_else(|_| Value::String(text.to_string()))
}

/// Every table of a study, every participant's rows, in join order, as `reader` may see them:
/// external ids as its role shows them, and the audit log for owners only.
pub async fn tables(store: &Store, study: &StudyRuntime, reader: &Researcher) -> Result<Vec<Table>, AppError> {
    let mut participants = Vec::new();
    let mut answers = Vec::new();
    let mut steps = Vec::new();
    let mut jobs = Vec::new();
    let mut models = Vec::new();
    let mut quality = Vec::new();
    let mut chosen = Vec::new();
    for p in store.participants(study.id).await? {
        let q = crate::quality::participant_quality(store, study, &p).await?;
        quality.extend(q.rounds.iter().map(|r| crate::quality::round_row(p.number, r)));
        let number = json!(p.number);
        let external = reader.external_id(study, p.external_id.as_deref()).map(Value::String).unwrap_or(Value::Null);
        participants.push(vec![
            number.clone(),
            json!(p.condition_number),
            external.clone(),
            stored_json(&p.condition),
            json!(p.completion_code),
            json!(p.joined_ms),
            p.finished_ms.map(|f| json!(f)).unwrap_or(Value::Null),
            p.device.clone().map(Value::String).unwrap_or(Value::Null),
            p.screen.clone().map(Value::String).unwrap_or(Value::Null),
            json!(q.flagged),
            if q.reasons.is_empty() { Value::Null } else { json!(q.reasons.join("; ")) },
        ]);
        for c in store.choices(p.id).await? {
            chosen.push(vec![
                number.clone(),
                json!(c.round),
                json!(c.query),
                json!(c.states.0),
                json!(c.states.1),
                json!(c.strategy),
                c.score.map(|v| json!(v)).unwrap_or(Value::Null),
                json!(c.fallback),
                json!(c.chosen_ms),
            ]);
        }
        for (a, events) in store.answers_with_events(p.id).await? {
            let round = study.protocol.rounds.iter().find(|r| r.id == a.round);
            let slot = round.and_then(|r| r.slot(a.query_index as usize));
            let shared = |j: usize| round.and_then(|r| r.selection).is_none_or(|sel| j < sel.warmup);
            let (pair, repeat) = match slot {
                Some(QuerySlot::New(j)) => (if shared(j) { json!(j) } else { Value::Null }, json!(false)),
                Some(QuerySlot::Repeat(j)) => (if shared(j) { json!(j) } else { Value::Null }, json!(true)),
                None => (Value::Null, Value::Null),
            };
            answers.push(vec![
                number.clone(),
                external.clone(),
                json!(a.round),
                json!(a.query_index),
                pair,
                repeat,
                json!(a.answer),
                json!(a.server_ms),
                a.client_ms.map(|c| json!(c)).unwrap_or(Value::Null),
                json!(a.answered_ms),
                stored_json(&events),
            ]);
        }
        for (step, payload) in store.completed_steps(p.id).await? {
            steps.push(vec![number.clone(), json!(step), json!(payload)]);
        }
        for j in store.jobs(p.id).await? {
            jobs.push(vec![
                number.clone(),
                json!(j.round),
                json!(j.n_answers),
                json!(j.status.name()),
                json!(j.attempts),
                j.error.map(Value::String).unwrap_or(Value::Null),
            ]);
        }
        for (round, n, model) in store.models(p.id).await? {
            models.push(vec![number.clone(), json!(round), json!(n), stored_json(&model)]);
        }
    }
    let mut tables = vec![
        Table { name: "participants", columns: PARTICIPANTS, rows: participants },
        Table { name: "answers", columns: ANSWERS, rows: answers },
        Table { name: "steps", columns: STEPS, rows: steps },
        Table { name: "jobs", columns: JOBS, rows: jobs },
        Table { name: "models", columns: MODELS, rows: models },
        Table { name: "pairs", columns: PAIRS, rows: pairs(study) },
        Table { name: "quality", columns: QUALITY, rows: quality },
        Table { name: "choices", columns: CHOICES, rows: chosen },
    ];
    if reader.role == Role::Owner {
        let rows = store
            .audit_log(study.protocol.slug.as_str())
            .await?
            .into_iter()
            .map(|e| {
                vec![
                    json!(e.id),
                    json!(e.at_ms),
                    e.token_id.map(|t| json!(t)).unwrap_or(Value::Null),
                    json!(e.who),
                    json!(e.action.name()),
                    json!(e.detail),
                    e.address.map(Value::String).unwrap_or(Value::Null),
                ]
            })
            .collect();
        tables.push(Table { name: "audit", columns: AUDIT, rows });
    }
    Ok(tables)
}

/// The rows of [`PAIRS`]: per round and query, state 1 then state 2.
fn pairs(study: &StudyRuntime) -> Vec<Vec<Value>> {
    let mut rows = Vec::new();
    for (round, pairs) in study.protocol.rounds.iter().zip(&study.pairs) {
        for (index, (first, second)) in pairs.iter().enumerate() {
            for (which, s) in [(1, first), (2, second)] {
                let mut row = vec![json!(round.id), json!(index), json!(which), json!(round.environment.name())];
                row.extend(s.state.to_array().iter().map(|v| json!(v)));
                row.extend(s.joints.0.iter().map(|q| json!(q)));
                rows.push(row);
            }
        }
    }
    rows
}

/// The bundle of a study's tables (see [`attune_report::bundle`]).
pub fn bundle(study: &StudyRuntime, tables: &[Table]) -> Result<Vec<u8>, AppError> {
    attune_report::bundle::write(&study.protocol, tables, attune_store::now_ms())
        .map_err(|e| AppError::Internal(format!("writing the bundle: {e}")))
}
