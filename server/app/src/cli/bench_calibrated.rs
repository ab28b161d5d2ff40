//! `attune bench calibrated`: training one calibrated feature (Table 1 settings), the reference
//! kernels against the fused step on every instruction set the CPU has, and the same training in
//! PyTorch, all in one run so the ratios compare like with like.

use anyhow::{anyhow, bail};
use attune_learn::fused::{FusedShape, train_net};
use attune_learn::nn::{Isa, Mlp, best_isa, set_isa};
use attune_learn::{CalibratedFeature, Dataset, NetScorer, Pair, TrainConfig};
use attune_sim::{Environment, SimulatedHuman};
use clap::Args;
use rand::SeedableRng;
use std::time::Instant;

/// Arguments of `attune bench calibrated`.
#[derive(Debug, Args)]
pub struct BenchCalibratedArgs {
    /// Labelled pairs.
    #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u64).range(1..=100_000))]
    pub m: u64,
    /// Runs of each variant, taken in turn; the median is reported.
    #[arg(long, default_value_t = 7, value_parser = clap::value_parser!(u64).range(1..=100))]
    pub repeat: u64,
}

/// The Weighted Block `table` feature (reshaped by the block's weight): states, answers, config.
struct Workload {
    data: Dataset,
    pairs: Vec<Pair>,
    config: TrainConfig,
}

impl Workload {
    fn new(m: usize) -> anyhow::Result<Workload> {
        let data = Dataset::new(Environment::Block, 10_000, 0, super::default_threads())?;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let pairs = data.feature_queries(2, m, &SimulatedHuman::default(), &mut rng);
        Ok(Workload { data, pairs, config: TrainConfig::CALIBRATED_FEATURE })
    }

    fn rows(&self) -> &[f32] {
        &self.data.table.calibrated_rows[2]
    }

    /// Floating-point operations of one whole training (what GFLOP/s divide).
    fn flops(&self) -> f64 {
        let shape = FusedShape::of(&CalibratedFeature::init_net(0)).map(|s| {
            let (b, m) = (self.config.batch, self.pairs.len());
            (m / b) as u64 * s.flops_per_step(b) + if m % b > 0 { s.flops_per_step(m % b) } else { 0 }
        });
        shape.unwrap_or(0) as f64 * self.config.epochs as f64
    }
}

/// How one training is run.
#[derive(Clone, Copy, Debug)]
enum Path {
    /// Layer by layer through [`NetScorer`] (the reference the fused step is tested against).
    Reference,
    /// The fused step.
    Fused,
}

fn train_once(w: &Workload, path: Path, seed: u64) -> Mlp {
    let net = CalibratedFeature::init_net(seed);
    match path {
        Path::Reference => {
            let mut scorer = NetScorer::new(net, w.rows(), &w.config);
            attune_learn::train(&mut scorer, &w.pairs, &w.config, seed);
            scorer.net
        }
        Path::Fused => train_net(net, w.rows(), &w.pairs, &w.config, seed).0,
    }
}

/// Median and minimum of a sample, in seconds.
fn summary(times: &mut [f64]) -> (f64, f64) {
    times.sort_by(f64::total_cmp);
    (attune_study::stats::quantile_sorted(times, 0.5).unwrap_or(0.0), times.first().copied().unwrap_or(0.0))
}

/// The core's clock (GHz) while it works, measured: a chain of dependent integer adds retires one
/// per cycle. (The clock /proc/cpuinfo names is the nominal one; under load the core boosts.)
#[allow(unsafe_code)]
fn clock_ghz() -> Option<f64> {
    #[cfg(target_arch = "x86_64")]
    {
        let iterations: u64 = 200_000_000;
        let t = Instant::now();
        // SAFETY: only registers are touched (rax, rcx), both declared as clobbered.
        unsafe {
            std::arch::asm!(
                "2:",
                "add rax, 1",
                "add rax, 1",
                "add rax, 1",
                "add rax, 1",
                "dec rcx",
                "jnz 2b",
                inout("rcx") iterations => _,
                out("rax") _,
                options(nostack, nomem),
            );
        }
        Some(4.0 * iterations as f64 / t.elapsed().as_secs_f64() / 1e9)
    }
    #[cfg(not(target_arch = "x86_64"))]
    None
}

