//! Ensembles: K networks trained on the same answers (each with its own seed, or its own
//! bootstrap of them), as active query selection retrains them whenever answers arrive.
//!
//! Each member is trained by the single-network step ([`crate::fused::train_net`]), so a member is
//! bit for bit the network trained alone from its seed, and the members are dealt to the cores
//! of the current rayon pool. On one core there is little to share: the members' weights
//! differ, so their multiplies and adds are their own, and what they could share (the gathered
//! batch, loop counters) is a small part of a step. Interleaving the members in the lanes of a
//! vector, so that a load served eight networks, measured 0.71x of training them in turn and
//! was removed. What an ensemble buys is the cores: one network's step on a batch of 64
//! rows is too small to split across threads (the threads would meet every few microseconds),
//! K members are not.

use crate::nn::Mlp;
use crate::preference::{Pair, TrainConfig};

/// One member of an ensemble: its initial network, its answers and its seed (minibatch order).
#[derive(Clone, Debug)]
pub struct Member {
    /// The network before training.
    pub net: Mlp,
    /// The answers it learns from (the same for every member, or a bootstrap of them).
    pub pairs: Vec<Pair>,
    /// Seed of its minibatch order.
    pub seed: u64,
}

/// A trained member: the network and the mean minibatch loss of every epoch.
#[derive(Clone, Debug, PartialEq)]
pub struct Trained {
    /// The trained network.
    pub net: Mlp,
    /// The mean minibatch loss of every epoch.
    pub loss_curve: Vec<f32>,
}

/// Trains every member over `rows` with `config`, side by side on the cores of the current rayon
/// pool (the global one unless called inside `ThreadPool::install`); the results come back in
/// the members' order and do not depend on the number of threads.
pub fn train_ensemble(members: Vec<Member>, rows: &[f32], config: &TrainConfig) -> Vec<Trained> {
    use rayon::prelude::*;
    members
        .into_par_iter()
        // one member per task: a member is milliseconds of work, far above rayon's cost per task
        .with_max_len(1)
        .map(|m| {
            let (net, loss_curve) = crate::fused::train_net(m.net, rows, &m.pairs, config, m.seed);
            Trained { net, loss_curve }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::CalibratedFeature;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn problem() -> (Vec<f32>, Vec<Pair>) {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let rows: Vec<f32> = (0..200 * 24).map(|_| rng.random_range(0.0..1.0)).collect();
        let pairs = (0..45)
            .map(|_| Pair {
                first: rng.random_range(0..200),
                second: rng.random_range(0..200),
                label: [0.0, 0.5, 1.0][rng.random_range(0..3)],
                head: 0,
            })
            .collect();
        (rows, pairs)
    }

    #[test]
    fn every_member_is_the_network_trained_alone_from_its_seed_on_any_thread_count() {
        let (rows, pairs) = problem();
        let config = TrainConfig { epochs: 30, ..TrainConfig::CALIBRATED_FEATURE };
        // members with their own seeds on the same answers, and one on a bootstrap
        let mut members: Vec<Member> = (0..7u64)
            .map(|k| Member { net: CalibratedFeature::init_net(100 + k), pairs: pairs.clone(), seed: 100 + k })
            .collect();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let bootstrap: Vec<Pair> = (0..pairs.len()).map(|_| pairs[rng.random_range(0..pairs.len())]).collect();
        members.push(Member { net: CalibratedFeature::init_net(9), pairs: bootstrap, seed: 9 });
        let alone: Vec<Trained> = members
            .iter()
            .map(|m| {
                let (net, loss_curve) = crate::fused::train_net(m.net.clone(), &rows, &m.pairs, &config, m.seed);
                Trained { net, loss_curve }
            })
            .collect();
        for threads in [1, 2, 3] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("a thread pool");
            let together = pool.install(|| train_ensemble(members.clone(), &rows, &config));
            assert_eq!(together.len(), alone.len());
            for (k, (t, a)) in together.iter().zip(&alone).enumerate() {
                assert!(t.net.params == a.net.params, "{threads} threads: member {k} differs from training it alone");
                assert_eq!(t.loss_curve, a.loss_curve, "{threads} threads: member {k}'s loss curve");
            }
        }
        // the members did not all learn the same network
        assert!(alone[0].net.params != alone[1].net.params);
    }
}
