//! Trajectories for the induced-trajectory metric: sets of varied, collision-free arm motions
//! between two configurations in one context.
//!
//! Generator: joint-space paths `q(t) = q_start + t * dq + sin(pi t) * delta`, `t` in `[0, 1]`,
//! where `dq` takes the short way round on continuous joints and `delta` is a random detour per
//! joint (uniform in `+-d`, with `d` itself uniform in `[0, max_detour]` per trajectory; the first
//! trajectory of a set is the straight path). The detours sweep the hand through different
//! heights, distances and orientations, so the trajectories of a set differ in every feature;
//! every waypoint is checked for collisions, limited joints are clamped, and a path with any
//! colliding waypoint is discarded.

use crate::collision::CollisionWorld;
use crate::jaco::{JOINT_LIMITS, JOINTS, Jaco, JointAngles};
use crate::sampling::{SampledState, StateSet};
use crate::scene::Scene;
use crate::state::State;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::{PI, TAU};

/// How many sets, of what, to generate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrajectoryOptions {
    /// Contexts (each a random pair of context values).
    pub contexts: usize,
    /// Start-goal pairs per context.
    pub pairs_per_context: usize,
    /// Trajectories per set.
    pub per_set: usize,
    /// Waypoints per trajectory, both ends included.
    pub waypoints: usize,
    /// Largest per-joint detour (rad).
    pub max_detour_rad: f64,
}

impl Default for TrajectoryOptions {
    fn default() -> Self {
        TrajectoryOptions { contexts: 10, pairs_per_context: 10, per_set: 100, waypoints: 10, max_detour_rad: 1.2 }
    }
}

/// One set: trajectories between the same start and goal in the same context.
#[derive(Clone, Debug, PartialEq)]
pub struct TrajectorySet {
    /// The context values of every waypoint.
    pub context: [f32; 2],
    /// State indices (into the source set) of the start and goal.
    pub start: usize,
    /// Goal index.
    pub goal: usize,
    /// The trajectories, each a sequence of states.
    pub trajectories: Vec<Vec<State>>,
    /// Each trajectory's joint-space detour (rad per joint): with the start and goal it gives
    /// the arm's configuration anywhere along the path, so a trajectory can be drawn as smoothly
    /// as an animation needs, not only at its waypoints ([`TrajectorySet::frames`]).
    pub detours: Vec<[f64; JOINTS]>,
}

impl TrajectorySet {
    /// The arm along trajectory `which` at `frames` evenly spaced times, both ends included: each
    /// a state (in the set's context) with the joint configuration that realises it, ready to be
    /// drawn. `None` for a trajectory the set does not have, or fewer than two frames.
    pub fn frames(&self, source: &StateSet, which: usize, frames: usize) -> Option<Vec<SampledState>> {
        let delta = self.detours.get(which)?;
        if frames < 2 {
            return None;
        }
        let (start, goal) = (source.states.get(self.start)?, source.states.get(self.goal)?);
        let jaco = Jaco::new();
        Some(
            (0..frames)
                .map(|k| {
                    let t = k as f64 / (frames - 1) as f64;
                    let joints = path(&start.joints, &goal.joints, delta, t);
                    let ee = jaco.forward(&joints).end_effector();
                    let state = State {
                        ee_position: ee.origin.to_array().map(|v| v as f32),
                        ee_rotation: crate::geometry::to_row_major(&ee.rotation).map(|v| v as f32),
                        context: self.context,
                        ..start.state
                    };
                    SampledState { state, joints, ik_residual_m: 0.0, targets_drawn: 0, ik_starts: 0 }
                })
                .collect(),
        )
    }
}

