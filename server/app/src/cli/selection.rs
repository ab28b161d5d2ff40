//! `attune experiment --selection uniform,...`: calibrated-feature learning curves under each
//! query selection strategy (`curves.csv` with MSE, Spearman and the monotone-fit MSE; one
//! `curves-RATIONALITY.svg` and `spearman-RATIONALITY.svg` each), the reward accuracy of
//! features from 50 and 100 queries of every strategy (`rewards.csv`) and `summary.md`: the
//! issue's targets per strategy, the queries each needs to reach uniform's 100-query quality,
//! paired differences with 95% intervals, and the best strategy by those targets.

use anyhow::Context;
use attune_learn::selection::Strategy;
use attune_learn::selection::experiment::{self, SelectionSweep};
use attune_report::paired::Measure;
use attune_report::sweeps::selection as report;
use attune_sim::Rationality;
use std::path::Path;

/// What `attune experiment` was given for a selection sweep.
pub struct SelectionArgs<'a> {
    pub out: &'a Path,
    pub strategies: Vec<Strategy>,
    pub rationalities: Vec<Rationality>,
    pub seeds: u64,
    pub smoke: bool,
    pub threads: usize,
}

pub fn run(args: SelectionArgs) -> anyhow::Result<()> {
    if !args.strategies.contains(&Strategy::Uniform) {
        anyhow::bail!("--selection: include `uniform`, the baseline every strategy is measured against");
    }
    let mut sweep = if args.smoke {
        SelectionSweep::smoke(args.strategies.clone(), args.rationalities.clone(), args.threads)
    } else {
        SelectionSweep::full(args.strategies.clone(), args.rationalities.clone(), args.threads)
    };
    if !args.smoke {
        sweep.seeds = (0..args.seeds).collect();
    }
    std::fs::create_dir_all(args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
    let bar = super::progress_bar(sweep.progress_units() as u64, "selection curves (state sets, then curves)");
    let start = std::time::Instant::now();
    let results = experiment::run(&sweep, &|| bar.inc(1))?;
    bar.finish_and_clear();
    let took = format!("{:.0} s on {} threads", start.elapsed().as_secs_f64(), args.threads);
    super::write_atomically(&args.out.join("curves.csv"), report::curves_csv(&results)?.as_bytes())?;
    super::write_atomically(&args.out.join("rewards.csv"), report::rewards_csv(&results)?.as_bytes())?;
    for &r in &sweep.rationalities {
        let label = experiment::rationality_label(r);
        report::plot(&results, &sweep, &label, Measure::Mse, &args.out.join(format!("curves-{label}.svg")))?;
        report::plot(&results, &sweep, &label, Measure::Spearman, &args.out.join(format!("spearman-{label}.svg")))?;
    }
    let command = format!(
        "attune experiment --selection {} --rationality {} --seeds {} --out {}{}",
        args.strategies.iter().map(|s| s.name()).collect::<Vec<_>>().join(","),
        sweep.rationalities.iter().map(|&r| experiment::rationality_label(r)).collect::<Vec<_>>().join(","),
        sweep.seeds.len(),
        args.out.display(),
        if args.smoke { " --smoke" } else { "" }
    );
    super::write_atomically(
        &args.out.join("summary.md"),
        report::summary(&results, &sweep, &command, &took).as_bytes(),
    )?;
    eprintln!(
        "wrote curves.csv, rewards.csv, {} plot(s) and summary.md to {} ({took})",
        2 * sweep.rationalities.len(),
        args.out.display()
    );
    Ok(())
}
