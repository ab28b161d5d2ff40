//! Study protocols: TOML files in `studies/`, parsed and validated into a [`Protocol`].
//!
//! Every error names the file, the key and what is wrong, so that a researcher editing a
//! protocol can fix it from the message alone.

use attune_sim::{BaseFeature, ContextElement, Environment, SampledState, SceneObject, StateSet};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use std::fmt;
use std::path::Path;

mod parse;
mod reward;

pub use reward::{
    BEHAVIOUR_FPS, BEHAVIOUR_FRAMES, MAX_REWARD_CONTEXTS, REWARD_QUERIES, RewardComparison, RewardRound,
    TRAJECTORIES_PER_CONTEXT,
};

/// A protocol that could not be loaded: which file, which key, and what is wrong.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{file}: {key}: {problem}")]
pub struct ProtocolError {
    /// The protocol file.
    pub file: String,
    /// The offending key, as a path (`rounds[1].models_after`), or `(file)` for the whole file.
    pub key: String,
    /// What is wrong.
    pub problem: String,
}

/// Text that is not a [`StudySlug`].
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("`{0}` is not a slug (1-40 of a-z, 0-9 and -, not starting with -)")]
pub struct BadSlug(pub String);

/// A study's URL slug: 1-40 lowercase ASCII letters, digits and hyphens, not starting with a
/// hyphen.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct StudySlug(String);

impl StudySlug {
    /// Validates a slug.
    pub fn parse(s: &str) -> Result<StudySlug, BadSlug> {
        let ok_chars = s.chars().all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '-');
        if s.is_empty() || s.len() > 40 || !ok_chars || s.starts_with('-') {
            return Err(BadSlug(s.to_string()));
        }
        Ok(StudySlug(s.to_string()))
    }
    /// The slug text.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

/// A slug is looked up by the text of a URL (`studies.get("hri26")`): it hashes and compares as
/// its text, so this is sound.
impl std::borrow::Borrow<str> for StudySlug {
    fn borrow(&self) -> &str {
        &self.0
    }
}

impl fmt::Display for StudySlug {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

/// Text that is not a [`RoundId`].
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("`{0}` is not a round id (1-40 of a-z, 0-9, - and _)")]
pub struct BadRoundId(pub String);

/// A round's id, unique in its protocol: 1-40 lowercase ASCII letters, digits, `-` and `_`. Never
/// a `:`, so it can be a part of a [`crate::step_key::StepKey`] (`likert:ROUND:POSITION`), and
/// safe in a file name.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct RoundId(String);

impl RoundId {
    /// Validates an id.
    pub fn parse(s: &str) -> Result<RoundId, BadRoundId> {
        let ok_chars = s.chars().all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '-' || c == '_');
        if s.is_empty() || s.len() > 40 || !ok_chars {
            return Err(BadRoundId(s.to_string()));
        }
        Ok(RoundId(s.to_string()))
    }
    /// The id's text.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

/// Reads as its text wherever text is wanted (a store column, a file name, a message); text
/// never becomes a `RoundId` without [`RoundId::parse`].
impl std::ops::Deref for RoundId {
    type Target = str;
    fn deref(&self) -> &str {
        &self.0
    }
}

impl fmt::Display for RoundId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::str::FromStr for RoundId {
    type Err = BadRoundId;
    fn from_str(s: &str) -> Result<RoundId, BadRoundId> {
        RoundId::parse(s)
    }
}

impl PartialEq<str> for RoundId {
    fn eq(&self, other: &str) -> bool {
        self.0 == other
    }
}

impl PartialEq<String> for RoundId {
    fn eq(&self, other: &String) -> bool {
        self.0 == *other
    }
}

/// A stored row's round (text) against a protocol's.
impl PartialEq<RoundId> for String {
    fn eq(&self, other: &RoundId) -> bool {
        *self == other.0
    }
}

impl PartialEq<&str> for RoundId {
    fn eq(&self, other: &&str) -> bool {
        self.0 == *other
    }
}

impl serde::Serialize for RoundId {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&self.0)
    }
}

impl<'de> serde::Deserialize<'de> for RoundId {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<RoundId, D::Error> {
        let text = <std::borrow::Cow<'de, str>>::deserialize(d)?;
        RoundId::parse(&text).map_err(serde::de::Error::custom)
    }
}

#[cfg(feature = "openapi")]
impl utoipa::PartialSchema for RoundId {
    fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
        use utoipa::openapi::schema::{ObjectBuilder, Type};
        ObjectBuilder::new()
            .schema_type(Type::String)
            .description(Some("A round's id, as its protocol names it"))
            .pattern(Some(r"^[a-z0-9_-]{1,40}$"))
            .examples(["stove"])
            .into()
    }
}

#[cfg(feature = "openapi")]
impl utoipa::ToSchema for RoundId {}

/// A questionnaire given after a round's queries.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum Questionnaire {
    /// System Usability Scale: 10 items, 5-point.
    Sus,
    /// NASA-TLX raw: 6 subscales, 21-point.
    NasaTlx,
}

impl Questionnaire {
    /// The protocol name.
    pub fn name(self) -> &'static str {
        match self {
            Questionnaire::Sus => "sus",
            Questionnaire::NasaTlx => "nasa_tlx",
        }
    }
    fn parse(s: &str) -> Option<Questionnaire> {
        [Questionnaire::Sus, Questionnaire::NasaTlx].into_iter().find(|q| q.name() == s)
    }
}

/// A name that is not a questionnaire.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("`{0}` is not a questionnaire (sus, nasa_tlx)")]
pub struct UnknownQuestionnaire(pub String);

impl std::str::FromStr for Questionnaire {
    type Err = UnknownQuestionnaire;
    fn from_str(s: &str) -> Result<Questionnaire, UnknownQuestionnaire> {
        Questionnaire::parse(s).ok_or_else(|| UnknownQuestionnaire(s.to_string()))
    }
}

/// One of the unlabeled models a participant inspects after a round.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum ModelVariant {
    /// The uncalibrated base feature (the "0 queries" model).
    BaseFeature,
    /// A calibrated feature trained on the round's first `n` answers.
    Trained(usize),
}

impl ModelVariant {
    /// As stored with Likert ratings and ranks: `base`, `trained_25`, ...
    pub fn name(&self) -> String {
        self.to_string()
    }
}

/// A name that is not a [`ModelVariant`]'s.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("`{0}` is not a model (base, trained_N)")]
pub struct UnknownModel(pub String);

impl std::str::FromStr for ModelVariant {
    type Err = UnknownModel;
    /// Reads back [`ModelVariant::name`].
    fn from_str(s: &str) -> Result<ModelVariant, UnknownModel> {
        let bad = || UnknownModel(s.to_string());
        match s {
            "base" => Ok(ModelVariant::BaseFeature),
            _ => s.strip_prefix("trained_").and_then(|n| n.parse().ok()).map(ModelVariant::Trained).ok_or_else(bad),
        }
    }
}

impl fmt::Display for ModelVariant {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ModelVariant::BaseFeature => f.write_str("base"),
            ModelVariant::Trained(n) => write!(f, "trained_{n}"),
        }
    }
}

