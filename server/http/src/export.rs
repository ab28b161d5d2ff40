//! A study's data as tables: every participant's rows, each table exportable as CSV or JSON
//! Lines, and all of them in one zip bundle with a manifest.
//!
//! Each table's columns carry their meaning, so the bundle's data dictionary is built from the
//! same list the rows are written by and cannot drift from it.

use crate::StudyRuntime;
use crate::error::AppError;
use attune_store::Store;
use attune_study::protocol::QuerySlot;
use serde_json::{Map, Value, json};

/// One exported table: its columns (name, meaning) and rows of cells in column order.
pub struct Table {
    /// The file stem (`answers` gives `answers.csv` and `answers.jsonl`).
    pub name: &'static str,
    /// Column names and what they mean.
    pub columns: &'static [(&'static str, &'static str)],
    /// Rows: `Null` is an empty cell; objects and arrays are JSON in CSV, nested in JSON Lines.
    pub rows: Vec<Vec<Value>>,
}

/// The formats a table can be exported in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// Comma-separated, a header line, RFC 4180 quoting.
    Csv,
    /// One JSON object per line.
    JsonLines,
}

impl Format {
    /// From a file extension.
    pub fn from_extension(ext: &str) -> Option<Format> {
        match ext {
            "csv" => Some(Format::Csv),
            "jsonl" => Some(Format::JsonLines),
            _ => None,
        }
    }

    /// The HTTP content type.
    pub fn content_type(self) -> &'static str {
        match self {
            Format::Csv => "text/csv; charset=utf-8",
            Format::JsonLines => "application/x-ndjson",
        }
    }
}

