//! A study's reward rounds on the server: the queries' pairs and the inspection contexts'
//! trajectory sets (the same for every participant, prepared when the study loads), the reward
//! job that learns a participant's two rewards and the behaviour of each, and the frames of a
//! behaviour's animation.
//!
//! A reward round's answers are stored in `answers` under the round's id, its job in
//! `training_jobs` like a feature round's (so leases, retries and the break work alike), and what
//! the job learned in `rewards` ([`attune_learn::reward_round::RoundRewards`] as JSON).

use crate::StudyRuntime;
use attune_learn::CalibratedFeature;
use attune_learn::reward_round::{
    ContextBehaviours, FeatureSource, LearnedReward, RewardBasis, RoundRewards, induced_trajectory,
};
use attune_sim::{Answer, ContextElement, SampledState, State, StateSet, TrajectorySet};
use attune_store::{AnswerRecord, Store, TrainingJob};
use attune_study::protocol::{BEHAVIOUR_FRAMES, Protocol, RewardComparison, RewardRound};
use attune_study::step_payload::RewardVariant;
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use utoipa::ToSchema;

/// What the server keeps of one reward round, prepared at load.
#[derive(Clone, Debug)]
pub struct RewardRuntime {
    /// The feature round whose reference set and input space the reward reads (its first
    /// taught round; the protocol makes every taught round share them).
    pub source: usize,
    /// The reward queries' pairs, in query order.
    pub pairs: Vec<(SampledState, SampledState)>,
    /// Per inspection context, the trajectories the robot chooses among.
    pub inspections: Vec<TrajectorySet>,
}

impl RewardRuntime {
    /// Prepares reward round `k` of `protocol` over the feature rounds' reference sets.
    pub fn build(protocol: &Protocol, k: usize, references: &[StateSet]) -> RewardRuntime {
        let r = &protocol.reward_rounds[k];
        let source = source_round(protocol, r);
        let set = &references[source];
        RewardRuntime {
            source,
            pairs: r.query_pairs(protocol.seed, set),
            inspections: r.inspection_sets(protocol.seed, set),
        }
    }
}

/// The feature round a reward round reads its state space from: its first taught round.
fn source_round(protocol: &Protocol, r: &RewardRound) -> usize {
    r.taught.first().and_then(|(_, id)| protocol.rounds.iter().position(|f| &f.id == id)).unwrap_or_default()
}

/// One context element's value, named: how the screens and the console say which context a
/// query or a behaviour is in.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ContextValue {
    /// The element (`heat`, `sharpness`, ...).
    pub element: ContextElement,
    /// Its value, in [0, 1].
    pub value: f64,
}

/// The named values of a reward round's context `c` (one per element of its environment).
pub fn named(r: &RewardRound, c: [f64; 2]) -> Vec<ContextValue> {
    r.environment.context_elements().iter().zip(c).map(|(&element, value)| ContextValue { element, value }).collect()
}

/// The features one reward reads: per taught feature the participant's model of that round
/// (`n_answers`: the model after that many answers; `None`: their largest), or the base feature
/// where no such model is stored.
fn features_of(
    r: &RewardRound,
    models: &[(String, i64, String)],
    n_answers: Option<usize>,
) -> Result<([Option<CalibratedFeature>; 3], Vec<FeatureSource>), String> {
    let mut features: [Option<CalibratedFeature>; 3] = [None, None, None];
    let mut sources = Vec::new();
    for (feature, id) in &r.taught {
        let model = models
            .iter()
            .filter(|(round, n, _)| round == id.as_str() && n_answers.is_none_or(|want| *n == want as i64))
            .max_by_key(|(_, n, _)| *n);
        if let Some((_, _, json)) = model {
            let f =
                CalibratedFeature::from_json(json).map_err(|e| format!("round `{id}`'s model is unreadable: {e}"))?;
            if let Some(slot) = features.get_mut(*feature) {
                *slot = Some(f);
            }
        }
        sources.push(FeatureSource { feature: *feature, round: id.to_string(), n_answers: model.map(|m| m.1) });
    }
    Ok((features, sources))
}

