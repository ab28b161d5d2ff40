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
}
