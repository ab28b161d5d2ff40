//! `attune experiment`: the paper's simulated experiments, with results, plots and a summary.

use anyhow::Context;
use attune_learn::experiment::{self, ExperimentConfig, ExperimentResults};
use attune_report::sweeps::experiment as report;
use attune_sim::{Environment, Rationality, SimulatedHuman};
use clap::Args;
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
    super::write_atomically(&out.join("results.csv"), report::results_csv(results)?.as_bytes())?;
    super::write_atomically(&out.join("curves.csv"), report::curves_csv(results)?.as_bytes())?;
    report::write_figures(results, config, out)?;
    // The seed-0 calibrated features, as loadable models with their provenance.
    let models = out.join("models");
    std::fs::create_dir_all(&models).with_context(|| format!("cannot create {}", models.display()))?;
    for cf in &results.features {
        let name = format!("{}_{}.json", cf.env.name(), cf.env.features()[cf.feature].name());
        super::write_atomically(&models.join(name), cf.to_json().context("serialising a model")?.as_bytes())?;
    }
    let summary = report::summary(results, config, (args.out, args.seeds, &rationality_name(args.rationality)), took);
    super::write_atomically(&out.join("summary.md"), summary.as_bytes())?;
    println!("{summary}");
    eprintln!("wrote results.csv, curves.csv, plots and summary.md to {} ({took})", out.display());
    Ok(())
}
