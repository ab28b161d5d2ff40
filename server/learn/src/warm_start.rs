//! Start from the crowd, finish with the person: a population calibrated feature trained on
//! earlier participants' answers to a round, and a person's feature warm-started from it.
//!
//! The paper's post-hoc analysis (Appendix D) found that half of its participants shared one
//! general contextual preference per feature, and its discussion proposes warm-starting from
//! crowdsourced data and refining per person. A [`PopulationPrior`] is that crowd: a calibrated
//! feature trained on the pooled answers of the participants given, never including the person
//! it will start (leave-self-out), and versioned by a digest of exactly which answers made it, so
//! that a model trained from it can say which prior it started from.
//!
//! Three ways of starting a person from the crowd are built, and [`experiment`] compares them
//! ([`PriorKind`]): from the population feature's network (pre-training), from a network
//! meta-learned so that a few of one person's answers adapt it (Reptile), or from the population
//! network with the population's judgements of pairs as soft pseudo-answers beside the person's
//! own (a prior over the network's outputs, which the person's answers outweigh as they add up).

pub mod experiment;

use crate::calibrated::{CalibratedFeature, InputSpace};
use crate::nn::Mlp;
use crate::preference::{Pair, TrainConfig};
use rand::seq::SliceRandom;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

/// How a person's feature starts from the crowd.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PriorKind {
    /// Fine-tuned from the population feature's network on the person's answers alone.
    Pretrained,
    /// Fine-tuned from an initialisation meta-learned over the crowd (Reptile: adapt to one
    /// earlier participant's answers, step toward the adapted weights, next participant): a
    /// starting point from which a few answers go far, rather than the crowd's average.
    Meta,
    /// Fine-tuned from the population network on the person's answers plus pairs of
    /// crowd-asked states labelled with the population feature's own probability of each order
    /// (a prior over the network's outputs): the crowd speaks as [`OUTPUT_PRIOR_PAIRS`] soft
    /// answers less one for each answer of the person's, so that it steadies the first few
    /// answers (fine-tuned on five answers alone, a network forgets much of what it started
    /// from) and yields to the person answer by answer.
    Outputs,
}

impl PriorKind {
    /// Every kind, in the order they are described.
    pub const ALL: [PriorKind; 3] = [PriorKind::Pretrained, PriorKind::Meta, PriorKind::Outputs];

    /// The name used in protocols and results.
    pub fn name(self) -> &'static str {
        match self {
            PriorKind::Pretrained => "pretrained",
            PriorKind::Meta => "meta",
            PriorKind::Outputs => "outputs",
        }
    }

    /// The kind named `name`.
    pub fn from_name(name: &str) -> Option<PriorKind> {
        PriorKind::ALL.into_iter().find(|k| k.name() == name)
    }
}

impl std::fmt::Display for PriorKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Pseudo-answers the population speaks with in a [`PriorKind::Outputs`] warm start of a person
/// who has not answered yet; each answer of theirs takes one away. Tried in exploratory runs of
/// the warm-start sweep against fixed counts (30, 60, 100, 150), which held people with a
/// variant preference back once they had answered many queries.
pub const OUTPUT_PRIOR_PAIRS: usize = 100;

/// Passes of meta-learning over the crowd ([`PriorKind::Meta`]).
const META_PASSES: usize = 2;
/// Epochs of each inner adaptation to one participant.
const META_INNER_EPOCHS: usize = 100;
/// The meta step at the first participant, decaying linearly to a tenth of it at the last.
const META_STEP: f32 = 0.5;

/// One earlier participant's labelled comparisons in a round, as rows of the round's dataset.
#[derive(Clone, Debug, PartialEq)]
pub struct Contribution {
    /// Who answered (the study's participant number or any id stable within the dataset).
    pub participant: String,
    /// Their answers.
    pub pairs: Vec<Pair>,
}

/// Which answers a population prior was trained on.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct PriorProvenance {
    /// The participants whose answers it pools, sorted.
    pub participants: Vec<String>,
    /// Their answers in all.
    pub answers: usize,
    /// The participant left out (the person the prior will start), if any.
    pub left_out: Option<String>,
    /// SHA-256 (hex) of the participants, their answers, the dataset, the seed and the
    /// optimiser: equal versions, equal priors.
    pub version: String,
}

/// A population calibrated feature: what the crowd taught, and who the crowd was.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PopulationPrior {
    /// The feature trained on the pooled answers.
    pub feature: CalibratedFeature,
    /// How persons start from it.
    pub kind: PriorKind,
    /// The network persons start from: the population feature's for [`PriorKind::Pretrained`]
    /// and [`PriorKind::Outputs`], the meta-learned one for [`PriorKind::Meta`].
    pub start: Mlp,
    /// Which answers.
    pub provenance: PriorProvenance,
}

