//! Position-only inverse kinematics: damped least squares with random restarts.
//!
//! Only the end-effector position is constrained; the orientation is whatever the solution from a
//! random start reaches, which is what makes the cup angle and pointing features vary over a
//! state set. A caller's predicate (the collision check) can reject a converged configuration,
//! and the solver then restarts, so the result is a collision-free configuration.

use crate::geometry::Vec3;
use crate::jaco::{ArmPose, JOINT_LIMITS, Jaco, JointAngles};
use rand::{Rng, RngExt};
use std::f64::consts::TAU;

/// Solver settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IkOptions {
    /// A solution is accepted when the end-effector is this close to the target (m).
    pub tolerance_m: f64,
    /// Damping of the least-squares step (m); trades speed for stability near singularities.
    pub damping: f64,
    /// Largest Cartesian error corrected in one step (m).
    pub max_step_m: f64,
    /// Iterations per start before restarting.
    pub max_iterations: usize,
    /// Random starts before giving up.
    pub max_restarts: usize,
}

impl Default for IkOptions {
    fn default() -> Self {
        IkOptions { tolerance_m: 1e-4, damping: 0.02, max_step_m: 0.08, max_iterations: 150, max_restarts: 12 }
    }
}

/// A configuration that reaches the target.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IkSolution {
    /// The joint angles, normalised (see [`JointAngles::normalized`]).
    pub joints: JointAngles,
    /// The pose at those angles.
    pub pose: ArmPose,
    /// Distance from the end-effector to the target (m).
    pub residual_m: f64,
    /// How many random starts were used (1 = the first).
    pub starts: usize,
}

/// Why no configuration was found.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum IkFailure {
    /// No start converged within tolerance.
    #[error("no start reached the target within tolerance (best residual {best_residual_m:.4} m)")]
    Unreachable {
        /// The smallest residual seen (m).
        best_residual_m: f64,
    },
    /// Starts converged but every converged configuration was rejected (e.g. collided).
    #[error("{converged} converged configurations were all rejected")]
    AllRejected {
        /// How many starts converged.
        converged: usize,
    },
}

/// A uniformly random configuration within the joint limits.
pub fn random_configuration(rng: &mut impl Rng) -> JointAngles {
    JointAngles(std::array::from_fn(|i| match JOINT_LIMITS[i] {
        Some((lo, hi)) => rng.random_range(lo..hi),
        None => rng.random_range(0.0..TAU),
    }))
}

/// Runs damped least squares from `start`; returns the final angles and residual.
pub fn descend(jaco: &Jaco, target: Vec3, start: JointAngles, opts: &IkOptions) -> (JointAngles, ArmPose, f64) {
    let mut q = start;
    let mut pose = jaco.forward(&q);
    let mut err = target - pose.end_effector().origin;
    let lambda2 = opts.damping * opts.damping;
    for _ in 0..opts.max_iterations {
        let e_norm = err.length();
        if e_norm <= opts.tolerance_m {
            break;
        }
        let e = if e_norm > opts.max_step_m { err * (opts.max_step_m / e_norm) } else { err };
        let cols = Jaco::position_jacobian(&pose);
        // A = J J^T + lambda^2 I (3x3, symmetric positive definite); solve A y = e.
        let mut a = [[0.0; 3]; 3];
        for c in &cols {
            let c = c.to_array();
            for r in 0..3 {
                for s in 0..3 {
                    a[r][s] += c[r] * c[s];
                }
            }
        }
        for (r, row) in a.iter_mut().enumerate() {
            row[r] += lambda2;
        }
        let y = solve3(&a, e.to_array());
        let y = Vec3::new(y[0], y[1], y[2]);
        for (i, c) in cols.iter().enumerate() {
            q.0[i] += c.dot(y);
            if let Some((lo, hi)) = JOINT_LIMITS[i] {
                q.0[i] = q.0[i].clamp(lo, hi);
            }
        }
        pose = jaco.forward(&q);
        err = target - pose.end_effector().origin;
    }
    (q, pose, err.length())
}