const PARTICIPANTS: &[(&str, &str)] = &[
    ("participant", "join order within the study, 0-based"),
    (
        "condition_number",
        "what the counterbalanced condition was assigned from: the smallest number not held by a participant who finished or was active when they joined",
    ),
    ("external_id", "the id given in the join link (e.g. a Prolific id), empty if none"),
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
    ("external_id", "the id given in the join link, empty if none"),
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

/// The names of the exportable tables.
pub const TABLES: &[&str] = &["participants", "answers", "steps", "jobs", "models", "pairs", "quality", "choices"];

/// A JSON text stored by the server, parsed back for export (stored text that is not JSON is
/// exported as the text itself rather than lost).
fn stored_json(text: &str) -> Value {
    serde_json::from_str(text).unwrap_or_else(|_| Value::String(text.to_string()))
}

/// Every table of a study, every participant's rows, in join order.
pub async fn tables(store: &Store, study: &StudyRuntime) -> Result<Vec<Table>, AppError> {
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
        let external = p.external_id.clone().map(Value::String).unwrap_or(Value::Null);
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
        for a in store.answers(p.id).await? {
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
                stored_json(&a.events),
            ]);
        }
        for (step, payload) in store.completed_steps(p.id).await? {
            steps.push(vec![number.clone(), json!(step), stored_json(&payload)]);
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
    Ok(vec![
        Table { name: "participants", columns: PARTICIPANTS, rows: participants },
        Table { name: "answers", columns: ANSWERS, rows: answers },
        Table { name: "steps", columns: STEPS, rows: steps },
        Table { name: "jobs", columns: JOBS, rows: jobs },
        Table { name: "models", columns: MODELS, rows: models },
        Table { name: "pairs", columns: PAIRS, rows: pairs(study) },
        Table { name: "quality", columns: QUALITY, rows: quality },
        Table { name: "choices", columns: CHOICES, rows: chosen },
    ])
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

/// A text cell, defused where a spreadsheet would run it as a formula (an external id such as
/// `=HYPERLINK(...)` typed into a join link); the csv writer quotes it as RFC 4180 says.
fn csv_text(s: &str) -> String {
    if s.starts_with(['=', '+', '-', '@', '\t', '\r']) { format!("'{s}") } else { s.to_string() }
}

fn csv_cell(v: &Value) -> String {
    match v {
        Value::Null => String::new(),
        Value::String(s) => csv_text(s),
        other => other.to_string(),
    }
}

/// Rows of cells as a CSV document, header first, quoted as RFC 4180 says, `\n` line ends: every
/// CSV file attune writes (exports, `attune states`, `attune experiment`) goes through here.
pub fn csv_document<S: AsRef<str>>(header: &[S], rows: impl Iterator<Item = Vec<String>>) -> String {
    // Flexible: records are checked against the columns by the tests, so the only failure left
    // would be writing to memory, which cannot fail.
    let mut w =
        csv::WriterBuilder::new().flexible(true).terminator(csv::Terminator::Any(b'\n')).from_writer(Vec::new());
    w.write_record(header.iter().map(AsRef::as_ref)).expect("writing CSV to memory");
    for r in rows {
        w.write_record(&r).expect("writing CSV to memory");
    }
    let bytes = w.into_inner().expect("writing CSV to memory");
    String::from_utf8(bytes).expect("CSV of UTF-8 cells is UTF-8")
}

impl Table {
    /// The table in a format, with the study's slug on every JSON line (CSV files are per study).
    pub fn render(&self, format: Format, slug: &str) -> String {
        let mut out = String::new();
        match format {
            Format::Csv => {
                let header: Vec<&str> = self.columns.iter().map(|(c, _)| *c).collect();
                out = csv_document(&header, self.rows.iter().map(|row| row.iter().map(csv_cell).collect()));
            }
            Format::JsonLines => {
                for row in &self.rows {
                    let mut line = Map::new();
                    line.insert("study".into(), json!(slug));
                    for ((c, _), v) in self.columns.iter().zip(row) {
                        line.insert((*c).into(), v.clone());
                    }
                    out.push_str(&Value::Object(line).to_string());
                    out.push('\n');
                }
            }
        }
        out
    }
}

/// The bundle: every table as CSV (models also as JSON Lines, where they read better), the
/// protocol as loaded, and a manifest with the seed, software version and data dictionary.
pub fn bundle(study: &StudyRuntime, tables: &[Table]) -> Result<Vec<u8>, AppError> {
    let slug = study.protocol.slug.as_str();
    let mut files: Vec<(String, String)> = vec![("protocol.toml".into(), study.protocol.source.clone())];
    for t in tables {
        files.push((format!("{}.csv", t.name), t.render(Format::Csv, slug)));
    }
    if let Some(models) = tables.iter().find(|t| t.name == "models") {
        files.push(("models.jsonl".into(), models.render(Format::JsonLines, slug)));
    }
    let dictionary: Map<String, Value> = tables
        .iter()
        .map(|t| {
            let cols = t.columns.iter().map(|(c, d)| json!({ "column": c, "meaning": d })).collect();
            (format!("{}.csv", t.name), Value::Array(cols))
        })
        .collect();
    let rows = |name: &str| tables.iter().find(|t| t.name == name).map(|t| t.rows.len()).unwrap_or(0);
    let mut names: Vec<String> = vec!["manifest.json".into()];
    names.extend(files.iter().map(|(n, _)| n.clone()));
    let manifest = json!({
        "study": slug, "title": study.protocol.title, "seed": study.protocol.seed,
        "software": format!("attune {}", env!("CARGO_PKG_VERSION")),
        "exported_ms": attune_store::now_ms(),
        "participants": rows("participants"), "answers": rows("answers"),
        "files": names,
        "dictionary": dictionary,
    });
    let manifest = serde_json::to_string_pretty(&manifest).map_err(|e| AppError::Internal(e.to_string()))?;
    files.insert(0, ("manifest.json".into(), manifest));
    let zip_error = |e: zip::result::ZipError| AppError::Internal(format!("writing the bundle: {e}"));
    let mut buf = std::io::Cursor::new(Vec::new());
    let mut zip = zip::ZipWriter::new(&mut buf);
    let options = zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Deflated);
    for (name, content) in &files {
        zip.start_file(name.as_str(), options).map_err(zip_error)?;
        std::io::Write::write_all(&mut zip, content.as_bytes())
            .map_err(|e| AppError::Internal(format!("writing the bundle: {e}")))?;
    }
    zip.finish().map_err(zip_error)?;
    Ok(buf.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_quotes_and_defuses_formulas_but_keeps_numbers_and_json_lines_as_given() {
        let t = Table {
            name: "answers",
            columns: &[("a", ""), ("b", ""), ("c", ""), ("d", "")],
            rows: vec![vec![json!("=HYPERLINK(\"x\")"), json!(-3), json!("a, \"b\""), json!({ "k": [1, 2] })]],
        };
        let csv = t.render(Format::Csv, "demo");
        assert_eq!(csv.lines().nth(1), Some(r#""'=HYPERLINK(""x"")",-3,"a, ""b""","{""k"":[1,2]}""#));
        let line: Value = serde_json::from_str(t.render(Format::JsonLines, "demo").trim()).unwrap();
        assert_eq!(line["a"], "=HYPERLINK(\"x\")", "JSON Lines keep the value as given");
        assert_eq!(line["d"]["k"][1], 2);
        assert_eq!(line["study"], "demo");
    }
}
