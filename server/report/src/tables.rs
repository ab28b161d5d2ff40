//! Tables as documents: CSV (RFC 4180, formula cells defused) and JSON Lines.
//!
//! Every CSV file attune writes goes through [`csv_document`]: the exports, `attune states`,
//! `attune experiment`, the representation and selection sweeps.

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