/// On the wire and in the store a model is its name (`base`, `trained_25`).
impl serde::Serialize for ModelVariant {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> serde::Deserialize<'de> for ModelVariant {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<ModelVariant, D::Error> {
        let text = <std::borrow::Cow<'de, str>>::deserialize(d)?;
        text.parse().map_err(serde::de::Error::custom)
    }
}

#[cfg(feature = "openapi")]
impl utoipa::PartialSchema for ModelVariant {
    fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
        use utoipa::openapi::schema::{ObjectBuilder, Type};
        ObjectBuilder::new()
            .schema_type(Type::String)
            .description(Some(
                "A model shown for inspection: `base` (the base feature) or `trained_N` (trained on N answers)",
            ))
            .pattern(Some(r"^(base|trained_[0-9]{1,9})$"))
            .examples(["trained_25"])
            .into()
    }
}

#[cfg(feature = "openapi")]
impl utoipa::ToSchema for ModelVariant {}

/// A query round: one feature of one environment, taught through contextual feature queries.
#[derive(Clone, Debug, PartialEq)]
pub struct Round {
    /// Identifier, unique in the protocol.
    pub id: RoundId,
    /// The environment.
    pub environment: Environment,
    /// The feature taught.
    pub feature: BaseFeature,
    /// Its index among the environment's three features.
    pub feature_index: usize,
    /// How participants read the feature ("distance to the stove").
    pub feature_name: String,
    /// The context element whose effect is taught (shown discretised).
    pub context: ContextElement,
    /// Contextual feature queries asked.
    pub queries: usize,
    /// Answer counts after which a model is trained (strictly increasing, at most `queries`).
    pub models_after: Vec<usize>,
    /// The written-preference prompt shown before the queries.
    pub preference_prompt: String,
    /// Questionnaires after the queries.
    pub questionnaires: Vec<Questionnaire>,
    /// Whether each inspected model is rated on the Likert items.
    pub likert: bool,
    /// Whether the inspected models are ranked.
    pub ranking: bool,
    /// Where the round's state pairs come from and which context elements vary in them.
    pub pairs: PairSet,
    /// Scene objects left undrawn in the round's views, its queries and its models alike.
    pub hidden: Vec<SceneObject>,
    /// The values of `context` a participant can show the round's models in (the inspection
    /// slider snaps to these), lowest first; each is one of the context's discrete values.
    pub inspection_contexts: Vec<f64>,
    /// How many reference states the round's models are shown over (and its inputs scaled by).
    pub reference_states: usize,
    /// Earlier queries asked again later in the round with the sides swapped, to see whether a
    /// participant answers the same way twice (`repeats`, default 0). Repeats are asked on top of
    /// `queries` and never trained on.
    pub repeats: usize,
    /// How the round's queries are chosen: `None` uniformly, the same pairs for everyone (the
    /// paper's design, `selection = "uniform"`); otherwise actively, per participant, from the
    /// round's candidate states after a warm-up of its first pairs.
    pub selection: Option<ActiveSelection>,
    /// Instructed-response checks placed among the round's queries (`attention_checks`), in
    /// order of `after`; never trained on, never counted as queries.
    pub attention_checks: Vec<crate::checks::AttentionCheck>,
    /// Whether participants who join after enough others completed the study start the round's
    /// features from the crowd's (`warm_start = "population"`), and ask fewer queries then.
    pub warm_start: Option<WarmStart>,
}

/// A round's warm start from earlier participants (`warm_start = "population"`).
///
/// Whether a participant starts from the crowd is decided once, from how many participants had
/// completed the study (pilots left out) when they joined, so that their part's length is known
/// from its first page and a reload never changes it. Their models are then trained from a
/// population prior over the completed, unflagged earlier participants' answers to the round,
/// never their own (`attune-http` trains it; the learning crate's `warm_start` module is the
/// method).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct WarmStart {
    /// Participants who must have completed the study before one joins for them to start from
    /// the crowd (`warm_start_minimum`, default [`WarmStart::DEFAULT_MINIMUM`]); below it they
    /// start from nothing, as in a round without a warm start.
    pub minimum: usize,
    /// New queries asked of a participant who starts from the crowd
    /// (`queries_after_warm_start`, one of the round's `models_after`, so that the last model they
    /// see is one every participant sees); `None`: the round's queries.
    pub queries: Option<usize>,
    /// How their features start from the crowd (`warm_start_prior`).
    pub prior: WarmStartPrior,
}

impl WarmStart {
    /// `warm_start_minimum`'s default: below five earlier people a crowd is mostly noise.
    pub const DEFAULT_MINIMUM: usize = 5;
}

/// How a warm-started participant's features start from the crowd: the three kinds the
/// learning crate compares (docs/warm-start.md). The study only names the choice.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum WarmStartPrior {
    /// From the population feature's network: the default, the kind that met the most of the
    /// warm-start sweep's targets (docs/warm-start.md).
    Pretrained,
    /// From a meta-learned initialisation.
    Meta,
    /// From the population network, with its judgements as soft pseudo-answers that yield to
    /// the participant's own: the lowest error on average, and no dip after the first answers,
    /// but behind from scratch in a few cells of people who do not share the crowd's preference.
    Outputs,
}

impl WarmStartPrior {
    /// Every kind, in the order protocols list them.
    pub const ALL: [WarmStartPrior; 3] = [WarmStartPrior::Pretrained, WarmStartPrior::Meta, WarmStartPrior::Outputs];

    /// The protocol's name.
    pub fn name(self) -> &'static str {
        match self {
            WarmStartPrior::Pretrained => "pretrained",
            WarmStartPrior::Meta => "meta",
            WarmStartPrior::Outputs => "outputs",
        }
    }
}

/// A round's active query selection (`selection = "active"`, `strategy`, `warmup`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ActiveSelection {
    /// The strategy after the warm-up.
    pub strategy: ActiveStrategy,
    /// The first new queries asked as in a uniform round, the same for everyone.
    pub warmup: usize,
}

/// How an active round picks its queries after the warm-up. Uniform is not one of them: a
/// uniform round has no [`ActiveSelection`] at all, so an "active uniform" round cannot be
/// written down. The learning crate's selection code runs it (`attune-http` maps the names);
/// the study domain only needs the choice, not the ensemble that makes it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ActiveStrategy {
    /// The pair the ensemble's members disagree on most.
    Disagreement,
    /// The pair whose answer tells the most about which member is right.
    Information,
    /// The same, over a deep ensemble.
    DeepBald,
    /// The pair whose answer tells the most about the answers to pairs like the test's (EPIG).
    Epig,
    /// EPIG, batches spread by k-centre.
    EpigDiverse,
    /// EPIG, every other query uniform.
    EpigMixed,
    /// EPIG, half the candidates aimed at contexts (pose held, context changed, or the reverse).
    EpigContext,
}

impl ActiveStrategy {
    /// Every one, in the order protocols list them.
    pub const ALL: [ActiveStrategy; 7] = [
        ActiveStrategy::Disagreement,
        ActiveStrategy::Information,
        ActiveStrategy::DeepBald,
        ActiveStrategy::Epig,
        ActiveStrategy::EpigDiverse,
        ActiveStrategy::EpigMixed,
        ActiveStrategy::EpigContext,
    ];

