//! State sets: collision-free states sampled from a seed, their normalisation, train/test splits
//! and visualisation sets.
//!
//! State `i` of a set with seed `s` is drawn from its own ChaCha8 stream `(s, i)`, so a set is the
//! same bit for bit whatever the number of threads that sampled it, and the first `k` states of a
//! larger set are the set of `k`.

use crate::collision::CollisionWorld;
use crate::env::{ContextElement, Environment};
use crate::features::FeatureRange;
use crate::geometry::Vec3;
use crate::ik::{IkOptions, solve_position};
use crate::jaco::{Jaco, JointAngles};
use crate::scene::{Scene, TABLE_TOP_Z};
use crate::state::State;
use rand::seq::SliceRandom;
use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Where end-effector targets are drawn: a box above the table, intersected with the arm's reach.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Workspace {
    /// x range (m).
    pub x: (f64, f64),
    /// y range (m).
    pub y: (f64, f64),
    /// z range (m); the lower end is above the table top.
    pub z: (f64, f64),
    /// Targets farther than this from the shoulder (joint 2) are skipped: the arm cannot reach
    /// them, and IK would only spend its restarts proving it.
    pub max_reach_m: f64,
    /// Targets closer than this to the robot's vertical axis are skipped (inside the arm's own
    /// column).
    pub min_radius_m: f64,
}

/// The shoulder (joint 2 origin) in the base frame, at the home configuration.
pub const SHOULDER: Vec3 = Vec3::new(0.0, 0.0, 0.15675 + 0.11875);

impl Workspace {
    /// The sampling workspace of every environment.
    pub const TABLETOP: Workspace = Workspace {
        x: (-0.8, 0.8),
        y: (-0.8, 0.1),
        z: (TABLE_TOP_Z + 0.05, 0.65),
        max_reach_m: 0.8,
        min_radius_m: 0.15,
    };

    /// Whether a target lies inside the workspace.
    pub fn contains(&self, p: Vec3) -> bool {
        let inside = |v: f64, (lo, hi): (f64, f64)| (lo..=hi).contains(&v);
        inside(p.x, self.x)
            && inside(p.y, self.y)
            && inside(p.z, self.z)
            && (p - SHOULDER).length() <= self.max_reach_m
            && crate::geometry::norm_xy(p) >= self.min_radius_m
    }

    /// A uniformly random target inside the workspace (rejection sampling in the box).
    pub fn sample(&self, rng: &mut impl Rng) -> Vec3 {
        loop {
            let p = Vec3::new(
                rng.random_range(self.x.0..self.x.1),
                rng.random_range(self.y.0..self.y.1),
                rng.random_range(self.z.0..self.z.1),
            );
            if self.contains(p) {
                return p;
            }
        }
    }
}

/// One sampled state and how it was reached.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SampledState {
    /// The 23-D state.
    pub state: State,
    /// The collision-free joint configuration that realises it.
    pub joints: JointAngles,
    /// Distance between the IK solution's end-effector and the drawn target (m).
    pub ik_residual_m: f64,
    /// How many targets were drawn before one was solved collision-free (1 = the first).
    pub targets_drawn: u32,
    /// IK starts used on the accepted target (1 = the first start converged collision-free).
    pub ik_starts: u32,
}

/// Sampling gave up: the workspace or the scene leaves no collision-free states.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
#[error("state {index}: no collision-free configuration after {targets} targets")]
pub struct SamplingError {
    /// The state index.
    pub index: u64,
    /// Targets tried.
    pub targets: u32,
}

/// Draws collision-free states of one environment.
pub struct StateSampler {
    env: Environment,
    jaco: Jaco,
    world: CollisionWorld,
    scene: Scene,
    workspace: Workspace,
    ik: IkOptions,
}

/// Targets tried for one state before [`SamplingError`].
const MAX_TARGETS: u32 = 10_000;

