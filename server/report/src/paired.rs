//! What the paper's sweeps compare arms by: a measure of a learned feature against the ground
//! truth, each seed's value of one arm beside the same seed's of another, and their mean.
//!
//! `attune experiment selection` and `attune experiment warm-start` judge their arms the same
//! way (paired differences over seeds, with 95% intervals from `attune_study::stats`), so the
//! measure and the pairing are here once.

/// What a learned feature is judged by against the ground truth.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Measure {
    /// Test MSE (lower is better).
    Mse,
    /// Spearman's rank correlation (higher is better): the scale-free measure.
    Spearman,
}

impl Measure {
    /// Both, MSE first.
    pub const BOTH: [Measure; 2] = [Measure::Mse, Measure::Spearman];

    /// The measure's value among a point's two.
    pub fn pick(self, mse: f64, spearman: f64) -> f64 {
        match self {
            Measure::Mse => mse,
            Measure::Spearman => spearman,
        }
    }

    /// `x` as a quality that rises as the measure gets better.
    pub fn rising(self, x: f64) -> f64 {
        if self == Measure::Spearman { x } else { -x }
    }

    /// Its name in a summary or on an axis.
    pub fn label(self) -> &'static str {
        match self {
            Measure::Mse => "test MSE",
            Measure::Spearman => "Spearman",
        }
    }

    /// Its name in a file name.
    pub fn file(self) -> &'static str {
        match self {
            Measure::Mse => "mse",
            Measure::Spearman => "spearman",
        }
    }
}

/// The mean, `None` of nothing.
pub fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// (seed, value) pairs in seed order.
pub fn by_seed(values: impl IntoIterator<Item = (u64, f64)>) -> Vec<(u64, f64)> {
    let mut v: Vec<(u64, f64)> = values.into_iter().collect();
    v.sort_by_key(|x| x.0);
    v
}

/// `arm`'s and `base`'s values of each seed both have, in `arm`'s order.
pub fn paired(arm: &[(u64, f64)], base: &[(u64, f64)]) -> Vec<(f64, f64)> {
    arm.iter().filter_map(|&(seed, v)| base.iter().find(|b| b.0 == seed).map(|b| (v, b.1))).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_pair_with_their_own_and_a_measure_rises_as_it_improves() {
        let arm = by_seed([(3, 0.5), (1, 0.25), (2, 0.75)]);
        assert_eq!(arm, [(1, 0.25), (2, 0.75), (3, 0.5)]);
        let base = [(3, 1.0), (1, 0.5)];
        assert_eq!(paired(&arm, &base), [(0.25, 0.5), (0.5, 1.0)], "seed 2 has no partner");
        assert!(Measure::Mse.rising(0.1) > Measure::Mse.rising(0.2), "a lower MSE is better");
        assert!(Measure::Spearman.rising(0.9) > Measure::Spearman.rising(0.2));
        assert_eq!(Measure::Spearman.pick(0.3, 0.8), 0.8);
        assert_eq!(mean(&[1.0, 2.0]), Some(1.5));
        assert_eq!(mean(&[]), None);
    }
}
