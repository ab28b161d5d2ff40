//! `attune experiment reward-round`: what a study's reward round can show, simulated first
//! ([`attune_learn::reward_round::experiment`]): `behaviour.csv` (each simulated participant's
//! induced-trajectory reward per context, budget and basis) and `summary.md` (calibrated against
//! base features: means, the per-participant paired difference with its 95% interval, wins and
//! a two-sided sign test, overall and per context).

use anyhow::Context;
use attune_learn::reward_round::RewardBasis;
use attune_learn::reward_round::experiment::{self, BehaviourPoint, RewardRoundSweep};
use attune_report::csv_document;
use attune_study::stats::mean_ci95;
use clap::Args;
use std::fmt::Write as _;
use std::path::PathBuf;

/// Arguments of `attune experiment reward-round`.
#[derive(Debug, Args)]
pub struct RewardRoundArgs {
    /// Output folder for behaviour.csv and summary.md.
    #[arg(long)]
    pub out: PathBuf,
    /// Seeds 0..N (each its own state set and 12 participants).
    #[arg(long, default_value_t = 30, value_parser = clap::value_parser!(u64).range(1..=100))]
    pub seeds: u64,
    /// A sweep that runs in seconds; its numbers mean nothing.
    #[arg(long)]
    pub smoke: bool,
    /// Worker threads (default: every core).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=256))]
    pub threads: Option<u64>,
}

pub fn run(args: RewardRoundArgs) -> anyhow::Result<()> {
    let threads = args.threads.map(|t| t as usize).unwrap_or_else(super::default_threads);
    let mut sweep = if args.smoke { RewardRoundSweep::smoke(threads) } else { RewardRoundSweep::full(threads) };
    if !args.smoke {
        sweep.seeds = (0..args.seeds).collect();
    }
    std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
    let bar = super::progress_bar(experiment::progress_units(&sweep) as u64, "reward round (participants)");
    let start = std::time::Instant::now();
    let points = experiment::run(&sweep, &|| bar.inc(1))?;
    bar.finish_and_clear();
    let took = format!("{:.0} s on {threads} threads", start.elapsed().as_secs_f64());
    let csv = csv_document(
        &["seed", "participant", "m_rew", "heat", "sharpness", "basis", "induced"],
        points.iter().map(|p| {
            vec![
                p.seed.to_string(),
                p.participant.to_string(),
                p.m_rew.to_string(),
                format!("{:.4}", p.context[0]),
                format!("{:.4}", p.context[1]),
                basis_name(p.basis).to_string(),
                p.induced.to_string(),
            ]
        }),
    );
    super::write_atomically(&args.out.join("behaviour.csv"), csv?.as_bytes())?;
    let command = format!(
        "attune experiment reward-round --seeds {} --out {}{}",
        sweep.seeds.len(),
        args.out.display(),
        if args.smoke { " --smoke" } else { "" }
    );
    super::write_atomically(&args.out.join("summary.md"), summary(&points, &sweep, &command, &took).as_bytes())?;
    eprintln!("wrote behaviour.csv and summary.md to {} ({took})", args.out.display());
    Ok(())
}

fn basis_name(b: RewardBasis) -> &'static str {
    match b {
        RewardBasis::Calibrated => "calibrated",
        RewardBasis::Base => "base",
    }
}

use attune_study::stats::sign_test;

/// Per (seed, participant) at one budget, the mean over `contexts` of each basis.
fn per_participant(points: &[BehaviourPoint], m: usize, contexts: &[[f32; 2]]) -> Vec<(f64, f64)> {
    let mut keys: Vec<(u64, usize)> = points.iter().map(|p| (p.seed, p.participant)).collect();
    keys.sort_unstable();
    keys.dedup();
    keys.iter()
        .filter_map(|&(seed, participant)| {
            let of = |basis: RewardBasis| {
                let v: Vec<f64> = points
                    .iter()
                    .filter(|p| {
                        (p.seed, p.participant, p.m_rew, p.basis) == (seed, participant, m, basis)
                            && contexts.contains(&p.context)
                    })
                    .map(|p| p.induced)
                    .collect();
                (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
            };
            Some((of(RewardBasis::Calibrated)?, of(RewardBasis::Base)?))
        })
        .collect()
}

fn row(pairs: &[(f64, f64)]) -> String {
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let c: Vec<f64> = pairs.iter().map(|x| x.0).collect();
    let b: Vec<f64> = pairs.iter().map(|x| x.1).collect();
    let d: Vec<f64> = pairs.iter().map(|x| x.0 - x.1).collect();
    let wins = d.iter().filter(|&&x| x > 0.0).count();
    let decided = d.iter().filter(|&&x| x != 0.0).count();
    let interval = match mean_ci95(&d) {
        Some((m, lo, hi)) => format!("{m:+.3} [{lo:+.3}, {hi:+.3}]"),
        None => "-".into(),
    };
    format!("{:.3} | {:.3} | {interval} | {wins} of {decided} | {:.3}", mean(&c), mean(&b), sign_test(wins, decided))
}

/// Overall and per context, at every budget.
pub fn summary(points: &[BehaviourPoint], sweep: &RewardRoundSweep, command: &str, took: &str) -> String {
    let mut s = String::new();
    let n = sweep.seeds.len() * sweep.participants;
    let _ = writeln!(
        s,
        "# A reward round, simulated: calibrated against base features\n\n`{command}` ({took}).\n\n{n} simulated participants ({} seeds x {}; Utensil; each taught `stove` and `human` from {} answers by their own preference, half the general one; Bradley-Terry answers). The induced trajectory of a reward is the one of {} it ranks first in a context; its score is its ground-truth return, min-max normalised in the set. Paired difference: calibrated less base per participant, mean over the contexts; wins: participants whose calibrated behaviour scores higher (ties left out); sign test two-sided.\n",
        sweep.seeds.len(),
        sweep.participants,
        sweep.feature_answers,
        sweep.per_set
    );
    let _ = writeln!(
        s,
        "<!-- overall: behaviour.csv -->\n| M_REW | calibrated | base | difference [95% interval] | wins | sign test p |\n|---|---|---|---|---|---|"
    );
    for &m in &sweep.m_rew {
        let _ = writeln!(s, "| {m} | {} |", row(&per_participant(points, m, &sweep.contexts)));
    }
    let _ = writeln!(s, "<!-- /overall -->\n");
    let _ = writeln!(
        s,
        "<!-- contexts: behaviour.csv -->\n| heat | sharpness | M_REW | calibrated | base | difference [95% interval] | wins | sign test p |\n|---|---|---|---|---|---|---|---|"
    );
    for &context in &sweep.contexts {
        for &m in &sweep.m_rew {
            let _ = writeln!(
                s,
                "| {:.3} | {:.3} | {m} | {} |",
                context[0],
                context[1],
                row(&per_participant(points, m, &[context]))
            );
        }
    }
    let _ = writeln!(s, "<!-- /contexts -->");
    s
}