fn path(start: &JointAngles, goal: &JointAngles, delta: &[f64; JOINTS], t: f64) -> JointAngles {
    let mut q = [0.0; JOINTS];
    for j in 0..JOINTS {
        let mut dq = goal.0[j] - start.0[j];
        if JOINT_LIMITS[j].is_none() {
            dq = (dq + PI).rem_euclid(TAU) - PI;
        }
        q[j] = start.0[j] + t * dq + (PI * t).sin() * delta[j];
        if let Some((lo, hi)) = JOINT_LIMITS[j] {
            q[j] = q[j].clamp(lo, hi);
        }
    }
    JointAngles(q)
}

/// Generates `contexts x pairs_per_context` sets between random states of `pool` (indices into
/// `set`, e.g. its test states), seeded. A set holds fewer than `per_set` trajectories only if
/// 50 x `per_set` attempts did not find enough collision-free ones.
pub fn trajectory_sets(set: &StateSet, pool: &[usize], opts: &TrajectoryOptions, seed: u64) -> Vec<TrajectorySet> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::new();
    if pool.len() < 2 {
        return out;
    }
    let motion = Motion::new(set);
    for _ in 0..opts.contexts {
        let context = [rng.random::<f64>() as f32, rng.random::<f64>() as f32];
        for _ in 0..opts.pairs_per_context {
            let a = pool[rng.random_range(0..pool.len())];
            let mut b = pool[rng.random_range(0..pool.len())];
            while b == a {
                b = pool[rng.random_range(0..pool.len())];
            }
            out.push(motion.set(set, a, b, context, opts, &mut rng));
        }
    }
    out
}

/// One set between states `start` and `goal` of `set` in `context`, seeded: what a study shows
/// a participant's robot choosing from in one inspection context (the trajectories differ only
/// in their detours, so a learned reward's choice among them is its behaviour there).
pub fn trajectory_set_between(
    set: &StateSet,
    start: usize,
    goal: usize,
    context: [f32; 2],
    opts: &TrajectoryOptions,
    seed: u64,
) -> TrajectorySet {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    Motion::new(set).set(set, start, goal, context, opts, &mut rng)
}

/// The arm, the scene and its collision world, built once for many sets.
struct Motion {
    jaco: Jaco,
    world: CollisionWorld,
}

impl Motion {
    fn new(set: &StateSet) -> Motion {
        Motion { jaco: Jaco::new(), world: CollisionWorld::new(&Scene::TABLETOP, set.env.held_object()) }
    }

