//! `attune experiment`: the paper's simulated experiments, with results, plots and a summary.

use anyhow::Context;
use attune_learn::experiment::{self, ExperimentConfig, ExperimentResults, FeatureSet, Method, Metric, Variant};
use attune_report::csv_document;
use attune_sim::{Environment, Rationality, SimulatedHuman};
use clap::Args;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `attune experiment`.
#[derive(Debug, Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct ExperimentArgs {
    /// `merge`: put shards together.
    #[command(subcommand)]
    pub command: Option<ExperimentCommand>,
    /// Output folder for results.csv, curves.csv, the SVG plots and summary.md (with `--shard`:
    /// for the shard's `shard.json`).
    #[arg(long, required = true)]
    pub out: Option<PathBuf>,
    /// Run one share of the jobs (environment x seed), `I/N` with I in 1..=N (a job array's task
    /// id): every N-th job from the I-th. Writes `shard.json`; `attune experiment merge` puts the
    /// shards together into the outputs one run would have written.
    #[arg(long, value_parser = parse_shard)]
    pub shard: Option<(usize, usize)>,
    /// A sweep that runs in seconds (the Weighted Block alone, tiny budgets and epochs, 600
    /// states): a smoke test of the pipeline; its numbers mean nothing.
    #[arg(long)]
    pub smoke: bool,
    /// Seeds 0..N.
    #[arg(long, default_value_t = 6, value_parser = clap::value_parser!(u64).range(1..=100))]
    pub seeds: u64,
    /// The simulated human: `perfect` or a Bradley-Terry rationality beta (> 0). A selection
    /// sweep takes several, comma-separated (`perfect,20`); the paper's sweep one.
    #[arg(long, default_value = "perfect", value_delimiter = ',', value_parser = parse_rationality)]
    pub rationality: Vec<Rationality>,
    /// Instead of the paper's sweep, calibrated-feature learning curves under these query
    /// selection strategies (comma-separated; `uniform` is the baseline and must be among them):
    /// `uniform`, `disagreement`, `information`, `deep_bald`, `epig`, `epig_diverse`,
    /// `epig_mixed`, `epig_context`. Writes curves.csv, rewards.csv, two plots per rationality
    /// (MSE and Spearman) and summary.md.
    #[arg(long, value_delimiter = ',')]
    pub selection: Option<Vec<attune_learn::selection::Strategy>>,
    /// Worker threads (default: every core).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=256))]
    pub threads: Option<u64>,
    /// States per environment.
    #[arg(long, default_value_t = 10_000, value_parser = clap::value_parser!(u64).range(100..=100_000))]
    pub n_states: u64,
}

/// `attune experiment` subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum ExperimentCommand {
    /// Put the shards of one sweep together: the same results.csv, curves.csv, plots and models
    /// as one run of the whole sweep.
    Merge(MergeArgs),
    /// Representation-learning curves (Appendix C.1.1, C.2): each calibrated feature's test MSE
    /// and each baseline's training-reward accuracy against its queries, per equivalence
    /// threshold epsilon.
    Representation(super::representation::RepresentationArgs),
    /// The method where it is not right by construction (rewards not linear in the calibrated
    /// features, a misnamed, missing or interacting context, a human whose reward answers
    /// disagree with their feature answers) and the comparisons the paper leaves out (base
    /// features, ground-truth features, a budget-matched reward-only learner, fine-tuning at the
    /// feature learning rate, M_REW up to 200), with 95% intervals over seeds.
    Robustness(super::robustness::RobustnessArgs),
    /// Warm start from the crowd: simulated populations (half sharing a general preference, the
    /// rest variants), the personal-ground-truth MSE and rank correlation of features
    /// warm-started from a population prior, from scratch and the population feature alone for
    /// k personal queries; or, with `--bundle`, leave one participant out on a study's answers.
    WarmStart(super::warm_start::WarmStartArgs),
    /// What a study's reward round can show, simulated: the ground-truth reward of the behaviour
    /// induced by a participant's reward over the calibrated features they taught, against one
    /// over base features, per inspection context and reward budget.
    RewardRound(super::reward_round::RewardRoundArgs),
}

/// Arguments of `attune experiment merge`.
#[derive(Debug, Args)]
pub struct MergeArgs {
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// The shards' folders (each with its shard.json), in any order.
    #[arg(required = true)]
    pub shards: Vec<PathBuf>,
}