    /// The name protocols and the exports use (the learning crate's strategy names).
    pub fn name(self) -> &'static str {
        match self {
            ActiveStrategy::Disagreement => "disagreement",
            ActiveStrategy::Information => "information",
            ActiveStrategy::DeepBald => "deep_bald",
            ActiveStrategy::Epig => "epig",
            ActiveStrategy::EpigDiverse => "epig_diverse",
            ActiveStrategy::EpigMixed => "epig_mixed",
            ActiveStrategy::EpigContext => "epig_context",
        }
    }
}

/// Pairs of candidate states an active round samples: its pool, whatever its query count.
pub const ACTIVE_POOL_PAIRS: usize = 200;
/// The warm-up unless the protocol says.
pub const DEFAULT_WARMUP: usize = 10;

/// What one position of a round's query sequence asks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum QuerySlot {
    /// The round's query pair `j` (0-based), the `j`-th new question.
    New(usize),
    /// Query pair `j` again, state 1 and state 2 swapped.
    Repeat(usize),
}

/// A round's state pairs: its own, or a set shared with other rounds of its environment, with
/// one or more context elements varying over their discrete values.
#[derive(Clone, Debug, PartialEq)]
pub struct PairSet {
    /// The shared set's name (`pairs = "..."`): rounds that name the same set ask about the same
    /// pairs, as the paper's two Utensil rounds did. `None`: pairs of the round's own.
    pub shared: Option<String>,
    /// The context elements that vary, each over its discrete values, in the environment's
    /// state order; any other context element is 0 in every state.
    pub vary: Vec<ContextElement>,
}

/// Reference states per round unless the protocol says: the paper's model inspection showed
/// 5,000 states.
pub const DEFAULT_REFERENCE_STATES: usize = 5000;
/// The range of `reference_states`: below a few hundred points a model's shape does not show;
/// the maximum is the heaviest frame measured within the 33 ms frame budget on a CPU rasteriser
/// at every screen size (BENCHMARKS.md, "Frames for every screen": 8,000 points).
pub const REFERENCE_STATES_RANGE: std::ops::RangeInclusive<usize> = 200..=8_000;
/// Contexts a model is shown in unless the protocol says, as in the paper's inspection.
pub const DEFAULT_INSPECTION_CONTEXTS: usize = 4;

/// `count` of `values` spread out from the lowest to the highest (all of them if there are
/// fewer): for stove heat's eight values and four contexts, 0, 2/7, 5/7 and 1.
pub fn spread_out(values: &[f64], count: usize) -> Vec<f64> {
    if values.len() <= count {
        return values.to_vec();
    }
    if count < 2 {
        return values.get(values.len() / 2).copied().into_iter().take(count).collect();
    }
    let last = (values.len() - 1) as f64;
    (0..count).map(|k| values[(last * k as f64 / (count - 1) as f64).round() as usize]).collect()
}

impl Round {
    /// The round as one participant does it: the round itself, or for a participant who starts
    /// from the crowd (`warm`) in a round with `queries_after_warm_start`, the round cut to those
    /// queries: its models after at most that many answers, its repeats at most half of them,
    /// its attention checks among them.
    /// Such a round has no repeats (the protocol refuses them together), so its query sequence
    /// is the first `queries_after_warm_start` of the whole round's, position for position.
    pub fn as_done(&self, warm: bool) -> std::borrow::Cow<'_, Round> {
        let Some(k) = self.warm_start.filter(|_| warm).and_then(|w| w.queries) else {
            return std::borrow::Cow::Borrowed(self);
        };
        std::borrow::Cow::Owned(Round {
            queries: k,
            models_after: self.models_after.iter().copied().filter(|&n| n <= k).collect(),
            attention_checks: self.attention_checks.iter().filter(|c| c.after < k).cloned().collect(),
            ..self.clone()
        })
    }

    /// Whether a participant who had `earlier_completed` others complete the study before they
    /// joined starts this round from the crowd.
    pub fn starts_warm(&self, earlier_completed: Option<i64>) -> bool {
        self.warm_start.is_some_and(|w| earlier_completed.is_some_and(|n| n >= w.minimum as i64))
    }

    /// Queries asked in all: the new ones and the repeats.
    pub fn asked(&self) -> usize {
        self.queries + self.repeats
    }

    /// The round's query sequence, one slot per position: the new queries in order, with the
    /// repeats of spread-out queries from the first half placed, spread out too, in the second
    /// half, so a repeat comes long after its original and never next to it.
    pub fn slots(&self) -> Vec<QuerySlot> {
        let (q, k) = (self.queries, self.repeats);
        let half = q / 2;
        // Repeat t asks query t * half / k again after new query half + (t + 1) (q - half) / (k + 1),
        // and never right after its original.
        let after = |t: usize| (half + (t + 1) * (q - half) / (k + 1)).max(t * half / k + 2).min(q);
        let mut out = Vec::with_capacity(q + k);
        let mut t = 0;
        for j in 0..q {
            out.push(QuerySlot::New(j));
            while t < k && after(t) == j + 1 {
                out.push(QuerySlot::Repeat(t * half / k));
                t += 1;
            }
        }
        out
    }

    /// The slot at `position`, if the round has it.
    pub fn slot(&self, position: usize) -> Option<QuerySlot> {
        self.slots().get(position).copied()
    }

    /// The position at which new query `j` is asked.
    pub fn position_of(&self, j: usize) -> Option<usize> {
        self.slots().iter().position(|&s| s == QuerySlot::New(j))
    }

    /// The query's wording, constant through the round.
    pub fn prompt(&self) -> String {
        format!("In which state is the {} better respected?", self.feature_name)
    }

    /// The models inspected after the round, in canonical order: the base feature, then each
    /// trained model.
    pub fn models(&self) -> Vec<ModelVariant> {
        std::iter::once(ModelVariant::BaseFeature)
            .chain(self.models_after.iter().map(|&n| ModelVariant::Trained(n)))
            .collect()
    }
}

/// How inspected models are ordered across participants.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ModelOrder {
    /// Appendix D.1's scheme (see [`crate::counterbalance`]).
    Paper,
}

/// Who may still enrol in a study.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Enrolment {
    /// New participants may join, up to `max_participants` in all if it is set.
    Open {
        /// The most participants the study enrols.
        max_participants: Option<u32>,
    },
    /// No one new may join (`[study] open = false`): a study that has its participants.
    Closed,
}

/// What a join link must carry as the participant's id at the recruiter (`[study] external_id`):
/// a study paid through Prolific requires Prolific's id, so that no one joins without one and a
/// link that lost it gets a clear page instead of a session nobody can be paid for.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ExternalIdRule {
    /// Whether a join without an id is refused.
    pub required: bool,
    /// The shape an id must have, if any.
    pub pattern: Option<IdPattern>,
}

/// A pattern a recruiter's ids match (a regular expression, matched against the whole id only
/// where it says `^...$`).
#[derive(Clone, Debug)]
pub struct IdPattern {
    source: String,
    regex: regex::Regex,
}

impl PartialEq for IdPattern {
    fn eq(&self, other: &IdPattern) -> bool {
        self.source == other.source
    }
}

