//! The exported bundle: every table of a study as CSV (models also as JSON Lines), the protocol
//! as loaded, and a [`Manifest`] with the seed, software version and data dictionary; and the
//! same bundle read back, so that `attune analyze` re-analyses a study where no server runs.
//!
//! The server writes it and the CLI reads it through these two functions and one manifest type,
//! so a column or a field cannot be renamed on one side only.

use crate::tables::{Format, Table};
use attune_study::protocol::{Protocol, ProtocolError};
use attune_study::results::ParticipantSteps;
use attune_study::step_key::StepKey;
use attune_study::step_payload::StepPayload;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap};
use std::io::{Read, Seek, Write};

/// `manifest.json`: what the bundle holds and how to read it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// The study's slug.
    pub study: String,
    /// The study's title.
    #[serde(default)]
    pub title: String,
    /// The protocol's seed (every draw of the study follows from it).
    pub seed: u64,
    /// `attune VERSION`.
    #[serde(default)]
    pub software: String,
    /// When the bundle was written, Unix milliseconds.
    #[serde(default)]
    pub exported_ms: i64,
    /// Participants who joined (rows of `participants.csv`).
    pub participants: usize,
    /// Answers given (rows of `answers.csv`).
    pub answers: usize,
    /// Every file in the bundle, this manifest first.
    #[serde(default)]
    pub files: Vec<String>,
    /// Per CSV file, its columns and what they mean.
    #[serde(default)]
    pub dictionary: BTreeMap<String, Vec<ColumnMeaning>>,
}

/// One column of the data dictionary.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ColumnMeaning {
    /// The column's name.
    pub column: String,
    /// What it holds.
    pub meaning: String,
}

/// A bundle that could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum BundleError {
    /// Not a zip archive.
    #[error("not a zip bundle: {0}")]
    NotZip(zip::result::ZipError),
    /// A file the analysis needs is missing.
    #[error("no {0} in the bundle")]
    Missing(&'static str),
    /// Reading or writing the archive failed.
    #[error("{file}: {message}")]
    Io {
        /// The file within the bundle.
        file: String,
        /// What went wrong.
        message: String,
    },
    /// A file does not hold what it should.
    #[error("{file}: {message}")]
    Invalid {
        /// The file and line.
        file: String,
        /// What is wrong there.
        message: String,
    },
    /// `protocol.toml` is not a valid protocol.
    #[error(transparent)]
    Protocol(#[from] ProtocolError),
    /// A file inflates to more than [`MAX_ENTRY_BYTES`]: no study's export is that large, and
    /// reading it whole would take as much memory again.
    #[error("{file} inflates to more than {} MiB, more than any study's export; not read", MAX_ENTRY_BYTES >> 20)]
    TooLarge {
        /// The file within the bundle.
        file: &'static str,
    },
}

/// The most a file of a bundle may inflate to when read back. The simulated hri26 study's
/// `steps.csv` (docs/analysis/bundle.zip) holds 22,884 bytes for 12 participants, so 5,000 such
/// participants are about 9 MiB, a fourteenth of it; a zip bomb stops here instead of at the
/// machine's memory.
pub const MAX_ENTRY_BYTES: u64 = 128 << 20;

fn invalid(file: impl Into<String>, message: impl std::fmt::Display) -> BundleError {
    BundleError::Invalid { file: file.into(), message: message.to_string() }
}

/// The bundle of a study's tables, as zip bytes: `manifest.json`, `protocol.toml`, each table as
/// `NAME.csv`, and `models.jsonl`.
pub fn write(protocol: &Protocol, tables: &[Table], exported_ms: i64) -> Result<Vec<u8>, BundleError> {
    let slug = protocol.slug.as_str();
    let mut files: Vec<(String, String)> = vec![("protocol.toml".into(), protocol.source.clone())];
    for t in tables {
        files.push((format!("{}.csv", t.name), t.render(Format::Csv, slug)));
    }
    if let Some(models) = tables.iter().find(|t| t.name == "models") {
        files.push(("models.jsonl".into(), models.render(Format::JsonLines, slug)));
    }
    let rows = |name: &str| tables.iter().find(|t| t.name == name).map_or(0, |t| t.rows.len());
    let mut names: Vec<String> = vec!["manifest.json".into()];
    names.extend(files.iter().map(|(n, _)| n.clone()));
    let manifest = Manifest {
        study: slug.to_string(),
        title: protocol.title.clone(),
        seed: protocol.seed,
        software: format!("attune {}", env!("CARGO_PKG_VERSION")),
        exported_ms,
        participants: rows("participants"),
        answers: rows("answers"),
        files: names,
        dictionary: tables
            .iter()
            .map(|t| {
                let columns = t
                    .columns
                    .iter()
                    .map(|(c, d)| ColumnMeaning { column: (*c).into(), meaning: (*d).into() })
                    .collect();
                (format!("{}.csv", t.name), columns)
            })
            .collect(),
    };
    let manifest = serde_json::to_string_pretty(&manifest).map_err(|e| invalid("manifest.json", e))?;
    files.insert(0, ("manifest.json".into(), manifest));
    let mut buf = std::io::Cursor::new(Vec::new());
    let mut zip = zip::ZipWriter::new(&mut buf);
    let options = zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Deflated);
    for (name, content) in &files {
        let io = |e: &dyn std::fmt::Display| BundleError::Io { file: name.clone(), message: e.to_string() };
        zip.start_file(name.as_str(), options).map_err(|e| io(&e))?;
        zip.write_all(content.as_bytes()).map_err(|e| io(&e))?;
    }
    zip.finish().map_err(|e| BundleError::Io { file: "the archive".into(), message: e.to_string() })?;
    Ok(buf.into_inner())
}

