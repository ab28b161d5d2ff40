//! `attune analyze BUNDLE.zip`: a study's analysis from its exported bundle alone (the protocol
//! and the steps table), the same JSON `GET .../analysis` answers: a study can be re-analysed
//! where no attune server runs, years later.

use anyhow::{Context, bail};
use attune_http::participant::StepPayload;
use attune_study::protocol::Protocol;
use attune_study::step_key::StepKey;
use clap::Args;
use std::collections::HashMap;
use std::io::Read;
use std::path::PathBuf;

/// Arguments of `attune analyze`.
#[derive(Debug, Args)]
pub struct AnalyzeArgs {
    /// The bundle (`GET /api/researcher/studies/{slug}/export/bundle.zip`).
    pub bundle: PathBuf,
    /// Write the JSON here instead of standard output.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Also draw the paper's Figure 6 (composite score and rank by query count and feature,
    /// mean with one SD) as SVG here: what the console's `figure-6.svg` shows.
    #[arg(long)]
    pub figure: Option<PathBuf>,
    /// Leave out the participants whose answers are flagged (participants.csv's `flagged`), as
    /// `GET .../analysis?without_flagged=true` does.
    #[arg(long)]
    pub without_flagged: bool,
}

/// The numbers of the participants participants.csv flags; `None` for a bundle exported before
/// attune flagged answers (no `flagged` column).
fn flagged(text: &str) -> anyhow::Result<Option<Vec<i64>>> {
    let mut reader = csv::Reader::from_reader(text.as_bytes());
    let header = reader.headers().context("participants.csv: no header")?.clone();
    let column = |name: &str| header.iter().position(|h| h == name);
    let number = column("participant").context("participants.csv: no `participant` column")?;
    let Some(flag) = column("flagged") else { return Ok(None) };
    let mut out = Vec::new();
    for (line, record) in reader.records().enumerate() {
        let record = record.with_context(|| format!("participants.csv line {}", line + 2))?;
        if &record[flag] == "true" {
            out.push(
                record[number].parse().with_context(|| format!("participants.csv line {}: participant", line + 2))?,
            );
        }
    }
    Ok(Some(out))
}

fn read(zip: &mut zip::ZipArchive<std::fs::File>, name: &str, bundle: &std::path::Path) -> anyhow::Result<String> {
    let mut file = zip.by_name(name).with_context(|| format!("{}: no {name} in the bundle", bundle.display()))?;
    let mut text = String::new();
    file.read_to_string(&mut text).with_context(|| format!("{}: reading {name}", bundle.display()))?;
    Ok(text)
}

pub fn run(a: AnalyzeArgs) -> anyhow::Result<()> {
    let file = std::fs::File::open(&a.bundle).with_context(|| format!("cannot open {}", a.bundle.display()))?;
    let mut zip = zip::ZipArchive::new(file).with_context(|| format!("{}: not a zip bundle", a.bundle.display()))?;
    let protocol_text = read(&mut zip, "protocol.toml", &a.bundle)?;
    let protocol = Protocol::parse("protocol.toml", &protocol_text)?;
    let manifest: serde_json::Value = serde_json::from_str(&read(&mut zip, "manifest.json", &a.bundle)?)
        .with_context(|| format!("{}: manifest.json is not JSON", a.bundle.display()))?;
    let participants = manifest["participants"].as_u64().context("manifest.json: no participant count")? as usize;
    let steps_csv = read(&mut zip, "steps.csv", &a.bundle)?;
    let mut by_participant: Vec<(i64, HashMap<StepKey, StepPayload>)> = Vec::new();
    let mut reader = csv::Reader::from_reader(steps_csv.as_bytes());
    let header = reader.headers().context("steps.csv: no header")?.clone();
    if header.iter().collect::<Vec<_>>() != ["participant", "step", "payload"] {
        bail!("steps.csv: columns {:?}, expected participant, step, payload", header.iter().collect::<Vec<_>>());
    }
    for (line, record) in reader.records().enumerate() {
        let record = record.with_context(|| format!("steps.csv line {}", line + 2))?;
        let at = || format!("steps.csv line {}", line + 2);
        let number: i64 = record[0].parse().with_context(|| format!("{}: participant `{}`", at(), &record[0]))?;
        let key: StepKey = record[1].parse().with_context(at)?;
        let payload: StepPayload =
            serde_json::from_str(&record[2]).with_context(|| format!("{}: payload of `{}`", at(), &record[1]))?;
        match by_participant.iter_mut().find(|(n, _)| *n == number) {
            Some((_, map)) => {
                map.insert(key, payload);
            }
            None => by_participant.push((number, HashMap::from([(key, payload)]))),
        }
    }
    let flagged = match flagged(&read(&mut zip, "participants.csv", &a.bundle)?)? {
        Some(f) => f,
        None if a.without_flagged => {
            bail!(
                "{}: participants.csv has no `flagged` column (exported before attune flagged answers)",
                a.bundle.display()
            )
        }
        None => Vec::new(),
    };
    let left_out = if a.without_flagged { flagged.clone() } else { Vec::new() };
    by_participant.retain(|(n, _)| !left_out.contains(n));
    let analysis = attune_http::researcher::analyze(&protocol, participants - left_out.len(), &by_participant);
    let analysis = attune_http::researcher::Analysis { flagged, left_out, ..analysis };
    if let Some(path) = &a.figure {
        let svg = attune_http::plots::figure_6(&analysis).map_err(|e| anyhow::anyhow!("{}", e.public_message()))?;
        super::write_atomically(path, svg.as_bytes())?;
    }
    let json = serde_json::to_string_pretty(&analysis).context("serialising the analysis")?;
    match &a.out {
        Some(path) => super::write_atomically(path, json.as_bytes())?,
        None => println!("{json}"),
    }
    Ok(())
}