impl IdPattern {
    /// Prolific's participant ids: 24 lower-case hex digits.
    pub const PROLIFIC: &str = "^[0-9a-f]{24}$";

    /// A pattern from its text; the regex engine's message when it is none.
    pub fn parse(source: &str) -> Result<IdPattern, String> {
        let regex = regex::RegexBuilder::new(source).size_limit(1 << 20).build().map_err(|e| e.to_string())?;
        Ok(IdPattern { source: source.to_string(), regex })
    }

    /// Whether `id` has the shape.
    pub fn matches(&self, id: &str) -> bool {
        self.regex.is_match(id)
    }

    /// The pattern as the protocol wrote it.
    pub fn as_str(&self) -> &str {
        &self.source
    }
}

impl ExternalIdRule {
    /// Whether a join's id is acceptable: `Err` says what is wrong with it, in words a
    /// participant can take back to the recruiter.
    pub fn check(&self, id: Option<&str>) -> Result<(), String> {
        match (id, &self.pattern) {
            (None, _) if self.required => Err("this study link has no participant id: please open the study from \
                 the recruiting platform's page again, so that its link carries your id"
                .into()),
            (Some(id), Some(p)) if !p.matches(id) => Err(format!(
                "the participant id in this link does not have the shape this study expects ({}): please open the \
                 study from the recruiting platform's page again",
                p.as_str()
            )),
            _ => Ok(()),
        }
    }
}

/// Joins a study takes a minute over every address, unless its protocol says (`[study]
/// joins_per_minute`): a platform's launch sends a few dozen at once, a crowd of scripts far more.
pub const DEFAULT_JOINS_PER_MINUTE: u32 = 120;

/// A validated study protocol.
#[derive(Clone, Debug, PartialEq)]
pub struct Protocol {
    /// URL slug.
    pub slug: StudySlug,
    /// Title shown to participants.
    pub title: String,
    /// Seed of the state pairs (the same for every participant).
    pub seed: u64,
    /// Consent text.
    pub consent: String,
    /// Shown on the finish page with the completion code.
    pub completion_message: String,
    /// The kinds of device participants may join from (`[study] devices`; default: every kind).
    pub devices: crate::devices::AcceptedDevices,
    /// Who may still enrol (`[study] open`, `max_participants`); participants already enrolled
    /// always come back.
    pub enrolment: Enrolment,
    /// How long a participant who started may make no request before their place and condition
    /// go to the next one to start (`[study] idle_minutes`, default 30): the participants who
    /// finish then stay balanced across conditions when others drop out. One who comes back
    /// later keeps theirs (and goes on even when the study has filled meanwhile).
    pub idle_after: std::time::Duration,
    /// The id a join link must carry (`[study] external_id`).
    pub external_id: ExternalIdRule,
    /// Joins a minute the study takes over every address (`[study] joins_per_minute`).
    pub joins_per_minute: u32,
    /// Instruction pages.
    pub instruction_pages: Vec<String>,
    /// The worked example: environment, feature and text.
    pub example: (Environment, BaseFeature, String),
    /// The feature rounds, in protocol order.
    pub rounds: Vec<Round>,
    /// The reward rounds, after every feature round, in file order.
    pub reward_rounds: Vec<RewardRound>,
    /// The round orders participants are assigned to in turn (indices into `rounds`).
    pub round_orders: Vec<Vec<usize>>,
    /// How inspected models are ordered.
    pub model_order: ModelOrder,
    /// When a participant's answers are flagged as untrustworthy (`[quality]`).
    pub quality: crate::quality::QualityRules,
    /// The code for each way a participant's part ends, and where the end page sends them
    /// (`[completion]`).
    pub completion: crate::outcome::CompletionSettings,
    /// How long a participant may take from joining (`[study] max_minutes`); past it the study
    /// ends for them with [`crate::outcome::Outcome::TimedOut`].
    pub time_limit: Option<std::time::Duration>,
    /// The comprehension quiz after the instructions (`[comprehension]`), if the study has one.
    pub comprehension: Option<crate::checks::ComprehensionQuiz>,
    /// What failed attention checks lead to (`[attention]`).
    pub attention: crate::checks::AttentionRules,
    /// The TOML text it was loaded from (exported with the data).
    pub source: String,
}

/// How long a participant may be idle before their condition is given back, unless the protocol
/// says: longer than anyone reads a page or thinks over a query, shorter than a study session.
pub const DEFAULT_IDLE_AFTER: std::time::Duration = std::time::Duration::from_secs(30 * 60);

/// Whether two protocol texts describe the same study for the data already collected under one of
/// them: equal but for who may still enrol (`[study] open`, `max_participants`), comments and
/// layout, none of which changes what a stored record means. A study that has participants may
/// take such a change (closing it, say); any other waits for a new slug.
pub fn same_study(a: &str, b: &str) -> bool {
    fn without_enrolment(text: &str) -> Option<toml::Table> {
        let mut table: toml::Table = text.parse().ok()?;
        if let Some(toml::Value::Table(study)) = table.get_mut("study") {
            study.remove("open");
            study.remove("max_participants");
        }
        Some(table)
    }
    a == b || matches!((without_enrolment(a), without_enrolment(b)), (Some(x), Some(y)) if x == y)
}

/// The longest time limit a protocol may set (minutes): a day.
pub const MAX_MINUTES: u32 = 24 * 60;

/// The longest an end page may wait before it redirects on its own (seconds).
pub const MAX_AUTO_REDIRECT_SECONDS: u32 = 600;

/// How long before the time limit a participant is warned: five minutes, or a fifth of the limit
/// when that is shorter (a ten-minute study warns at eight).
pub fn warning_before(limit: std::time::Duration) -> std::time::Duration {
    (limit / 5).min(std::time::Duration::from_secs(5 * 60))
}

/// Most queries a round may ask.
pub const MAX_QUERIES: usize = 1000;

impl Protocol {
    /// Parses and validates protocol `text`; `file` names it in errors.
    pub fn parse(file: &str, text: &str) -> Result<Protocol, ProtocolError> {
        parse::protocol(text).map_err(|p| ProtocolError { file: file.to_string(), key: p.key, problem: p.problem })
    }

