//! The simulated world of attune, pure and deterministic.
//!
//! Everything the paper's experiments and the study server stand on: the Kinova Jaco 7-DoF arm
//! ([`Jaco`], forward kinematics, position-only IK with random restarts), rapier/parry collision
//! checks of the arm and the object it holds ([`CollisionWorld`]), the fixed tabletop
//! [`Scene`], the 23-dimensional [`State`], the six [`BaseFeature`]s of Appendix B, the three
//! [`Environment`]s and their [`ContextElement`]s, seeded [`StateSet`]s, the seven
//! [`GroundTruthFeature`]s of Appendix C.1.2 and the [`SimulatedHuman`] that answers queries.
//!
//! No I/O, no global state: every random draw takes a seed.
//!
//! ```
//! use attune_sim::{Environment, SimulatedHuman, StateSet, Answer};
//! use rand::SeedableRng;
//!
//! let set = StateSet::sample(Environment::Utensil, 20, 7, 1, |_| {}).unwrap();
//! let (a, b) = (&set.states[0].state, &set.states[1].state);
//! let human = SimulatedHuman::default();
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
//! // "In which state is the human distance better respected?"
//! let answer = human.answer_feature_query(&set.normalization, 1, a, b, &mut rng);
//! let gt = |s| set.normalization.ground_truth(s)[1];
//! assert_eq!(answer == Answer::Equal, (gt(a) - gt(b)).abs() <= 0.01);
//! ```
#![deny(missing_docs)]

mod collision;
mod env;
mod features;
mod geometry;
mod ground_truth;
mod human;
mod ik;
mod jaco;
mod personal;
mod sampling;
mod scene;
mod state;
mod trajectory;

pub use collision::{
    BLOCK_HALF, Body, CUP_HEIGHT, CUP_RADIUS, Collision, CollisionWorld, HeldObject, LINK_RADII, UTENSIL_BACK,
    UTENSIL_RADIUS, UTENSIL_TIP,
};
pub use env::{ContextElement, Environment, UnknownEnvironment};
pub use features::{BaseFeature, FeatureRange, HUMAN_CAP, LAPTOP_CAP, STOVE_CAP, UnknownFeature};
pub use geometry::{Frame, Mat3, Vec3};
pub use ground_truth::{GroundTruthFeature, bowl, gaussian, logistic, modified_logistic};
pub use human::{Answer, GroundTruthReward, Rationality, SimulatedHuman, UnknownAnswer};
pub use ik::{IkFailure, IkOptions, IkSolution, descend, random_configuration, solve_position};
pub use jaco::{ArmPose, HAND_LENGTH, JOINT_LIMITS, JOINTS, Jaco, JointAngles};
pub use personal::{PersonalTruth, Variant, population};
pub use sampling::{
    Normalization, SHOULDER, SampledState, SamplingError, StateSampler, StateSet, TrainTestSplit, Workspace,
    visualisation_set,
};
pub use scene::{Block, Capsule, FLOOR_Z, Scene, SceneObject, TABLE_TOP_Z};
pub use state::{STATE_DIM, STATE_LAYOUT, State};
pub use trajectory::{TrajectoryOptions, TrajectorySet, trajectory_set_between, trajectory_sets};