impl StateSampler {
    /// A sampler for the environment in the tabletop scene.
    pub fn new(env: Environment) -> StateSampler {
        let scene = Scene::TABLETOP;
        StateSampler {
            env,
            jaco: Jaco::new(),
            world: CollisionWorld::new(&scene, env.held_object()),
            scene,
            workspace: Workspace::TABLETOP,
            ik: IkOptions::default(),
        }
    }

    /// The collision checker it uses (to re-check states independently of sampling).
    pub fn collision_world(&self) -> &CollisionWorld {
        &self.world
    }

    /// The random stream of state `index` in the set with `seed`: keyed by the seed and the
    /// environment (so the three environments' sets are independent), one stream per index.
    pub fn stream(env: Environment, seed: u64, index: u64) -> ChaCha8Rng {
        let mut key = [0u8; 32];
        key[..8].copy_from_slice(&seed.to_le_bytes());
        let tag: u64 = match env {
            Environment::Block => 1,
            Environment::Cup => 2,
            Environment::Utensil => 3,
        };
        key[8..16].copy_from_slice(&tag.to_le_bytes());
        let mut rng = ChaCha8Rng::from_seed(key);
        rng.set_stream(index);
        rng
    }

    /// State `index` of the set with `seed`.
    pub fn sample(&self, seed: u64, index: u64) -> Result<SampledState, SamplingError> {
        let mut rng = Self::stream(self.env, seed, index);
        for drawn in 1..=MAX_TARGETS {
            let target = self.workspace.sample(&mut rng);
            let Ok(sol) = solve_position(&self.jaco, target, &mut rng, &self.ik, |pose| self.world.is_free(pose))
            else {
                continue;
            };
            let context = [rng.random::<f64>() as f32, rng.random::<f64>() as f32];
            let ee = sol.pose.end_effector();
            let state = State {
                ee_position: ee.origin.to_array().map(|v| v as f32),
                ee_rotation: crate::geometry::to_row_major(&ee.rotation).map(|v| v as f32),
                laptop: self.scene.laptop.to_array().map(|v| v as f32),
                stove: self.scene.stove.to_array().map(|v| v as f32),
                human: self.scene.human.to_array().map(|v| v as f32),
                context,
            };
            return Ok(SampledState {
                state,
                joints: sol.joints,
                ik_residual_m: sol.residual_m,
                targets_drawn: drawn,
                ik_starts: sol.starts as u32,
            });
        }
        Err(SamplingError { index, targets: MAX_TARGETS })
    }

    /// The environment it samples.
    pub fn environment(&self) -> Environment {
        self.env
    }
}

/// The per-environment normalisation of the three base features: min and max over a state set.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Normalization {
    /// The environment.
    pub env: Environment,
    /// Range of each of `env.features()`, same order.
    pub ranges: [FeatureRange; 3],
}

impl Normalization {
    /// The ranges over `states`; `None` for an empty set.
    pub fn over<'a>(env: Environment, states: impl IntoIterator<Item = &'a State> + Clone) -> Option<Normalization> {
        let feats = env.features();
        let mut ranges = [FeatureRange { min: 0.0, max: 0.0 }; 3];
        for (r, f) in ranges.iter_mut().zip(feats) {
            *r = FeatureRange::of(states.clone().into_iter().map(|s| f.raw(s)))?;
        }
        Some(Normalization { env, ranges })
    }

    /// The three raw base features of a state.
    pub fn raw(&self, s: &State) -> [f64; 3] {
        self.env.features().map(|f| f.raw(s))
    }

    /// The three normalised base features of a state.
    pub fn normalized(&self, s: &State) -> [f64; 3] {
        let raw = self.raw(s);
        std::array::from_fn(|i| self.ranges[i].normalize(raw[i]))
    }

    /// The three ground-truth calibrated features of a state.
    pub fn ground_truth(&self, s: &State) -> [f64; 3] {
        let phi = self.normalized(s);
        let gts = self.env.ground_truth();
        std::array::from_fn(|i| {
            let c = self.env.context_index(gts[i].context()).map(|k| s.context[k] as f64).unwrap_or(0.0);
            gts[i].value(phi[i], c)
        })
    }
}