/// Why no prior could be trained.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum WarmStartError {
    /// Nobody's answers remain to pool.
    #[error("no earlier participant's answers to train a population prior from{}", left_out.as_ref().map(|p| format!(" once participant `{p}` is left out")).unwrap_or_default())]
    NoContributions {
        /// The participant left out.
        left_out: Option<String>,
    },
    /// One participant was given twice: their answers would count double.
    #[error("participant `{0}` is given twice; each participant's answers count once")]
    Duplicate(String),
}

impl PopulationPrior {
    /// Trains the population feature `feature` on the answers of every participant in
    /// `contributions` but `leave_out`, over `rows` (the round's dataset, named `dataset`), and
    /// the start of `kind`. The order of `contributions` does not matter: they are pooled in
    /// participant order.
    #[allow(clippy::too_many_arguments)]
    pub fn train(
        kind: PriorKind,
        inputs: InputSpace,
        feature: usize,
        rows: &[f32],
        contributions: &[Contribution],
        leave_out: Option<&str>,
        dataset: String,
        config: TrainConfig,
        seed: u64,
    ) -> Result<PopulationPrior, WarmStartError> {
        let kept = pooled(contributions, leave_out)?;
        let pairs: Vec<Pair> = kept.iter().flat_map(|c| c.pairs.iter().copied()).collect();
        let version = version(kind, &kept, &dataset, &config, seed);
        let provenance = PriorProvenance {
            participants: kept.iter().map(|c| c.participant.clone()).collect(),
            answers: pairs.len(),
            left_out: leave_out.map(str::to_string),
            version,
        };
        let feature = CalibratedFeature::train(inputs, feature, rows, pairs, dataset, config, seed);
        let start = match kind {
            PriorKind::Meta => meta_learn(&feature.net, rows, &kept, config, seed),
            PriorKind::Pretrained | PriorKind::Outputs => feature.net.clone(),
        };
        Ok(PopulationPrior { feature, kind, start, provenance })
    }

    /// The version [`PopulationPrior::train`] would give these arguments, without training:
    /// to look a prior up before training it again.
    pub fn version_of(
        kind: PriorKind,
        contributions: &[Contribution],
        leave_out: Option<&str>,
        dataset: &str,
        config: TrainConfig,
        seed: u64,
    ) -> Result<String, WarmStartError> {
        Ok(version(kind, &pooled(contributions, leave_out)?, dataset, &config, seed))
    }

    /// A person's feature started from this prior and trained on their own `pairs` (rows of
    /// the prior's dataset), as its [`PriorKind`] says: with no answers, the population feature
    /// itself (what the crowd knows is the best guess about someone who said nothing). The
    /// model's provenance names the prior's version and keeps only the person's own answers.
    pub fn warm_start(&self, rows: &[f32], pairs: Vec<Pair>, config: TrainConfig, seed: u64) -> CalibratedFeature {
        let f = &self.feature;
        let mut person = if pairs.is_empty() {
            CalibratedFeature {
                provenance: crate::calibrated::Provenance {
                    pairs: Vec::new(),
                    seed,
                    config,
                    loss_curve: Vec::new(),
                    ..f.provenance.clone()
                },
                ..f.clone()
            }
        } else {
            let own = pairs.len();
            let mut trained_on = pairs;
            if self.kind == PriorKind::Outputs {
                trained_on.extend(self.pseudo_answers(rows, own, seed));
            }
            let mut person = CalibratedFeature::train_from(
                self.start.clone(),
                f.inputs,
                f.feature,
                rows,
                trained_on,
                f.provenance.dataset.clone(),
                config,
                seed,
            );
            person.provenance.pairs.truncate(own);
            person
        };
        person.provenance.warm_start = Some(self.provenance.version.clone());
        person
    }