fn parse_shard(s: &str) -> Result<(usize, usize), String> {
    let bad = || format!("`{s}` is not I/N with 1 <= I <= N (e.g. 2/8)");
    let (i, n) = s.split_once('/').ok_or_else(bad)?;
    let (i, n): (usize, usize) = (i.trim().parse().map_err(|_| bad())?, n.trim().parse().map_err(|_| bad())?);
    if i == 0 || i > n {
        return Err(bad());
    }
    Ok((i, n))
}

/// What a shard writes: the sweep it belongs to (to check that merged shards match), and its
/// jobs' results in job order.
#[derive(Debug, serde::Serialize, serde::Deserialize)]
struct Shard {
    /// I of `I/N`.
    index: usize,
    /// N of `I/N`.
    count: usize,
    /// The sweep's settings: seeds, rationality, states.
    seeds: u64,
    rationality: String,
    n_states: u64,
    smoke: bool,
    threads: usize,
    elapsed_s: f64,
    /// Each job's (environment, seed) and results.
    jobs: Vec<(Environment, u64, ExperimentResults)>,
}

fn rationality_name(r: Rationality) -> String {
    match r {
        Rationality::Perfect => "perfect".to_string(),
        Rationality::BradleyTerry { beta } => beta.to_string(),
    }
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

/// The sweep's configuration from its arguments.
fn config_of(smoke: bool, seeds: u64, rationality: Rationality, n_states: u64, threads: usize) -> ExperimentConfig {
    let human = SimulatedHuman { rationality, epsilon: SimulatedHuman::EPSILON };
    let mut config = if smoke {
        ExperimentConfig::smoke(human, threads)
    } else {
        let mut c = ExperimentConfig::paper(human, threads);
        c.n_states = n_states as usize;
        c
    };
    config.seeds = (0..seeds).collect();
    config
}

pub fn run(args: ExperimentArgs) -> anyhow::Result<()> {
    match args.command {
        Some(ExperimentCommand::Merge(m)) => return merge(m),
        Some(ExperimentCommand::Representation(r)) => return super::representation::run(r),
        Some(ExperimentCommand::Robustness(r)) => return super::robustness::run(r),
        Some(ExperimentCommand::WarmStart(w)) => return super::warm_start::run(w),
        Some(ExperimentCommand::RewardRound(r)) => return super::reward_round::run(r),
        None => {}
    }
    let out = args.out.clone().context("--out is required")?;
    let threads = args.threads.map(|t| t as usize).unwrap_or_else(super::default_threads);
    if let Some(strategies) = args.selection {
        if args.shard.is_some() {
            anyhow::bail!(
                "--shard: a selection sweep runs whole (all eight strategies, 6 seeds, in about 8 minutes on 2 cores)"
            );
        }
        return super::selection::run(super::selection::SelectionArgs {
            out: &out,
            strategies,
            rationalities: args.rationality,
            seeds: args.seeds,
            smoke: args.smoke,
            threads,
        });
    }
    let rationality = match args.rationality[..] {
        [one] => one,
        _ => anyhow::bail!("--rationality: the paper's sweep takes one (several only with --selection)"),
    };
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    let config = config_of(args.smoke, args.seeds, rationality, args.n_states, threads);
    let start = Instant::now();
    if let Some((index, count)) = args.shard {
        let jobs = experiment::shard(&config, index - 1, count);
        let bar =
            super::progress_bar(jobs.len() as u64 * 4, &format!("shard {index}/{count} (env x seed x feature set)"));
        let results = experiment::run_jobs(&config, &jobs, &|| bar.inc(1))?;
        bar.finish_and_clear();
        let shard = Shard {
            index,
            count,
            seeds: args.seeds,
            rationality: rationality_name(rationality),
            n_states: args.n_states,
            smoke: args.smoke,
            threads,
            elapsed_s: start.elapsed().as_secs_f64(),
            jobs: jobs.into_iter().zip(results).map(|((e, s), r)| (e, s, r)).collect(),
        };
        let text = serde_json::to_string(&shard).context("serialising the shard")?;
        super::write_atomically(&out.join("shard.json"), text.as_bytes())?;
        eprintln!(
            "wrote shard {index}/{count} ({} jobs) to {} in {:.0} s",
            shard.jobs.len(),
            out.join("shard.json").display(),
            shard.elapsed_s
        );
        return Ok(());
    }
    let bar = super::progress_bar(experiment::progress_units(&config) as u64, "experiments (env x seed x feature set)");
    let results = experiment::run(&config, &|| bar.inc(1))?;
    bar.finish_and_clear();
    let elapsed = start.elapsed().as_secs_f64();
    let summary_args = SummaryArgs { out: &out, seeds: args.seeds, rationality };
    write_outputs(&results, &config, &summary_args, &format!("{elapsed:.0} s on {threads} threads"))
}

/// Puts shards together: each shard of one sweep once, every job covered, in job order.
fn merge(m: MergeArgs) -> anyhow::Result<()> {
    let mut shards = Vec::new();
    for dir in &m.shards {
        let path = dir.join("shard.json");
        let text = std::fs::read_to_string(&path).with_context(|| format!("cannot read {}", path.display()))?;
        let shard: Shard = serde_json::from_str(&text)
            .with_context(|| format!("{}: not a shard.json of attune experiment", path.display()))?;
        shards.push(shard);
    }
    let first = shards.first().context("no shards given")?;
    let sweep = |s: &Shard| (s.count, s.seeds, s.rationality.clone(), s.n_states, s.smoke);
    if let Some(other) = shards.iter().find(|s| sweep(s) != sweep(first)) {
        anyhow::bail!(
            "shard {}/{} is of another sweep (seeds {}, rationality {}, {} states) than shard {}/{}",
            other.index,
            other.count,
            other.seeds,
            other.rationality,
            other.n_states,
            first.index,
            first.count
        );
    }
    let mut seen: Vec<usize> = shards.iter().map(|s| s.index).collect();
    seen.sort_unstable();
    let want: Vec<usize> = (1..=first.count).collect();
    if seen != want {
        anyhow::bail!("the shards given are {seen:?} of {}: each of 1..={} is needed once", first.count, first.count);
    }
    let rationality = parse_rationality(&first.rationality).map_err(|e| anyhow::anyhow!(e))?;
    let config = config_of(first.smoke, first.seeds, rationality, first.n_states, first.threads);
    let order = experiment::jobs(&config);
    let elapsed: f64 = shards.iter().map(|s| s.elapsed_s).sum();
    let count = first.count;
    let mut jobs: Vec<(Environment, u64, ExperimentResults)> = shards.into_iter().flat_map(|s| s.jobs).collect();
    let position = |j: &(Environment, u64, ExperimentResults)| order.iter().position(|o| *o == (j.0, j.1));
    if let Some(stray) = jobs.iter().find(|j| position(j).is_none()) {
        anyhow::bail!("a shard holds job ({}, seed {}), which the sweep does not have", stray.0, stray.1);
    }
    jobs.sort_by_key(|j| position(j));
    if jobs.len() != order.len() {
        anyhow::bail!("the shards hold {} jobs; the sweep has {}", jobs.len(), order.len());
    }
    let results = ExperimentResults::concat(jobs.into_iter().map(|(_, _, r)| r));
    std::fs::create_dir_all(&m.out).with_context(|| format!("cannot create {}", m.out.display()))?;
    let summary_args = SummaryArgs { out: &m.out, seeds: config.seeds.len() as u64, rationality };
    write_outputs(&results, &config, &summary_args, &format!("{elapsed:.0} s over {count} shards"))
}

/// What the summary says of the command that made it.
struct SummaryArgs<'a> {
    out: &'a std::path::Path,
    seeds: u64,
    rationality: Rationality,
}

