//! `attune bench calibrated`: training one calibrated feature (Table 1 settings), the reference
//! kernels against the fused step on every instruction set the CPU has, and the same training in
//! PyTorch, all in one run so the ratios compare like with like.

use anyhow::{Context, anyhow, bail};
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
    /// Also train the same network on the same batches in PyTorch
    /// (`server/learn/bench/pytorch_calibrated.py`; `pip install -r
    /// server/learn/bench/requirements.txt`) and compare times and test MSE.
    #[arg(long)]
    pub against_pytorch: bool,
    /// The Python that has PyTorch.
    #[arg(long, default_value = "python3")]
    pub python: std::path::PathBuf,
    /// The PyTorch script.
    #[arg(long, default_value = "server/learn/bench/pytorch_calibrated.py")]
    pub pytorch_script: std::path::PathBuf,
    /// Instead of the kernels' table: networks per second of an ensemble of K members (seeds
    /// 0..K on the same answers) against one network, on one core and on all of them.
    #[arg(long, value_parser = clap::value_parser!(u64).range(2..=256))]
    pub ensemble: Option<u64>,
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

/// The core's clock (GHz) while it works, measured: a chain of dependent integer multiplies
/// retires one every three cycles (their latency on every x86-64 core since Nehalem and Zen).
/// (The clock /proc/cpuinfo names is the nominal one; under load the core boosts. A chain of
/// `add rax, 1` is no clock: Golden Cove's renamer folds such adds and ran it at "13 GHz".)
#[allow(unsafe_code)]
fn clock_ghz() -> Option<f64> {
    #[cfg(target_arch = "x86_64")]
    {
        let iterations: u64 = 100_000_000;
        let t = Instant::now();
        // SAFETY: no memory is touched (`nomem`, `nostack`), only rax, rcx and rdx, all declared
        // as operands whose outputs are discarded, and the flags, which `asm!` takes as clobbered;
        // the loop ends when rcx, counted down from `iterations` > 0, reaches zero.
        unsafe {
            std::arch::asm!(
                "2:",
                "imul rax, rdx",
                "imul rax, rdx",
                "imul rax, rdx",
                "imul rax, rdx",
                "dec rcx",
                "jnz 2b",
                inout("rcx") iterations => _,
                inout("rdx") 3u64 => _,
                inout("rax") 1u64 => _,
                options(nostack, nomem),
            );
        }
        Some(3.0 * 4.0 * iterations as f64 / t.elapsed().as_secs_f64() / 1e9)
    }
    #[cfg(not(target_arch = "x86_64"))]
    None
}

/// Single-precision FLOP per cycle of one core at an instruction set's peak: two 16-wide
/// (AVX-512), 8-wide (AVX2) or 4-wide (SSE) multiply-add pipes. (Zen 3 reaches AVX2's with
/// separate multiply and add pipes too; a Sapphire Rapids core has three 8-wide pipes but two
/// 16-wide ones, so without FMA it reaches three quarters of AVX2's and half of AVX-512's.)
fn flop_per_cycle(isa: Isa) -> f64 {
    match isa {
        Isa::Avx512 => 64.0,
        Isa::Avx2 => 32.0,
        Isa::Baseline => 16.0,
    }
}

pub fn run(a: BenchCalibratedArgs) -> anyhow::Result<()> {
    let work = Workload::new(a.m as usize)?;
    let repeat = a.repeat as usize;
    if let Some(k) = a.ensemble {
        return ensemble(&work, k as usize, repeat);
    }
    let isas: Vec<Isa> = Isa::ALL.into_iter().rev().filter(|&i| set_isa(i)).collect();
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
        Some(g) => {
            let peaks: Vec<String> =
                isas.iter().rev().map(|&i| format!("{:.1} with {i:?}", g * flop_per_cycle(i))).collect();
            println!("core clock {g:.2} GHz (measured): peak GFLOP/s {}", peaks.join(", "))
        }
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
    if a.against_pytorch {
        against_pytorch(&work, &a)?;
    }
    Ok(())
}

/// One run of the PyTorch script (one training) on the exported data.
fn run_pytorch(a: &BenchCalibratedArgs, data: &std::path::Path) -> anyhow::Result<PytorchRun> {
    let output = std::process::Command::new(&a.python)
        .arg(&a.pytorch_script)
        .arg("--data")
        .arg(data)
        .arg("--repeat")
        .arg("1")
        .env("OMP_NUM_THREADS", "1")
        .output()
        .with_context(|| format!("running {} {}", a.python.display(), a.pytorch_script.display()))?;
    if !output.status.success() {
        let err = String::from_utf8_lossy(&output.stderr);
        let tail: Vec<&str> = err.lines().rev().take(3).collect();
        bail!(
            "the PyTorch script failed ({}): {}",
            output.status,
            tail.into_iter().rev().collect::<Vec<_>>().join(" | ")
        );
    }
    let stdout = String::from_utf8_lossy(&output.stdout);
    let line = stdout.lines().last().ok_or_else(|| anyhow!("the PyTorch script printed nothing"))?;
    serde_json::from_str(line).context("reading the PyTorch script's result")
}

