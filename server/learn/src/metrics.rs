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

#[cfg(test)]
mod tests {
    use super::*;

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
