//! The descriptive statistics every view of a study uses (the console, the plots, the analysis,
//! the benchmarks), defined once, so that two views of the same numbers cannot disagree.

use serde::{Deserialize, Serialize};

/// The `p` quantile (`0..=1`) of values already sorted ascending, interpolating linearly between
/// the closest ranks (R's type 7, numpy's default): the median of an even count is the mean of the
/// middle two. `None` when there are no values or `p` is outside `0..=1`.
pub fn quantile_sorted(sorted: &[f64], p: f64) -> Option<f64> {
    if sorted.is_empty() || !(0.0..=1.0).contains(&p) {
        return None;
    }
    let at = (sorted.len() - 1) as f64 * p;
    let (lo, hi) = (at.floor() as usize, at.ceil() as usize);
    Some(sorted[lo] + (sorted[hi] - sorted[lo]) * (at - lo as f64))
}

/// The `p` quantile of `values` in any order (see [`quantile_sorted`]).
pub fn quantile(values: &[f64], p: f64) -> Option<f64> {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    quantile_sorted(&v, p)
}

/// The median: the middle value, or the mean of the middle two.
pub fn median(values: &[f64]) -> Option<f64> {
    quantile(values, 0.5)
}

/// Mean and sample standard deviation (n - 1; 0 for one value). `None` when empty.
pub fn mean_sd(values: &[f64]) -> Option<(f64, f64)> {
    if values.is_empty() {
        return None;
    }
    let n = values.len() as f64;
    let m = values.iter().sum::<f64>() / n;
    let var = if values.len() > 1 { values.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0) } else { 0.0 };
    Some((m, var.sqrt()))
}

/// The mean of `values` and its two-sided 95% interval under Student's t with n - 1 degrees of
/// freedom: how the results tables state what a mean over seeds may be. `None` below two values.
pub fn mean_ci95(values: &[f64]) -> Option<(f64, f64, f64)> {
    use statrs::distribution::{ContinuousCDF, StudentsT};
    if values.len() < 2 {
        return None;
    }
    let (mean, sd) = mean_sd(values)?;
    let n = values.len() as f64;
    let t = StudentsT::new(0.0, 1.0, n - 1.0).ok()?.inverse_cdf(0.975);
    let half = t * sd / n.sqrt();
    Some((mean, mean - half, mean + half))
}

/// A summary of a sample, as the console shows response times.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// How many values.
    pub n: usize,
    /// Their mean.
    pub mean: f64,
    /// Their median ([`median`]).
    pub median: f64,
    /// The 90th percentile ([`quantile`]).
    pub p90: f64,
    /// The smallest.
    pub min: f64,
    /// The largest.
    pub max: f64,
}

impl Summary {
    /// The summary of `values`; `None` when there are none.
    pub fn of(values: &[f64]) -> Option<Summary> {
        let mut v = values.to_vec();
        v.sort_by(f64::total_cmp);
        let (mean, _) = mean_sd(&v)?;
        Some(Summary {
            n: v.len(),
            mean,
            median: quantile_sorted(&v, 0.5)?,
            p90: quantile_sorted(&v, 0.9)?,
            min: v[0],
            max: v[v.len() - 1],
        })
    }
}

/// Two-sided exact sign test: the chance of a split at least as uneven as `wins` of `n` when
/// either side is as likely (ties are left out before counting `n`).
pub fn sign_test(wins: usize, n: usize) -> f64 {
    if n == 0 {
        return 1.0;
    }
    let k = wins.min(n - wins.min(n));
    // P(X <= k) for X ~ Binomial(n, 1/2), from the log of each term
    let ln_choose = |n: usize, k: usize| -> f64 { (1..=k).map(|i| ((n - k + i) as f64 / i as f64).ln()).sum() };
    let tail: f64 = (0..=k).map(|i| (ln_choose(n, i) - n as f64 * std::f64::consts::LN_2).exp()).sum();
    (2.0 * tail).min(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_interpolate_between_ranks_as_numpy_does() {
        // numpy.quantile([1, 2, 3, 4], [0, 0.5, 0.9, 1]) = [1, 2.5, 3.7, 4]
        let v = [4.0, 1.0, 3.0, 2.0];
        assert_eq!(median(&v), Some(2.5), "an even count: the mean of the middle two");
        assert!((quantile(&v, 0.9).unwrap() - 3.7).abs() < 1e-12);
        assert_eq!((quantile(&v, 0.0), quantile(&v, 1.0)), (Some(1.0), Some(4.0)));
        assert_eq!(median(&[5.0, 1.0, 3.0]), Some(3.0));
        assert_eq!(median(&[]), None);
        assert_eq!(quantile(&v, 1.5), None);
    }

    #[test]
    fn mean_sd_and_the_summary_agree_with_a_hand_computation() {
        // mean 5, sample variance ((9+1+1+9)/3) = 20/3
        let (m, sd) = mean_sd(&[2.0, 4.0, 6.0, 8.0]).unwrap();
        assert_eq!(m, 5.0);
        assert!((sd - (20.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert_eq!(mean_sd(&[3.0]), Some((3.0, 0.0)));
        assert_eq!(mean_sd(&[]), None);
        let s = Summary::of(&[8.0, 2.0, 6.0, 4.0]).unwrap();
        assert_eq!((s.n, s.mean, s.median, s.min, s.max), (4, 5.0, 5.0, 2.0, 8.0));
        assert!((s.p90 - 7.4).abs() < 1e-12);
        assert_eq!(Summary::of(&[]), None);
    }

    #[test]
    fn a_95_interval_uses_students_t() {
        // n = 6, sd = 1: t(0.975, 5) = 2.5706 (tables), half-width 2.5706 / sqrt(6)
        let v = [-1.0, 1.0, -1.0, 1.0, -1.0, 1.0];
        let (m, lo, hi) = mean_ci95(&v).unwrap();
        let sd = (6.0f64 / 5.0).sqrt();
        assert!(m.abs() < 1e-12);
        assert!((hi - 2.570_581_836 * sd / 6f64.sqrt()).abs() < 1e-6, "{hi}");
        assert!((lo + hi).abs() < 1e-12);
        assert_eq!(mean_ci95(&[1.0]), None);
    }

    #[test]
    fn the_sign_test_is_the_binomial_tail_twice() {
        // 9 of 12: P(X >= 9) = (220 + 66 + 12 + 1) / 4096 = 299 / 4096, doubled
        assert!((sign_test(9, 12) - 598.0 / 4096.0).abs() < 1e-12);
        assert!((sign_test(3, 12) - 598.0 / 4096.0).abs() < 1e-12, "either side");
        assert_eq!(sign_test(6, 12), 1.0);
        assert!((sign_test(12, 12) - 2.0 / 4096.0).abs() < 1e-15);
        assert_eq!(sign_test(0, 0), 1.0);
    }
}
