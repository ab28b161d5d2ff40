//! The frames the render stream and the break screens draw: a query's state, a behaviour's
//! frames, a round's model or base feature over its reference poses; each with what it shows
//! (its [`FrameContent`], the frame cache's key) and what its viewer is likely to ask for next.

use crate::frame_cache::FrameContent;
use crate::rendering::{Build, ImageFormat};
use crate::{ServiceError, Session, StudyRuntime, StudyService};
use attune_learn::CalibratedFeature;
use attune_render::{Camera, CameraPreset};
use attune_sim::visualisation_set;
use attune_study::flow::{Step, current_step};
use attune_study::protocol::{ModelVariant, RoundId};
use attune_study::step_payload::RewardVariant;
use attune_view as view;
use std::sync::Arc;

/// What a view draws, and what its viewer is likely to ask for next.
pub struct Framed {
    /// Builds the frame, on the render thread.
    pub build: Build,
    /// What the frame shows, for the frame cache.
    pub content: FrameContent,
    /// Views to draw ahead, in idle render time, once the viewer settles.
    pub ahead: Vec<Ahead>,
}

/// A view to draw ahead at the size and format of the last frame.
pub struct Ahead {
    /// Builds the frame, on the render thread.
    pub build: Build,
    /// What the frame shows, for the frame cache.
    pub content: FrameContent,
    /// The camera it is drawn from.
    pub camera: AheadCamera,
}

/// Where a frame drawn ahead is looked at from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AheadCamera {
    /// The camera of the frame just drawn: for the other state, toggled to next.
    InUse,
    /// The front camera, where every query starts (web/screens/query.js): in a uniform round
    /// every participant's front views of query k are one picture.
    Front,
}

impl Framed {
    /// A frame with nothing to draw ahead of it.
    pub fn alone((build, content): (Build, FrameContent)) -> Framed {
        Framed { build, content, ahead: Vec::new() }
    }
}

/// A query state's frame: what it draws and shows.
pub fn state_view(
    env: attune_sim::Environment,
    state: attune_sim::SampledState,
    hidden: &[attune_sim::SceneObject],
) -> (Build, FrameContent) {
    let content = FrameContent::state(env, &state, hidden);
    let hidden = hidden.to_vec();
    (Box::new(move || Ok(view::state_frame(env, &state, &hidden))), content)
}

/// State `which` of reward query `index` of reward round `round`, and the other ahead.
pub fn reward_state_view(s: &Session, round: usize, index: usize, which: u8) -> Result<Framed, String> {
    let pair = s.study.rewards[round].pairs.get(index).ok_or("the query is not served yet")?;
    let (state, other) = match which {
        1 => (pair.0, pair.1),
        2 => (pair.1, pair.0),
        _ => return Err("which: must be 1 or 2".into()),
    };
    let env = s.study.protocol.reward_rounds[round].environment;
    let hidden = crate::reward_round::hidden(&s.study, round);
    let (build, content) = state_view(env, state, hidden);
    let (b, c) = state_view(env, other, hidden);
    Ok(Framed { build, content, ahead: vec![Ahead { build: b, content: c, camera: AheadCamera::InUse }] })
}

/// Frame `frame` of a behaviour, with the next few frames drawn ahead at the same camera, so a
/// playing animation finds its frames drawn.
pub fn behaviour_view(
    study: &Arc<StudyRuntime>,
    round: usize,
    rewards: &attune_learn::reward_round::RoundRewards,
    context: usize,
    variant: attune_study::step_payload::RewardVariant,
    frame: usize,
) -> Result<Framed, String> {
    let frames = crate::reward_round::behaviour_frames(study, round, rewards, context, variant)?;
    let env = study.protocol.reward_rounds[round].environment;
    let hidden = crate::reward_round::hidden(study, round);
    let at = *frames.get(frame).ok_or_else(|| format!("frame: a behaviour has {} frames", frames.len()))?;
    let (build, content) = state_view(env, at, hidden);
    let ahead = frames
        .iter()
        .skip(frame + 1)
        .take(BEHAVIOUR_AHEAD)
        .map(|&f| {
            let (build, content) = state_view(env, f, hidden);
            Ahead { build, content, camera: AheadCamera::InUse }
        })
        .collect();
    Ok(Framed { build, content, ahead })
}

/// Frames of a behaviour drawn ahead of the one asked for.
pub const BEHAVIOUR_AHEAD: usize = 4;

/// The size a comparison page loads a behaviour's frames at (the browser scales them to its
/// view): one size for every screen, so the frames drawn in the break are the ones asked for.
pub const BEHAVIOUR_SIZE: (u32, u32) = (960, 540);

