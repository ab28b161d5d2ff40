//! Start from the crowd, finish with the person: a population calibrated feature trained on
//! earlier participants' answers to a round, and a person's feature warm-started from it.
//!
//! The paper's post-hoc analysis (Appendix D) found that half of its participants shared one
//! general contextual preference per feature, and its discussion proposes warm-starting from
//! crowdsourced data and refining per person. A [`PopulationPrior`] is that crowd: a calibrated
//! feature trained on the pooled answers of the participants given, never including the person
//! it will start (leave-self-out), and versioned by a digest of exactly which answers made it, so
//! that a model trained from it can say which prior it started from.

use crate::calibrated::{CalibratedFeature, InputSpace};
use crate::preference::{Pair, TrainConfig};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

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
    /// `contributions` but `leave_out`, over `rows` (the round's dataset, named `dataset`). The
    /// order of `contributions` does not matter: they are pooled in participant order.
    #[allow(clippy::too_many_arguments)]
    pub fn train(
        inputs: InputSpace,
        feature: usize,
        rows: &[f32],
        contributions: &[Contribution],
        leave_out: Option<&str>,
        dataset: String,
        config: TrainConfig,
        seed: u64,
    ) -> Result<PopulationPrior, WarmStartError> {
        let mut kept: Vec<&Contribution> =
            contributions.iter().filter(|c| Some(c.participant.as_str()) != leave_out).collect();
        kept.sort_by(|a, b| a.participant.cmp(&b.participant));
        if let Some(w) = kept.windows(2).find(|w| w[0].participant == w[1].participant) {
            return Err(WarmStartError::Duplicate(w[0].participant.clone()));
        }
        let pairs: Vec<Pair> = kept.iter().flat_map(|c| c.pairs.iter().copied()).collect();
        if pairs.is_empty() {
            return Err(WarmStartError::NoContributions { left_out: leave_out.map(str::to_string) });
        }
        let version = version(&kept, &dataset, &config, seed);
        let provenance = PriorProvenance {
            participants: kept.iter().map(|c| c.participant.clone()).collect(),
            answers: pairs.len(),
            left_out: leave_out.map(str::to_string),
            version,
        };
        let feature = CalibratedFeature::train(inputs, feature, rows, pairs, dataset, config, seed);
        Ok(PopulationPrior { feature, provenance })
    }

    /// A person's feature started from this prior's network and trained on their own `pairs`
    /// (rows of the prior's dataset): with none, the prior itself. The model's provenance names
    /// the prior's version.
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
            CalibratedFeature::train_from(
                f.net.clone(),
                f.inputs,
                f.feature,
                rows,
                pairs,
                f.provenance.dataset.clone(),
                config,
                seed,
            )
        };
        person.provenance.warm_start = Some(self.provenance.version.clone());
        person
    }
}

fn version(kept: &[&Contribution], dataset: &str, config: &TrainConfig, seed: u64) -> String {
    let mut h = Sha256::new();
    let mut part = |bytes: &[u8]| {
        h.update((bytes.len() as u64).to_le_bytes());
        h.update(bytes);
    };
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
        PopulationPrior::train(data.inputs, 2, &data.table.calibrated_rows[2], c, leave_out, data.describe(), CONFIG, 7)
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