    /// [`OUTPUT_PRIOR_PAIRS`] less `own` pairs of states the crowd was asked about, drawn from
    /// `seed`, each labelled with the population feature's probability that the first is
    /// preferred.
    fn pseudo_answers(&self, rows: &[f32], own: usize, seed: u64) -> Vec<Pair> {
        let mut states: Vec<u32> = self.feature.provenance.pairs.iter().flat_map(|p| [p.first, p.second]).collect();
        states.sort_unstable();
        states.dedup();
        if states.len() < 2 {
            return Vec::new();
        }
        let w = InputSpace::CALIBRATED_WIDTH;
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x05ee_d0fc_40d5);
        let pairs: Vec<(u32, u32)> = (0..OUTPUT_PRIOR_PAIRS.saturating_sub(own))
            .map(|_| {
                let a = rng.random_range(0..states.len());
                let mut b = rng.random_range(0..states.len() - 1);
                if b >= a {
                    b += 1;
                }
                (states[a], states[b])
            })
            .collect();
        let x: Vec<f32> = pairs
            .iter()
            .flat_map(|&(a, b)| [a, b])
            .flat_map(|r| rows[r as usize * w..(r as usize + 1) * w].iter().copied())
            .collect();
        crate::ftz::enable_flush_to_zero();
        let z = self.feature.net.predict(&x);
        pairs
            .iter()
            .enumerate()
            .map(|(i, &(first, second))| {
                let p = 1.0 / (1.0 + (z[2 * i + 1] - z[2 * i]).exp());
                // exactly 0.5 is an `equal` answer to the loss, weighted as one; a soft label is not
                let label = if p == 0.5 { 0.5 + f32::EPSILON } else { p };
                Pair { first, second, label, head: 0 }
            })
            .collect()
    }
}

/// The contributions pooled, in participant order: all but `leave_out`'s, each participant once,
/// with at least one answer among them.
fn pooled<'a>(
    contributions: &'a [Contribution],
    leave_out: Option<&str>,
) -> Result<Vec<&'a Contribution>, WarmStartError> {
    let mut kept: Vec<&Contribution> =
        contributions.iter().filter(|c| Some(c.participant.as_str()) != leave_out).collect();
    kept.sort_by(|a, b| a.participant.cmp(&b.participant));
    if let Some(w) = kept.windows(2).find(|w| w[0].participant == w[1].participant) {
        return Err(WarmStartError::Duplicate(w[0].participant.clone()));
    }
    if kept.iter().all(|c| c.pairs.is_empty()) {
        return Err(WarmStartError::NoContributions { left_out: leave_out.map(str::to_string) });
    }
    Ok(kept)
}

/// Reptile over the crowd: from the population network, adapt to each participant's answers in
/// a seeded order for [`META_INNER_EPOCHS`] and move a shrinking step toward the adapted
/// weights, [`META_PASSES`] times.
fn meta_learn(population: &Mlp, rows: &[f32], kept: &[&Contribution], config: TrainConfig, seed: u64) -> Mlp {
    let mut net = population.clone();
    let inner = TrainConfig { epochs: META_INNER_EPOCHS, ..config };
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x3e7a_1ea2_0000);
    let mut order: Vec<usize> = (0..kept.len()).collect();
    let steps = (META_PASSES * kept.len()).max(1);
    let mut t = 0;
    for _ in 0..META_PASSES {
        order.shuffle(&mut rng);
        for &i in &order {
            if kept[i].pairs.is_empty() {
                t += 1;
                continue;
            }
            let (adapted, _) = crate::fused::train_net(net.clone(), rows, &kept[i].pairs, &inner, rng.random());
            let step = META_STEP * (1.0 - 0.9 * t as f32 / steps as f32);
            for (p, q) in net.params.iter_mut().zip(&adapted.params) {
                *p += step * (q - *p);
            }
            t += 1;
        }
    }
    net
}