/// Behaviour frames waiting to be drawn ahead at most: 20 participants' breaks of a round of
/// 8 contexts (8 x 2 x 36 frames each); each waiting frame holds one state (a few hundred bytes).
pub const BEHAVIOUR_LANE: usize = 20 * 8 * 2 * 36;

/// Queues `frames` (states of one environment, in order) to be drawn ahead from the front camera
/// at [`BEHAVIOUR_SIZE`] in JPEG, in the lane of behaviour frames.
pub fn draw_behaviour_ahead(
    app: &StudyService,
    env: attune_sim::Environment,
    hidden: &[attune_sim::SceneObject],
    frames: &[attune_sim::SampledState],
) {
    let camera = CameraPreset::Front.camera();
    for &f in frames {
        let (build, content) = state_view(env, f, hidden);
        let key = content.view(&camera, BEHAVIOUR_SIZE, ImageFormat::Jpeg);
        let at = (camera, BEHAVIOUR_SIZE, ImageFormat::Jpeg);
        app.rendering.draw_behaviour_ahead(&app.frames, build, at, key, BEHAVIOUR_LANE);
    }
}

/// A point cloud of a round's model (`None`: the base feature) over the round's reference poses,
/// and what it shows.
pub fn feature_build(
    study: &Arc<StudyRuntime>,
    round: usize,
    model: Option<CalibratedFeature>,
    context: usize,
) -> Result<(Build, FrameContent), String> {
    let r = &study.protocol.rounds[round];
    // The protocol's inspection contexts (the paper's slider snapped to four of them).
    let values = &r.inspection_contexts;
    let value =
        *values.get(context).ok_or_else(|| format!("context: round `{}` has {} contexts", r.id, values.len()))?;
    // Frames are keyed by what they show: the model's whole text, so that two participants'
    // equal models share frames.
    let text =
        model.as_ref().map(CalibratedFeature::to_json).transpose().map_err(|e| format!("a model as JSON: {e}"))?;
    let content = FrameContent::feature(study.protocol.slug.as_str(), r.id.as_str(), text.as_deref(), value);
    let study = study.clone();
    // Short: the legend panel is as wide as its title, and the page names the model beside it.
    let title = r.feature.name().to_string();
    let build: Build = Box::new(move || {
        let r = &study.protocol.rounds[round];
        let reference = &study.references[round];
        let states = visualisation_set(r.environment, &reference.states, r.context, value)
            .ok_or_else(|| format!("`{}` is not a context of the {} environment", r.context, r.environment))?;
        let shown = match model {
            Some(model) => model.evaluate(&states),
            None => states.iter().map(|s| reference.normalization.normalized(s)[r.feature_index] as f32).collect(),
        };
        Ok(view::feature_frame(r.environment, &states, &shown, (r.context, value as f32), &title, &r.hidden))
    });
    Ok((build, content))
}

/// How long a viewer must ask for nothing new before the views it is likely to ask for next are
/// drawn ahead: longer than the gap between two frames of a drag, shorter than the time it takes
/// to read the question and press a key.
pub const AHEAD_AFTER: std::time::Duration = std::time::Duration::from_millis(150);

/// How a participant looks at a query's states, for what to draw ahead of them: the other state
/// is drawn ahead at a preset camera (shared by everyone who looks from there), and at a camera
/// of the participant's own only once they were seen switching states at one. One who orbits and
/// never switches there would leave every such frame unseen.
#[derive(Debug, Default)]
pub struct Looking {
    last: Option<(u8, Camera)>,
    compares_after_orbit: bool,
}

impl Looking {
    /// A frame of state `which` was shown from `camera`.
    pub fn saw(&mut self, which: u8, camera: Camera) {
        let own = !CameraPreset::ALL.iter().any(|p| p.camera() == camera);
        self.compares_after_orbit |= own && self.last.is_some_and(|(w, c)| w != which && c == camera);
        self.last = Some((which, camera));
    }

    /// Whether the other state is worth drawing ahead at `camera`.
    pub fn other_state_ahead(&self, camera: &Camera) -> bool {
        self.compares_after_orbit || CameraPreset::ALL.iter().any(|p| p.camera() == *camera)
    }
}