/// Single-precision FLOP per cycle of one core at an instruction set's peak: two 8-wide (AVX2)
/// or 4-wide (SSE) multiply-add pipes, or as many separate multiply and add pipes.
fn flop_per_cycle(isa: Isa) -> f64 {
    match isa {
        Isa::Avx2 => 32.0,
        Isa::Baseline => 16.0,
    }
}

pub fn run(a: BenchCalibratedArgs) -> anyhow::Result<()> {
    let work = Workload::new(a.m as usize)?;
    let repeat = a.repeat as usize;
    let isas: Vec<Isa> = [Isa::Baseline, Isa::Avx2].into_iter().filter(|&i| set_isa(i)).collect();
    set_isa(best_isa());
    let variants: Vec<(Path, Isa)> =
        [Path::Reference, Path::Fused].into_iter().flat_map(|p| isas.iter().map(move |&i| (p, i))).collect();
    // One thread = one core; FTZ is set by the trainer. The variants take turns, run by run, so
    // a busy moment on the machine falls on all of them.
    let results = std::thread::scope(|scope| {
        scope
            .spawn(|| {
                let mut times = vec![Vec::new(); variants.len()];
                let mut trained: Vec<Option<Mlp>> = vec![None; variants.len()];
                for k in 0..repeat {
                    for (v, &(path, isa)) in variants.iter().enumerate() {
                        set_isa(isa);
                        let t = Instant::now();
                        let net = train_once(&work, path, k as u64);
                        times[v].push(t.elapsed().as_secs_f64());
                        if k == 0 {
                            trained[v] = Some(net);
                        }
                    }
                }
                set_isa(best_isa());
                (times, trained)
            })
            .join()
    })
    .map_err(|_| anyhow!("the benchmark thread panicked"))?;
    let (mut times, trained) = results;
    // every variant trained the same network from seed 0
    if trained.windows(2).any(|p| p[0].as_ref().map(|n| &n.params) != p[1].as_ref().map(|n| &n.params)) {
        bail!("the variants trained different networks from the same seed: a kernel is wrong");
    }
    let flops = work.flops();
    let ghz = std::thread::spawn(clock_ghz).join().ok().flatten();
    println!(
        "calibrated feature (24-32-32-32-1), M = {}, {} epochs, batch {}, one thread, {repeat} runs each, {:.2} GFLOP per training:",
        a.m,
        work.config.epochs,
        work.config.batch,
        flops / 1e9
    );
    match ghz {
        Some(g) => println!(
            "core clock {g:.2} GHz (measured): peak {:.1} GFLOP/s with AVX2, {:.1} with SSE",
            g * flop_per_cycle(Isa::Avx2),
            g * flop_per_cycle(Isa::Baseline)
        ),
        None => println!("core clock not measured on this architecture: no peak to compare with"),
    }
    println!(
        "| training | kernels | median (ms) | min (ms) | GFLOP/s (median) | share of peak | against reference baseline |"
    );
    println!("|---|---|---|---|---|---|---|");
    let base = times.first_mut().map(|t| summary(t).0).unwrap_or(1.0);
    for ((path, isa), t) in variants.iter().zip(&mut times) {
        let (median, min) = summary(t);
        let rate = flops / median / 1e9;
        let share = ghz.map_or("-".to_string(), |g| format!("{:.0}%", 100.0 * rate / (g * flop_per_cycle(*isa))));
        println!(
            "| {path:?} | {isa:?} | {:.1} | {:.1} | {rate:.1} | {share} | {:.2}x |",
            median * 1e3,
            min * 1e3,
            base / median
        );
    }
    println!("every variant trained the same network from the same seed, bit for bit");
    Ok(())
}
