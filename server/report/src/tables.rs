//! Tables as documents: CSV (RFC 4180, formula cells defused) and JSON Lines.
//!
//! Every CSV file attune writes goes through [`csv_document`]: the exports, `attune states`,
//! `attune experiment`, the representation and selection sweeps.

use crate::rows::{Row, RowError, cells};
use serde_json::{Map, Value};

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

    /// The file extension.
    pub fn extension(self) -> &'static str {
        match self {
            Format::Csv => "csv",
            Format::JsonLines => "jsonl",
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

/// A text cell, defused where a spreadsheet would run it as a formula (an external id such as
/// `=HYPERLINK(...)` typed into a join link); the csv writer quotes it as RFC 4180 says.
///
/// Spreadsheets skip leading spaces before they look for a formula, and some take the
/// full-width signs (`＝＋－＠`, what an East Asian keyboard types) for the ASCII ones, so a cell
/// that starts with any whitespace, or whose first other character is a sign of either width,
/// is prefixed with `'` too.
fn csv_text(s: &str) -> String {
    const SIGNS: [char; 8] = ['=', '+', '-', '@', '\u{FF1D}', '\u{FF0B}', '\u{FF0D}', '\u{FF20}'];
    let leading_space = s.starts_with(char::is_whitespace);
    if leading_space || s.trim_start().starts_with(SIGNS) { format!("'{s}") } else { s.to_string() }
}

fn csv_cell(v: &Value) -> String {
    match v {
        Value::Null => String::new(),
        Value::String(s) => csv_text(s),
        other => other.to_string(),
    }
}

/// Rows of cells as a CSV document, header first, quoted as RFC 4180 says, `\n` line ends: every
/// CSV file attune writes (exports, `attune states`, `attune experiment`) goes through here. A row
/// whose width is not the header's is refused, naming it, rather than written misaligned.
pub fn csv_document<S: AsRef<str>>(header: &[S], rows: impl Iterator<Item = Vec<String>>) -> Result<String, RowError> {
    let mut w = csv::WriterBuilder::new().terminator(csv::Terminator::Any(b'\n')).from_writer(Vec::new());
    let what = || header.iter().map(AsRef::as_ref).collect::<Vec<&str>>().join(",");
    let failed = |problem: String| RowError { table: format!("the CSV document of columns {}", what()), problem };
    w.write_record(header.iter().map(AsRef::as_ref)).map_err(|e| failed(e.to_string()))?;
    for (i, r) in rows.enumerate() {
        if r.len() != header.len() {
            return Err(failed(format!("row {} has {} cells for {} columns", i + 1, r.len(), header.len())));
        }
        w.write_record(&r).map_err(|e| failed(e.to_string()))?;
    }
    let bytes = w.into_inner().map_err(|e| failed(e.to_string()))?;
    String::from_utf8(bytes).map_err(|e| failed(e.to_string()))
}

/// A table's document written a row at a time: the header, then each row's bytes, appended to
/// whatever buffer the caller sends on (an export streams its rows rather than holding them).
pub struct RowEncoder {
    format: Format,
    columns: &'static [(&'static str, &'static str)],
    slug: String,
    csv: csv::WriterBuilder,
}

impl RowEncoder {
    /// An encoder for a table of these columns in `format`, with the study's slug on every JSON
    /// line (CSV files are per study).
    pub fn new(format: Format, columns: &'static [(&'static str, &'static str)], slug: &str) -> RowEncoder {
        // A row's writer lives for that row (the csv writer gives its output up only when
        // dropped), with a small buffer of its own; so it cannot tell a row's width from the
        // header's, and `row` checks it.
        let mut csv = csv::WriterBuilder::new();
        csv.terminator(csv::Terminator::Any(b'\n')).buffer_capacity(1024);
        RowEncoder { format, columns, slug: slug.to_string(), csv }
    }

    /// The document's start (the CSV header line; nothing for JSON Lines), appended to `out`.
    pub fn header(&mut self, out: &mut Vec<u8>) {
        if self.format == Format::Csv {
            let header = self.columns.iter().map(|(c, _)| *c);
            self.csv_record(header, out);
        }
    }

    /// One typed row, appended to `out` (see [`RowEncoder::row`]).
    pub fn typed<R: Row>(&mut self, row: &R, out: &mut Vec<u8>) -> Result<(), RowError> {
        self.row(&cells(row)?, out)
    }

    /// One row, appended to `out`: `Null` is an empty cell; objects and arrays are JSON in CSV,
    /// nested in JSON Lines. A row of another width than the columns is refused.
    pub fn row(&mut self, row: &[Value], out: &mut Vec<u8>) -> Result<(), RowError> {
        if row.len() != self.columns.len() {
            let table = self.columns.iter().map(|(c, _)| *c).collect::<Vec<_>>().join(",");
            let problem = format!("{} cells for {} columns", row.len(), self.columns.len());
            return Err(RowError { table: format!("columns {table}"), problem });
        }
        match self.format {
            Format::Csv => {
                self.csv_record(row.iter().map(csv_cell), out);
            }
            Format::JsonLines => {
                let mut line = Map::new();
                line.insert("study".into(), Value::String(self.slug.clone()));
                for ((c, _), v) in self.columns.iter().zip(row) {
                    line.insert((*c).into(), v.clone());
                }
                out.extend_from_slice(Value::Object(line).to_string().as_bytes());
                out.push(b'\n');
            }
        }
        Ok(())
    }

    fn csv_record<I: IntoIterator<Item = T>, T: AsRef<[u8]>>(&self, record: I, out: &mut Vec<u8>) {
        let mut w = self.csv.from_writer(out);
        // Into memory, which cannot fail.
        w.write_record(record).expect("writing CSV to memory");
        w.flush().expect("writing CSV to memory");
    }
}

impl Table {
    /// The table in a format, with the study's slug on every JSON line (CSV files are per study).
    pub fn render(&self, format: Format, slug: &str) -> Result<String, RowError> {
        let mut out = Vec::new();
        let mut encoder = RowEncoder::new(format, self.columns, slug);
        encoder.header(&mut out);
        for row in &self.rows {
            encoder.row(row, &mut out)?;
        }
        Ok(String::from_utf8(out).expect("a document of UTF-8 cells is UTF-8"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn csv_quotes_and_defuses_formulas_but_keeps_numbers_and_json_lines_as_given() {
        let t = Table {
            name: "answers",
            columns: &[("a", ""), ("b", ""), ("c", ""), ("d", "")],
            rows: vec![vec![json!("=HYPERLINK(\"x\")"), json!(-3), json!("a, \"b\""), json!({ "k": [1, 2] })]],
        };
        let csv = t.render(Format::Csv, "demo").unwrap();
        assert_eq!(csv.lines().nth(1), Some(r#""'=HYPERLINK(""x"")",-3,"a, ""b""","{""k"":[1,2]}""#));
        // Leading whitespace and full-width signs are defused too; a sign inside a cell is text.
        for (cell, shown) in [
            (" =1+1", "' =1+1"),
            ("\t@SUM(A1)", "'\t@SUM(A1)"),
            ("\u{00A0}+1", "'\u{00A0}+1"),
            ("\u{FF1D}HYPERLINK(1)", "'\u{FF1D}HYPERLINK(1)"),
            ("\u{FF0B}1", "'\u{FF0B}1"),
            ("\u{FF0D}1", "'\u{FF0D}1"),
            ("\u{FF20}A1", "'\u{FF20}A1"),
            ("\r\n=1", "'\r\n=1"),
            ("PID=1", "PID=1"),
            ("a -b", "a -b"),
            ("", ""),
        ] {
            assert_eq!(csv_text(cell), shown, "{cell:?}");
        }
        let line: Value = serde_json::from_str(t.render(Format::JsonLines, "demo").unwrap().trim()).unwrap();
        assert_eq!(line["a"], "=HYPERLINK(\"x\")", "JSON Lines keep the value as given");
        assert_eq!(line["d"]["k"][1], 2);
        assert_eq!(line["study"], "demo");
    }
}