/// Why a view has no frame: the viewer asked for something it may not see or that is not there
/// (said to it as is), or a service failed.
#[derive(Debug, thiserror::Error)]
pub enum FrameError {
    /// Refused, in words for the viewer.
    #[error("{0}")]
    Refused(String),
    /// The store or a stored record failed.
    #[error(transparent)]
    Service(#[from] ServiceError),
}

impl From<String> for FrameError {
    fn from(m: String) -> FrameError {
        FrameError::Refused(m)
    }
}

impl From<&str> for FrameError {
    fn from(m: &str) -> FrameError {
        FrameError::Refused(m.to_string())
    }
}

/// State `which` (1 or 2) of the participant's current query (or of the query an attention
/// check repeats, or of their reward query), with the other state and the next query's drawn
/// ahead.
pub async fn query_state(app: &StudyService, s: &Session, which: u8) -> Result<Framed, FrameError> {
    let progress = app.progress(s).await?;
    // An attention check shows the pair of the query answered just before it.
    let (round, index, query) = match current_step(&s.study.protocol, &s.condition, &progress) {
        Step::Query { round, index } => (round, index, true),
        Step::RewardQuery { round, index } => return Ok(reward_state_view(s, round, index, which)?),
        Step::AttentionCheck { round, check } => {
            (round, s.study.protocol.rounds[round].attention_checks[check].after.saturating_sub(1), false)
        }
        _ => return Err("the current step is not a query".into()),
    };
    let choices = match s.study.protocol.rounds[round].selection {
        Some(_) => app.store.choices(s.participant.id).await.map_err(ServiceError::from)?,
        None => Vec::new(),
    };
    let pair = s.study.pair_at(round, index, &choices).ok_or("the query is not served yet")?;
    let (state, other) = match which {
        1 => (pair.0, pair.1),
        2 => (pair.1, pair.0),
        _ => return Err("which: must be 1 or 2".into()),
    };
    let r = &s.study.protocol.rounds[round];
    let (build, content) = state_view(r.environment, state, &r.hidden);
    // Next: the other state at this camera; while this query is answered, the next one's (known
    // already in a uniform round, or once an active round has chosen it).
    let (b, c) = state_view(r.environment, other, &r.hidden);
    let mut ahead = vec![Ahead { build: b, content: c, camera: AheadCamera::InUse }];
    if let Some(next) = s.study.pair_at(round, index + 1, &choices).filter(|_| query) {
        for (state, camera) in [(next.0, AheadCamera::Front), (next.1, AheadCamera::Front)] {
            let (build, content) = state_view(r.environment, state, &r.hidden);
            ahead.push(Ahead { build, content, camera });
        }
    }
    Ok(Framed { build, content, ahead })
}

/// The model at position `k` of the participant's current round's order, in inspection context
/// `context`.
pub async fn participant_model(
    app: &StudyService,
    s: &Session,
    k: usize,
    context: usize,
) -> Result<Framed, FrameError> {
    let progress = app.progress(s).await?;
    let round = match current_step(&s.study.protocol, &s.condition, &progress) {
        Step::Likert { round, .. } | Step::Ranking { round } => round,
        _ => return Err("models are shown once a round's models are ready".into()),
    };
    let order = attune_study::flow::shown_models(&s.condition, round, &progress.rounds[round]);
    let variant = order.get(k).ok_or_else(|| format!("position: this round has {} models", order.len()))?;
    let model = match variant {
        ModelVariant::BaseFeature => None,
        ModelVariant::Trained(n) => {
            let r = &s.study.protocol.rounds[round].id;
            let stored = app.store.model(s.participant.id, r, *n as i64).await.map_err(ServiceError::from)?;
            Some(stored.ok_or("the model is not trained yet")?)
        }
    };
    Ok(feature_build(&s.study, round, model, context).map(Framed::alone)?)
}

/// Frame `frame` of behaviour `which` (1 or 2, in the order shown) of the participant's current
/// comparison.
pub async fn participant_behaviour(
    app: &StudyService,
    s: &Session,
    which: u8,
    frame: usize,
) -> Result<Framed, FrameError> {
    let progress = app.progress(s).await?;
    let Step::Behaviour { round, context } = current_step(&s.study.protocol, &s.condition, &progress) else {
        return Err("behaviours are shown on a behaviour comparison".into());
    };
    let first = s.condition.shown_first(round, context);
    let variant = match which {
        1 => first,
        2 => first.other(),
        _ => return Err("which: must be 1 or 2".into()),
    };
    let rewards = crate::reward_round::rewards_of(app, s.participant.id, round, &s.study).await?;
    Ok(behaviour_view(&s.study, round, &rewards, context, variant, frame)?)
}

/// A participant's model (by number, round and answers) in inspection context `context`, for a
/// researcher who may see it.
pub async fn researcher_model(
    app: &StudyService,
    study: &Arc<StudyRuntime>,
    number: i64,
    round: &RoundId,
    n: i64,
    context: usize,
) -> Result<Framed, FrameError> {
    let k = feature_round(study, round)?;
    let p = participant(app, study, number).await?;
    let model = app.store.model(p.id, round, n).await.map_err(ServiceError::from)?;
    let model = model.ok_or_else(|| format!("no model of participant {number}, round `{round}`, {n} answers"))?;
    Ok(feature_build(study, k, Some(model), context).map(Framed::alone)?)
}

/// Frame `frame` of a participant's behaviour under one reward in one context of a reward
/// round, for a researcher who may see it.
pub async fn researcher_behaviour(
    app: &StudyService,
    study: &Arc<StudyRuntime>,
    number: i64,
    round: &RoundId,
    (context, variant, frame): (usize, RewardVariant, usize),
) -> Result<Framed, FrameError> {
    let k = crate::reward_round::reward_round(&study.protocol, round)
        .ok_or_else(|| format!("round: no reward round `{round}`"))?;
    let p = participant(app, study, number).await?;
    let rewards = crate::reward_round::rewards_of(app, p.id, k, study).await?;
    Ok(behaviour_view(study, k, &rewards, context, variant, frame)?)
}

/// A round's base feature in inspection context `context`.
pub fn base(study: &Arc<StudyRuntime>, round: &RoundId, context: usize) -> Result<Framed, FrameError> {
    let k = feature_round(study, round)?;
    Ok(feature_build(study, k, None, context).map(Framed::alone)?)
}

async fn participant(
    app: &StudyService,
    study: &StudyRuntime,
    number: i64,
) -> Result<attune_store::Participant, FrameError> {
    let p = app.store.participant_by_number(study.id, number).await.map_err(ServiceError::from)?;
    Ok(p.ok_or_else(|| format!("participant: no participant {number}"))?)
}

/// The index of the feature round `round`, or the viewer's error.
fn feature_round(study: &StudyRuntime, round: &RoundId) -> Result<usize, FrameError> {
    let k = study.protocol.rounds.iter().position(|r| &r.id == round);
    Ok(k.ok_or_else(|| format!("round: no round `{round}`"))?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_other_state_is_drawn_ahead_at_a_participants_own_camera_only_once_they_switch_at_one() {
        let front = CameraPreset::Front.camera();
        let orbit = |yaw: f32| Camera { yaw: front.yaw + yaw, ..front };
        let mut l = Looking::default();
        l.saw(1, front);
        assert!(l.other_state_ahead(&front), "a preset: shared by everyone who looks from there");
        l.saw(2, front);
        l.saw(2, orbit(5.0));
        l.saw(2, orbit(10.0));
        assert!(!l.other_state_ahead(&orbit(10.0)), "orbiting alone says nothing of switching there");
        assert!(l.other_state_ahead(&CameraPreset::Top.camera()));
        // switching states at a preset is not it either
        l.saw(1, front);
        l.saw(2, front);
        assert!(!l.other_state_ahead(&orbit(10.0)));
        // switching at a camera of their own: from now on, wherever they orbit
        l.saw(2, orbit(20.0));
        l.saw(1, orbit(20.0));
        assert!(l.other_state_ahead(&orbit(33.0)));
    }

    use attune_study::protocol::Protocol;

    async fn demo() -> Arc<StudyRuntime> {
        // The runtime keeps what it needs in memory; the store is not used after loading.
        let dir = tempfile::tempdir().expect("a scratch folder");
        let store =
            attune_store::Store::open(&format!("sqlite://{}", dir.path().join("s.db").display())).await.unwrap();
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let protocol = Protocol::load(&root.join("studies/demo.toml")).unwrap();
        Arc::new(StudyRuntime::load(&store, protocol).await.unwrap())
    }

    fn values(build: Build) -> Vec<f32> {
        build().unwrap().points.unwrap().values
    }

    #[tokio::test]
    async fn a_learned_models_points_follow_the_context_and_the_base_features_do_not() {
        let study = demo().await;
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let model = std::fs::read_to_string(root.join("docs/results/perfect/models/utensil_stove.json")).unwrap();
        let model = attune_learn::CalibratedFeature::from_json(&model).unwrap();
        let (cold, cold_content) = feature_build(&study, 0, Some(model.clone()), 0).unwrap();
        let (hot, hot_content) = feature_build(&study, 0, Some(model), 3).unwrap();
        assert_ne!(cold_content, hot_content, "two contexts are two frames");
        let (cold, hot) = (values(cold), values(hot));
        assert_eq!(cold.len(), attune_study::protocol::DEFAULT_REFERENCE_STATES);
        let changed = cold.iter().zip(&hot).filter(|(a, b)| (*a - *b).abs() > 0.05).count();
        assert!(changed > cold.len() / 10, "the stove feature depends on the heat: {changed} points changed");
        // the base feature is the plain stove distance: the same in every context
        let (base_cold, base_content) = feature_build(&study, 0, None, 0).unwrap();
        assert_ne!(base_content, cold_content, "the base feature is not the model");
        let base_cold = values(base_cold);
        let base_hot = values(feature_build(&study, 0, None, 3).unwrap().0);
        assert_eq!(base_cold, base_hot);
        assert!(feature_build(&study, 0, None, 4).is_err(), "models are shown in four of heat's 8 values");
    }
}
