//! A study's reward rounds on the server: the queries' pairs and the inspection contexts'
//! trajectory sets (the same for every participant, prepared when the study loads), the reward
//! job that learns a participant's two rewards and the behaviour of each, and the frames of a
//! behaviour's animation.
//!
//! A reward round's answers are stored in `answers` under the round's id, its job in
//! `training_jobs` like a feature round's (so leases, retries and the break work alike), and what
//! the job learned in `rewards` ([`attune_learn::reward_round::RoundRewards`] as JSON).

use crate::StudyRuntime;
use crate::trainer::JobError;
use attune_learn::CalibratedFeature;
use attune_learn::reward_round::{
    ContextBehaviours, FeatureSource, LearnedReward, RewardBasis, RoundRewards, induced_trajectory,
};
use attune_sim::{Answer, SampledState, State, StateSet, TrajectorySet};
use attune_store::{AnswerRecord, Store, TrainingJob};
use attune_study::protocol::{BEHAVIOUR_FRAMES, Protocol, RewardComparison, RewardRound};
use attune_study::step_payload::RewardVariant;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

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

pub use attune_study::screen::{ContextValue, named};

/// The features one reward reads: per taught feature the participant's model of that round
/// (`n_answers`: the model after that many answers; `None`: their largest), or the base feature
/// where no such model is stored.
fn features_of(
    r: &RewardRound,
    models: &[(attune_study::protocol::RoundId, i64, CalibratedFeature)],
    n_answers: Option<usize>,
) -> Result<([Option<CalibratedFeature>; 3], Vec<FeatureSource>), JobError> {
    let mut features: [Option<CalibratedFeature>; 3] = [None, None, None];
    let mut sources = Vec::new();
    for (feature, id) in &r.taught {
        let model = models
            .iter()
            .filter(|(round, n, _)| round == id && n_answers.is_none_or(|want| *n == want as i64))
            .max_by_key(|(_, n, _)| *n);
        if let (Some((_, _, f)), Some(slot)) = (model, features.get_mut(*feature)) {
            *slot = Some(f.clone());
        }
        sources.push(FeatureSource { feature: *feature, round: id.to_string(), n_answers: model.map(|m| m.1) });
    }
    Ok((features, sources))
}

/// Trains the reward job of reward round `k`: the participant's calibrated reward and the round's
/// comparison from their reward answers, and each one's induced trajectory in every inspection
/// context: the [`RoundRewards`], for the `rewards` table.
pub async fn reward_job(
    store: &Store,
    study: &Arc<StudyRuntime>,
    k: usize,
    job: &TrainingJob,
    answers: &[AnswerRecord],
) -> Result<RoundRewards, JobError> {
    let r = &study.protocol.reward_rounds[k];
    let mut given: Vec<(usize, Answer)> =
        answers.iter().filter(|a| a.round == r.id.as_str()).map(|a| (a.query_index as usize, a.answer)).collect();
    given.sort_by_key(|g| g.0);
    given.retain(|g| g.0 < r.queries);
    if given.len() < r.queries {
        return Err(JobError::Data(format!(
            "reward round `{}` has {} of its {} answers",
            r.id,
            given.len(),
            r.queries
        )));
    }
    let models = store.models(job.participant).await?;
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
                let none = || {
                    JobError::Data(format!(
                        "an inspection context has no trajectories to choose from ({:?})",
                        set.context
                    ))
                };
                Ok(ContextBehaviours {
                    context: set.context,
                    calibrated: induced_trajectory(&calibrated, &features, inputs, set).ok_or_else(none)?,
                    comparison: induced_trajectory(&comparison, &compared, inputs, set).ok_or_else(none)?,
                })
            })
            .collect::<Result<Vec<_>, JobError>>()?;
        Ok(RoundRewards { calibrated, calibrated_features, comparison, comparison_features, behaviours })
    })
    .await
    .map_err(crate::trainer::JobError::panicked("reward training"))?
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
    app: &crate::StudyService,
    participant: attune_store::ParticipantId,
    k: usize,
    study: &StudyRuntime,
) -> Result<RoundRewards, crate::ServiceError> {
    let id = &study.protocol.reward_rounds[k].id;
    app.store
        .reward(participant, id)
        .await?
        .ok_or_else(|| crate::ServiceError::NotReady(format!("the rewards of round `{id}` are not learned yet")))
}