/// results.csv, curves.csv, the plots, the seed-0 models and summary.md.
fn write_outputs(
    results: &ExperimentResults,
    config: &ExperimentConfig,
    args: &SummaryArgs,
    took: &str,
) -> anyhow::Result<()> {
    let out = args.out;
    super::write_atomically(&out.join("results.csv"), results_csv(results)?.as_bytes())?;
    super::write_atomically(&out.join("curves.csv"), curves_csv(results)?.as_bytes())?;
    crate::cli::plots::write_all(results, config, out)?;
    // The seed-0 calibrated features, as loadable models with their provenance.
    let models = out.join("models");
    std::fs::create_dir_all(&models).with_context(|| format!("cannot create {}", models.display()))?;
    for cf in &results.features {
        let name = format!("{}_{}.json", cf.env.name(), cf.env.features()[cf.feature].name());
        super::write_atomically(&models.join(name), cf.to_json().context("serialising a model")?.as_bytes())?;
    }
    let summary = summary(results, config, args, took);
    super::write_atomically(&out.join("summary.md"), summary.as_bytes())?;
    println!("{summary}");
    eprintln!("wrote results.csv, curves.csv, plots and summary.md to {} ({took})", out.display());
    Ok(())
}

fn results_csv(r: &ExperimentResults) -> Result<String, attune_report::RowError> {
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

fn curves_csv(r: &ExperimentResults) -> Result<String, attune_report::RowError> {
    csv_document(
        &["env", "feature", "seed", "m", "mse"],
        r.curves.iter().map(|c| {
            vec![c.env.to_string(), c.feature.to_string(), c.seed.to_string(), c.m.to_string(), c.mse.to_string()]
        }),
    )
}

/// The values over seeds of one cell, in the rows' order.
pub fn cell_values(
    r: &ExperimentResults,
    env: Environment,
    fs: FeatureSet,
    method: Method,
    variant: Variant,
    m: usize,
    metric: Metric,
) -> Vec<f64> {
    r.rows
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
        .collect()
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
    let v = cell_values(r, env, fs, method, variant, m, metric);
    let (mean, sd) = attune_study::stats::mean_sd(&v)?;
    Some((mean, sd / (v.len() as f64).sqrt()))
}

/// The query-savings table: per cell, the reward queries calibrated features (frozen) need to
/// reach the accuracy the best baseline (fine-tuned) has at the largest budget, interpolated
/// linearly over the budgets measured, and the largest budget over that.
fn savings(s: &mut String, r: &ExperimentResults, config: &ExperimentConfig) {
    let Some(&top) = config.m_rew.iter().max() else { return };
    let methods = &config.methods;
    let _ = writeln!(
        s,
        "Query savings: the reward queries Calibrated Features need to reach the best baseline's accuracy at \
         M_REW = {top} (interpolated between the budgets measured), and {top} over that:\n"
    );
    let _ = writeln!(s, "| env | feature set | best baseline at {top} | Calibrated Features reach it at | savings |");
    let _ = writeln!(s, "|---|---|---|---|---|");
    for &env in &config.envs {
        for fs in FeatureSet::EVERY {
            let best = methods[1..]
                .iter()
                .filter_map(|&b| {
                    cell(r, env, fs, b, b.reported_variant(), top, Metric::RewardAccuracy).map(|c| (b, c.0))
                })
                .max_by(|a, b| a.1.total_cmp(&b.1));
            let curve: Vec<(usize, f64)> = config
                .m_rew
                .iter()
                .filter_map(|&m| {
                    cell(r, env, fs, methods[0], Variant::Frozen, m, Metric::RewardAccuracy).map(|c| (m, c.0))
                })
                .collect();
            let Some((baseline, target)) = best else { continue };
            let (at, factor) = match attune_learn::queries_to_reach(&curve, target) {
                Some(m) if m > 0.0 => (format!("{m:.1}"), format!("{:.1}x", top as f64 / m)),
                Some(_) => ("0".into(), "-".into()),
                None => (format!("not within {top}"), "< 1x".to_string()),
            };
            let _ = writeln!(s, "| {} | {} | {target:.3} ({baseline}) | {at} | {factor} |", env.title(), fs.name(env));
        }
    }
    let _ = writeln!(s);
}

fn summary(r: &ExperimentResults, config: &ExperimentConfig, args: &SummaryArgs, took: &str) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Simulated experiments: summary\n");
    let _ = writeln!(
        s,
        "`attune experiment --out {} --seeds {} --rationality {}`: {} environments x {} seeds, M_REW {:?}, {} test rewards, {} test pairs; {took}.\n",
        args.out.display(),
        args.seeds,
        rationality_name(args.rationality),
        config.envs.len(),
        config.seeds.len(),
        config.m_rew,
        config.test_rewards,
        config.eval_pairs,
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
    savings(&mut s, r, config);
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
