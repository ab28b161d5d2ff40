//! `attune experiment`: the paper's simulated experiments, with results, plots and a summary.

use anyhow::Context;
use attune_http::export::csv_document;
use attune_learn::experiment::{self, ExperimentConfig, ExperimentResults, FeatureSet, Method, Metric, Variant};
use attune_sim::{Environment, Rationality, SimulatedHuman};
use clap::Args;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `attune experiment`.
#[derive(Debug, Args)]
pub struct ExperimentArgs {
    /// Output folder for results.csv, curves.csv, the SVG plots and summary.md.
    #[arg(long)]
    pub out: PathBuf,
    /// Seeds 0..N.
    #[arg(long, default_value_t = 6, value_parser = clap::value_parser!(u64).range(1..=100))]
    pub seeds: u64,
    /// The simulated human: `perfect` or a Bradley-Terry rationality beta (> 0).
    #[arg(long, default_value = "perfect", value_parser = parse_rationality)]
    pub rationality: Rationality,
    /// Worker threads (default: every core).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=256))]
    pub threads: Option<u64>,
    /// States per environment.
    #[arg(long, default_value_t = 10_000, value_parser = clap::value_parser!(u64).range(100..=100_000))]
    pub n_states: u64,
}

pub fn parse_rationality(s: &str) -> Result<Rationality, String> {
    if s == "perfect" {
        return Ok(Rationality::Perfect);
    }
    match s.parse::<f64>() {
        Ok(beta) if beta > 0.0 && beta.is_finite() => Ok(Rationality::BradleyTerry { beta }),
        _ => Err(format!("`{s}` is neither `perfect` nor a positive number")),
    }
}

pub fn run(args: ExperimentArgs) -> anyhow::Result<()> {
    std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
    let threads = args.threads.map(|t| t as usize).unwrap_or_else(super::default_threads);
    let human = SimulatedHuman { rationality: args.rationality, epsilon: SimulatedHuman::EPSILON };
    let mut config = ExperimentConfig::paper(human, threads);
    config.seeds = (0..args.seeds).collect();
    config.n_states = args.n_states as usize;
    let bar = super::progress_bar(experiment::progress_units(&config) as u64, "experiments (env x seed x feature set)");
    let start = Instant::now();
    let results = experiment::run(&config, &|| bar.inc(1))?;
    bar.finish_and_clear();
    let elapsed = start.elapsed().as_secs_f64();
    super::write_atomically(&args.out.join("results.csv"), results_csv(&results).as_bytes())?;
    super::write_atomically(&args.out.join("curves.csv"), curves_csv(&results).as_bytes())?;
    crate::cli::plots::write_all(&results, &config, &args.out)?;
    // The seed-0 calibrated features, as loadable models with their provenance.
    let models = args.out.join("models");
    std::fs::create_dir_all(&models).with_context(|| format!("cannot create {}", models.display()))?;
    for cf in &results.features {
        let name = format!("{}_{}.json", cf.env.name(), cf.env.features()[cf.feature].name());
        super::write_atomically(&models.join(name), cf.to_json().context("serialising a model")?.as_bytes())?;
    }
    let summary = summary(&results, &config, &args, elapsed);
    super::write_atomically(&args.out.join("summary.md"), summary.as_bytes())?;
    println!("{summary}");
    eprintln!("wrote results.csv, curves.csv, plots and summary.md to {} in {:.0} s", args.out.display(), elapsed);
    Ok(())
}

fn results_csv(r: &ExperimentResults) -> String {
    let header = ["env", "experiment", "feature_set", "method", "variant", "seed", "m_rew", "metric", "value"];
    csv_document(
        &header,
        r.rows.iter().map(|row| {
            vec![
                row.env.to_string(),
                row.experiment.to_string(),
                row.feature_set.name(row.env),
                row.method.to_string(),
                row.variant.to_string(),
                row.seed.to_string(),
                row.m_rew.to_string(),
                row.metric.to_string(),
                row.value.to_string(),
            ]
        }),
    )
}

fn curves_csv(r: &ExperimentResults) -> String {
    csv_document(
        &["env", "feature", "seed", "m", "mse"],
        r.curves.iter().map(|c| {
            vec![c.env.to_string(), c.feature.to_string(), c.seed.to_string(), c.m.to_string(), c.mse.to_string()]
        }),
    )
}