/// What the analysis reads back from a bundle.
#[derive(Debug)]
pub struct Bundle {
    /// `manifest.json`.
    pub manifest: Manifest,
    /// `protocol.toml`, parsed.
    pub protocol: Protocol,
    /// `steps.csv`: every participant's completed steps, by participant number.
    pub steps: Vec<ParticipantSteps>,
    /// `participants.csv`'s flagged participants, by number; `None` for a bundle exported before
    /// attune flagged answers (no `flagged` column).
    pub flagged: Option<Vec<i64>>,
}

impl Bundle {
    /// Reads a bundle's manifest, protocol, steps and flags.
    pub fn read<R: Read + Seek>(archive: R) -> Result<Bundle, BundleError> {
        let mut zip = zip::ZipArchive::new(archive).map_err(BundleError::NotZip)?;
        let protocol = Protocol::parse("protocol.toml", &text(&mut zip, "protocol.toml")?)?;
        let manifest: Manifest =
            serde_json::from_str(&text(&mut zip, "manifest.json")?).map_err(|e| invalid("manifest.json", e))?;
        let steps = steps(&text(&mut zip, "steps.csv")?)?;
        let flagged = flagged(&text(&mut zip, "participants.csv")?)?;
        Ok(Bundle { manifest, protocol, steps, flagged })
    }
}

fn text<R: Read + Seek>(zip: &mut zip::ZipArchive<R>, name: &'static str) -> Result<String, BundleError> {
    text_within(zip, name, MAX_ENTRY_BYTES)
}

/// A file of the archive as text, refused once it inflates past `limit` (what its header says
/// is not trusted: the bytes are counted as they come).
fn text_within<R: Read + Seek>(
    zip: &mut zip::ZipArchive<R>,
    name: &'static str,
    limit: u64,
) -> Result<String, BundleError> {
    let file = zip.by_name(name).map_err(|_| BundleError::Missing(name))?;
    if file.size() > limit {
        return Err(BundleError::TooLarge { file: name });
    }
    let mut out = String::new();
    file.take(limit + 1)
        .read_to_string(&mut out)
        .map_err(|e| BundleError::Io { file: name.into(), message: e.to_string() })?;
    if out.len() as u64 > limit {
        return Err(BundleError::TooLarge { file: name });
    }
    Ok(out)
}

/// `steps.csv` (participant, step, payload) by participant, in the order they first appear.
fn steps(csv_text: &str) -> Result<Vec<ParticipantSteps>, BundleError> {
    let mut reader = csv::Reader::from_reader(csv_text.as_bytes());
    let header: Vec<String> =
        reader.headers().map_err(|e| invalid("steps.csv", e))?.iter().map(str::to_string).collect();
    if header != ["participant", "step", "payload"] {
        return Err(invalid("steps.csv", format!("columns {header:?}, expected participant, step, payload")));
    }
    let mut by_participant: Vec<(i64, HashMap<StepKey, StepPayload>)> = Vec::new();
    for (line, record) in reader.records().enumerate() {
        let at = format!("steps.csv line {}", line + 2);
        let record = record.map_err(|e| invalid(&at, e))?;
        let number: i64 = record[0].parse().map_err(|_| invalid(&at, format!("participant `{}`", &record[0])))?;
        let key: StepKey = record[1].parse().map_err(|e| invalid(&at, e))?;
        let payload: StepPayload =
            serde_json::from_str(&record[2]).map_err(|e| invalid(&at, format!("payload of `{}`: {e}", &record[1])))?;
        match by_participant.iter_mut().find(|(n, _)| *n == number) {
            Some((_, map)) => {
                map.insert(key, payload);
            }
            None => by_participant.push((number, HashMap::from([(key, payload)]))),
        }
    }
    Ok(by_participant)
}