    /// Loads a protocol file.
    pub fn load(path: &Path) -> Result<Protocol, ProtocolError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ProtocolError {
            file: file.clone(),
            key: "(file)".into(),
            problem: format!("cannot read: {e}"),
        })?;
        Protocol::parse(&file, &text)
    }

    /// Loads every `*.toml` in a folder, sorted by file name; slugs must be unique.
    pub fn load_dir(dir: &Path) -> Result<Vec<Protocol>, ProtocolError> {
        let folder = dir.display().to_string();
        let entries = std::fs::read_dir(dir).map_err(|e| ProtocolError {
            file: folder.clone(),
            key: "(folder)".into(),
            problem: format!("cannot read: {e}"),
        })?;
        let mut paths: Vec<_> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "toml"))
            .collect();
        paths.sort();
        let mut out: Vec<Protocol> = Vec::new();
        for p in paths {
            let protocol = Protocol::load(&p)?;
            if out.iter().any(|q| q.slug == protocol.slug) {
                return Err(ProtocolError {
                    file: p.display().to_string(),
                    key: "study.slug".into(),
                    problem: format!("`{}` is used by another protocol in {folder}", protocol.slug),
                });
            }
            out.push(protocol);
        }
        Ok(out)
    }

    /// The state pairs of a round, the same for every participant: poses from a state set seeded
    /// by the protocol seed and the round (or, for a shared set, its name), each varying context
    /// element at a seeded discrete value and the others 0, as in the paper's discretised study
    /// environment. Rounds sharing a set get the same pairs. Each state comes with the joint
    /// configuration that realises it, so it can be drawn.
    pub fn query_pairs(&self, round: usize) -> Result<Vec<(SampledState, SampledState)>, attune_sim::SamplingError> {
        let r = &self.rounds[round];
        let seed = match &r.pairs.shared {
            None => self.seed.wrapping_mul(1_000_003).wrapping_add(round as u64),
            Some(name) => self.seed.wrapping_mul(1_000_003) ^ fnv1a(name.as_bytes()),
        };
        // An active round's pairs are its candidate states, two by two: the warm-up asks the first.
        let n = if r.selection.is_some() { r.queries.max(ACTIVE_POOL_PAIRS) } else { r.queries };
        let set = StateSet::sample(r.environment, 2 * n, seed, 1, |_| {})?;
        let varying: Vec<(usize, Vec<f64>)> =
            r.pairs.vary.iter().filter_map(|&e| Some((r.environment.context_index(e)?, e.discrete_values()))).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed);
        let states: Vec<SampledState> = set
            .states
            .iter()
            .map(|s| {
                let mut state = s.state;
                state.context = [0.0, 0.0];
                for (k, values) in &varying {
                    state.context[*k] = values[rng.random_range(0..values.len())] as f32;
                }
                SampledState { state, ..*s }
            })
            .collect();
        Ok(states.chunks_exact(2).map(|c| (c[0], c[1])).collect())
    }
}