/// Mean and standard error over seeds of one cell.
pub fn cell(
    r: &ExperimentResults,
    env: Environment,
    fs: FeatureSet,
    method: Method,
    variant: Variant,
    m: usize,
    metric: Metric,
) -> Option<(f64, f64)> {
    let v: Vec<f64> = r
        .rows
        .iter()
        .filter(|x| {
            x.env == env
                && x.feature_set == fs
                && x.method == method
                && x.variant == variant
                && x.m_rew == m
                && x.metric == metric
        })
        .map(|x| x.value)
        .collect();
    let (mean, sd) = attune_study::stats::mean_sd(&v)?;
    Some((mean, sd / (v.len() as f64).sqrt()))
}

fn summary(r: &ExperimentResults, config: &ExperimentConfig, args: &ExperimentArgs, elapsed: f64) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Simulated experiments: summary\n");
    let _ = writeln!(
        s,
        "`attune experiment --out {} --seeds {} --rationality {}`: {} environments x {} seeds, M_REW {:?}, {} test rewards, {} test pairs; {:.0} s on {} threads.\n",
        args.out.display(),
        args.seeds,
        match args.rationality {
            Rationality::Perfect => "perfect".to_string(),
            Rationality::BradleyTerry { beta } => beta.to_string(),
        },
        config.envs.len(),
        config.seeds.len(),
        config.m_rew,
        config.test_rewards,
        config.eval_pairs,
        elapsed,
        config.threads
    );
    let methods = &config.methods;
    let labels: Vec<String> = methods.iter().map(|m| m.label()).collect();
    let _ = writeln!(
        s,
        "Reward accuracy (mean over seeds; ours frozen, baselines fine-tuned), and the gap to the best baseline:\n"
    );
    let _ = writeln!(s, "| env | feature set | M_REW | Calibrated Features | best baseline | gap |");
    let _ = writeln!(s, "|---|---|---|---|---|---|");
    let mut wins = 0;
    let mut cells = 0;
    for &env in &config.envs {
        for fs in FeatureSet::EVERY {
            for m in [5usize, 10, 50] {
                let ours = cell(r, env, fs, methods[0], Variant::Frozen, m, Metric::RewardAccuracy);
                let best = methods[1..]
                    .iter()
                    .filter_map(|&b| {
                        cell(r, env, fs, b, b.reported_variant(), m, Metric::RewardAccuracy).map(|c| (b, c.0))
                    })
                    .max_by(|a, b| a.1.total_cmp(&b.1));
                if let (Some((o, _)), Some((name, b))) = (ours, best) {
                    if m != 50 {
                        cells += 1;
                        if o > b {
                            wins += 1;
                        }
                    }
                    let _ = writeln!(
                        s,
                        "| {} | {} | {} | {:.3} | {:.3} ({}) | {:+.3} |",
                        env.title(),
                        fs.name(env),
                        m,
                        o,
                        b,
                        name,
                        o - b
                    );
                }
            }
        }
    }
    let _ =
        writeln!(s, "\nCalibrated features beat the best baseline in {wins} of {cells} cells at M_REW = 5 and 10.\n");
    let _ = writeln!(
        s,
        "Induced-trajectory reward at M_REW = {} (normalised within each set, 1 = best trajectory):\n",
        config.trajectory_m_rew
    );
    let _ = writeln!(s, "| env | feature set | {} |", labels.join(" | "));
    let _ = writeln!(s, "|---|---|{}", "---|".repeat(methods.len()));
    for &env in &config.envs {
        for fs in FeatureSet::EVERY {
            let vals: Vec<String> = methods
                .iter()
                .map(|&m| {
                    cell(r, env, fs, m, m.reported_variant(), config.trajectory_m_rew, Metric::TrajectoryReward)
                        .map(|c| format!("{:.3}", c.0))
                        .unwrap_or_else(|| "-".into())
                })
                .collect();
            let _ = writeln!(s, "| {} | {} | {} |", env.title(), fs.name(env), vals.join(" | "));
        }
    }
    s
}