/// A seeded set of collision-free states of one environment with its normalisation.
#[derive(Clone, Debug, PartialEq)]
pub struct StateSet {
    /// The environment.
    pub env: Environment,
    /// The seed every state was drawn from.
    pub seed: u64,
    /// The states, index order.
    pub states: Vec<SampledState>,
    /// Min/max of each base feature over `states`.
    pub normalization: Normalization,
}

impl StateSet {
    /// Samples `n` states (n >= 1) with `threads` worker threads, calling `progress` with the
    /// number of states finished so far (from the workers, one call at a time). State `i` is
    /// drawn from `(seed, i)` alone, so the set is the same on any number of threads.
    pub fn sample(
        env: Environment,
        n: usize,
        seed: u64,
        threads: usize,
        progress: impl FnMut(usize) + Send,
    ) -> Result<StateSet, SamplingError> {
        use rayon::prelude::*;
        let sampler = StateSampler::new(env);
        let progress = std::sync::Mutex::new((0usize, progress));
        let work = || {
            (0..n)
                .into_par_iter()
                .map(|i| {
                    let r = sampler.sample(seed, i as u64);
                    if let Ok(mut p) = progress.lock() {
                        p.0 += 1;
                        let done = p.0;
                        (p.1)(done);
                    }
                    r
                })
                .collect::<Result<Vec<SampledState>, SamplingError>>()
        };
        // Without threads of its own (the system refused them), the work still gets done on
        // rayon's shared pool.
        let states = match rayon::ThreadPoolBuilder::new().num_threads(threads.clamp(1, n.max(1))).build() {
            Ok(pool) => pool.install(work),
            Err(_) => work(),
        }?;
        StateSet::from_states(env, seed, states).ok_or(SamplingError { index: 0, targets: 0 })
    }

    /// A set from states sampled elsewhere; `None` when `states` is empty.
    pub fn from_states(env: Environment, seed: u64, states: Vec<SampledState>) -> Option<StateSet> {
        let normalization = Normalization::over(env, states.iter().map(|s| &s.state))?;
        Some(StateSet { env, seed, states, normalization })
    }

    /// Number of states.
    pub fn len(&self) -> usize {
        self.states.len()
    }

    /// Whether the set is empty (never, for a set built by this module).
    pub fn is_empty(&self) -> bool {
        self.states.is_empty()
    }
}

/// An 80/20 split of state indices into train and test, shuffled by a seed.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TrainTestSplit {
    /// The seed of the shuffle.
    pub seed: u64,
    /// Training indices (80%, rounded to the nearest state).
    pub train: Vec<usize>,
    /// Test indices (the rest).
    pub test: Vec<usize>,
}

impl TrainTestSplit {
    /// Fraction of states used for training.
    pub const TRAIN_FRACTION: f64 = 0.8;

    /// Splits `0..n`.
    pub fn new(n: usize, seed: u64) -> TrainTestSplit {
        let mut idx: Vec<usize> = (0..n).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        idx.shuffle(&mut rng);
        let n_train = (n as f64 * Self::TRAIN_FRACTION).round() as usize;
        let test = idx.split_off(n_train);
        TrainTestSplit { seed, train: idx, test }
    }
}