/// Solves a 3x3 symmetric positive-definite system by Cholesky.
fn solve3(a: &[[f64; 3]; 3], b: [f64; 3]) -> [f64; 3] {
    let l00 = a[0][0].sqrt();
    let l10 = a[1][0] / l00;
    let l20 = a[2][0] / l00;
    let l11 = (a[1][1] - l10 * l10).sqrt();
    let l21 = (a[2][1] - l20 * l10) / l11;
    let l22 = (a[2][2] - l20 * l20 - l21 * l21).sqrt();
    let z0 = b[0] / l00;
    let z1 = (b[1] - l10 * z0) / l11;
    let z2 = (b[2] - l20 * z0 - l21 * z1) / l22;
    let x2 = z2 / l22;
    let x1 = (z1 - l21 * x2) / l11;
    let x0 = (z0 - l10 * x1 - l20 * x2) / l00;
    [x0, x1, x2]
}

/// Finds a configuration whose end-effector reaches `target` and that `accept` approves,
/// restarting from random configurations drawn from `rng`.
pub fn solve_position(
    jaco: &Jaco,
    target: Vec3,
    rng: &mut impl Rng,
    opts: &IkOptions,
    mut accept: impl FnMut(&ArmPose) -> bool,
) -> Result<IkSolution, IkFailure> {
    let mut best = f64::INFINITY;
    let mut converged = 0;
    for start in 1..=opts.max_restarts {
        let (q, pose, residual) = descend(jaco, target, random_configuration(rng), opts);
        best = best.min(residual);
        if residual > opts.tolerance_m {
            continue;
        }
        converged += 1;
        if accept(&pose) {
            // Wrapping continuous joints changes no frame, so `pose` still holds.
            return Ok(IkSolution { joints: q.normalized(), pose, residual_m: residual, starts: start });
        }
    }
    if converged == 0 {
        Err(IkFailure::Unreachable { best_residual_m: best })
    } else {
        Err(IkFailure::AllRejected { converged })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn cholesky_solves_a_known_system() {
        let a = [[4.0, 1.0, 0.5], [1.0, 3.0, 0.2], [0.5, 0.2, 2.0]];
        let x = [0.3, -1.2, 2.5];
        let b = std::array::from_fn(|r| (0..3).map(|c| a[r][c] * x[c]).sum());
        let got = solve3(&a, b);
        for i in 0..3 {
            assert!((got[i] - x[i]).abs() < 1e-12);
        }
    }

    #[test]
    fn reaches_random_reachable_targets_within_a_millimetre() {
        let jaco = Jaco::new();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let opts = IkOptions::default();
        for _ in 0..300 {
            // A target that some configuration reaches, found by FK of a random configuration.
            let target = jaco.end_effector_position(&random_configuration(&mut rng));
            let sol = solve_position(&jaco, target, &mut rng, &opts, |_| true).expect("reachable target");
            let reached = jaco.end_effector_position(&sol.joints);
            assert!((reached - target).length() < 1e-3, "residual {}", (reached - target).length());
            assert!((sol.residual_m - (reached - target).length()).abs() < 1e-9);
            assert!(sol.joints.within_limits());
        }
    }

    #[test]
    fn unreachable_target_is_reported_with_its_residual() {
        let jaco = Jaco::new();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let far = Vec3::new(3.0, 0.0, 0.0);
        match solve_position(&jaco, far, &mut rng, &IkOptions::default(), |_| true) {
            Err(IkFailure::Unreachable { best_residual_m }) => assert!(best_residual_m > 1.5),
            other => panic!("expected Unreachable, got {other:?}"),
        }
    }

    #[test]
    fn rejected_solutions_trigger_restarts_and_failure() {
        let jaco = Jaco::new();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let target = Vec3::new(0.3, -0.4, 0.3);
        let mut seen = 0;
        let out = solve_position(&jaco, target, &mut rng, &IkOptions::default(), |_| {
            seen += 1;
            false
        });
        assert!(matches!(out, Err(IkFailure::AllRejected { converged }) if converged == seen && seen > 0));
    }
}
