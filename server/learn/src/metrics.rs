//! The paper's metrics: calibrated-feature MSE, reward accuracy and induced-trajectory reward.

/// Mean squared error between predictions and ground truth.
pub fn mse(predicted: &[f32], truth: &[f64]) -> f64 {
    let n = predicted.len().min(truth.len()).max(1);
    predicted.iter().zip(truth).map(|(&p, &t)| (p as f64 - t).powi(2)).sum::<f64>() / n as f64
}

/// Win rate of a learned reward over state pairs: the fraction of pairs ordered as the ground
/// truth orders them. Pairs the ground truth cannot order (equal values) are left out; `None`
/// when no pair is left.
pub fn reward_accuracy(learned: &[f32], truth: &[f64], pairs: &[(usize, usize)]) -> Option<f64> {
    let mut scored = 0usize;
    let mut agree = 0usize;
    for &(a, b) in pairs {
        let dt = truth[a] - truth[b];
        if dt == 0.0 {
            continue;
        }
        scored += 1;
        let dl = learned[a] - learned[b];
        if (dl > 0.0) == (dt > 0.0) && dl != 0.0 {
            agree += 1;
        }
    }
    (scored > 0).then(|| agree as f64 / scored as f64)
}

/// Induced-trajectory reward of one set: the ground-truth reward of the trajectory the learned
/// reward ranks first, min-max normalised within the set (1 = the best trajectory of the set).
/// `learned` and `truth` hold one return per trajectory.
pub fn induced_trajectory_reward(learned: &[f64], truth: &[f64]) -> Option<f64> {
    let best = learned.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1))?.0;
    let lo = truth.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = truth.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    Some(if hi > lo { (truth[best] - lo) / (hi - lo) } else { 1.0 })
}

/// How many queries a learning curve needs to reach `target`, interpolated linearly between
/// the budgets it was measured at (`curve`: (queries, value), queries increasing): the first
/// crossing. `None` if it never reaches it within the curve. The query-savings factor of a
/// method over another is the other's budget over this.
pub fn queries_to_reach(curve: &[(usize, f64)], target: f64) -> Option<f64> {
    let first = curve.first()?;
    if first.1 >= target {
        return Some(first.0 as f64);
    }
    curve.windows(2).find_map(|w| {
        let ((m0, v0), (m1, v1)) = (w[0], w[1]);
        (v1 >= target && v0 < target).then(|| m0 as f64 + (target - v0) / (v1 - v0) * (m1 - m0) as f64)
    })
}

/// Ranks of `values` from 1, ties sharing their mean rank (as Spearman's coefficient needs).
fn mean_ranks(values: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..values.len()).collect();
    order.sort_by(|&a, &b| values[a].total_cmp(&values[b]));
    let mut ranks = vec![0.0; values.len()];
    let mut i = 0;
    while i < order.len() {
        let mut j = i + 1;
        while j < order.len() && values[order[j]] == values[order[i]] {
            j += 1;
        }
        // positions i..j (0-based) share ranks i+1..=j: their mean
        let rank = (i + j + 1) as f64 / 2.0;
        for &k in &order[i..j] {
            ranks[k] = rank;
        }
        i = j;
    }
    ranks
}

/// Spearman's rank correlation between predictions and ground truth: the Pearson correlation of
/// their mean ranks. Comparisons identify a feature only up to a monotone rescaling, and this is
/// blind to one. `None` when either side is constant or there are fewer than two values.
pub fn spearman(predicted: &[f32], truth: &[f64]) -> Option<f64> {
    let n = predicted.len().min(truth.len());
    if n < 2 {
        return None;
    }
    let p = mean_ranks(&predicted[..n].iter().map(|&x| f64::from(x)).collect::<Vec<_>>());
    let t = mean_ranks(&truth[..n]);
    let mean = (n as f64 + 1.0) / 2.0;
    let (mut cov, mut vp, mut vt) = (0.0, 0.0, 0.0);
    for (a, b) in p.iter().zip(&t) {
        cov += (a - mean) * (b - mean);
        vp += (a - mean).powi(2);
        vt += (b - mean).powi(2);
    }
    (vp > 0.0 && vt > 0.0).then(|| cov / (vp * vt).sqrt())
}