/// Queues every frame of a participant's behaviours (each context, both rewards) to be drawn
/// ahead into the frame cache, at the camera and size the comparison page first asks for
/// ([`crate::frames::BEHAVIOUR_SIZE`], the front camera), in idle render time. The lane of frames
/// drawn ahead is bounded; frames dropped from it are drawn when asked for.
pub fn draw_behaviours_ahead(app: &crate::StudyService, study: &StudyRuntime, k: usize, rewards: &RoundRewards) {
    if app.draw_ahead == 0 {
        return;
    }
    let env = study.protocol.reward_rounds[k].environment;
    let mut frames = Vec::new();
    for context in 0..rewards.behaviours.len() {
        for variant in RewardVariant::BOTH {
            if let Ok(f) = behaviour_frames(study, k, rewards, context, variant) {
                frames.extend(f);
            }
        }
    }
    crate::frames::draw_behaviour_ahead(app, env, hidden(study, k), &frames);
}

/// A participant's reward rounds as the console shows them
/// (`GET /api/researcher/studies/{slug}/participants/{number}/rewards`).
#[derive(Debug, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ParticipantRewards {
    /// The study's slug.
    pub study: String,
    /// The participant's number.
    pub participant: i64,
    /// Each reward round of the protocol, in order.
    pub rounds: Vec<RewardRoundView>,
}

/// One participant's reward round.
#[derive(Debug, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct RewardRoundView {
    /// The round's id.
    pub round: String,
    /// Its environment.
    pub environment: attune_sim::Environment,
    /// The environment's features, in the order of the weights.
    pub features: Vec<attune_sim::BaseFeature>,
    /// Reward queries answered, of `queries`.
    pub answered: usize,
    /// Reward queries in the round.
    pub queries: usize,
    /// The reward job's status (`queued`, `running`, `done`, `failed`), none before the last answer.
    pub job: Option<String>,
    /// Why the job's last try failed, if it did.
    pub error: Option<String>,
    /// The calibrated reward, once learned.
    pub calibrated: Option<RewardView>,
    /// The comparison, once learned.
    pub comparison: Option<RewardView>,
    /// `base` or `models_after_N`: what the comparison is.
    pub comparison_kind: String,
    /// Per inspection context, the behaviours and the participant's choice.
    pub contexts: Vec<ContextView>,
    /// Frames of each behaviour's animation (stream `show`: `{"kind":"behaviour","study",
    /// "participant","round","context","reward","frame"}`).
    pub frames: usize,
    /// Frames a second to play them at.
    pub frames_per_second: usize,
}

/// One learned reward.
#[derive(Debug, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct RewardView {
    /// One weight per feature of the environment.
    pub weights: Vec<f32>,
    /// Which model it read per taught feature (the others read base features).
    pub reads: Vec<FeatureRead>,
    /// Reward answers it learned from (ties are left out).
    pub pairs: usize,
}

/// The model a reward read for one feature.
#[derive(Debug, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct FeatureRead {
    /// The feature.
    pub feature: attune_sim::BaseFeature,
    /// The round that taught it.
    pub round: String,
    /// Answers its model was trained on; none: no model was stored, the base feature was read.
    pub n_answers: Option<i64>,
}

/// One inspection context of a participant's reward round.
#[derive(Debug, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ContextView {
    /// The context's value of each element.
    pub context_values: Vec<ContextValue>,
    /// The calibrated reward's behaviour, once learned.
    pub calibrated: Option<BehaviourView>,
    /// The comparison's.
    pub comparison: Option<BehaviourView>,
    /// What the participant said, once they compared the two here.
    pub choice: Option<ChoiceView>,
}

/// One behaviour: which trajectory of the context's set its reward chose.
#[derive(Debug, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct BehaviourView {
    /// The trajectory's index in the set.
    pub chosen: usize,
    /// Its learned return (the highest of the set's); none for an empty set.
    pub learned_return: Option<f64>,
    /// Trajectories in the set.
    pub of: usize,
}

