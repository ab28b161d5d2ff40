//! The exported bundle: every table of a study as CSV (models also as JSON Lines), the protocol
//! as loaded, and a [`Manifest`] with the seed, software version and data dictionary; and the
//! same bundle read back, so that `attune analyze` re-analyses a study where no server runs.
//!
//! The server writes it and the CLI reads it through these two functions and one manifest type,
//! so a column or a field cannot be renamed on one side only.

use crate::rows::{AnswerRow, Row, StepRow};
use crate::tables::{Format, RowEncoder, Table};
use attune_study::protocol::{Protocol, ProtocolError};
use attune_study::results::{ParticipantSteps, RoundSpan};
use attune_study::step_key::StepKey;
use attune_study::step_payload::StepPayload;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::collections::{BTreeMap, HashMap};
use std::io::{Read, Seek, Write};
use zip::ZipWriter;
use zip::write::{SimpleFileOptions, StreamWriter};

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
    /// A row whose cells are not its table's columns: refused before it is written.
    #[error(transparent)]
    Row(#[from] crate::rows::RowError),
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

/// A bundle written as it is made: each table's rows go into the archive one at a time and out
/// through `W` as they are compressed, so a study of any size is exported in the memory of one
/// participant's rows. `protocol.toml` and `manifest.json` come last (the manifest counts the
/// rows), then the archive's directory.
///
/// The archive is written for a stream (sizes after each file's data, zip64 where a file needs
/// it), which every zip reader reads.
pub struct BundleWriter<W: Write> {
    zip: ZipWriter<StreamWriter<W>>,
    slug: String,
    /// What the archive holds so far, and the dictionary of its CSV files.
    files: Vec<String>,
    dictionary: BTreeMap<String, Vec<ColumnMeaning>>,
    /// The file being written: its name, encoder and rows so far.
    current: Option<(String, RowEncoder, usize)>,
    /// Rows written per finished file.
    rows: HashMap<String, usize>,
    buffer: Vec<u8>,
}

impl<W: Write> BundleWriter<W> {
    /// A bundle of the study `slug`, written to `out`.
    pub fn new(out: W, slug: &str) -> BundleWriter<W> {
        BundleWriter {
            zip: ZipWriter::new_stream(out),
            slug: slug.to_string(),
            files: Vec::new(),
            dictionary: BTreeMap::new(),
            current: None,
            rows: HashMap::new(),
            buffer: Vec::new(),
        }
    }

    fn options() -> SimpleFileOptions {
        // zip64 where a file outgrows 4 GiB: a file's size is not known before its rows are.
        SimpleFileOptions::default()
            .compression_method(zip::CompressionMethod::Deflated)
            .compression_level(Some(1))
            .large_file(true)
    }

    fn io(file: &str, e: impl std::fmt::Display) -> BundleError {
        BundleError::Io { file: file.to_string(), message: e.to_string() }
    }

    fn end_file(&mut self) {
        if let Some((name, _, rows)) = self.current.take() {
            self.rows.insert(name, rows);
        }
    }

    /// Starts the file `NAME.csv` (or `.jsonl`) of a table with these columns; the rows that
    /// follow are its rows. A CSV file's columns go into the data dictionary.
    pub fn table(
        &mut self,
        name: &str,
        columns: &'static [(&'static str, &'static str)],
        format: Format,
    ) -> Result<(), BundleError> {
        self.end_file();
        let file = format!("{name}.{}", format.extension());
        self.zip.start_file(file.as_str(), Self::options()).map_err(|e| Self::io(&file, e))?;
        let mut encoder = RowEncoder::new(format, columns, &self.slug);
        encoder.header(&mut self.buffer);
        self.zip.write_all(&self.buffer).map_err(|e| Self::io(&file, e))?;
        self.buffer.clear();
        if format == Format::Csv {
            let meanings =
                columns.iter().map(|(c, d)| ColumnMeaning { column: (*c).into(), meaning: (*d).into() }).collect();
            self.dictionary.insert(file.clone(), meanings);
        }
        self.files.push(file.clone());
        self.current = Some((file, encoder, 0));
        Ok(())
    }

    /// One typed row of the table started last.
    pub fn typed<R: crate::rows::Row>(&mut self, row: &R) -> Result<(), BundleError> {
        self.row(&crate::rows::cells(row)?)
    }

    /// One row of the table started last.
    pub fn row(&mut self, row: &[Value]) -> Result<(), BundleError> {
        let Some((file, encoder, rows)) = self.current.as_mut() else {
            return Err(Self::io("the archive", "a row before any table"));
        };
        encoder.row(row, &mut self.buffer)?;
        *rows += 1;
        let written = self.zip.write_all(&self.buffer);
        self.buffer.clear();
        written.map_err(|e| Self::io(file, e))
    }

    /// Writes `protocol.toml`, then `manifest.json` (with the rows counted in `participants.csv`
    /// and `answers.csv`), then the archive's directory; gives back the output.
    pub fn finish(mut self, protocol: &Protocol, exported_ms: i64) -> Result<W, BundleError> {
        self.end_file();
        let count = |name: &str| self.rows.get(name).copied().unwrap_or(0);
        let mut files = vec!["manifest.json".to_string(), "protocol.toml".to_string()];
        files.extend(self.files.iter().cloned());
        let manifest = Manifest {
            study: self.slug.clone(),
            title: protocol.title.clone(),
            seed: protocol.seed,
            software: format!("attune {}", env!("CARGO_PKG_VERSION")),
            exported_ms,
            participants: count("participants.csv"),
            answers: count("answers.csv"),
            files,
            dictionary: std::mem::take(&mut self.dictionary),
        };
        let manifest = serde_json::to_string_pretty(&manifest).map_err(|e| invalid("manifest.json", e))?;
        for (name, content) in [("protocol.toml", protocol.source.as_str()), ("manifest.json", manifest.as_str())] {
            self.zip.start_file(name, Self::options()).map_err(|e| Self::io(name, e))?;
            self.zip.write_all(content.as_bytes()).map_err(|e| Self::io(name, e))?;
        }
        let out = self.zip.finish().map_err(|e| Self::io("the archive", e))?;
        Ok(out.into_inner())
    }
}

/// The bundle of a study's tables, as zip bytes: each table as `NAME.csv`, `models.jsonl`,
/// `protocol.toml` and `manifest.json` (what [`BundleWriter`] writes, for tables in memory).
pub fn write(protocol: &Protocol, tables: &[Table], exported_ms: i64) -> Result<Vec<u8>, BundleError> {
    let mut bundle = BundleWriter::new(Vec::new(), protocol.slug.as_str());
    let mut write = |t: &Table, format: Format| -> Result<(), BundleError> {
        bundle.table(t.name, t.columns, format)?;
        t.rows.iter().try_for_each(|row| bundle.row(row))
    };
    for t in tables {
        write(t, Format::Csv)?;
    }
    if let Some(models) = tables.iter().find(|t| t.name == "models") {
        write(models, Format::JsonLines)?;
    }
    bundle.finish(protocol, exported_ms)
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
    /// `answers.csv`, as the spans of each participant's rounds (the analysis's time per round).
    pub spans: Vec<RoundSpan>,
}

impl Bundle {
    /// Reads a bundle's manifest, protocol, steps, flags and answer spans.
    pub fn read<R: Read + Seek>(archive: R) -> Result<Bundle, BundleError> {
        let mut zip = zip::ZipArchive::new(archive).map_err(BundleError::NotZip)?;
        let protocol = Protocol::parse("protocol.toml", &text(&mut zip, "protocol.toml")?)?;
        let manifest: Manifest =
            serde_json::from_str(&text(&mut zip, "manifest.json")?).map_err(|e| invalid("manifest.json", e))?;
        let steps = steps(&text(&mut zip, "steps.csv")?)?;
        let flagged = flagged(&text(&mut zip, "participants.csv")?)?;
        // A bundle cut down to its steps (as a lab may share one) has no times: no spans then.
        let spans = match text(&mut zip, "answers.csv") {
            Ok(csv) => spans(&csv)?,
            Err(BundleError::Missing(_)) => Vec::new(),
            Err(e) => return Err(e),
        };
        Ok(Bundle { manifest, protocol, steps, flagged, spans })
    }
}

/// One row of a bundle's `answers.csv`, as warm start's leave-one-participant-out reads it.
#[derive(Clone, Debug, PartialEq)]
pub struct BundleAnswer {
    /// The participant's number.
    pub participant: i64,
    /// The round's id.
    pub round: String,
    /// Position in the round's sequence.
    pub query_index: usize,
    /// Which of the round's shared pairs it asked (`None` for an active round's chosen pair).
    pub pair_index: Option<usize>,
    /// A repeat (a quality check, never trained on).
    pub repeat: bool,
    /// The answer.
    pub answer: attune_sim::Answer,
}

impl Bundle {
    /// A bundle's answers (`answers.csv`) and the participants `participants.csv` flags.
    pub fn answers<R: Read + Seek>(archive: R) -> Result<(Vec<BundleAnswer>, Vec<i64>), BundleError> {
        let mut zip = zip::ZipArchive::new(archive).map_err(BundleError::NotZip)?;
        let flagged = flagged(&text(&mut zip, "participants.csv")?)?.unwrap_or_default();
        let rows: Vec<AnswerRow> =
            crate::rows::read_csv(&text(&mut zip, "answers.csv")?).map_err(|e| invalid(e.at, e.problem))?;
        let out = rows
            .into_iter()
            .map(|r| BundleAnswer {
                participant: r.participant,
                round: r.round,
                query_index: r.query_index.max(0) as usize,
                pair_index: r.pair_index.map(|i| i.max(0) as usize),
                repeat: r.repeat == Some(true),
                answer: r.answer,
            })
            .collect();
        Ok((out, flagged))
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
    let columns: Vec<&str> = StepRow::COLUMNS.iter().map(|(c, _)| *c).collect();
    if header != columns {
        return Err(invalid("steps.csv", format!("columns {header:?}, expected {}", columns.join(", "))));
    }
    let rows: Vec<StepRow> = crate::rows::read_csv(csv_text).map_err(|e| invalid(e.at, e.problem))?;
    let mut by_participant: Vec<(i64, HashMap<StepKey, StepPayload>)> = Vec::new();
    for StepRow { participant, step, payload } in rows {
        match by_participant.iter_mut().find(|(n, _)| *n == participant) {
            Some((_, map)) => {
                map.insert(step, payload);
            }
            None => by_participant.push((participant, HashMap::from([(step, payload)]))),
        }
    }
    Ok(by_participant)
}

/// The numbers of the participants `participants.csv` flags; `None` without a `flagged` column.
/// `answers.csv`'s times, as each participant's round spans.
fn spans(csv_text: &str) -> Result<Vec<RoundSpan>, BundleError> {
    let mut reader = csv::Reader::from_reader(csv_text.as_bytes());
    let header = reader.headers().map_err(|e| invalid("answers.csv", e))?.clone();
    let column = |name: &str| {
        header.iter().position(|h| h == name).ok_or_else(|| invalid("answers.csv", format!("no `{name}` column")))
    };
    let (number, round, server, answered) =
        (column("participant")?, column("round")?, column("server_ms")?, column("answered_ms")?);
    let mut rows: Vec<(i64, String, i64, i64)> = Vec::new();
    for (line, record) in reader.records().enumerate() {
        let at = format!("answers.csv line {}", line + 2);
        let record = record.map_err(|e| invalid(&at, e))?;
        let int = |i: usize| {
            record[i].parse::<i64>().map_err(|_| invalid(&at, format!("`{}` is not a whole number", &record[i])))
        };
        rows.push((int(number)?, record[round].to_string(), int(server)?, int(answered)?));
    }
    let mut numbers: Vec<i64> = rows.iter().map(|r| r.0).collect();
    numbers.sort_unstable();
    numbers.dedup();
    Ok(numbers
        .into_iter()
        .flat_map(|n| RoundSpan::of_answers(n, rows.iter().filter(|r| r.0 == n).map(|r| (r.1.as_str(), r.2, r.3))))
        .collect())
}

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

    /// Counts what reaches it, as a client's connection would.
    #[derive(Default)]
    struct Counted {
        bytes: usize,
    }

    impl Write for Counted {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            self.bytes += buf.len();
            Ok(buf.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn a_bundle_leaves_as_its_rows_are_written_and_reads_back() {
        // rows that do not deflate to nothing (letters from a xorshift, seed 7): what reaches
        // the output before the end is what the writer did not keep
        let mut state: u64 = 7;
        let mut letter = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            char::from(b'a' + (state % 26) as u8)
        };
        let columns: &'static [(&str, &str)] = &[("participant", ""), ("events", "")];
        let mut bundle = BundleWriter::new(Counted::default(), "demo");
        bundle.table("answers", columns, Format::Csv).unwrap();
        let mut written = 0;
        for i in 0..20_000 {
            let noise: String = (0..64).map(|_| letter()).collect();
            written += noise.len();
            bundle.row(&[json!(i), json!(noise)]).unwrap();
        }
        let before_end = bundle.zip.get_ref().map_or(0, |w| w.get_ref().bytes);
        assert!(before_end > written / 2, "{before_end} of {written} bytes of rows had left before the end");
        let out = bundle.finish(&demo(), 1).unwrap();
        assert!(out.bytes > before_end);
        // and the same rows read back from a bundle in memory
        let mut bundle = BundleWriter::new(Vec::new(), "demo");
        bundle.table("participants", &[("participant", ""), ("flagged", "")], Format::Csv).unwrap();
        for i in 0..3 {
            bundle.row(&[json!(i), json!(i == 1)]).unwrap();
        }
        bundle.table("steps", &[("participant", ""), ("step", ""), ("payload", "")], Format::Csv).unwrap();
        bundle.row(&[json!(0), json!("consent"), json!({})]).unwrap();
        bundle.table("models", &[("participant", "")], Format::JsonLines).unwrap();
        bundle.row(&[json!(0)]).unwrap();
        let bytes = bundle.finish(&demo(), 5).unwrap();
        let back = Bundle::read(std::io::Cursor::new(bytes.clone())).unwrap();
        assert_eq!((back.manifest.participants, back.manifest.exported_ms), (3, 5));
        assert_eq!(back.flagged, Some(vec![1]));
        assert_eq!(
            back.manifest.files,
            ["manifest.json", "protocol.toml", "participants.csv", "steps.csv", "models.jsonl"]
        );
        assert!(!back.manifest.dictionary.contains_key("models.jsonl"), "the dictionary is of the CSV files");
        let mut archive = zip::ZipArchive::new(std::io::Cursor::new(bytes)).unwrap();
        let mut models = String::new();
        archive.by_name("models.jsonl").unwrap().read_to_string(&mut models).unwrap();
        assert_eq!(models, "{\"participant\":0,\"study\":\"demo\"}\n");
    }

    #[test]
    fn a_bad_step_row_names_its_line() {
        let err = steps("participant,step,payload\n0,consent,{}\n1,nonsense,{}\n").unwrap_err();
        assert!(err.to_string().starts_with("steps.csv line 3:"), "{err}");
    }
}