fn version(kind: PriorKind, kept: &[&Contribution], dataset: &str, config: &TrainConfig, seed: u64) -> String {
    let mut h = Sha256::new();
    let mut part = |bytes: &[u8]| {
        h.update((bytes.len() as u64).to_le_bytes());
        h.update(bytes);
    };
    part(kind.name().as_bytes());
    part(dataset.as_bytes());
    part(&seed.to_le_bytes());
    part(format!("{config:?}").as_bytes());
    for c in kept {
        part(c.participant.as_bytes());
        let answers: Vec<u8> = c
            .pairs
            .iter()
            .flat_map(|p| [p.first.to_le_bytes(), p.second.to_le_bytes(), p.label.to_bits().to_le_bytes()].concat())
            .collect();
        part(&answers);
    }
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Dataset;
    use attune_sim::SimulatedHuman;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    const CONFIG: TrainConfig = TrainConfig { epochs: 100, ..TrainConfig::CALIBRATED_FEATURE };

    fn crowd(data: &Dataset, n: usize, answers: usize) -> Vec<Contribution> {
        (0..n)
            .map(|k| {
                let mut rng = ChaCha8Rng::seed_from_u64(100 + k as u64);
                let pairs = data.feature_queries(2, answers, &SimulatedHuman::default(), &mut rng);
                Contribution { participant: format!("p{k}"), pairs }
            })
            .collect()
    }

    fn prior(data: &Dataset, c: &[Contribution], leave_out: Option<&str>) -> Result<PopulationPrior, WarmStartError> {
        PopulationPrior::train(
            PriorKind::Pretrained,
            data.inputs,
            2,
            &data.table.calibrated_rows[2],
            c,
            leave_out,
            data.describe(),
            CONFIG,
            7,
        )
    }

    #[test]
    fn a_participant_is_never_in_their_own_prior_and_the_prior_says_who_is() {
        let data = Dataset::new(attune_sim::Environment::Block, 600, 1, 2).unwrap();
        let c = crowd(&data, 3, 20);
        let all = prior(&data, &c, None).unwrap();
        assert_eq!(all.provenance.participants, ["p0", "p1", "p2"]);
        assert_eq!(all.provenance.answers, 60);
        let without = prior(&data, &c, Some("p1")).unwrap();
        assert_eq!(without.provenance.participants, ["p0", "p2"]);
        assert_eq!((without.provenance.answers, without.provenance.left_out.as_deref()), (40, Some("p1")));
        // none of p1's answers is among those it was trained on
        let trained = &without.feature.provenance.pairs;
        assert_eq!(trained.len(), 40);
        assert_eq!(trained[..20], c[0].pairs[..], "p0's answers");
        assert_eq!(trained[20..], c[2].pairs[..], "then p2's, p1's left out");
        assert_ne!(all.provenance.version, without.provenance.version);
        // nobody left: said, not trained on nothing
        let alone = prior(&data, &c[1..2], Some("p1")).unwrap_err();
        assert_eq!(alone, WarmStartError::NoContributions { left_out: Some("p1".into()) });
        assert!(alone.to_string().contains("once participant `p1` is left out"), "{alone}");
        let twice = [c[0].clone(), c[0].clone()];
        assert_eq!(prior(&data, &twice, None).unwrap_err(), WarmStartError::Duplicate("p0".into()));
    }

    #[test]
    fn the_same_answers_and_seed_give_the_same_prior_in_any_order() {
        let data = Dataset::new(attune_sim::Environment::Block, 600, 1, 2).unwrap();
        let c = crowd(&data, 3, 15);
        let a = prior(&data, &c, None).unwrap();
        let reversed: Vec<Contribution> = c.iter().rev().cloned().collect();
        let b = prior(&data, &reversed, None).unwrap();
        assert_eq!(a, b, "bit for bit, and the same version");
        let other_seed = PopulationPrior::train(
            PriorKind::Pretrained,
            data.inputs,
            2,
            &data.table.calibrated_rows[2],
            &c,
            None,
            data.describe(),
            CONFIG,
            8,
        )
        .unwrap();
        assert_ne!(a.provenance.version, other_seed.provenance.version);
        assert_ne!(a.feature.net, other_seed.feature.net);
    }

    #[test]
    fn a_warm_start_begins_at_the_prior_and_moves_with_the_persons_answers() {
        let data = Dataset::new(attune_sim::Environment::Block, 600, 1, 2).unwrap();
        let c = crowd(&data, 3, 20);
        let p = prior(&data, &c, Some("p2")).unwrap();
        let rows = &data.table.calibrated_rows[2];
        let none = p.warm_start(rows, Vec::new(), CONFIG, 3);
        assert_eq!(none.evaluate_rows(rows), p.feature.evaluate_rows(rows), "no answers yet: the prior itself");
        assert_eq!(none.provenance.warm_start.as_deref(), Some(p.provenance.version.as_str()));
        assert!(none.provenance.pairs.is_empty(), "trained on none of the person's answers");
        // the left-out person's own answers: trained from the prior's weights, on theirs only
        let own = p.warm_start(rows, c[2].pairs.clone(), CONFIG, 3);
        assert_eq!(own.provenance.pairs, c[2].pairs);
        assert_eq!(own.provenance.warm_start, none.provenance.warm_start);
        assert_ne!(own.net, p.feature.net, "their answers moved it");
        // from scratch on the same answers is another model, and says it started from nothing
        let scratch = CalibratedFeature::train(data.inputs, 2, rows, c[2].pairs.clone(), data.describe(), CONFIG, 3);
        assert_ne!(scratch.net, own.net);
        assert_eq!(scratch.provenance.warm_start, None);
        // stored and read back, a warm-started model still names its prior
        let back = CalibratedFeature::from_json(&own.to_json().unwrap()).unwrap();
        assert_eq!(back.provenance.warm_start, own.provenance.warm_start);
    }
}