/// Trains the reward job of reward round `k`: the participant's calibrated reward and the round's
/// comparison from their reward answers, and each one's induced trajectory in every inspection
/// context. Returns the [`RoundRewards`] as JSON, for the `rewards` table.
pub async fn reward_job(
    store: &Store,
    study: &Arc<StudyRuntime>,
    k: usize,
    job: &TrainingJob,
    answers: &[AnswerRecord],
) -> Result<String, String> {
    let r = &study.protocol.reward_rounds[k];
    let mut given: Vec<(usize, Answer)> =
        answers.iter().filter(|a| a.round == r.id.as_str()).map(|a| (a.query_index as usize, a.answer)).collect();
    given.sort_by_key(|g| g.0);
    given.retain(|g| g.0 < r.queries);
    if given.len() < r.queries {
        return Err(format!("reward round `{}` has {} of its {} answers", r.id, given.len(), r.queries));
    }
    let models = store.models(job.participant).await.map_err(|e| e.to_string())?;
    let (features, calibrated_features) = features_of(r, &models, None)?;
    let (comparison_basis, compared, comparison_features) = match r.comparison {
        RewardComparison::BaseFeatures => (RewardBasis::Base, [None, None, None], Vec::new()),
        RewardComparison::ModelsAfter(n) => {
            let (f, s) = features_of(r, &models, Some(n))?;
            (RewardBasis::Calibrated, f, s)
        }
    };
    let seed = study.protocol.seed ^ (job.participant.get() as u64).wrapping_mul(0x9E37_79B9) ^ 0x2e3a_12d5;
    let study = study.clone();
    tokio::task::spawn_blocking(move || {
        let rt = &study.rewards[k];
        let inputs = &study.inputs[rt.source];
        let states: Vec<State> = rt.pairs.iter().flat_map(|(a, b)| [a.state, b.state]).collect();
        let answers: Vec<(usize, usize, Answer)> = given.iter().map(|&(j, a)| (2 * j, 2 * j + 1, a)).collect();
        let calibrated = LearnedReward::train(RewardBasis::Calibrated, &features, inputs, &states, &answers, seed);
        let comparison = LearnedReward::train(comparison_basis, &compared, inputs, &states, &answers, seed);
        let behaviours = rt
            .inspections
            .iter()
            .map(|set| {
                let none = || format!("an inspection context has no trajectories to choose from ({:?})", set.context);
                Ok(ContextBehaviours {
                    context: set.context,
                    calibrated: induced_trajectory(&calibrated, &features, inputs, set).ok_or_else(none)?,
                    comparison: induced_trajectory(&comparison, &compared, inputs, set).ok_or_else(none)?,
                })
            })
            .collect::<Result<Vec<_>, String>>()?;
        let outcome = RoundRewards { calibrated, calibrated_features, comparison, comparison_features, behaviours };
        serde_json::to_string(&outcome).map_err(|e| e.to_string())
    })
    .await
    .map_err(|e| format!("reward training panicked: {e}"))?
}

/// The index of the reward round with this id, if the protocol has one.
pub fn reward_round(protocol: &Protocol, id: &str) -> Option<usize> {
    protocol.reward_rounds.iter().position(|r| r.id.as_str() == id)
}

/// The frames of one behaviour: the arm along the trajectory `variant`'s reward chose in
/// context `context` of reward round `k`, [`BEHAVIOUR_FRAMES`] of them.
pub fn behaviour_frames(
    study: &StudyRuntime,
    k: usize,
    rewards: &RoundRewards,
    context: usize,
    variant: RewardVariant,
) -> Result<Vec<SampledState>, String> {
    let r = &study.protocol.reward_rounds[k];
    let rt = &study.rewards[k];
    let set = rt
        .inspections
        .get(context)
        .ok_or_else(|| format!("context: round `{}` has {} contexts", r.id, rt.inspections.len()))?;
    let pair = rewards.behaviours.get(context).ok_or("the reward's behaviours do not cover this context")?;
    let chosen = match variant {
        RewardVariant::Calibrated => pair.calibrated.chosen,
        RewardVariant::Comparison => pair.comparison.chosen,
    };
    set.frames(&study.references[rt.source], chosen, BEHAVIOUR_FRAMES)
        .ok_or_else(|| format!("trajectory {chosen} is not in the context's set"))
}

/// What a participant's reward round `k` learned, read from the store.
pub async fn rewards_of(
    app: &crate::AppState,
    participant: attune_store::ParticipantId,
    k: usize,
    study: &StudyRuntime,
) -> Result<RoundRewards, crate::error::AppError> {
    use crate::error::AppError;
    let id = &study.protocol.reward_rounds[k].id;
    let json = app
        .store
        .reward(participant, id)
        .await?
        .ok_or_else(|| AppError::Conflict(format!("the rewards of round `{id}` are not learned yet")))?;
    serde_json::from_str(&json)
        .map_err(|e| AppError::Internal(format!("stored rewards of round `{id}` unreadable: {e}")))
}

/// Queues every frame of a participant's behaviours (each context, both rewards) to be drawn
/// ahead into the frame cache, at the camera and size the comparison page first asks for
/// ([`crate::stream::BEHAVIOUR_SIZE`], the front camera), in idle render time. The lane of frames
/// drawn ahead is bounded; frames dropped from it are drawn when asked for.
pub fn draw_behaviours_ahead(app: &crate::AppState, study: &StudyRuntime, k: usize, outcome: &str) {
    if app.limits.draw_ahead == 0 {
        return;
    }
    let Ok(rewards) = serde_json::from_str::<RoundRewards>(outcome) else { return };
    let env = study.protocol.reward_rounds[k].environment;
    let mut frames = Vec::new();
    for context in 0..rewards.behaviours.len() {
        for variant in RewardVariant::BOTH {
            if let Ok(f) = behaviour_frames(study, k, &rewards, context, variant) {
                frames.extend(f);
            }
        }
    }
    crate::stream::draw_behaviour_ahead(app, env, &frames);
}