/// A stable 64-bit hash of a shared pair set's name (FNV-1a): the set's seed must not change
/// between builds, which `std`'s hasher does not promise.
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashSet;

    fn studies() -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../studies")
    }

    #[test]
    fn the_shipped_protocols_load() {
        let all = Protocol::load_dir(&studies()).unwrap();
        let slugs: Vec<&str> = all.iter().map(|p| p.slug.as_str()).collect();
        assert_eq!(slugs, vec!["demo", "hri26-active", "hri26-reward", "hri26"]);
        let hri = &all[3];
        // the reward study is the paper's study, round for round, and then its reward round
        let reward = &all[2];
        assert_eq!(reward.rounds, hri.rounds);
        assert_eq!((hri.reward_rounds.len(), reward.reward_rounds.len()), (0, 1));
        assert_eq!(reward.reward_rounds[0].queries, 20);
        assert_eq!(hri.rounds.len(), 3);
        let fam = &hri.rounds[0];
        assert_eq!(
            (fam.environment, fam.feature, fam.queries, fam.models_after.clone()),
            (Environment::Cup, BaseFeature::Laptop, 50, vec![25, 50])
        );
        for r in &hri.rounds[1..] {
            assert_eq!(
                (r.environment, r.queries, r.models_after.clone()),
                (Environment::Utensil, 100, vec![25, 50, 100])
            );
            assert_eq!(r.questionnaires, vec![Questionnaire::Sus, Questionnaire::NasaTlx]);
            assert_eq!(r.models().len(), 4);
        }
        assert_eq!(hri.rounds[1].prompt(), "In which state is the distance to the person better respected?");
        assert_eq!(hri.round_orders, vec![vec![0, 1, 2], vec![0, 2, 1]]);
        for p in &all {
            assert!(p.devices.accepts_all(), "{} accepts desktops, tablets and phones", p.slug);
        }
        let desktops_only = with("devices = [\"desktop\", \"tablet\", \"phone\"]", "devices = [\"desktop\"]").unwrap();
        assert_eq!(desktops_only.devices.devices(), &[crate::devices::Device::Desktop]);
        let unsaid = with("devices = [\"desktop\", \"tablet\", \"phone\"]\n", "").unwrap();
        assert!(unsaid.devices.accepts_all(), "a protocol that does not say accepts every device");
        assert_eq!(unsaid.enrolment, Enrolment::Open { max_participants: None }, "open, no cap, unless it says");
        let capped = with("devices = [", "max_participants = 40\ndevices = [").unwrap();
        assert_eq!(capped.enrolment, Enrolment::Open { max_participants: Some(40) });
        let closed = with("devices = [", "open = false\ndevices = [").unwrap();
        assert_eq!(closed.enrolment, Enrolment::Closed);
        let zero = with("devices = [", "max_participants = 0\ndevices = [").unwrap_err();
        assert_eq!(zero.key, "study.max_participants");
        assert_eq!(unsaid.idle_after, DEFAULT_IDLE_AFTER);
        let idle = with("devices = [", "idle_minutes = 45\ndevices = [").unwrap();
        assert_eq!(idle.idle_after, std::time::Duration::from_secs(45 * 60));
        assert_eq!(with("devices = [", "idle_minutes = 0\ndevices = [").unwrap_err().key, "study.idle_minutes");
    }

    #[test]
    fn a_protocol_can_require_the_recruiters_id_and_limit_joins() {
        let hri = std::fs::read_to_string(studies().join("hri26.toml")).unwrap();
        let with =
            |key: &str| Protocol::parse("x.toml", &hri.replacen("devices = [", &format!("{key}\ndevices = ["), 1));
        let unsaid = with("").unwrap();
        assert_eq!(
            (unsaid.external_id.clone(), unsaid.joins_per_minute),
            (ExternalIdRule::default(), DEFAULT_JOINS_PER_MINUTE)
        );
        assert!(unsaid.external_id.check(None).is_ok(), "no id needed unless the protocol says");
        let prolific = with("external_id = \"prolific\"").unwrap().external_id;
        assert!(prolific.check(Some("5f0c8a1b2c3d4e5f6a7b8c9d")).is_ok());
        assert!(prolific.check(None).unwrap_err().contains("has no participant id"));
        assert!(prolific.check(Some("{{%PROLIFIC_PID%}}")).unwrap_err().contains("^[0-9a-f]{24}$"));
        let own = with("external_id = { required = true, pattern = \"^P[0-9]{2}$\" }").unwrap().external_id;
        assert!(own.check(Some("P07")).is_ok() && own.check(Some("P007")).is_err() && own.check(None).is_err());
        let optional = with("external_id = { pattern = \"^P[0-9]+$\" }").unwrap().external_id;
        assert!(optional.check(None).is_ok() && optional.check(Some("Q1")).is_err());
        assert_eq!(with("external_id = \"mturk\"").unwrap_err().key, "study.external_id");
        assert_eq!(with("external_id = { pattern = \"^[\" }").unwrap_err().key, "study.external_id.pattern");
        assert_eq!(with("joins_per_minute = 30").unwrap().joins_per_minute, 30);
        assert_eq!(with("joins_per_minute = 0").unwrap_err().key, "study.joins_per_minute");
    }

    #[test]
    fn query_pairs_are_seeded_and_use_discrete_contexts() {
        let hri = Protocol::load(&studies().join("hri26.toml")).unwrap();
        let a = hri.query_pairs(1).unwrap();
        assert_eq!(a.len(), 100);
        assert_eq!(a, hri.query_pairs(1).unwrap(), "every participant gets the same pairs");
        assert_eq!(a, hri.query_pairs(2).unwrap(), "the two Utensil rounds share their pairs (Appendix D)");
        let discrete = |e: ContextElement| -> Vec<f32> { e.discrete_values().iter().map(|&v| v as f32).collect() };
        let (heat, sharpness) = (discrete(ContextElement::Heat), discrete(ContextElement::Sharpness));
        let mut seen = (HashSet::new(), HashSet::new());
        for (s1, s2) in &a {
            for s in [&s1.state, &s2.state] {
                assert!(heat.contains(&s.context[0]) && sharpness.contains(&s.context[1]), "{:?}", s.context);
                seen.0.insert(s.context[0].to_bits());
                seen.1.insert(s.context[1].to_bits());
            }
        }
        assert_eq!((seen.0.len(), seen.1.len()), (8, 4), "both contexts vary over all their values");
        // the familiarization round varies fullness only: heat is 0 in every state
        let fam = hri.query_pairs(0).unwrap();
        assert!(fam.iter().all(|(x, y)| x.state.context[0] == 0.0 && y.state.context[0] == 0.0));
        assert_ne!(fam[0].0.state, a[0].0.state);
        // the paper's display: the laptop is not drawn in the Utensil rounds; models are shown
        // in four spread-out contexts over 5,000 states
        let human = &hri.rounds[1];
        assert_eq!(human.hidden, vec![SceneObject::Laptop]);
        assert_eq!(human.inspection_contexts, ContextElement::Sharpness.discrete_values());
        let stove = &hri.rounds[2];
        assert_eq!(stove.inspection_contexts, vec![0.0, 2.0 / 7.0, 5.0 / 7.0, 1.0]);
        assert_eq!((stove.reference_states, fam.len()), (DEFAULT_REFERENCE_STATES, 50));
        assert!(hri.rounds[0].hidden.is_empty());
    }

    #[test]
    fn a_round_without_the_new_keys_keeps_its_own_pairs() {
        // Protocols written before pairs could be shared ask about the same pairs as before:
        // the seed and the draws of a round's own pairs did not change.
        let own = with("pairs = \"utensil\"\nvary = [\"heat\", \"sharpness\"]\nhidden = [\"laptop\"]\n", "").unwrap();
        assert_eq!(own.rounds[1].pairs, PairSet { shared: None, vary: vec![ContextElement::Sharpness] });
        let pairs = own.query_pairs(1).unwrap();
        assert!(pairs.iter().all(|(x, _)| x.state.context[0] == 0.0), "heat is 0 when only sharpness varies");
        assert_ne!(pairs, own.query_pairs(2).unwrap(), "without `pairs` each round has its own");
        let (first, second) = (pairs[0].0.state, pairs[0].1.state);
        // pairs.csv of hri26 exported by the build before shared pairs existed (feff034)
        // (the CSV writes each f32 widened to f64, exactly)
        assert_eq!(first.ee_position.map(f64::from), [-0.24144940078258514, -0.6928395628929138, 0.24072037637233734]);
        assert_eq!((first.context, second.context), ([0.0, 1.0], [0.0, 1.0 / 3.0]));
        assert_eq!(second.ee_position.map(f64::from), [0.1976146697998047, 0.04649781808257103, 0.3785691261291504]);
        assert_eq!(spread_out(&[0.0, 0.5, 1.0], 4), vec![0.0, 0.5, 1.0]);
        assert_eq!(spread_out(&ContextElement::Weight.discrete_values(), 2), vec![0.0, 1.0]);
    }

    fn with(replace: &str, by: &str) -> Result<Protocol, ProtocolError> {
        let text = std::fs::read_to_string(studies().join("hri26.toml")).unwrap();
        assert!(text.contains(replace), "test fixture: {replace}");
        Protocol::parse("hri26.toml", &text.replacen(replace, by, 1))
    }

    #[test]
    fn closing_or_resizing_a_study_keeps_it_the_same_study_and_nothing_else_does() {
        let text = std::fs::read_to_string(studies().join("hri26.toml")).unwrap();
        let closed = text.replacen("seed = ", "open = false\nmax_participants = 40\nseed = ", 1);
        assert!(same_study(&text, &closed));
        assert!(same_study(&text, &format!("# a note\n{text}")), "comments change nothing");
        assert!(!same_study(&text, &text.replacen("queries = 50", "queries = 40", 1)));
        assert!(!same_study(&text, &text.replacen("seed = ", "max_minutes = 30\nseed = ", 1)));
        assert!(!same_study("not toml [", "not toml [".replace('[', "]").as_str()));
    }

    #[test]
    fn completion_settings_and_the_time_limit_are_read_and_checked() {
        use crate::outcome::{CompletionCode, Outcome};
        let plain = Protocol::load(&studies().join("hri26.toml")).unwrap();
        assert_eq!(
            plain.completion,
            crate::outcome::CompletionSettings::default(),
            "a generated code for completers only"
        );
        assert_eq!(plain.time_limit, None);
        let tail = "\n[completion]\nredirect = \"https://app.prolific.com/submissions/complete?cc={code}\"\n[completion.codes]\nwithdrawn = \"CWITHDRW\"\n";
        let text = std::fs::read_to_string(studies().join("hri26.toml")).unwrap();
        let paid = Protocol::parse("paid.toml", &format!("{text}{tail}")).unwrap();
        assert_eq!(paid.completion.code(Outcome::Completed), Some(&CompletionCode::Generated));
        assert_eq!(paid.completion.code(Outcome::Withdrawn), Some(&CompletionCode::Fixed("CWITHDRW".into())));
        assert_eq!(paid.completion.code(Outcome::Declined), None);
        assert_eq!(paid.completion.auto_redirect, crate::outcome::DEFAULT_AUTO_REDIRECT);
        let refused = |extra: &str| Protocol::parse("paid.toml", &format!("{text}{extra}")).unwrap_err();
        let e = refused("\n[completion]\nauto_redirect_seconds = 3\n");
        assert_eq!(e.key, "completion.auto_redirect_seconds", "{e}");
        let e = refused("\n[completion]\nredirect = \"https://x.example/?cc={kode}\"\n");
        assert!(e.key == "completion.redirect" && e.problem.contains("{kode}"), "{e}");
        let e = refused("\n[completion.codes]\ndeclined = \"no spaces\"\n");
        assert_eq!(e.key, "completion.codes.declined", "{e}");
        let e = refused("\n[completion.codes]\nfinished = \"X\"\n");
        assert!(e.problem.contains("finished"), "an unknown outcome is named: {e}");
        let limited = with("seed = ", "max_minutes = 40\nseed = ").unwrap();
        assert_eq!(limited.time_limit, Some(std::time::Duration::from_secs(40 * 60)));
        assert_eq!(warning_before(std::time::Duration::from_secs(40 * 60)), std::time::Duration::from_secs(5 * 60));
        assert_eq!(warning_before(std::time::Duration::from_secs(10 * 60)), std::time::Duration::from_secs(2 * 60));
        assert_eq!(with("seed = ", "max_minutes = 0\nseed = ").unwrap_err().key, "study.max_minutes");
    }

    #[test]
    fn checks_are_read_and_every_way_they_could_not_work_is_refused() {
        use attune_sim::Answer;
        let quiz = "\n[comprehension]\ntries = 3\n[[comprehension.questions]]\nquestion = \"What if both states respect it equally?\"\noptions = [\"State 1\", \"States are equal\"]\nanswer = \"States are equal\"\n[attention]\nend_after_failures = 2\n";
        let checks = "queries = 50\nattention_checks = [{ after = 10, answer = \"equal\" }, { after = 40, answer = \"state2\" }]";
        let text = std::fs::read_to_string(studies().join("hri26.toml")).unwrap().replacen("queries = 50", checks, 1);
        let p = Protocol::parse("checks.toml", &format!("{text}{quiz}")).unwrap();
        let round = &p.rounds[0];
        assert_eq!(
            round.attention_checks.iter().map(|c| (c.after, c.answer)).collect::<Vec<_>>(),
            [(10, Answer::Equal), (40, Answer::State2)]
        );
        let q = p.comprehension.as_ref().unwrap();
        assert_eq!((q.tries, q.questions.len(), q.questions[0].correct), (3, 1, 1));
        assert_eq!(p.attention.end_after_failures, Some(2));
        let plain = Protocol::load(&studies().join("hri26.toml")).unwrap();
        assert_eq!((plain.comprehension, plain.attention.end_after_failures), (None, None), "no checks unless asked");

        let refused = |from: &str, to: &str| {
            let bad = format!("{text}{quiz}").replacen(from, to, 1);
            Protocol::parse("checks.toml", &bad).unwrap_err()
        };
        let e = refused("after = 40", "after = 50");
        assert_eq!(e.key, "rounds[0].attention_checks[1].after", "{e}");
        assert!(e.problem.contains("between two of the round's 50 queries"), "{e}");
        let e = refused("after = 40", "after = 10");
        assert!(e.problem.contains("strictly increasing"), "{e}");
        let e = refused("answer = \"state2\"", "answer = \"second\"");
        assert_eq!(e.key, "rounds[0].attention_checks[1].answer", "{e}");
        let e = refused("end_after_failures = 2", "end_after_failures = 3");
        assert!(e.key == "attention.end_after_failures" && e.problem.contains("1..=2"), "{e}");
        let e = refused("tries = 3", "tries = 1");
        assert!(e.key == "comprehension.tries" && e.problem.contains("at least two"), "{e}");
        let e = refused("answer = \"States are equal\"", "answer = \"Equal\"");
        assert!(e.key == "comprehension.questions[0].answer" && e.problem.contains("`Equal`"), "{e}");
        let e = refused("options = [\"State 1\", \"States are equal\"]", "options = [\"States are equal\"]");
        assert_eq!(e.key, "comprehension.questions[0].options", "{e}");
    }

    #[test]
    fn an_active_round_samples_its_candidate_pool_and_a_uniform_one_its_queries() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../studies/hri26-active.toml");
        let active = Protocol::load(&path).unwrap();
        let information = ActiveStrategy::Information;
        assert_eq!(active.rounds[0].selection, None, "familiarization stays uniform");
        for k in [1, 2] {
            assert_eq!(active.rounds[k].selection, Some(ActiveSelection { strategy: information, warmup: 10 }));
            assert_eq!(active.rounds[k].pairs.shared, None);
            assert_eq!(active.query_pairs(k).unwrap().len(), ACTIVE_POOL_PAIRS);
        }
        assert_eq!(active.query_pairs(0).unwrap().len(), 50);
        // every strategy can be named
        let text = std::fs::read_to_string(&path).unwrap();
        for strategy in ActiveStrategy::ALL {
            let named = text.replace("strategy = \"information\"", &format!("strategy = \"{}\"", strategy.name()));
            let p = Protocol::parse("hri26-active.toml", &named).unwrap();
            assert_eq!(p.rounds[1].selection.map(|s| s.strategy), Some(strategy));
        }
    }

    #[test]
    fn a_warm_started_round_is_read_and_a_warm_participant_does_its_shorter_round() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../studies/hri26.toml");
        let text = std::fs::read_to_string(&path).unwrap().replacen(
            "models_after = [25, 50, 100]",
            "models_after = [25, 50, 100]\nwarm_start = \"population\"\nqueries_after_warm_start = 50\nattention_checks = [{ after = 10, answer = \"equal\" }, { after = 70, answer = \"state1\" }]",
            1,
        );
        let p = Protocol::parse("hri26.toml", &text).unwrap();
        let r = &p.rounds[1];
        let w = WarmStart { minimum: WarmStart::DEFAULT_MINIMUM, queries: Some(50), prior: WarmStartPrior::Pretrained };
        assert_eq!(r.warm_start, Some(w));
        assert_eq!(p.rounds[0].warm_start, None, "only where the protocol says");
        assert!(!r.starts_warm(None) && !r.starts_warm(Some(4)) && r.starts_warm(Some(5)));
        assert!(!p.rounds[0].starts_warm(Some(100)));
        let cold = r.as_done(false);
        assert_eq!((cold.asked(), cold.models_after.len(), cold.attention_checks.len()), (100, 3, 2));
        let warm = r.as_done(true);
        assert_eq!((warm.asked(), &warm.models_after[..], warm.attention_checks.len()), (50, &[25, 50][..], 1));
        assert_eq!(warm.slots()[..], r.slots()[..50], "position for position the whole round's first 50");
    }

    #[test]
    fn bad_protocols_name_the_file_the_key_and_the_problem() {
        let cases = [
            ("slug = \"hri26\"", "slug = \"HRI 26\"", "study.slug", "not a slug"),
            (
                "environment = \"cup\"\nfeature = \"laptop\"",
                "environment = \"kitchen\"\nfeature = \"laptop\"",
                "rounds[0].environment",
                "kitchen",
            ),
            ("feature = \"human\"", "feature = \"table\"", "rounds[1].feature", "not a feature of the utensil"),
            ("context = \"heat\"", "context = \"weight\"", "rounds[2].context", "not a context"),
            ("queries = 50", "queries = 0", "rounds[0].queries", "outside"),
            ("queries = 50", "queries = 50\nrepeats = 26", "rounds[0].repeats", "more than half the round's 50"),
            (
                "hidden = [\"laptop\"]",
                "hidden = [\"laptop\"]\nselection = \"active\"",
                "rounds[1].pairs",
                "cannot share",
            ),
            ("likert = true", "likert = true\nstrategy = \"information\"", "rounds[0].selection", "need `selection"),
            ("likert = true", "likert = true\nselection = \"sometimes\"", "rounds[0].selection", "neither"),
            (
                "likert = true",
                "likert = true\nselection = \"active\"\nstrategy = \"uniform\"",
                "rounds[0].strategy",
                "needs one of disagreement, information, deep_bald, epig",
            ),
            (
                "likert = true",
                "likert = true\nselection = \"active\"\nstrategy = \"bald\"",
                "rounds[0].strategy",
                "`bald` is not a selection strategy (disagreement, information, deep_bald",
            ),
            (
                "likert = true",
                "likert = true\nselection = \"active\"\nwarmup = 1",
                "rounds[0].warmup",
                "outside 2..=50",
            ),
            (
                "likert = true",
                "likert = true\nwarm_start = \"crowd\"",
                "rounds[0].warm_start",
                "`crowd` is not a warm start",
            ),
            (
                "likert = true",
                "likert = true\nqueries_after_warm_start = 25",
                "rounds[0].queries_after_warm_start",
                "needs `warm_start = \"population\"`",
            ),
            (
                "likert = true",
                "likert = true\nwarm_start = \"population\"\nwarm_start_minimum = 0",
                "rounds[0].warm_start_minimum",
                "0 is outside 1..=10000",
            ),
            (
                "likert = true",
                "likert = true\nwarm_start = \"population\"\nqueries_after_warm_start = 50",
                "rounds[0].queries_after_warm_start",
                "50 is not fewer than the round's 50 queries",
            ),
            (
                "likert = true",
                "likert = true\nwarm_start = \"population\"\nqueries_after_warm_start = 20",
                "rounds[0].queries_after_warm_start",
                "20 is not one of models_after (25, 50)",
            ),
            (
                "likert = true",
                "likert = true\nwarm_start = \"population\"\nqueries_after_warm_start = 25\nrepeats = 2",
                "rounds[0].queries_after_warm_start",
                "cannot be used with `repeats`",
            ),
            (
                "likert = true",
                "likert = true\nwarm_start = \"population\"\nwarm_start_prior = \"maml\"",
                "rounds[0].warm_start_prior",
                "`maml` is not a kind of prior (pretrained, meta, outputs)",
            ),
            (
                "[counterbalance]",
                "[quality]\nmin_held_out_fit = 1.5\n[counterbalance]",
                "quality.min_held_out_fit",
                "not a share",
            ),
            (
                "[counterbalance]",
                "[quality]\nmin_answer_ms = 90000\n[counterbalance]",
                "quality.min_answer_ms",
                "more than a minute",
            ),
            (
                "models_after = [25, 50]\n",
                "models_after = [25, 60]\n",
                "rounds[0].models_after",
                "60 is outside 1..=50",
            ),
            ("models_after = [25, 50]\n", "models_after = [50, 25]\n", "rounds[0].models_after", "strictly increasing"),
            (
                "questionnaires = [\"sus\", \"nasa_tlx\"]",
                "questionnaires = [\"sus\", \"tlx\"]",
                "rounds[1].questionnaires",
                "tlx",
            ),
            (
                "[\"familiarization\", \"human\", \"stove\"],",
                "[\"familiarization\", \"human\"],",
                "counterbalance.round_orders[0]",
                "every round",
            ),
            ("model_order = \"paper\"", "model_order = \"random\"", "counterbalance.model_order", "random"),
            ("[features.human]\nname = \"distance to the person\"\n", "", "features.human", "display name"),
            ("id = \"stove\"", "id = \"human\"", "rounds[2].id", "earlier round"),
            ("id = \"stove\"", "id = \"stove:hot\"", "rounds[2].id", "not a round id"),
            (
                "devices = [\"desktop\", \"tablet\", \"phone\"]",
                "devices = [\"desktop\", \"watch\"]",
                "study.devices",
                "`watch`",
            ),
            ("devices = [\"desktop\", \"tablet\", \"phone\"]", "devices = []", "study.devices", "at least one"),
            ("vary = [\"heat\", \"sharpness\"]", "vary = [\"heat\", \"fullness\"]", "rounds[1].vary", "not a context"),
            ("vary = [\"heat\", \"sharpness\"]", "vary = [\"heat\"]", "rounds[1].vary", "round's context `sharpness`"),
            ("vary = [\"heat\", \"sharpness\"]", "vary = [\"sharpness\", \"sharpness\"]", "rounds[1].vary", "twice"),
            ("pairs = \"utensil\"", "pairs = \"Utensil pairs\"", "rounds[1].pairs", "not a pair set name"),
            (
                "queries = 100\nmodels_after = [25, 50, 100]\npreference_prompt = \"Think about how hot",
                "queries = 90\nmodels_after = [25, 50, 90]\npreference_prompt = \"Think about how hot",
                "rounds[2].pairs",
                "with 100 queries, this one asks 90",
            ),
            ("hidden = [\"laptop\"]", "hidden = [\"human\"]", "rounds[1].hidden", "what the round's feature `human`"),
            ("hidden = [\"laptop\"]", "hidden = [\"stove\"]", "rounds[1].hidden", "heat"),
            ("hidden = [\"laptop\"]", "hidden = [\"cat\"]", "rounds[1].hidden", "not an object of the scene"),
            (
                "hidden = [\"laptop\"]",
                "inspection_contexts = [0.0, 0.5]",
                "rounds[1].inspection_contexts",
                "0.5 is not one",
            ),
            (
                "hidden = [\"laptop\"]",
                "inspection_contexts = [0.667, 0.333]",
                "rounds[1].inspection_contexts",
                "increasing",
            ),
            ("hidden = [\"laptop\"]", "inspection_contexts = []", "rounds[1].inspection_contexts", "at least one"),
            ("hidden = [\"laptop\"]", "reference_states = 50000", "rounds[1].reference_states", "outside 200..=8000"),
        ];
        for (from, to, key, problem) in cases {
            let e = with(from, to).expect_err(to);
            assert_eq!(e.file, "hri26.toml");
            assert_eq!(e.key, key, "{e}");
            assert!(e.problem.contains(problem), "{e}");
            assert!(e.to_string().starts_with("hri26.toml: "));
        }
    }

    #[test]
    fn model_names_read_back_and_sort_in_the_protocols_order() {
        let models = [
            ModelVariant::BaseFeature,
            ModelVariant::Trained(5),
            ModelVariant::Trained(10),
            ModelVariant::Trained(100),
        ];
        for m in models {
            assert_eq!(m.name().parse::<ModelVariant>(), Ok(m));
        }
        let mut by_name: Vec<ModelVariant> =
            ["trained_100", "trained_10", "base", "trained_5"].iter().map(|n| n.parse().unwrap()).collect();
        by_name.sort();
        assert_eq!(by_name, models, "base first, then by answers (not as strings sort)");
        for bad in ["", "trained_", "trained_x", "Base", "trained_-1"] {
            assert_eq!(bad.parse::<ModelVariant>().unwrap_err(), UnknownModel(bad.to_string()));
            assert!(UnknownModel(bad.to_string()).to_string().ends_with("is not a model (base, trained_N)"));
        }
    }

    #[test]
    fn syntax_and_unknown_keys_are_reported_with_a_line() {
        let e = with("seed = 2026", "seed = 2026\ncolour = \"blue\"").unwrap_err();
        assert!(e.problem.contains("colour") && e.problem.contains("line"), "{e}");
        let e = with("seed = 2026", "seed = ").unwrap_err();
        assert_eq!(e.key, "(file)");
        assert!(e.problem.contains("line"), "{e}");
        let e = with("seed = 2026", "seed = -4").unwrap_err();
        assert!(e.problem.contains("line"), "{e}");
    }
}
