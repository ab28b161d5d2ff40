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
use attune_report::{BundleWriter, RowEncoder};
use attune_service::console::Seen;
use attune_store::{Role, Store};
use attune_study::protocol::QuerySlot;
use attune_study::step_key::StepKey;
use attune_study::step_payload::StepPayload;
use axum::body::Bytes;
use serde_json::{Value, json};
use std::io::Write;
use std::sync::{Arc, Mutex, PoisonError};
use tokio::sync::mpsc;

const PARTICIPANTS: &[(&str, &str)] = &[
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

const PRIORS: &[(&str, &str)] = &[
    (
        "version",
        "SHA-256 of exactly which participants' answers, dataset, seed and optimiser made the prior; a warm-started model's provenance.warm_start in models.csv names it",
    ),
    ("round", "round id"),
    ("kind", "how participants start from it: pretrained, meta or outputs (the protocol's warm_start_prior)"),
    ("participants", "JSON array of the participant numbers whose answers it pools (never the participant it starts)"),
    ("answers", "their answers in all"),
    ("created_ms", "when it was trained, Unix milliseconds"),
    (
        "prior",
        "JSON: the population feature (its network and provenance, with every pooled answer as a pair of rows) and the network persons start from",
    ),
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
    (
        "strategy",
        "what chose it: the round's strategy (docs/active.md), or uniform for a fallback or a mixture's uniform share",
    ),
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
        "consent, instructions:PAGE, comprehension:TRY, attention:ROUND:CHECK, preference:ROUND, questionnaire:ROUND:NAME, likert:ROUND:POSITION, ranking:ROUND, behaviour:ROUND:CONTEXT",
    ),
    (
        "payload",
        "JSON as submitted: {text} for preferences, {values} for questionnaires (SUS 1-5, NASA-TLX 0-20), {model, values} for Likert (1-7, S2 negatively worded, stored as given), {ranks} for rankings, {chosen, wrong} for a try at the quiz, {answer, expected} for an attention check (checks.csv has them as rows), {shown_first, preferred, calibrated_rating, comparison_rating} for a behaviour comparison (comparisons.csv has them as rows)",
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

/// Every attention check and every try at the comprehension quiz, passed or failed: what a
/// researcher approves or rejects a paid submission by.
const CHECKS: &[(&str, &str)] = &[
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

/// What each participant's reward round learned: one row per reward (the calibrated one and the
/// round's comparison).
const REWARDS: &[(&str, &str)] = &[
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

/// The robot's behaviour under each reward in each inspection context.
const BEHAVIOURS: &[(&str, &str)] = &[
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

/// What each participant said of the two behaviours in each context.
const COMPARISONS: &[(&str, &str)] = &[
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

/// Every trajectory the robot chose among, per reward round and context: the same for every
/// participant (the round's seeded task), so a behaviour is named by its index here.
const TRAJECTORIES: &[(&str, &str)] = &[
    ("round", "reward round id"),
    ("context", "0-based index of the round's inspection context"),
    ("trajectory", "0-based index in the context's set (the first is the straight path)"),
    ("waypoints", "JSON list of states, each the 23 values in the order pairs.csv gives them, start to goal"),
    ("joints", "JSON list of the Jaco's 7 joint angles (rad) at each waypoint: the arm as it is drawn"),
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
    (
        "action",
        "export, token_created, token_revoked, study_registered, study_changed, resume_code_reset, participant_erased or pilot_opened",
    ),
    ("detail", "what it was done to: the file and the external ids in it, the token, the participant's number"),
    ("address", "the address the request came from, empty on the server's own machine"),
];

/// The names of the exportable tables (`audit` for owners only).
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

/// A JSON text stored by the server, parsed back for export (stored text that is not JSON is
/// exported as the text itself rather than lost).
fn stored_json(text: &str) -> Value {
    serde_json::from_str(text).unwrap_or_else(|_| Value::String(text.to_string()))
}

/// The columns of a table by name.
fn columns(table: &str) -> Option<&'static [(&'static str, &'static str)]> {
    Some(match table {
        "participants" => PARTICIPANTS,
        "answers" => ANSWERS,
        "steps" => STEPS,
        "jobs" => JOBS,
        "models" => MODELS,
        "pairs" => PAIRS,
        "priors" => PRIORS,
        "quality" => QUALITY,
        "choices" => CHOICES,
        "checks" => CHECKS,
        "rewards" => REWARDS,
        "behaviours" => BEHAVIOURS,
        "comparisons" => COMPARISONS,
        "trajectories" => TRAJECTORIES,
        "audit" => AUDIT,
        _ => return None,
    })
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
    fn row(&mut self, row: &[Value]) -> Result<(), Stopped> {
        match &mut self.sink {
            Sink::Bundle(bundle) => bundle.row(row)?,
            Sink::Table(encoder) => encoder.row(row, &mut self.spool.lock()),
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
                out.row(&[
                    json!(r.version),
                    json!(r.round),
                    json!(r.kind),
                    json!(r.participants),
                    json!(r.answers),
                    json!(r.created_ms),
                    prior.as_deref().map(stored_json).unwrap_or(Value::Null),
                ])?;
                out.send(false).await?;
            }
        }
        "audit" => {
            if reader.role != Role::Owner {
                return Err(Stopped::Failed("the audit log is for owners".into()));
            }
            for e in store.audit_log(study.protocol.slug.as_str()).await.map_err(AppError::from)? {
                out.row(&[
                    json!(e.id),
                    json!(e.at_ms),
                    e.token_id.map(|t| json!(t)).unwrap_or(Value::Null),
                    json!(e.who),
                    json!(e.action.name()),
                    json!(e.detail),
                    e.address.map(Value::String).unwrap_or(Value::Null),
                ])?;
                out.send(false).await?;
            }
        }
        _ => {
            for seen in people {
                for row in participant_rows(store, study, reader, name, seen).await? {
                    out.row(&row)?;
                }
                out.send(false).await?;
            }
        }
    }
    Ok(())
}

/// One participant's rows of a table (one of the per-participant ones).
async fn participant_rows(
    store: &Store,
    study: &StudyRuntime,
    reader: &Researcher,
    name: &str,
    seen: &Seen,
) -> Result<Vec<Vec<Value>>, AppError> {
    let p = &seen.participant;
    let q = &seen.digest.quality;
    let number = json!(p.number);
    let external = reader
        .external_id(study, attune_service::pseudonym::IdKind::Participant, p.external_id.as_deref())
        .map(Value::String)
        .unwrap_or(Value::Null);
    Ok(match name {
        "participants" => vec![vec![
            number,
            // Consent gives the number: before it, a participant holds none.
            p.started_ms.map(|_| json!(p.condition_number)).unwrap_or(Value::Null),
            external,
            stored_json(&p.condition),
            p.ending.as_ref().and_then(|e| e.code.clone()).map(Value::String).unwrap_or(Value::Null),
            json!(p.joined_ms),
            p.finished_ms.map(|f| json!(f)).unwrap_or(Value::Null),
            p.device.clone().map(Value::String).unwrap_or(Value::Null),
            p.screen.clone().map(Value::String).unwrap_or(Value::Null),
            json!(q.flagged),
            if q.reasons.is_empty() { Value::Null } else { json!(q.reasons.join("; ")) },
            p.recruiter_study.clone().map(Value::String).unwrap_or(Value::Null),
            reader
                .external_id(study, attune_service::pseudonym::IdKind::Submission, p.recruiter_session.as_deref())
                .map(Value::String)
                .unwrap_or(Value::Null),
            json!(p.pilot),
            p.ending.as_ref().map(|e| json!(e.outcome.name())).unwrap_or(Value::Null),
            p.ending.as_ref().map(|e| json!(e.at_ms)).unwrap_or(Value::Null),
            p.earlier_completed.map(|n| json!(n)).unwrap_or(Value::Null),
        ]],
        "quality" => q.rounds.iter().map(|r| attune_service::quality::round_row(p.number, r)).collect(),
        "choices" => store
            .choices(p.id)
            .await?
            .into_iter()
            .map(|c| {
                vec![
                    number.clone(),
                    json!(c.round),
                    json!(c.query),
                    json!(c.states.0),
                    json!(c.states.1),
                    json!(c.strategy),
                    c.score.map(|v| json!(v)).unwrap_or(Value::Null),
                    json!(c.fallback),
                    json!(c.chosen_ms),
                ]
            })
            .collect(),
        "answers" => store
            .answers_with_events(p.id)
            .await?
            .into_iter()
            .map(|(a, events)| {
                let round = study.protocol.rounds.iter().find(|r| r.id == a.round);
                let slot = round.and_then(|r| r.slot(a.query_index as usize));
                let shared = |j: usize| round.and_then(|r| r.selection).is_none_or(|sel| j < sel.warmup);
                let reward = attune_service::reward_round::reward_round(&study.protocol, &a.round).is_some();
                let (pair, repeat) = match slot {
                    Some(QuerySlot::New(j)) => (if shared(j) { json!(j) } else { Value::Null }, json!(false)),
                    Some(QuerySlot::Repeat(j)) => (if shared(j) { json!(j) } else { Value::Null }, json!(true)),
                    // A reward query asks the round's pair of its own index.
                    None if reward => (json!(a.query_index), json!(false)),
                    None => (Value::Null, Value::Null),
                };
                vec![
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
                ]
            })
            .collect(),
        "steps" => {
            seen.digest.steps.iter().map(|(step, payload)| vec![number.clone(), json!(step), json!(payload)]).collect()
        }
        "checks" => {
            seen.digest.steps.iter().filter_map(|(step, payload)| check_row(study, p.number, step, payload)).collect()
        }
        "jobs" => seen
            .digest
            .jobs
            .iter()
            .map(|j| {
                vec![
                    number.clone(),
                    json!(j.round),
                    json!(j.n_answers),
                    json!(j.status.name()),
                    json!(j.attempts),
                    j.error.clone().map(Value::String).unwrap_or(Value::Null),
                ]
            })
            .collect(),
        "models" => store
            .models(p.id)
            .await?
            .into_iter()
            .map(|(round, n, model)| vec![number.clone(), json!(round), json!(n), stored_json(&model)])
            .collect(),
        "rewards" | "behaviours" => {
            let mut rows = Vec::new();
            for (round, json) in store.rewards(p.id).await? {
                let Some(k) = attune_service::reward_round::reward_round(&study.protocol, &round) else { continue };
                let learned: attune_learn::reward_round::RoundRewards = serde_json::from_str(&json)
                    .map_err(|e| AppError::Internal(format!("participant {}: stored rewards: {e}", p.number)))?;
                if name == "rewards" {
                    rows.extend(reward_rows(study, k, p.number, &learned));
                } else {
                    rows.extend(behaviour_rows(study, k, p.number, &learned));
                }
            }
            rows
        }
        "comparisons" => seen
            .digest
            .steps
            .iter()
            .filter_map(|(step, payload)| match (step, payload) {
                (
                    StepKey::Behaviour { round, context },
                    StepPayload::Behaviour {
                        shown_first,
                        preferred,
                        calibrated_rating,
                        comparison_rating,
                        client_ms,
                        events,
                    },
                ) => Some(vec![
                    number.clone(),
                    json!(round),
                    json!(context),
                    json!(shown_first.name()),
                    json!(preferred),
                    json!(calibrated_rating),
                    json!(comparison_rating),
                    client_ms.map(|ms| json!(ms)).unwrap_or(Value::Null),
                    json!(events),
                ]),
                _ => None,
            })
            .collect(),
        other => return Err(AppError::Internal(format!("no table `{other}` per participant"))),
    })
}

/// A completed step's row of [`CHECKS`], if it is a check.
fn check_row(study: &StudyRuntime, number: i64, step: &StepKey, payload: &StepPayload) -> Option<Vec<Value>> {
    let protocol = &study.protocol;
    let passed = json!(!payload.failed_check());
    match (step, payload) {
        (StepKey::AttentionCheck { round, check }, StepPayload::Check { answer, expected }) => {
            let after = protocol.rounds.iter().find(|r| r.id == *round).and_then(|r| r.attention_checks.get(*check));
            Some(vec![
                json!(number),
                json!("attention"),
                json!(round),
                json!(check),
                after.map(|c| json!(c.after)).unwrap_or(Value::Null),
                json!(expected),
                json!(answer),
                passed,
            ])
        }
        (StepKey::Comprehension { attempt }, StepPayload::Quiz { chosen, .. }) => {
            let right: Option<Vec<usize>> =
                protocol.comprehension.as_ref().map(|q| q.questions.iter().map(|q| q.correct).collect());
            Some(vec![
                json!(number),
                json!("comprehension"),
                Value::Null,
                json!(attempt),
                Value::Null,
                right.map(|r| json!(r)).unwrap_or(Value::Null),
                json!(chosen),
                passed,
            ])
        }
        _ => None,
    }
}

/// The rows of [`REWARDS`] of one participant's reward round `k`.
fn reward_rows(
    study: &StudyRuntime,
    k: usize,
    number: i64,
    learned: &attune_learn::reward_round::RoundRewards,
) -> Vec<Vec<Value>> {
    let r = &study.protocol.reward_rounds[k];
    let names = r.environment.features();
    [
        ("calibrated", &learned.calibrated, &learned.calibrated_features),
        ("comparison", &learned.comparison, &learned.comparison_features),
    ]
    .into_iter()
    .map(|(which, reward, reads)| {
        let weights: serde_json::Map<String, Value> =
            names.iter().zip(reward.weights).map(|(f, w)| (f.name().to_string(), json!(w))).collect();
        let reads: Vec<Value> = reads
            .iter()
            .map(|s| {
                json!({
                    "feature": names.get(s.feature).map(|f| f.name()),
                    "round": s.round,
                    "n_answers": s.n_answers,
                })
            })
            .collect();
        vec![
            json!(number),
            json!(r.id),
            json!(which),
            Value::Object(weights),
            json!(reward.bias),
            json!(reads),
            json!(reward.pairs.len()),
            json!(reward.seed),
        ]
    })
    .collect()
}

/// The rows of [`BEHAVIOURS`] of one participant's reward round `k`.
fn behaviour_rows(
    study: &StudyRuntime,
    k: usize,
    number: i64,
    learned: &attune_learn::reward_round::RoundRewards,
) -> Vec<Vec<Value>> {
    let r = &study.protocol.reward_rounds[k];
    let mut rows = Vec::new();
    for (c, b) in learned.behaviours.iter().enumerate() {
        for (which, t) in [("calibrated", &b.calibrated), ("comparison", &b.comparison)] {
            rows.push(vec![
                json!(number),
                json!(r.id),
                json!(c),
                json!(b.context[0]),
                json!(b.context[1]),
                json!(which),
                json!(t.chosen),
                t.returns.get(t.chosen).map(|v| json!(v)).unwrap_or(Value::Null),
                json!(t.returns),
            ]);
        }
    }
    rows
}

/// The rows of [`TRAJECTORIES`]: per reward round and context, every trajectory of its set.
fn trajectories(study: &StudyRuntime) -> Vec<Vec<Value>> {
    let mut rows = Vec::new();
    for (r, rt) in study.protocol.reward_rounds.iter().zip(&study.rewards) {
        for (c, set) in rt.inspections.iter().enumerate() {
            for (i, t) in set.trajectories.iter().enumerate() {
                let waypoints: Vec<Vec<f32>> = t.iter().map(|w| w.to_array().to_vec()).collect();
                let joints: Vec<Vec<f64>> = set
                    .frames(&study.references[rt.source], i, t.len())
                    .map(|f| f.iter().map(|s| s.joints.0.to_vec()).collect())
                    .unwrap_or_default();
                rows.push(vec![json!(r.id), json!(c), json!(i), json!(waypoints), json!(joints)]);
            }
        }
    }
    rows
}

/// The rows of [`PAIRS`]: per round and query, state 1 then state 2; then each reward round's.
fn pairs(study: &StudyRuntime) -> Vec<Vec<Value>> {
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
                let mut row = vec![json!(id), json!(index), json!(which), json!(environment.name())];
                row.extend(s.state.to_array().iter().map(|v| json!(v)));
                row.extend(s.joints.0.iter().map(|q| json!(q)));
                rows.push(row);
            }
        }
    }
    rows
}