/// What the PyTorch script prints.
#[derive(serde::Deserialize)]
struct PytorchRun {
    torch: String,
    threads: u64,
    times_s: Vec<f64>,
    first_epoch_loss: f64,
    last_epoch_loss: f64,
    params: Vec<f32>,
}

/// Trains seed 0's network on the same batches in PyTorch; compares times, losses and test MSE.
fn against_pytorch(work: &Workload, a: &BenchCalibratedArgs) -> anyhow::Result<()> {
    let seed = 0;
    let init = CalibratedFeature::init_net(seed);
    let path = std::env::temp_dir().join(format!("attune-pytorch-{}.json", std::process::id()));
    let input = pytorch_input(work, &init, seed);
    std::fs::write(&path, serde_json::to_vec(&input)?).with_context(|| format!("writing {}", path.display()))?;
    let turns = take_turns(work, a, &init, seed, &path);
    let _ = std::fs::remove_file(&path);
    let Turns { mut attune_times, mut torch_times, mut after_pytorch, run } = turns?;
    let mut run = run.ok_or_else(|| anyhow!("no PyTorch run"))?;
    if run.params.len() != init.len() {
        bail!("the PyTorch script returned {} parameters, the network has {}", run.params.len(), init.len());
    }
    let (curve, attune_mse, torch_mse) = test_mse(work, &init, seed, std::mem::take(&mut run.params));
    let test = &work.data.split.test;
    let (t_med, t_min) = summary(&mut torch_times);
    let fused = summary(&mut attune_times);
    println!(
        "\nthe same network (seed 0's weights) on the same batches, one thread each; PyTorch {} ({} thread), {} runs:",
        run.torch, run.threads, a.repeat
    );
    println!(
        "| implementation | median (ms) | min (ms) | epoch 1 loss | epoch {} loss | test MSE ({} states) |",
        curve.len(),
        test.len()
    );
    println!("|---|---|---|---|---|---|");
    let (first, last) = (curve.first().copied().unwrap_or(0.0), curve.last().copied().unwrap_or(0.0));
    println!(
        "| attune (fused, {:?}) | {:.1} | {:.1} | {first:.7} | {last:.5} | {attune_mse:.4} |",
        best_isa(),
        fused.0 * 1e3,
        fused.1 * 1e3
    );
    println!(
        "| PyTorch | {:.1} | {:.1} | {:.7} | {:.5} | {torch_mse:.4} |",
        t_med * 1e3,
        t_min * 1e3,
        run.first_epoch_loss,
        run.last_epoch_loss
    );
    let first = summary(&mut after_pytorch);
    println!("attune is {:.1}x faster (medians; {:.1}x by the minimum)", t_med / fused.0, t_min / fused.1);
    println!(
        "(attune's first training after each PyTorch run, not counted above: median {:.1} ms, min {:.1} ms)",
        first.0 * 1e3,
        first.1 * 1e3
    );
    Ok(())
}

/// What the PyTorch script trains on: the configuration, the initial weights, the rows, the
/// pairs and every epoch's batch order, as attune's own training draws them.
fn pytorch_input(work: &Workload, init: &Mlp, seed: u64) -> serde_json::Value {
    use attune_learn::fused::BatchOrder;
    let mut order = BatchOrder::new(work.pairs.len(), seed);
    let orders: Vec<Vec<usize>> = (0..work.config.epochs).map(|_| order.shuffle().to_vec()).collect();
    serde_json::json!({
        "config": {
            "lr": work.config.lr,
            "weight_decay": work.config.weight_decay,
            "batch": work.config.batch,
            "equal_weight": work.config.loss.equal_weight,
            "logit_reg": work.config.loss.logit_reg,
        },
        "layers": init.layers.iter().map(|l| [l.inputs, l.outputs]).collect::<Vec<_>>(),
        "init": init.params,
        "width": attune_learn::InputSpace::CALIBRATED_WIDTH,
        "rows": work.rows(),
        "pairs": work.pairs.iter().map(|p| (p.first, p.second, p.label)).collect::<Vec<_>>(),
        "orders": orders,
    })
}

/// The trainings' times, taking turns, and PyTorch's last run.
struct Turns {
    attune_times: Vec<f64>,
    torch_times: Vec<f64>,
    /// attune's first training after each PyTorch run.
    after_pytorch: Vec<f64>,
    run: Option<PytorchRun>,
}

/// attune and PyTorch take turns, one training each, so a slow moment of the machine falls on
/// both (PyTorch's import and loading are outside its timing).
fn take_turns(
    work: &Workload,
    a: &BenchCalibratedArgs,
    init: &Mlp,
    seed: u64,
    path: &std::path::Path,
) -> anyhow::Result<Turns> {
    let mut turns = Turns { attune_times: Vec::new(), torch_times: Vec::new(), after_pytorch: Vec::new(), run: None };
    for _ in 0..a.repeat {
        // Two trainings a turn: the first right after PyTorch's process ran, the second not.
        for times in [&mut turns.after_pytorch, &mut turns.attune_times] {
            let t = Instant::now();
            let trained = std::thread::scope(|s| {
                s.spawn(|| train_net(init.clone(), work.rows(), &work.pairs, &work.config, seed)).join()
            });
            times.push(t.elapsed().as_secs_f64());
            std::hint::black_box(trained.map_err(|_| anyhow!("the training thread panicked"))?);
        }
        let result = run_pytorch(a, path)?;
        turns.torch_times.extend_from_slice(&result.times_s);
        turns.run = Some(result);
    }
    Ok(turns)
}

