use attune_learn::fused::train_net;
use attune_learn::nn::{Isa, set_isa};
use attune_learn::{Pair, TrainConfig};
use attune_learn::CalibratedFeature;
use rand::{RngExt, SeedableRng};
fn main() {
    let isa = match std::env::args().nth(1).as_deref() { Some("avx2") => Isa::Avx2, Some("base") => Isa::Baseline, _ => Isa::Avx512 };
    let n: usize = std::env::args().nth(2).and_then(|s| s.parse().ok()).unwrap_or(30);
    set_isa(isa);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let rows: Vec<f32> = (0..1000 * 24).map(|_| rng.random_range(0.0..1.0)).collect();
    let pairs: Vec<Pair> = (0..100).map(|_| Pair { first: rng.random_range(0..1000), second: rng.random_range(0..1000), label: [0.0, 0.5, 1.0][rng.random_range(0..3)], head: 0 }).collect();
    let config = TrainConfig::CALIBRATED_FEATURE;
    let mut times = vec![];
    for s in 0..n {
        let t = std::time::Instant::now();
        let (net, _) = train_net(CalibratedFeature::init_net(s as u64), &rows, &pairs, &config, s as u64);
        times.push(t.elapsed().as_secs_f64() * 1e3);
        std::hint::black_box(net);
    }
    times.sort_by(f64::total_cmp);
    println!("{isa:?}: median {:.2} ms, min {:.2}", times[n / 2], times[0]);
}
