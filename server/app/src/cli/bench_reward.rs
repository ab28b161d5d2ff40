//! `attune bench reward`: what a study's reward round costs in the break: training a
//! participant's linear reward over their calibrated features (and the base-feature comparison)
//! from M reward answers, generating one inspection context's trajectory set and choosing the
//! induced trajectory from it. One thread, Table 2 settings.

use attune_learn::reward_round::{LearnedReward, RewardBasis, induced_trajectory};
use attune_learn::{CalibratedFeature, Dataset, TrainConfig};
use attune_sim::{Answer, Environment, GroundTruthReward, SimulatedHuman, State, TrajectoryOptions};
use clap::Args;
use rand::SeedableRng;
use std::time::Instant;

/// Arguments of `attune bench reward`.
#[derive(Debug, Args)]
pub struct BenchRewardArgs {
    /// Reward answers (the paper's M_REW: 5 to 50).
    #[arg(long, default_value_t = 50, value_parser = clap::value_parser!(u64).range(1..=1_000))]
    pub m_rew: u64,
    /// Trajectories in an inspection context's set.
    #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u64).range(1..=10_000))]
    pub per_set: u64,
    /// Runs of each, taken in turn; the median is reported.
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u64).range(1..=100))]
    pub repeat: u64,
}

pub fn run(a: BenchRewardArgs) -> anyhow::Result<()> {
    let data = Dataset::new(Environment::Utensil, 5_000, 0, super::default_threads())?;
    let features: [Option<CalibratedFeature>; 3] = std::array::from_fn(|i| {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(10 + i as u64);
        let pairs = data.feature_queries(i, 100, &SimulatedHuman::default(), &mut rng);
        let rows = &data.table.calibrated_rows[i];
        let config = TrainConfig::CALIBRATED_FEATURE;
        Some(CalibratedFeature::train(data.inputs, i, rows, pairs, data.describe(), config, i as u64))
    });
    let truth = GroundTruthReward::sample(Environment::Utensil, [true, true, true], 5);
    let states: Vec<State> = (0..data.table.len()).map(|i| *data.state(i)).collect();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let human = SimulatedHuman::default();
    let answers: Vec<(usize, usize, Answer)> = (0..a.m_rew)
        .map(|_| {
            let (x, y) = Dataset::draw_pair(&data.split.train, &mut rng);
            (x, y, human.compare(data.table.reward_value(&truth, x), data.table.reward_value(&truth, y), &mut rng))
        })
        .collect();
    let opts = TrajectoryOptions { per_set: a.per_set as usize, ..TrajectoryOptions::default() };
    let (mut train, mut base, mut sets, mut choose) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for r in 0..a.repeat {
        let t = Instant::now();
        let reward = LearnedReward::train(RewardBasis::Calibrated, &features, &data.inputs, &states, &answers, r);
        train.push(t.elapsed().as_secs_f64());
        let t = Instant::now();
        std::hint::black_box(LearnedReward::train(RewardBasis::Base, &features, &data.inputs, &states, &answers, r));
        base.push(t.elapsed().as_secs_f64());
        let t = Instant::now();
        let set = attune_sim::trajectory_set_between(&data.set, 0, 1, [1.0, 0.0], &opts, r);
        sets.push(t.elapsed().as_secs_f64());
        let t = Instant::now();
        std::hint::black_box(induced_trajectory(&reward, &features, &data.inputs, &set));
        choose.push(t.elapsed().as_secs_f64());
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        1000.0 * attune_study::stats::quantile_sorted(v, 0.5).unwrap_or(0.0)
    };
    println!(
        "reward round, Utensil: {} reward answers over 5,000 states, {} trajectories of {} waypoints a context; one thread, median of {}",
        a.m_rew, a.per_set, opts.waypoints, a.repeat
    );
    println!("| step | time |\n|---|---|");
    println!(
        "| linear reward over the calibrated features (Table 2: {} epochs) | {:.1} ms |",
        TrainConfig::CALIBRATED_REWARD.epochs,
        median(&mut train)
    );
    println!("| the same over the base features (the comparison) | {:.1} ms |", median(&mut base));
    println!(
        "| one context's trajectory set (joint-space paths through forward kinematics, every waypoint collision-checked) | {:.1} ms |",
        median(&mut sets)
    );
    println!("| the induced trajectory: every waypoint's reward, the best return | {:.1} ms |", median(&mut choose));
    Ok(())
}
