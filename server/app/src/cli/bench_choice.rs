//! `attune bench choice`: how long choosing one query takes in a study, per active strategy, as
//! `attune-http` runs it (its [`attune_service::active::study_config`], one choice at a time, the
//! pool the size of an active round's candidate states), at every answer count of a 100-query
//! round after the warm-up.

use anyhow::Context;
use attune_learn::selection::{QueryPool, Strategy, choose_after};
use attune_learn::{Dataset, Pair};
use attune_sim::{Environment, SimulatedHuman};
use clap::Args;
use rand::SeedableRng;
use std::time::Instant;

/// Arguments of `attune bench choice`.
#[derive(Debug, Args)]
pub struct BenchChoiceArgs {
    /// The strategies timed (comma-separated).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "disagreement,information,deep_bald,epig,epig_diverse,epig_mixed,epig_context"
    )]
    pub strategies: Vec<Strategy>,
    /// Queries of the round: choices are timed for every one after the warm-up of 10.
    #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u64).range(12..=1000))]
    pub queries: u64,
    /// Threads a choice may use (the server lets each choice use the cores it finds free; one is
    /// the case of as many choices at once as cores).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=256))]
    pub threads: u64,
}

pub fn run(args: BenchChoiceArgs) -> anyhow::Result<()> {
    if args.strategies.contains(&Strategy::Uniform) {
        anyhow::bail!("--strategies: `uniform` chooses nothing to time");
    }
    // An active round's pool: the states of its 200 candidate pairs (the Utensil human feature).
    let states = 2 * attune_study::protocol::ACTIVE_POOL_PAIRS;
    let data = Dataset::new(Environment::Utensil, states, 0, 2)?;
    let rows = &data.table.calibrated_rows[1];
    let eligible: Vec<usize> = (0..data.table.len()).collect();
    let pool = QueryPool { rows, eligible: &eligible };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let human = SimulatedHuman {
        rationality: attune_sim::Rationality::BradleyTerry { beta: 20.0 },
        epsilon: SimulatedHuman::EPSILON,
    };
    let answers: Vec<Pair> = (0..args.queries)
        .map(|_| {
            let (a, b) = Dataset::draw_pair(&eligible, &mut rng);
            let gt = &data.table.ground_truth;
            let label = human.compare(gt[a][1], gt[b][1], &mut rng).label() as f32;
            Pair { first: a as u32, second: b as u32, label, head: 0 }
        })
        .collect();
    let threads = rayon::ThreadPoolBuilder::new()
        .num_threads(args.threads as usize)
        .start_handler(|_| attune_learn::enable_flush_to_zero())
        .build()
        .context("starting the worker threads")?;
    println!(
        "one choice at a time, {} thread(s), pool of {states} states, new queries 11..{} (answers 9..{})",
        args.threads,
        args.queries,
        args.queries - 2
    );
    println!("| strategy | p50 ms | p95 ms | max ms |");
    println!("|---|---|---|---|");
    for &strategy in &args.strategies {
        let config = attune_service::active::study_config(strategy, 2);
        let mut ms: Vec<f64> = threads.install(|| {
            // Query j is chosen from the answers before j - 1, with j - 1 pending, as the study does.
            (11..args.queries as usize)
                .map(|j| {
                    let pending = [(answers[j - 1].first, answers[j - 1].second)];
                    let start = Instant::now();
                    let chosen = choose_after(&pool, &answers[..j - 1], &pending, &config, 1, j as u64);
                    let took = start.elapsed().as_secs_f64() * 1e3;
                    chosen.map(|_| took)
                })
                .collect::<Result<Vec<f64>, _>>()
        })?;
        ms.sort_by(f64::total_cmp);
        let q = |p| attune_study::stats::quantile_sorted(&ms, p).unwrap_or(0.0);
        println!("| {strategy} | {:.1} | {:.1} | {:.1} |", q(0.5), q(0.95), ms.last().copied().unwrap_or(0.0));
    }
    Ok(())
}
