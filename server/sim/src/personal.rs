//! Personal contextual preferences: the ways people's preferences in the paper's study varied
//! around the general one (Appendix D, Tables "Grouped preferences"), as transforms of a
//! ground-truth calibrated feature, so that simulated participants can disagree with each other
//! and with the design.
//!
//! The paper found that half of its participants shared one general contextual preference per
//! feature (the ground truth of Appendix C) and the rest held variants: a context below which the
//! feature does not matter ("the spoon and spatula should be fine wherever"), one step between off
//! and on ("if the stove is on at all ..."), a distance past which nothing changes ("past a certain
//! distance it doesn't matter"). A reversed effect is not among them; it is here as the variant no
//! crowd prior should be allowed to impose.

use crate::ground_truth::GroundTruthFeature;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// How one person's preference differs from the general one.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum Variant {
    /// The general preference: the ground truth as defined.
    General,
    /// Below context `threshold` the feature does not matter (the context counts as 0, where the
    /// ground truths are indifferent); from it on, as the general preference.
    ContextThreshold {
        /// The context value from which the feature matters (in (0, 1)).
        threshold: f64,
    },
    /// Any context above 0 counts as the highest: "if it is on at all".
    OnAtAll,
    /// Past a normalised base-feature value `saturation` nothing changes: the value there is
    /// the general preference's at the feature's end of range.
    SaturatesAt {
        /// Where the feature stops mattering (in (0, 1)).
        saturation: f64,
    },
    /// The context's effect the other way round (context `c` read as `1 - c`).
    Reversed,
}

/// One person's calibrated feature: a ground truth and how they differ from it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PersonalTruth {
    /// The ground truth it varies.
    pub feature: GroundTruthFeature,
    /// How.
    pub variant: Variant,
}

impl PersonalTruth {
    /// The person's value for normalised base feature `phi` and context `c` (both in [0, 1]).
    pub fn value(&self, phi: f64, c: f64) -> f64 {
        let (phi, c) = match self.variant {
            Variant::General => (phi, c),
            Variant::ContextThreshold { threshold } => (phi, if c < threshold { 0.0 } else { c }),
            Variant::OnAtAll => (phi, if c > 0.0 { 1.0 } else { 0.0 }),
            Variant::SaturatesAt { saturation } => ((phi / saturation).min(1.0), c),
            Variant::Reversed => (phi, 1.0 - c),
        };
        self.feature.value(phi, c)
    }
}

/// A population's variants for one feature, drawn as the paper's study found them: a share
/// `general` hold the general preference, the others one of the paper's variants (threshold,
/// on-at-all, saturation; parameters drawn uniformly from the middle of their range) or, with
/// probability `reversed` among them, the reversed effect. Seeded: the same seed, the same people.
pub fn population(n: usize, general: f64, reversed: f64, seed: u64) -> Vec<Variant> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            if rng.random::<f64>() < general {
                return Variant::General;
            }
            if rng.random::<f64>() < reversed {
                return Variant::Reversed;
            }
            match rng.random_range(0..3) {
                0 => Variant::ContextThreshold { threshold: rng.random_range(0.25..0.75) },
                1 => Variant::OnAtAll,
                _ => Variant::SaturatesAt { saturation: rng.random_range(0.4..0.8) },
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use GroundTruthFeature as G;

    fn truth(variant: Variant) -> PersonalTruth {
        PersonalTruth { feature: G::Stove, variant }
    }

    #[test]
    fn the_general_variant_is_the_ground_truth() {
        for (phi, c) in [(0.1, 0.9), (0.5, 0.5), (0.9, 0.3)] {
            assert_eq!(truth(Variant::General).value(phi, c), G::Stove.value(phi, c));
        }
    }

    #[test]
    fn each_variant_changes_what_the_paper_says_it_changes() {
        // below the threshold the stove does not matter (the ground truth is 1 at heat 0)
        let t = truth(Variant::ContextThreshold { threshold: 0.5 });
        assert_eq!(t.value(0.2, 0.3), 1.0);
        assert_eq!(t.value(0.2, 0.8), G::Stove.value(0.2, 0.8));
        // on at all: a warm stove is as bad as the hottest
        assert_eq!(truth(Variant::OnAtAll).value(0.6, 0.1), G::Stove.value(0.6, 1.0));
        assert_eq!(truth(Variant::OnAtAll).value(0.6, 0.0), 1.0);
        // past the saturation distance, as far as it gets
        let s = truth(Variant::SaturatesAt { saturation: 0.5 });
        assert_eq!(s.value(0.7, 0.9), G::Stove.value(1.0, 0.9));
        assert_eq!(s.value(0.25, 0.9), G::Stove.value(0.5, 0.9));
        // reversed: the coldest stove is treated as the hottest
        assert_eq!(truth(Variant::Reversed).value(0.4, 0.0), G::Stove.value(0.4, 1.0));
    }

    #[test]
    fn a_population_is_seeded_and_about_as_general_as_asked() {
        let a = population(400, 0.5, 0.0, 7);
        assert_eq!(a, population(400, 0.5, 0.0, 7));
        assert_ne!(a, population(400, 0.5, 0.0, 8));
        let general = a.iter().filter(|v| **v == Variant::General).count();
        assert!((170..=230).contains(&general), "{general} of 400 general at a half");
        assert!(!a.contains(&Variant::Reversed), "no reversed effect unless asked");
        assert!(population(400, 0.0, 1.0, 7).iter().all(|v| *v == Variant::Reversed));
    }
}
