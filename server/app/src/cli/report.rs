//! `attune scene-report`: the figures and tables of docs/environments.md.
//!
//! For each environment it samples a state set and writes the range of every base feature
//! (a Markdown table), histograms of the environment's three features, and the sampled
//! end-effector positions seen from above and from the side, with the scene's objects marked.

use anyhow::Context;
use attune_report::scene;
use attune_sim::{Environment, StateSet};
use clap::Args;
use std::path::PathBuf;

/// Arguments of `attune scene-report`.
#[derive(Debug, Args)]
pub struct ReportArgs {
    /// States per environment.
    #[arg(long, default_value_t = 10_000, value_parser = clap::value_parser!(u64).range(10..=1_000_000))]
    pub n: u64,
    /// Seed of every environment's set.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Folder for feature_ranges.md, histograms.svg and ee_positions.svg (created if missing).
    #[arg(long)]
    pub out: PathBuf,
}

pub fn run(args: ReportArgs) -> anyhow::Result<()> {
    std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
    let mut sets = Vec::new();
    for env in Environment::ALL {
        let bar = super::progress_bar(args.n, &format!("sampling {env}"));
        let set = StateSet::sample(env, args.n as usize, args.seed, super::default_threads(), |d| {
            bar.set_position(d as u64)
        })?;
        bar.finish_and_clear();
        sets.push(set);
    }
    let table = scene::ranges_table(&sets);
    super::write_atomically(&args.out.join("feature_ranges.md"), table.as_bytes())?;
    print!("{table}");
    scene::histograms(&sets, &args.out.join("histograms.svg"))?;
    scene::ee_positions(&sets, &args.out.join("ee_positions.svg"))?;
    eprintln!("wrote feature_ranges.md, histograms.svg and ee_positions.svg to {}", args.out.display());
    Ok(())
}
