//! `attune bench ...`: throughput figures for BENCHMARKS.md.

use crate::cli::states::parse_env;
use attune_sim::{Environment, StateSet};
use clap::{Args, Subcommand};
use std::time::Instant;

/// Benchmarks.
#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// States per second of the full pipeline (target draw, IK with restarts, collision checks,
    /// context draw, normalisation).
    States(BenchStatesArgs),
}

/// Arguments of `attune bench states`.
#[derive(Debug, Args)]
pub struct BenchStatesArgs {
    /// Environment (default: all three).
    #[arg(long, value_parser = parse_env)]
    pub env: Option<Environment>,
    /// States per run.
    #[arg(long, default_value_t = 10_000, value_parser = clap::value_parser!(u64).range(1..=10_000_000))]
    pub n: u64,
    /// Runs per environment; the median is reported.
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u64).range(1..=100))]
    pub repeat: u64,
    /// Worker threads (1 measures one core).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=256))]
    pub threads: u64,
    /// Seed of the first run; run k uses seed + k.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

pub fn run(cmd: BenchCommand) -> anyhow::Result<()> {
    match cmd {
        BenchCommand::States(a) => states(a),
    }
}

fn states(a: BenchStatesArgs) -> anyhow::Result<()> {
    let envs = a.env.map(|e| vec![e]).unwrap_or_else(|| Environment::ALL.to_vec());
    println!("| environment | states | threads | median (s) | min (s) | states/s (median) | targets per state | IK starts per state |");
    println!("|---|---|---|---|---|---|---|---|");
    for env in envs {
        let mut times = Vec::new();
        let (mut drawn, mut starts) = (0.0, 0.0);
        for k in 0..a.repeat {
            let t = Instant::now();
            let set = StateSet::sample(env, a.n as usize, a.seed + k, a.threads as usize, |_| {})?;
            times.push(t.elapsed().as_secs_f64());
            drawn = set.states.iter().map(|s| s.targets_drawn as f64).sum::<f64>() / set.len() as f64;
            starts = set.states.iter().map(|s| s.ik_starts as f64).sum::<f64>() / set.len() as f64;
        }
        times.sort_by(f64::total_cmp);
        let median = times[times.len() / 2];
        println!(
            "| {} | {} | {} | {:.3} | {:.3} | {:.0} | {:.2} | {:.2} |",
            env.title(),
            a.n,
            a.threads,
            median,
            times[0],
            a.n as f64 / median,
            drawn,
            starts
        );
    }
    Ok(())
}
