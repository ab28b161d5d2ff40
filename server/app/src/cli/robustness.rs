//! `attune experiment robustness`: the method where it is not right by construction, and the
//! comparisons the paper leaves out; results.csv, two plots and summary.md.

use anyhow::Context;
use attune_learn::robustness::{self, RobustnessConfig, Scenario};
use attune_report::sweeps::robustness as report;
use attune_sim::{Rationality, SimulatedHuman};
use clap::Args;
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `attune experiment robustness`.
#[derive(Debug, Args)]
pub struct RobustnessArgs {
    /// Output folder for results.csv, robustness.svg, comparisons.svg and summary.md.
    #[arg(long)]
    pub out: PathBuf,
    /// Seeds 0..N.
    #[arg(long, default_value_t = 6, value_parser = clap::value_parser!(u64).range(2..=100))]
    pub seeds: u64,
    /// Scenarios, comma-separated (default: all): paper, product, threshold, misnamed, missing,
    /// interacting, disagree-P (P percent of reward answers by the uncalibrated reward).
    #[arg(long, value_delimiter = ',')]
    pub scenarios: Option<Vec<Scenario>>,
    /// The simulated human: `perfect` or a Bradley-Terry rationality beta (> 0).
    #[arg(long, default_value = "perfect", value_parser = super::experiment::parse_rationality)]
    pub rationality: Rationality,
    /// Seconds instead of minutes (the Weighted Block, tiny sizes): a smoke test; its numbers
    /// mean nothing.
    #[arg(long)]
    pub smoke: bool,
    /// Worker threads (default: every core).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=256))]
    pub threads: Option<u64>,
}

pub fn run(args: RobustnessArgs) -> anyhow::Result<()> {
    let threads = args.threads.map(|t| t as usize).unwrap_or_else(super::default_threads);
    let human = SimulatedHuman { rationality: args.rationality, epsilon: SimulatedHuman::EPSILON };
    let mut config =
        if args.smoke { RobustnessConfig::smoke(human, threads) } else { RobustnessConfig::standard(human, threads) };
    config.seeds = (0..args.seeds).collect();
    if let Some(s) = args.scenarios.clone() {
        config.scenarios = s;
    }
    std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
    let start = Instant::now();
    let bar = super::progress_bar(robustness::progress_units(&config) as u64, "robustness (env x seed x scenario)");
    let rows = robustness::run(&config, &|| bar.inc(1))?;
    bar.finish_and_clear();
    let took = format!("{:.0} s on {threads} threads", start.elapsed().as_secs_f64());
    super::write_atomically(&args.out.join("results.csv"), report::results_csv(&rows)?.as_bytes())?;
    let cells = report::Cells::new(&rows);
    report::gaps_plot(&cells, &config, &args.out.join("robustness.svg"))?;
    report::comparisons_plot(&cells, &config, &args.out.join("comparisons.svg"))?;
    let invocation =
        report::Invocation { out: &args.out, seeds: args.seeds, smoke: args.smoke, rationality: args.rationality };
    let summary = report::summary(&cells, &config, &invocation, &took);
    super::write_atomically(&args.out.join("summary.md"), summary.as_bytes())?;
    println!("{summary}");
    eprintln!("wrote results.csv, robustness.svg, comparisons.svg and summary.md to {} ({took})", args.out.display());
    Ok(())
}