/// The numbers of the participants `participants.csv` flags; `None` without a `flagged` column.
fn flagged(csv_text: &str) -> Result<Option<Vec<i64>>, BundleError> {
    let mut reader = csv::Reader::from_reader(csv_text.as_bytes());
    let header = reader.headers().map_err(|e| invalid("participants.csv", e))?.clone();
    let column = |name: &str| header.iter().position(|h| h == name);
    let number = column("participant").ok_or_else(|| invalid("participants.csv", "no `participant` column"))?;
    let Some(flag) = column("flagged") else { return Ok(None) };
    let mut out = Vec::new();
    for (line, record) in reader.records().enumerate() {
        let at = format!("participants.csv line {}", line + 2);
        let record = record.map_err(|e| invalid(&at, e))?;
        if &record[flag] == "true" {
            out.push(record[number].parse().map_err(|_| invalid(&at, format!("participant `{}`", &record[number])))?);
        }
    }
    Ok(Some(out))
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn demo() -> Protocol {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../studies/demo.toml");
        Protocol::load(&path).unwrap()
    }

    #[test]
    fn a_bundle_reads_back_as_written() {
        let protocol = demo();
        let tables = vec![
            Table {
                name: "participants",
                columns: &[("participant", "number"), ("flagged", "flag")],
                rows: vec![vec![json!(0), json!(false)], vec![json!(1), json!(true)]],
            },
            Table {
                name: "steps",
                columns: &[("participant", ""), ("step", ""), ("payload", "")],
                rows: vec![
                    vec![json!(0), json!("consent"), json!({})],
                    vec![json!(1), json!("preference:stove"), json!({ "text": "away, \"far\"" })],
                    vec![json!(0), json!("instructions:0"), json!({})],
                ],
            },
        ];
        let bytes = write(&protocol, &tables, 42).unwrap();
        let back = Bundle::read(std::io::Cursor::new(bytes)).unwrap();
        assert_eq!(back.manifest.participants, 2);
        assert_eq!(back.manifest.answers, 0);
        assert_eq!(back.manifest.seed, protocol.seed);
        assert_eq!(back.manifest.exported_ms, 42);
        assert_eq!(back.manifest.files[..2], ["manifest.json", "protocol.toml"]);
        assert_eq!(back.manifest.dictionary["steps.csv"].len(), 3);
        assert_eq!(back.protocol.slug.as_str(), protocol.slug.as_str());
        assert_eq!(back.flagged, Some(vec![1]));
        let numbers: Vec<i64> = back.steps.iter().map(|(n, _)| *n).collect();
        assert_eq!(numbers, [0, 1]);
        assert_eq!(back.steps[0].1.len(), 2);
        let text = StepPayload::Text { text: "away, \"far\"".into() };
        assert_eq!(back.steps[1].1[&StepKey::Preference { round: "stove".parse().unwrap() }], text);
    }

    #[test]
    fn a_file_that_is_no_bundle_or_lacks_the_steps_says_so() {
        let err = Bundle::read(std::io::Cursor::new(b"protocol".to_vec())).unwrap_err();
        assert!(err.to_string().starts_with("not a zip bundle"), "{err}");
        let mut buf = std::io::Cursor::new(Vec::new());
        let mut zip = zip::ZipWriter::new(&mut buf);
        zip.start_file("protocol.toml", zip::write::SimpleFileOptions::default()).unwrap();
        zip.write_all(demo().source.as_bytes()).unwrap();
        zip.finish().unwrap();
        let err = Bundle::read(std::io::Cursor::new(buf.into_inner())).unwrap_err();
        assert_eq!(err.to_string(), "no manifest.json in the bundle");
    }

    #[test]
    fn a_file_that_inflates_past_the_limit_is_refused_as_it_is_read() {
        let mut buf = std::io::Cursor::new(Vec::new());
        let mut zip = zip::ZipWriter::new(&mut buf);
        let deflated = zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Deflated);
        zip.start_file("steps.csv", deflated).unwrap();
        zip.write_all(&vec![b'a'; 4096]).unwrap();
        zip.finish().unwrap();
        let mut archive = zip::ZipArchive::new(std::io::Cursor::new(buf.into_inner())).unwrap();
        assert_eq!(text_within(&mut archive, "steps.csv", 4096).unwrap().len(), 4096, "up to the limit is read");
        let err = text_within(&mut archive, "steps.csv", 4095).unwrap_err();
        assert!(matches!(err, BundleError::TooLarge { file: "steps.csv" }), "{err}");
        assert!(err.to_string().contains("steps.csv inflates to more than"), "{err}");
    }

    #[test]
    fn a_bad_step_row_names_its_line() {
        let err = steps("participant,step,payload\n0,consent,{}\n1,nonsense,{}\n").unwrap_err();
        assert!(err.to_string().starts_with("steps.csv line 3:"), "{err}");
    }
}
