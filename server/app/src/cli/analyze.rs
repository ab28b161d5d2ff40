//! `attune analyze BUNDLE.zip`: a study's analysis from its exported bundle alone (the protocol
//! and the steps table), the same JSON `GET .../analysis` answers: a study can be re-analysed
//! where no attune server runs, years later.

use anyhow::{Context, bail};
use attune_report::Bundle;
use attune_study::results::{Analysis, analyze};
use clap::Args;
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

pub fn run(a: AnalyzeArgs) -> anyhow::Result<()> {
    let file = std::fs::File::open(&a.bundle).with_context(|| format!("cannot open {}", a.bundle.display()))?;
    let Bundle { manifest, protocol, mut steps, flagged, spans } =
        Bundle::read(file).with_context(|| format!("{}", a.bundle.display()))?;
    let flagged = match flagged {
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
    steps.retain(|(n, _)| !left_out.contains(n));
    let analysis = analyze(&protocol, manifest.participants - left_out.len(), &steps, &spans);
    let analysis = Analysis { flagged, left_out, ..analysis };
    if let Some(path) = &a.figure {
        super::write_atomically(path, attune_report::figures::figure_6(&analysis)?.as_bytes())?;
    }
    let json = serde_json::to_string_pretty(&analysis).context("serialising the analysis")?;
    match &a.out {
        Some(path) => super::write_atomically(path, json.as_bytes())?,
        None => println!("{json}"),
    }
    Ok(())
}
