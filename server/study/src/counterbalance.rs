//! Counterbalancing (Appendix D.1): which round order a participant gets, and in which order they
//! see the unlabeled models of each round.
//!
//! Participants are numbered in join order. Participant `p` takes round order `p mod R` (R round
//! orders; the paper's two: `human` first or `stove` first) and slot `s = p div R` within it.
//! Models: a round with three models (the familiarization round: base, 25, 50) uses all 3! = 6
//! orders, slot `s` taking order `s mod 6`, so over 12 participants each order appears twice, once
//! per round order. Rounds with four models (base, 25, 50, 100) take their orders from three
//! balanced (Williams) Latin squares, 12 distinct orders in which every model sits in every
//! position three times; slot `s` and the round's place `k` among the four-model rounds pick order
//! `(2 s + k) mod 12`: unique within a round-order condition for up to six participants, reused
//! across the two conditions. Other model counts rotate a cyclic Latin square.

use crate::protocol::{ModelVariant, Protocol, RoundId};

/// A participant's assigned condition.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Condition {
    /// The participant's number in join order (0-based).
    pub participant: u32,
    /// Index into the protocol's round orders.
    pub round_order_index: usize,
    /// The rounds in the order this participant does them (indices into `rounds`).
    pub round_order: Vec<usize>,
    /// For each round (protocol index), the models in the order they are shown.
    pub model_orders: Vec<Vec<ModelVariant>>,
}

/// A participant's condition as stored with them and shown to researchers: round ids and model
/// names in the participant's order, so that the record reads without the protocol's indices.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ConditionNames {
    /// Round ids in the order the participant does them.
    pub round_order: Vec<RoundId>,
    /// Per round (in protocol order), the models in the order they are shown.
    pub model_orders: Vec<Vec<ModelVariant>>,
}

impl ConditionNames {
    /// The names of `condition` under `protocol`.
    pub fn of(protocol: &Protocol, condition: &Condition) -> ConditionNames {
        ConditionNames {
            round_order: condition.round_order.iter().map(|&r| protocol.rounds[r].id.clone()).collect(),
            model_orders: condition.model_orders.clone(),
        }
    }
}

/// The three 4x4 Williams squares: each row is an order of model indices 0..4.
const FOUR: [[usize; 4]; 12] = [
    [0, 1, 3, 2],
    [1, 2, 0, 3],
    [2, 3, 1, 0],
    [3, 0, 2, 1],
    [0, 2, 3, 1],
    [2, 1, 0, 3],
    [1, 3, 2, 0],
    [3, 0, 1, 2],
    [0, 3, 1, 2],
    [3, 2, 0, 1],
    [2, 1, 3, 0],
    [1, 0, 2, 3],
];

const THREE: [[usize; 3]; 6] = [[0, 1, 2], [0, 2, 1], [1, 0, 2], [1, 2, 0], [2, 0, 1], [2, 1, 0]];

impl Condition {
    /// The condition of participant `p`.
    pub fn assign(protocol: &Protocol, p: u32) -> Condition {
        let orders = protocol.round_orders.len().max(1);
        let round_order_index = p as usize % orders;
        let slot = p as usize / orders;
        let round_order = protocol.round_orders[round_order_index].clone();
        let mut four_seen = 0;
        let mut model_orders = vec![Vec::new(); protocol.rounds.len()];
        for &r in &round_order {
            let models = protocol.rounds[r].models();
            let order: Vec<usize> = match models.len() {
                3 => THREE[slot % 6].to_vec(),
                4 => {
                    let o = FOUR[(2 * slot + four_seen) % 12].to_vec();
                    four_seen += 1;
                    o
                }
                n => (0..n).map(|i| (i + slot) % n).collect(),
            };
            model_orders[r] = order.into_iter().map(|i| models[i]).collect();
        }
        Condition { participant: p, round_order_index, round_order, model_orders }
    }

    /// The reward whose behaviour this participant sees first in context `context` of reward
    /// round `round`: alternated from context to context, and the other way round for the next
    /// participant, so each context is seen calibrated-first by half of every two participants
    /// and nobody can learn that "Behaviour 1" is always the same reward.
    pub fn shown_first(&self, round: usize, context: usize) -> crate::step_payload::RewardVariant {
        use crate::step_payload::RewardVariant;
        if (self.participant as usize + round + context).is_multiple_of(2) {
            RewardVariant::Calibrated
        } else {
            RewardVariant::Comparison
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashSet;

    fn hri26() -> Protocol {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../studies/hri26.toml");
        Protocol::load(&path).unwrap()
    }

    #[test]
    fn behaviours_are_shown_in_an_order_balanced_over_participants_and_alternated_over_contexts() {
        use crate::step_payload::RewardVariant;
        let p = hri26();
        for context in 0..4 {
            let first: Vec<RewardVariant> = (0..10).map(|n| Condition::assign(&p, n).shown_first(0, context)).collect();
            let calibrated = first.iter().filter(|&&v| v == RewardVariant::Calibrated).count();
            assert_eq!(calibrated, 5, "context {context}: half of the participants see calibrated first");
        }
        let one = Condition::assign(&p, 4);
        assert_ne!(one.shown_first(0, 0), one.shown_first(0, 1), "alternated within a participant");
    }

    #[test]
    fn the_williams_squares_are_twelve_distinct_balanced_orders() {
        let distinct: HashSet<_> = FOUR.iter().collect();
        assert_eq!(distinct.len(), 12);
        for pos in 0..4 {
            for model in 0..4 {
                assert_eq!(FOUR.iter().filter(|o| o[pos] == model).count(), 3, "model {model} at {pos}");
            }
        }
        for square in FOUR.chunks(4) {
            // each model directly follows each other model exactly once in a Williams square
            let mut follows = HashSet::new();
            for row in square {
                for w in row.windows(2) {
                    assert!(follows.insert((w[0], w[1])), "{square:?}");
                }
            }
            assert_eq!(follows.len(), 12);
        }
    }

    #[test]
    fn twelve_participants_are_balanced_as_appendix_d1_describes() {
        let p = hri26();
        let conditions: Vec<Condition> = (0..12).map(|i| Condition::assign(&p, i)).collect();
        // half teach human first, half stove first
        assert_eq!(conditions.iter().filter(|c| c.round_order == vec![0, 1, 2]).count(), 6);
        assert_eq!(conditions.iter().filter(|c| c.round_order == vec![0, 2, 1]).count(), 6);
        // familiarization: all six orders, each twice, once per round-order condition
        for order in THREE {
            let models = p.rounds[0].models();
            let want: Vec<_> = order.iter().map(|&i| models[i]).collect();
            let who: Vec<usize> =
                conditions.iter().filter(|c| c.model_orders[0] == want).map(|c| c.round_order_index).collect();
            assert_eq!(who.len(), 2, "{want:?}");
            assert_ne!(who[0], who[1]);
        }
        // experimental rounds: within a condition, the 12 orders (6 participants x 2 rounds) are unique
        for cond in 0..2 {
            let mut seen = HashSet::new();
            for c in conditions.iter().filter(|c| c.round_order_index == cond) {
                for r in [1, 2] {
                    assert!(seen.insert(c.model_orders[r].clone()), "participant {} round {r}", c.participant);
                }
            }
            assert_eq!(seen.len(), 12);
        }
        // every participant sees every model of every round exactly once
        for c in &conditions {
            for (r, round) in p.rounds.iter().enumerate() {
                let mut got = c.model_orders[r].clone();
                got.sort();
                let mut want = round.models();
                want.sort();
                assert_eq!(got, want);
            }
        }
    }
}