/// attune's training curve, and both networks' test MSE, evaluated by attune and normalised over
/// the training states as a study does.
fn test_mse(work: &Workload, init: &Mlp, seed: u64, torch_params: Vec<f32>) -> (Vec<f32>, f64, f64) {
    let (net, curve) = train_net(init.clone(), work.rows(), &work.pairs, &work.config, seed);
    let model = CalibratedFeature::train(
        work.data.inputs,
        2,
        work.rows(),
        work.pairs.clone(),
        String::new(),
        work.config,
        seed,
    );
    let torch_model = CalibratedFeature { net: Mlp { params: torch_params, ..net.clone() }, ..model.clone() };
    let w = attune_learn::InputSpace::CALIBRATED_WIDTH;
    let mut seen: Vec<u32> = work.pairs.iter().flat_map(|p| [p.first, p.second]).collect();
    seen.sort_unstable();
    seen.dedup();
    let seen_rows: Vec<f32> =
        seen.iter().flat_map(|&r| work.rows()[r as usize * w..(r as usize + 1) * w].to_vec()).collect();
    let test = &work.data.split.test;
    let test_rows: Vec<f32> = test.iter().flat_map(|&i| work.rows()[i * w..(i + 1) * w].to_vec()).collect();
    let mse = |mut cf: CalibratedFeature| {
        cf.normalize_over(&seen_rows);
        let v = cf.evaluate_rows(&test_rows);
        test.iter().zip(&v).map(|(&i, &p)| (p as f64 - work.data.table.ground_truth[i][2]).powi(2)).sum::<f64>()
            / v.len().max(1) as f64
    };
    (curve, mse(model), mse(torch_model))
}

/// Networks per second: one network alone (one thread), then K members through
/// `train_ensemble` in a pool of one thread and in a pool of every core, taking turns.
fn ensemble(work: &Workload, k: usize, repeat: usize) -> anyhow::Result<()> {
    use attune_learn::ensemble::{Member, train_ensemble};
    let members: Vec<Member> = (0..k as u64)
        .map(|seed| Member { net: CalibratedFeature::init_net(seed), pairs: work.pairs.clone(), seed })
        .collect();
    let cores = super::default_threads();
    let pools = [1, cores]
        .into_iter()
        .map(|n| rayon::ThreadPoolBuilder::new().num_threads(n).build().map(|p| (n, p)))
        .collect::<Result<Vec<_>, _>>()?;
    let (mut alone, mut together) = (Vec::new(), vec![Vec::new(); pools.len()]);
    // each pool's first ensemble, every one checked against the members trained alone
    let mut first: Vec<Option<Vec<attune_learn::ensemble::Trained>>> = vec![None; pools.len()];
    for _ in 0..repeat {
        let (one, pool) = &pools[0];
        debug_assert_eq!(*one, 1);
        let t = Instant::now();
        std::hint::black_box(pool.install(|| train_once(work, Path::Fused, 0)));
        alone.push(t.elapsed().as_secs_f64());
        for ((times, kept), (_, pool)) in together.iter_mut().zip(&mut first).zip(&pools) {
            let t = Instant::now();
            let trained = pool.install(|| train_ensemble(members.clone(), work.rows(), &work.config));
            times.push(t.elapsed().as_secs_f64());
            kept.get_or_insert(trained);
        }
    }
    for ((threads, _), trained) in pools.iter().zip(first) {
        let trained = trained.ok_or_else(|| anyhow!("no ensemble was trained"))?;
        for (seed, member) in trained.iter().enumerate() {
            if member.net != train_once(work, Path::Fused, seed as u64) {
                bail!(
                    "ensemble member {seed} ({threads} threads) differs from the network trained alone from seed {seed}"
                );
            }
        }
    }
    let (one, _) = summary(&mut alone);
    println!(
        "calibrated feature (24-32-32-32-1), M = {}, {} epochs, batch {}: an ensemble of {k} (seeds 0..{k}, the same answers), {repeat} runs each",
        work.pairs.len(),
        work.config.epochs,
        work.config.batch
    );
    println!("| training | threads | median (ms) | networks per second | against one network |");
    println!("|---|---|---|---|---|");
    println!("| one network | 1 | {:.1} | {:.1} | 1.00x |", one * 1e3, 1.0 / one);
    for (times, (n, _)) in together.iter_mut().zip(&pools) {
        let (median, _) = summary(times);
        let rate = k as f64 / median;
        println!("| ensemble of {k} | {n} | {:.1} | {rate:.1} | {:.2}x |", median * 1e3, rate * one);
    }
    println!("every member is bit for bit the network trained alone from its seed");
    Ok(())
}
