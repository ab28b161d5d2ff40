//! `attune bench prior`: training a population prior of N earlier participants (each kind), and
//! one person's warm start from it, as a study's trainer does them: one thread, Table 1 settings.

use attune_learn::warm_start::{Contribution, PopulationPrior, PriorKind};
use attune_learn::{Dataset, TrainConfig};
use attune_sim::{Environment, SimulatedHuman};
use clap::Args;
use rand::SeedableRng;
use std::time::Instant;

/// Arguments of `attune bench prior`.
#[derive(Debug, Args)]
pub struct BenchPriorArgs {
    /// Earlier participants pooled.
    #[arg(long, default_value_t = 50, value_parser = clap::value_parser!(u64).range(1..=10_000))]
    pub participants: u64,
    /// Answers of each (a round's queries).
    #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u64).range(1..=1_000))]
    pub answers: u64,
    /// The person's own answers in the warm start.
    #[arg(long, default_value_t = 25, value_parser = clap::value_parser!(u64).range(1..=1_000))]
    pub own: u64,
    /// Runs of each, taken in turn; the median is reported.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u64).range(1..=100))]
    pub repeat: u64,
}

pub fn run(a: BenchPriorArgs) -> anyhow::Result<()> {
    let data = Dataset::new(Environment::Block, 10_000, 0, super::default_threads())?;
    let crowd: Vec<Contribution> = (0..a.participants)
        .map(|k| {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(100 + k);
            let pairs = data.feature_queries(2, a.answers as usize, &SimulatedHuman::default(), &mut rng);
            Contribution { participant: k.to_string(), pairs }
        })
        .collect();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let own = data.feature_queries(2, a.own as usize, &SimulatedHuman::default(), &mut rng);
    let rows = &data.table.calibrated_rows[2];
    let config = TrainConfig::CALIBRATED_FEATURE;
    let (mut prior_s, mut warm_s) = (vec![Vec::new(); 3], vec![Vec::new(); 3]);
    for r in 0..a.repeat {
        for (i, kind) in PriorKind::ALL.into_iter().enumerate() {
            let t = Instant::now();
            let prior = PopulationPrior::train(kind, data.inputs, 2, rows, &crowd, None, data.describe(), config, r)?;
            prior_s[i].push(t.elapsed().as_secs_f64());
            let t = Instant::now();
            let person = prior.warm_start(rows, own.clone(), config, r);
            warm_s[i].push(t.elapsed().as_secs_f64());
            std::hint::black_box(person);
        }
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        attune_study::stats::quantile_sorted(v, 0.5).unwrap_or(0.0)
    };
    println!(
        "population prior of {} participants x {} answers ({} pairs), then one warm start on {} own answers; one thread, {} epochs, median of {}",
        a.participants,
        a.answers,
        a.participants * a.answers,
        a.own,
        config.epochs,
        a.repeat
    );
    println!("| kind | prior | warm start |\n|---|---|---|");
    for (i, kind) in PriorKind::ALL.into_iter().enumerate() {
        println!("| {kind} | {:.2} s | {:.1} ms |", median(&mut prior_s[i]), 1000.0 * median(&mut warm_s[i]));
    }
    Ok(())
}