    fn set(
        &self,
        set: &StateSet,
        a: usize,
        b: usize,
        context: [f32; 2],
        opts: &TrajectoryOptions,
        rng: &mut ChaCha8Rng,
    ) -> TrajectorySet {
        let (qs, qg) = (set.states[a].joints, set.states[b].joints);
        let template = set.states[a].state;
        let mut trajectories = Vec::with_capacity(opts.per_set);
        let mut detours = Vec::with_capacity(opts.per_set);
        let mut attempts = 0;
        while trajectories.len() < opts.per_set && attempts < 50 * opts.per_set {
            attempts += 1;
            let d = if attempts == 1 { 0.0 } else { rng.random_range(0.0..opts.max_detour_rad) };
            let delta: [f64; JOINTS] = std::array::from_fn(|_| if d > 0.0 { rng.random_range(-d..d) } else { 0.0 });
            let mut states = Vec::with_capacity(opts.waypoints);
            let ok = (0..opts.waypoints).all(|k| {
                let t = k as f64 / (opts.waypoints.max(2) - 1) as f64;
                let pose = self.jaco.forward(&path(&qs, &qg, &delta, t));
                if !self.world.is_free(&pose) {
                    return false;
                }
                let ee = pose.end_effector();
                states.push(State {
                    ee_position: ee.origin.to_array().map(|v| v as f32),
                    ee_rotation: crate::geometry::to_row_major(&ee.rotation).map(|v| v as f32),
                    context,
                    ..template
                });
                true
            });
            if ok {
                trajectories.push(states);
                detours.push(delta);
            }
        }
        TrajectorySet { context, start: a, goal: b, trajectories, detours }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::Environment;

    #[test]
    fn sets_are_full_collision_free_varied_and_seeded() {
        let set = StateSet::sample(Environment::Cup, 200, 1, 2, |_| {}).unwrap();
        let pool: Vec<usize> = (0..200).collect();
        let opts =
            TrajectoryOptions { contexts: 2, pairs_per_context: 2, per_set: 20, waypoints: 8, max_detour_rad: 1.2 };
        let sets = trajectory_sets(&set, &pool, &opts, 4);
        assert_eq!(sets.len(), 4);
        assert_eq!(sets, trajectory_sets(&set, &pool, &opts, 4));
        for s in &sets {
            assert_eq!(s.trajectories.len(), 20);
            let start = set.states[s.start].state.ee_position;
            let goal = set.states[s.goal].state.ee_position;
            let mut mid_heights = Vec::new();
            for t in &s.trajectories {
                assert_eq!(t.len(), 8);
                // every path runs from the start pose to the goal pose, in the set's context
                for k in 0..3 {
                    assert!((t[0].ee_position[k] - start[k]).abs() < 1e-4);
                    assert!((t[7].ee_position[k] - goal[k]).abs() < 1e-4);
                }
                assert!(t.iter().all(|w| w.context == s.context));
                mid_heights.push(t[4].ee_position[2]);
            }
            let (lo, hi) = mid_heights.iter().fold((f32::MAX, f32::MIN), |(a, b), &h| (a.min(h), b.max(h)));
            assert!(hi - lo > 0.1, "the detours vary the path: mid heights {lo}..{hi}");
        }
    }

    #[test]
    fn a_set_between_two_states_runs_between_them_in_the_context_given() {
        let set = StateSet::sample(Environment::Utensil, 100, 3, 2, |_| {}).unwrap();
        let opts = TrajectoryOptions { per_set: 12, waypoints: 6, ..TrajectoryOptions::default() };
        let s = trajectory_set_between(&set, 4, 9, [0.5, 0.25], &opts, 11);
        assert_eq!(s, trajectory_set_between(&set, 4, 9, [0.5, 0.25], &opts, 11), "seeded");
        assert_eq!((s.start, s.goal, s.context, s.trajectories.len()), (4, 9, [0.5, 0.25], 12));
        let goal = set.states[9].state.ee_position;
        for t in &s.trajectories {
            assert!(t.iter().all(|w| w.context == [0.5, 0.25]));
            assert!((0..3).all(|k| (t[5].ee_position[k] - goal[k]).abs() < 1e-4));
        }
        assert_ne!(s.trajectories, trajectory_set_between(&set, 4, 9, [0.5, 0.25], &opts, 12).trajectories);
    }

    #[test]
    fn frames_run_through_a_trajectorys_waypoints_at_any_rate() {
        let set = StateSet::sample(Environment::Utensil, 100, 3, 2, |_| {}).unwrap();
        let opts = TrajectoryOptions { per_set: 6, waypoints: 6, ..TrajectoryOptions::default() };
        let s = trajectory_set_between(&set, 4, 9, [0.5, 0.25], &opts, 11);
        assert_eq!(s.detours.len(), s.trajectories.len());
        for which in 0..s.trajectories.len() {
            // 5 frames between waypoints: every 5th frame is a waypoint, the frames between move on
            let frames = s.frames(&set, which, 26).unwrap();
            assert_eq!(frames.len(), 26);
            for (k, w) in s.trajectories[which].iter().enumerate() {
                let f = &frames[5 * k].state;
                assert!(
                    (0..3).all(|i| (f.ee_position[i] - w.ee_position[i]).abs() < 1e-4),
                    "frame {} is waypoint {k}",
                    5 * k
                );
                assert_eq!(f.context, [0.5, 0.25]);
            }
            assert_ne!(frames[1].joints, frames[0].joints);
        }
        assert_eq!(s.frames(&set, s.trajectories.len(), 10), None, "no such trajectory");
        assert_eq!(s.frames(&set, 0, 1), None, "an animation has two frames or more");
    }
}