/// States for a qualitative picture of a feature in one discrete context: the given states'
/// end-effector poses with `element` set to `value` and the environment's other context value at 0.
///
/// Returns `None` when the environment has no such element.
pub fn visualisation_set(
    env: Environment,
    poses: &[SampledState],
    element: ContextElement,
    value: f64,
) -> Option<Vec<State>> {
    let k = env.context_index(element)?;
    Some(
        poses
            .iter()
            .map(|s| {
                let mut st = s.state;
                st.context = [0.0, 0.0];
                st.context[k] = value as f32;
                st
            })
            .collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::BaseFeature;

    #[test]
    fn same_seed_same_states_bit_for_bit_whatever_the_threads() {
        let a = StateSet::sample(Environment::Cup, 60, 11, 1, |_| {}).unwrap();
        let b = StateSet::sample(Environment::Cup, 60, 11, 2, |_| {}).unwrap();
        assert_eq!(a, b);
        for (x, y) in a.states.iter().zip(&b.states) {
            assert_eq!(x.state.to_array().map(f32::to_bits), y.state.to_array().map(f32::to_bits));
        }
        let c = StateSet::sample(Environment::Cup, 60, 12, 2, |_| {}).unwrap();
        assert_ne!(a.states[0].state, c.states[0].state);
        // a smaller set is a prefix of a larger one
        let small = StateSet::sample(Environment::Cup, 10, 11, 1, |_| {}).unwrap();
        assert_eq!(small.states[..], a.states[..10]);
    }

    #[test]
    fn sampled_states_are_collision_free_when_checked_again() {
        for env in Environment::ALL {
            let set = StateSet::sample(env, 300, 5, 2, |_| {}).unwrap();
            // An independent checker, built afresh, over a fresh forward-kinematics pass.
            let world = CollisionWorld::new(&Scene::TABLETOP, env.held_object());
            let jaco = Jaco::new();
            for s in &set.states {
                let pose = jaco.forward(&s.joints);
                assert_eq!(world.collisions(&pose), vec![], "{env}: {:?}", s.joints);
                let ee = pose.end_effector().origin;
                let st = Vec3::new(
                    s.state.ee_position[0] as f64,
                    s.state.ee_position[1] as f64,
                    s.state.ee_position[2] as f64,
                );
                assert!((ee - st).length() < 1e-6);
                assert!(s.ik_residual_m <= 1e-3);
                assert!(s.joints.within_limits());
                assert!(ee.z > TABLE_TOP_Z + 0.04, "EE above the table");
                for c in s.state.context {
                    assert!((0.0..1.0).contains(&c));
                }
            }
        }
    }

    #[test]
    fn normalised_features_span_the_unit_interval_over_the_set() {
        let set = StateSet::sample(Environment::Utensil, 200, 3, 2, |_| {}).unwrap();
        let norm = set.normalization;
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for s in &set.states {
            let v = norm.normalized(&s.state);
            for i in 0..3 {
                lo[i] = lo[i].min(v[i]);
                hi[i] = hi[i].max(v[i]);
            }
            for g in norm.ground_truth(&s.state) {
                assert!((0.0..=1.0).contains(&g));
            }
        }
        assert_eq!(lo, [0.0; 3]);
        assert_eq!(hi, [1.0; 3]);
        assert_eq!(norm.env.features(), [BaseFeature::Stove, BaseFeature::Human, BaseFeature::Point]);
    }

    #[test]
    fn split_is_eighty_twenty_disjoint_and_seeded() {
        let s = TrainTestSplit::new(10_000, 4);
        assert_eq!(s.train.len(), 8_000);
        assert_eq!(s.test.len(), 2_000);
        let mut all: Vec<usize> = s.train.iter().chain(&s.test).copied().collect();
        all.sort();
        assert_eq!(all, (0..10_000).collect::<Vec<_>>());
        assert_eq!(s, TrainTestSplit::new(10_000, 4));
        assert_ne!(s.train, TrainTestSplit::new(10_000, 5).train);
    }

    #[test]
    fn visualisation_sets_fix_one_context_and_zero_the_other() {
        let set = StateSet::sample(Environment::Block, 20, 2, 1, |_| {}).unwrap();
        let values = ContextElement::Weight.discrete_values();
        let vis = visualisation_set(Environment::Block, &set.states, ContextElement::Weight, values[5]).unwrap();
        assert_eq!(vis.len(), 20);
        for (v, s) in vis.iter().zip(&set.states) {
            assert_eq!(v.context, [0.0, values[5] as f32]);
            assert_eq!(v.ee_position, s.state.ee_position);
        }
        let heat = visualisation_set(Environment::Block, &set.states, ContextElement::Heat, 1.0).unwrap();
        assert_eq!(heat[0].context, [1.0, 0.0]);
        assert!(visualisation_set(Environment::Block, &set.states, ContextElement::Sharpness, 1.0).is_none());
    }
}
