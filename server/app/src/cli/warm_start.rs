//! `attune experiment warm-start`: does the crowd help or hurt the individual? Simulated
//! populations ([`attune_learn::warm_start::experiment`]) give `curves.csv` (the warm start of
//! the best kind of prior against from scratch and the population feature alone), `kinds.csv`
//! (every kind of prior), `priors.csv` (the time each prior took), one plot per rationality,
//! group and measure, and `summary.md` with the targets. With `--bundle`, the same
//! comparison on a study's answers, leave one participant out (see [`super::warm_start_bundle`]).

use anyhow::Context;
use attune_learn::selection::experiment::rationality_label;
use attune_learn::warm_start::experiment::{self, Group, WarmStartSweep};
use attune_report::paired::Measure;
use attune_report::sweeps::warm_start as report;
use attune_sim::Rationality;
use clap::Args;
use std::path::PathBuf;

/// Arguments of `attune experiment warm-start`.
#[derive(Debug, Args)]
pub struct WarmStartArgs {
    /// Output folder for the CSVs, plots and summary.md.
    #[arg(long)]
    pub out: PathBuf,
    /// A study's bundle (`attune study export`): leave-one-participant-out on its answers
    /// instead of simulated populations.
    #[arg(long)]
    pub bundle: Option<PathBuf>,
    /// Simulated humans: `perfect` and Bradley-Terry betas, comma-separated.
    #[arg(long, default_value = "perfect,20", value_delimiter = ',', value_parser = super::experiment::parse_rationality)]
    pub rationality: Vec<Rationality>,
    /// Seeds 0..N.
    #[arg(long, default_value_t = 6, value_parser = clap::value_parser!(u64).range(2..=100))]
    pub seeds: u64,
    /// A sweep that runs in seconds; its numbers mean nothing.
    #[arg(long)]
    pub smoke: bool,
    /// Worker threads (default: every core).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=256))]
    pub threads: Option<u64>,
    /// With `--bundle`: the personal answer counts k to score (comma-separated).
    #[arg(long, value_delimiter = ',', default_value = "0,5,10,15,20,25")]
    pub k: Vec<usize>,
}

pub fn run(args: WarmStartArgs) -> anyhow::Result<()> {
    let threads = args.threads.map(|t| t as usize).unwrap_or_else(super::default_threads);
    if let Some(bundle) = &args.bundle {
        return super::warm_start_bundle::run(bundle, &args.out, &args.k, threads);
    }
    let mut sweep = if args.smoke {
        WarmStartSweep::smoke(args.rationality.clone(), threads)
    } else {
        WarmStartSweep::full(args.rationality.clone(), threads)
    };
    if !args.smoke {
        sweep.seeds = (0..args.seeds).collect();
    }
    std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
    let bar = super::progress_bar(sweep.progress_units() as u64, "warm start (state sets, then feature cells)");
    let start = std::time::Instant::now();
    let results = experiment::run(&sweep, &|| bar.inc(1))?;
    bar.finish_and_clear();
    let took = format!("{:.0} s on {threads} threads", start.elapsed().as_secs_f64());
    let best = report::best_kind(&results.points, &sweep);
    super::write_atomically(&args.out.join("curves.csv"), report::curves_csv(&results, best)?.as_bytes())?;
    super::write_atomically(&args.out.join("kinds.csv"), report::kinds_csv(&results)?.as_bytes())?;
    super::write_atomically(&args.out.join("priors.csv"), report::priors_csv(&results, &sweep)?.as_bytes())?;
    let mut plots = 0;
    for &r in &sweep.rationalities {
        let label = rationality_label(r);
        for group in [Group::Shared, Group::Variant] {
            for measure in [Measure::Mse, Measure::Spearman] {
                let path = args.out.join(format!("{}-{}-{label}.svg", measure.file(), group.name()));
                report::plot(&results, &sweep, best, &label, group, measure, &path)?;
                plots += 1;
            }
        }
    }
    let command = format!(
        "attune experiment warm-start --rationality {} --seeds {} --out {}{}",
        sweep.rationalities.iter().map(|&r| rationality_label(r)).collect::<Vec<_>>().join(","),
        sweep.seeds.len(),
        args.out.display(),
        if args.smoke { " --smoke" } else { "" }
    );
    let text = report::summary(&results, &sweep, best, &command, &took);
    super::write_atomically(&args.out.join("summary.md"), text.as_bytes())?;
    eprintln!(
        "wrote curves.csv, kinds.csv, priors.csv, {plots} plots and summary.md to {} ({took})",
        args.out.display()
    );
    Ok(())
}