/// Mean squared error of the best monotone (non-decreasing) map from predictions to ground truth:
/// the isotonic regression of the truth on the predictions (pool adjacent violators), tied
/// predictions sharing one fitted value. The part of the MSE that a monotone rescaling, which
/// comparisons cannot identify, could not remove: what is left is the feature's shape.
pub fn fitted_mse(predicted: &[f32], truth: &[f64]) -> f64 {
    let n = predicted.len().min(truth.len());
    if n == 0 {
        return 0.0;
    }
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| predicted[a].total_cmp(&predicted[b]));
    // Blocks of (sum, count, sum of squares); tied predictions start in one block.
    let mut blocks: Vec<(f64, f64, f64)> = Vec::with_capacity(n);
    let mut i = 0;
    while i < n {
        let mut block = (0.0, 0.0, 0.0);
        let mut j = i;
        while j < n && predicted[order[j]] == predicted[order[i]] {
            let t = truth[order[j]];
            block = (block.0 + t, block.1 + 1.0, block.2 + t * t);
            j += 1;
        }
        blocks.push(block);
        while blocks.len() > 1 {
            let (b, a) = (blocks[blocks.len() - 1], blocks[blocks.len() - 2]);
            if a.0 / a.1 <= b.0 / b.1 {
                break;
            }
            blocks.pop();
            let last = blocks.len() - 1;
            blocks[last] = (a.0 + b.0, a.1 + b.1, a.2 + b.2);
        }
        i = j;
    }
    // Within a block fitted at its mean, the squared error is the sum of squares less sum^2/count.
    blocks.iter().map(|&(s, c, q)| (q - s * s / c).max(0.0)).sum::<f64>() / n as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn queries_to_reach_interpolates_the_first_crossing() {
        let curve = [(0, 0.5), (5, 0.70), (10, 0.80), (20, 0.85), (50, 0.90)];
        assert_eq!(queries_to_reach(&curve, 0.75), Some(7.5), "halfway from 0.70 at 5 to 0.80 at 10");
        assert_eq!(queries_to_reach(&curve, 0.80), Some(10.0));
        assert!((queries_to_reach(&curve, 0.87).unwrap() - 32.0).abs() < 1e-9, "20 + 0.02 / 0.05 x 30");
        assert_eq!(queries_to_reach(&curve, 0.95), None, "never reached within 50");
        assert_eq!(queries_to_reach(&curve, 0.4), Some(0.0));
        // a dip does not count as reaching: the first crossing from below
        let dip = [(0, 0.5), (5, 0.8), (10, 0.7), (20, 0.9)];
        assert!((queries_to_reach(&dip, 0.75).unwrap() - 0.25 / 0.3 * 5.0).abs() < 1e-9);
        assert_eq!(queries_to_reach(&[], 0.5), None);
    }

    #[test]
    fn metrics_by_hand() {
        assert!((mse(&[1.0, 0.0], &[0.5, 0.5]) - 0.25).abs() < 1e-12);
        let truth = [0.0, 1.0, 2.0, 2.0];
        let learned = [0.0f32, 2.0, 1.0, 5.0];
        // (0,1) agree, (1,2) disagree, (2,3) tie in truth (skipped), (0,3) agree
        assert_eq!(reward_accuracy(&learned, &truth, &[(0, 1), (1, 2), (2, 3), (0, 3)]), Some(2.0 / 3.0));
        assert_eq!(reward_accuracy(&learned, &truth, &[(2, 3)]), None);
        // a learned tie counts as wrong
        assert_eq!(reward_accuracy(&[1.0, 1.0], &[0.0, 1.0], &[(0, 1)]), Some(0.0));
        // the learned reward picks trajectory 2, whose true return is 3 in [1, 5]: 0.5
        assert_eq!(induced_trajectory_reward(&[0.1, 0.2, 0.9], &[5.0, 1.0, 3.0]), Some(0.5));
        assert_eq!(induced_trajectory_reward(&[], &[]), None);
    }

    #[test]
    fn spearman_and_the_monotone_fit_by_hand() {
        // a monotone rescaling changes neither
        let truth = [0.1, 0.4, 0.2, 0.9, 0.5];
        let squashed: Vec<f32> = truth.iter().map(|&t| (t * t * t) as f32).collect();
        assert!((spearman(&squashed, &truth).unwrap() - 1.0).abs() < 1e-12);
        assert!(fitted_mse(&squashed, &truth) < 1e-12);
        assert!(mse(&squashed, &truth) > 0.01, "while the plain MSE punishes it");
        let reversed: Vec<f32> = truth.iter().map(|&t| -t as f32).collect();
        assert!((spearman(&reversed, &truth).unwrap() + 1.0).abs() < 1e-12);
        // ties share their mean rank: ranks p = (1.5, 1.5, 3, 4), t = (1, 2, 3, 4);
        // pearson of those = 0.9486832980505138 (scipy.stats.spearmanr gives the same)
        let r = spearman(&[0.0, 0.0, 1.0, 2.0], &[1.0, 2.0, 3.0, 4.0]).unwrap();
        assert!((r - 0.9486832980505138).abs() < 1e-12, "{r}");
        assert_eq!(spearman(&[1.0, 1.0], &[0.0, 1.0]), None, "a constant prediction has no ranks");
        // isotonic fit of truth (3, 1, 2) on increasing predictions: pool to (2, 2, 2) -> errors 1, 1, 0
        assert!((fitted_mse(&[0.0, 1.0, 2.0], &[3.0, 1.0, 2.0]) - 2.0 / 3.0).abs() < 1e-12);
        // (1, 3, 2): pool the last two to 2.5 -> errors 0, 0.25, 0.25
        assert!((fitted_mse(&[0.0, 1.0, 2.0], &[1.0, 3.0, 2.0]) - 0.5 / 3.0).abs() < 1e-12);
        // tied predictions get one value: truth 0 and 1 at the same prediction -> 0.5 each, error 0.25 each
        assert!((fitted_mse(&[0.5, 0.5], &[0.0, 1.0]) - 0.25).abs() < 1e-12);
        assert_eq!(fitted_mse(&[], &[]), 0.0);
    }
}
