//! `attune experiment representation`: representation-learning curves (Appendix C.1.1, C.2):
//! `representation.csv`, `representation.svg` and `summary.md`.

use anyhow::Context;
use attune_learn::representation::{self, RepresentationConfig};
use attune_report::sweeps::representation as report;
use attune_sim::{Environment, Rationality};
use clap::Args;
use std::path::PathBuf;

/// Arguments of `attune experiment representation`.
#[derive(Debug, Args)]
pub struct RepresentationArgs {
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Environments, comma-separated (`block`, `cup`, `utensil`).
    #[arg(long, value_delimiter = ',', default_value = "block")]
    pub envs: Vec<Environment>,
    /// The simulated human's equivalence thresholds, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "0.01,0.001,0.0001", value_parser = parse_epsilon)]
    pub epsilons: Vec<f64>,
    /// Seeds 0..N.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u64).range(1..=100))]
    pub seeds: u64,
    /// The simulated human: `perfect` or a Bradley-Terry rationality beta (> 0).
    #[arg(long, default_value = "perfect", value_parser = super::experiment::parse_rationality)]
    pub rationality: Rationality,
    /// A sweep that runs in seconds: a smoke test whose numbers mean nothing.
    #[arg(long)]
    pub smoke: bool,
    /// Worker threads (default: every core).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=256))]
    pub threads: Option<u64>,
}

fn parse_epsilon(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(e) if (0.0..1.0).contains(&e) => Ok(e),
        _ => Err(format!("`{s}` is not an equivalence threshold in [0, 1)")),
    }
}

pub fn run(args: RepresentationArgs) -> anyhow::Result<()> {
    let threads = args.threads.map(|t| t as usize).unwrap_or_else(super::default_threads);
    let mut config = if args.smoke {
        RepresentationConfig::smoke(args.rationality, threads)
    } else {
        RepresentationConfig::paper(args.rationality, threads)
    };
    config.envs = args.envs.clone();
    config.epsilons = args.epsilons.clone();
    if !args.smoke {
        config.seeds = (0..args.seeds).collect();
    }
    std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
    let jobs = representation::jobs(&config);
    let bar = super::progress_bar(jobs.len() as u64, "representation curves (env x seed x epsilon)");
    let start = std::time::Instant::now();
    let points = representation::run(&config, &|| bar.inc(1))?;
    bar.finish_and_clear();
    let took = format!("{:.0} s on {threads} threads", start.elapsed().as_secs_f64());
    super::write_atomically(&args.out.join("representation.csv"), report::points_csv(&points)?.as_bytes())?;
    report::plot(&points, &config, &args.out.join("representation.svg"))?;
    let command = format!(
        "attune experiment representation --out {} --envs {} --epsilons {} --seeds {} --rationality {}{}",
        args.out.display(),
        args.envs.iter().map(|e| e.name()).collect::<Vec<_>>().join(","),
        args.epsilons.iter().map(|e| e.to_string()).collect::<Vec<_>>().join(","),
        config.seeds.len(),
        match args.rationality {
            Rationality::Perfect => "perfect".to_string(),
            Rationality::BradleyTerry { beta } => beta.to_string(),
        },
        if args.smoke { " --smoke" } else { "" }
    );
    super::write_atomically(
        &args.out.join("summary.md"),
        report::summary(&points, &config, &command, &took).as_bytes(),
    )?;
    eprintln!("wrote representation.csv, representation.svg and summary.md to {} ({took})", args.out.display());
    Ok(())
}