/// A participant's comparison in one context.
#[derive(Debug, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ChoiceView {
    /// Whose behaviour was shown first.
    pub shown_first: RewardVariant,
    /// Which moved as they wanted.
    pub preferred: attune_study::step_payload::BehaviourChoice,
    /// How well the calibrated reward's behaviour did (1-7).
    pub calibrated_rating: i64,
    /// How well the comparison's did (1-7).
    pub comparison_rating: i64,
}

/// Everything [`ParticipantRewards`] says of participant `p`.
pub async fn participant_rewards(
    app: &crate::StudyService,
    study: &StudyRuntime,
    slug: String,
    p: &attune_store::Participant,
) -> Result<ParticipantRewards, crate::ServiceError> {
    use attune_study::step_key::StepKey;
    use attune_study::step_payload::StepPayload;
    let counts = app.store.answer_counts(p.id).await?;
    let jobs = app.store.jobs(p.id).await?;
    let steps = app.store.completed_steps(p.id).await?;
    let mut rounds = Vec::new();
    for r in &study.protocol.reward_rounds {
        let features = r.environment.features().to_vec();
        let job = jobs.iter().rfind(|j| j.round == r.id.as_str());
        let learned = app.store.reward(p.id, &r.id).await?;
        let view = |reward: &LearnedReward, sources: &[FeatureSource]| RewardView {
            weights: reward.weights.to_vec(),
            reads: sources
                .iter()
                .filter_map(|s| {
                    Some(FeatureRead {
                        feature: *features.get(s.feature)?,
                        round: s.round.clone(),
                        n_answers: s.n_answers,
                    })
                })
                .collect(),
            pairs: reward.pairs.len(),
        };
        let behaviour = |t: &attune_learn::reward_round::InducedTrajectory| BehaviourView {
            chosen: t.chosen,
            learned_return: t.returns.get(t.chosen).copied(),
            of: t.returns.len(),
        };
        let contexts = r
            .contexts
            .iter()
            .enumerate()
            .map(|(c, &value)| {
                let pair = learned.as_ref().and_then(|l| l.behaviours.get(c));
                let choice = steps.iter().find_map(|(key, payload)| match (key, payload) {
                    (
                        StepKey::Behaviour { round, context },
                        StepPayload::Behaviour { shown_first, preferred, calibrated_rating, comparison_rating, .. },
                    ) if *round == r.id && *context == c => Some(ChoiceView {
                        shown_first: *shown_first,
                        preferred: *preferred,
                        calibrated_rating: *calibrated_rating,
                        comparison_rating: *comparison_rating,
                    }),
                    _ => None,
                });
                ContextView {
                    context_values: named(r, value),
                    calibrated: pair.map(|b| behaviour(&b.calibrated)),
                    comparison: pair.map(|b| behaviour(&b.comparison)),
                    choice,
                }
            })
            .collect();
        rounds.push(RewardRoundView {
            round: r.id.to_string(),
            environment: r.environment,
            features: features.clone(),
            answered: counts.iter().find(|(round, _)| *round == r.id).map(|(_, n)| *n as usize).unwrap_or(0),
            queries: r.queries,
            job: job.map(|j| j.status.name().to_string()),
            error: job.and_then(|j| j.error.clone()),
            calibrated: learned.as_ref().map(|l| view(&l.calibrated, &l.calibrated_features)),
            comparison: learned.as_ref().map(|l| view(&l.comparison, &l.comparison_features)),
            comparison_kind: match r.comparison {
                RewardComparison::BaseFeatures => "base".into(),
                RewardComparison::ModelsAfter(n) => format!("models_after_{n}"),
            },
            contexts,
            frames: BEHAVIOUR_FRAMES,
            frames_per_second: attune_study::protocol::BEHAVIOUR_FPS,
        });
    }
    Ok(ParticipantRewards { study: slug, participant: p.number, rounds })
}

/// The scene objects a reward round's views leave out: its first taught round's (the paper's
/// Utensil rounds hide the laptop, which none of their features concern), so the scene the
/// participant judges overall is the one they taught in.
pub fn hidden(study: &StudyRuntime, k: usize) -> &[attune_sim::SceneObject] {
    study.protocol.rounds.get(study.rewards[k].source).map(|r| r.hidden.as_slice()).unwrap_or_default()
}
