//! From a protocol's TOML text to a [`Protocol`]: the raw shape serde reads, then one check per
//! section, each naming the key it refuses and why. The file name is added by
//! [`Protocol::parse`], so these work on text alone.

use super::{
    ActiveSelection, ActiveStrategy, DEFAULT_IDLE_AFTER, DEFAULT_INSPECTION_CONTEXTS, DEFAULT_JOINS_PER_MINUTE,
    DEFAULT_REFERENCE_STATES, DEFAULT_WARMUP, Enrolment, ExternalIdRule, IdPattern, MAX_AUTO_REDIRECT_SECONDS,
    MAX_MINUTES, MAX_QUERIES, ModelOrder, PairSet, Protocol, Questionnaire, REFERENCE_STATES_RANGE, RewardRound, Round,
    RoundId, StudySlug, WarmStart, WarmStartPrior,
};
use crate::checks::{AttentionCheck, AttentionRules, ComprehensionQuiz, MAX_QUIZ_TRIES, MIN_QUIZ_TRIES, QuizQuestion};
use crate::devices::AcceptedDevices;
use crate::outcome::{CompletionCode, CompletionSettings, DEFAULT_AUTO_REDIRECT, Outcome, RedirectTemplate};
use crate::quality::QualityRules;
use attune_sim::{BaseFeature, ContextElement, Environment, SceneObject};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::time::Duration;

/// What is wrong at one key of a protocol (a [`super::ProtocolError`] without its file).
#[derive(Debug)]
pub(super) struct Problem {
    pub(super) key: String,
    pub(super) problem: String,
}

fn at(key: impl Into<String>, problem: impl ToString) -> Problem {
    Problem { key: key.into(), problem: problem.to_string() }
}

/// Names the keys of round `i` (`rounds[1].models_after`).
#[derive(Clone, Copy)]
struct RoundAt(usize);

impl RoundAt {
    fn at(self, key: &str, problem: impl ToString) -> Problem {
        at(format!("rounds[{}].{key}", self.0), problem)
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawProtocol {
    study: RawStudy,
    instructions: RawInstructions,
    features: BTreeMap<String, RawFeature>,
    /// Read by kind: a feature round ([`RawRound`]) or a reward round.
    rounds: Vec<toml::Table>,
    counterbalance: RawCounterbalance,
    quality: Option<RawQuality>,
    completion: Option<RawCompletion>,
    comprehension: Option<RawComprehension>,
    attention: Option<RawAttention>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawComprehension {
    tries: Option<usize>,
    questions: Vec<RawQuizQuestion>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawQuizQuestion {
    question: String,
    options: Vec<String>,
    answer: String,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawAttention {
    end_after_failures: Option<usize>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawAttentionCheck {
    after: usize,
    answer: String,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCompletion {
    redirect: Option<String>,
    auto_redirect_seconds: Option<u32>,
    codes: Option<RawCodes>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCodes {
    completed: Option<String>,
    declined: Option<String>,
    screened_out: Option<String>,
    timed_out: Option<String>,
    failed_checks: Option<String>,
    withdrawn: Option<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawQuality {
    min_answer_ms: Option<u32>,
    max_fast_share: Option<f64>,
    min_repeat_agreement: Option<f64>,
    min_held_out_fit: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawStudy {
    slug: String,
    title: String,
    seed: u64,
    consent: String,
    completion_message: String,
    devices: Option<Vec<String>>,
    max_participants: Option<u32>,
    open: Option<bool>,
    idle_minutes: Option<u32>,
    max_minutes: Option<u32>,
    external_id: Option<RawExternalId>,
    joins_per_minute: Option<u32>,
}

/// `external_id = "prolific"`, or `external_id = { required = true, pattern = "^...$" }`.
#[derive(Deserialize)]
#[serde(untagged)]
enum RawExternalId {
    Named(String),
    Rule(RawExternalIdRule),
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawExternalIdRule {
    required: Option<bool>,
    pattern: Option<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawInstructions {
    pages: Vec<String>,
    example_environment: String,
    example_feature: String,
    example_text: String,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFeature {
    name: String,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRound {
    id: String,
    environment: String,
    feature: String,
    context: String,
    queries: usize,
    models_after: Vec<usize>,
    preference_prompt: String,
    questionnaires: Vec<String>,
    likert: bool,
    ranking: bool,
    pairs: Option<String>,
    vary: Option<Vec<String>>,
    hidden: Option<Vec<String>>,
    inspection_contexts: Option<Vec<f64>>,
    reference_states: Option<usize>,
    repeats: Option<usize>,
    selection: Option<String>,
    strategy: Option<String>,
    warmup: Option<usize>,
    attention_checks: Option<Vec<RawAttentionCheck>>,
    warm_start: Option<String>,
    warm_start_minimum: Option<usize>,
    queries_after_warm_start: Option<usize>,
    warm_start_prior: Option<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCounterbalance {
    round_orders: Vec<Vec<String>>,
    model_order: String,
}

fn line_of(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())].matches('\n').count() + 1
}

/// Parses and validates a protocol's text.
pub(super) fn protocol(text: &str) -> Result<Protocol, Problem> {
    let raw: RawProtocol = toml::from_str(text).map_err(|e| {
        let line = e.span().map(|s| format!(" (line {})", line_of(text, s.start))).unwrap_or_default();
        let message = e.message().lines().next().unwrap_or("invalid TOML").to_string();
        at("(file)", format!("{message}{line}"))
    })?;
    let study = study(&raw.study)?;
    let example = example(&raw.instructions)?;
    if raw.rounds.is_empty() {
        return Err(at("rounds", "needs at least one round"));
    }
    let mut rounds = Vec::new();
    let mut reward_rounds: Vec<RewardRound> = Vec::new();
    for (i, mut table) in raw.rounds.into_iter().enumerate() {
        let kind = match table.get("kind") {
            None => "feature".to_string(),
            Some(toml::Value::String(k)) => k.clone(),
            Some(other) => {
                return Err(at(format!("rounds[{i}].kind"), format!("must be a string, not {}", other.type_str())));
            }
        };
        match kind.as_str() {
            "feature" => {
                if !reward_rounds.is_empty() {
                    return Err(at(
                        format!("rounds[{i}]"),
                        "a feature round cannot follow a reward round: reward rounds come last, over the features taught before them",
                    ));
                }
                table.remove("kind");
                let r: RawRound = toml::Value::Table(table)
                    .try_into()
                    .map_err(|e: toml::de::Error| at(format!("rounds[{i}]"), e.message()))?;
                let next = round(RoundAt(i), &r, &raw.features, &rounds)?;
                rounds.push(next);
            }
            "reward" => {
                let next = RewardRound::from_table(i, table, &rounds, &reward_rounds)?;
                reward_rounds.push(next);
            }
            other => {
                return Err(at(
                    format!("rounds[{i}].kind"),
                    format!("`{other}` is not a round kind (feature, reward)"),
                ));
            }
        }
    }
    if rounds.is_empty() {
        return Err(at("rounds", "needs at least one feature round"));
    }
    let round_orders = round_orders(&raw.counterbalance.round_orders, &rounds)?;
    let model_order = match raw.counterbalance.model_order.as_str() {
        "paper" => ModelOrder::Paper,
        other => return Err(at("counterbalance.model_order", format!("unknown scheme `{other}` (expected paper)"))),
    };
    let quality = quality_rules(raw.quality.as_ref())?;
    let completion = completion(raw.completion.as_ref())?;
    let comprehension = raw.comprehension.as_ref().map(comprehension).transpose()?;
    let attention = attention(raw.attention.as_ref(), &rounds)?;
    Ok(Protocol {
        quality,
        completion,
        comprehension,
        attention,
        time_limit: study.time_limit,
        slug: study.slug,
        title: raw.study.title,
        devices: study.devices,
        enrolment: study.enrolment,
        idle_after: study.idle_after,
        external_id: study.external_id,
        joins_per_minute: study.joins_per_minute,
        seed: raw.study.seed,
        consent: raw.study.consent.trim().to_string(),
        completion_message: raw.study.completion_message,
        instruction_pages: raw.instructions.pages,
        example,
        rounds,
        reward_rounds,
        round_orders,
        model_order,
        source: text.to_string(),
    })
}

/// The `[study]` keys that need checking.
struct Study {
    slug: StudySlug,
    enrolment: Enrolment,
    idle_after: Duration,
    devices: AcceptedDevices,
    time_limit: Option<Duration>,
    external_id: ExternalIdRule,
    joins_per_minute: u32,
}

fn study(raw: &RawStudy) -> Result<Study, Problem> {
    let slug = StudySlug::parse(&raw.slug).map_err(|p| at("study.slug", p))?;
    if raw.title.trim().is_empty() {
        return Err(at("study.title", "must not be empty"));
    }
    let enrolment = match (raw.open.unwrap_or(true), raw.max_participants) {
        (false, _) => Enrolment::Closed,
        (true, None) => Enrolment::Open { max_participants: None },
        (true, Some(0)) => return Err(at("study.max_participants", "must be at least 1 (or `open = false`)")),
        (true, Some(n)) => Enrolment::Open { max_participants: Some(n) },
    };
    let idle_after = match raw.idle_minutes {
        None => DEFAULT_IDLE_AFTER,
        Some(0) => return Err(at("study.idle_minutes", "must be at least 1")),
        Some(m) => Duration::from_secs(u64::from(m) * 60),
    };
    let devices = match &raw.devices {
        None => AcceptedDevices::all(),
        Some(names) => AcceptedDevices::parse(names).map_err(|p| at("study.devices", p))?,
    };
    let time_limit = match raw.max_minutes {
        None => None,
        Some(m) if !(1..=MAX_MINUTES).contains(&m) => {
            return Err(at("study.max_minutes", format!("must be 1-{MAX_MINUTES} (minutes a participant may take)")));
        }
        Some(m) => Some(Duration::from_secs(u64::from(m) * 60)),
    };
    let external_id = match &raw.external_id {
        None => ExternalIdRule::default(),
        Some(RawExternalId::Named(name)) if name == "prolific" => ExternalIdRule {
            required: true,
            pattern: Some(IdPattern::parse(IdPattern::PROLIFIC).map_err(|p| at("study.external_id", p))?),
        },
        Some(RawExternalId::Named(other)) => {
            return Err(at(
                "study.external_id",
                format!(
                    "`{other}` is no recruiter attune knows: write \"prolific\", or {{ required = true, pattern = \"^...$\" }}"
                ),
            ));
        }
        Some(RawExternalId::Rule(rule)) => ExternalIdRule {
            required: rule.required.unwrap_or(false),
            pattern: rule
                .pattern
                .as_deref()
                .map(IdPattern::parse)
                .transpose()
                .map_err(|p| at("study.external_id.pattern", p))?,
        },
    };
    let joins_per_minute = match raw.joins_per_minute {
        None => DEFAULT_JOINS_PER_MINUTE,
        Some(0) => return Err(at("study.joins_per_minute", "must be at least 1 (or `open = false`)")),
        Some(n) => n,
    };
    Ok(Study { slug, enrolment, idle_after, devices, time_limit, external_id, joins_per_minute })
}

/// The worked example of `[instructions]`, after checking there is a page to show.
fn example(raw: &RawInstructions) -> Result<(Environment, BaseFeature, String), Problem> {
    if raw.pages.is_empty() {
        return Err(at("instructions.pages", "needs at least one page"));
    }
    let env: Environment = raw.example_environment.parse().map_err(|e| at("instructions.example_environment", e))?;
    let feature: BaseFeature = raw.example_feature.parse().map_err(|e| at("instructions.example_feature", e))?;
    if !env.features().contains(&feature) {
        return Err(at(
            "instructions.example_feature",
            format!("`{feature}` is not a feature of the {env} environment"),
        ));
    }
    Ok((env, feature, raw.example_text.clone()))
}

/// One round, checked against itself and the rounds before it (ids and shared pair sets).
fn round(
    here: RoundAt,
    r: &RawRound,
    features: &BTreeMap<String, RawFeature>,
    earlier: &[Round],
) -> Result<Round, Problem> {
    if earlier.iter().any(|e| e.id == *r.id) {
        return Err(here.at("id", format!("`{}` is used by an earlier round", r.id)));
    }
    let id = RoundId::parse(&r.id).map_err(|e| here.at("id", e))?;
    let (environment, feature, feature_index, context) = target(here, r)?;
    if r.queries == 0 || r.queries > MAX_QUERIES {
        return Err(here.at("queries", format!("{} is outside 1..={MAX_QUERIES}", r.queries)));
    }
    models_after(here, r)?;
    let feature_name = features.get(feature.name()).map(|f| f.name.clone()).ok_or_else(|| {
        at(format!("features.{}", feature.name()), "missing: every round's feature needs a display name")
    })?;
    let questionnaires = r
        .questionnaires
        .iter()
        .map(|q| {
            Questionnaire::parse(q).ok_or_else(|| {
                here.at("questionnaires", format!("unknown questionnaire `{q}` (expected sus or nasa_tlx)"))
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    if r.preference_prompt.trim().is_empty() {
        return Err(here.at("preference_prompt", "must not be empty"));
    }
    let pairs = pair_set(here, environment, context, r)?;
    shared_pairs_agree(here, r, environment, &pairs, earlier)?;
    let hidden = hidden(here, r, feature, &pairs)?;
    let inspection_contexts = inspection_contexts(here, r, context)?;
    let reference_states = r.reference_states.unwrap_or(DEFAULT_REFERENCE_STATES);
    if !REFERENCE_STATES_RANGE.contains(&reference_states) {
        return Err(here.at(
            "reference_states",
            format!(
                "{reference_states} is outside {}..={}",
                REFERENCE_STATES_RANGE.start(),
                REFERENCE_STATES_RANGE.end()
            ),
        ));
    }
    let repeats = r.repeats.unwrap_or(0);
    if repeats > r.queries / 2 {
        return Err(here.at(
            "repeats",
            format!("{repeats} is more than half the round's {} queries (repeats come from the first half)", r.queries),
        ));
    }
    let selection = selection(here, r, &pairs)?;
    let attention_checks = attention_checks(here, r, repeats)?;
    let warm_start = warm_start(here, r)?;
    Ok(Round {
        warm_start,
        attention_checks,
        id,
        environment,
        feature,
        feature_index,
        feature_name,
        context,
        queries: r.queries,
        models_after: r.models_after.clone(),
        preference_prompt: r.preference_prompt.clone(),
        questionnaires,
        likert: r.likert,
        ranking: r.ranking,
        pairs,
        hidden,
        inspection_contexts,
        reference_states,
        repeats,
        selection,
    })
}

/// What a round teaches: its environment, its feature (and that feature's index there) and the
/// context whose effect is taught.
fn target(here: RoundAt, r: &RawRound) -> Result<(Environment, BaseFeature, usize, ContextElement), Problem> {
    let environment: Environment = r.environment.parse().map_err(|e| here.at("environment", e))?;
    let feature: BaseFeature = r.feature.parse().map_err(|e| here.at("feature", e))?;
    let feature_index = environment.features().iter().position(|&f| f == feature).ok_or_else(|| {
        here.at(
            "feature",
            format!(
                "`{feature}` is not a feature of the {environment} environment (it has {})",
                names(&environment.features())
            ),
        )
    })?;
    let context = context_of(environment, &r.context).ok_or_else(|| {
        here.at(
            "context",
            format!(
                "`{}` is not a context of the {environment} environment (it has {})",
                r.context,
                contexts(environment)
            ),
        )
    })?;
    Ok((environment, feature, feature_index, context))
}

fn context_of(env: Environment, name: &str) -> Option<ContextElement> {
    env.context_elements().into_iter().find(|c| c.name() == name)
}

fn contexts(env: Environment) -> String {
    env.context_elements().iter().map(|c| c.name()).collect::<Vec<_>>().join(", ")
}

/// `models_after`: answer counts within the round's queries, strictly increasing.
fn models_after(here: RoundAt, r: &RawRound) -> Result<(), Problem> {
    if r.models_after.is_empty() {
        return Err(here.at("models_after", "needs at least one answer count"));
    }
    for (k, &n) in r.models_after.iter().enumerate() {
        if n == 0 || n > r.queries {
            return Err(here.at("models_after", format!("{n} is outside 1..={} (the round's queries)", r.queries)));
        }
        if k > 0 && n <= r.models_after[k - 1] {
            return Err(here.at("models_after", "must be strictly increasing"));
        }
    }
    Ok(())
}

/// A round's pair set from its `pairs` and `vary` keys.
fn pair_set(here: RoundAt, env: Environment, context: ContextElement, r: &RawRound) -> Result<PairSet, Problem> {
    if let Some(name) = &r.pairs {
        let ok = name.chars().all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '-' || c == '_');
        if name.is_empty() || name.len() > 40 || !ok {
            return Err(here.at("pairs", format!("`{name}` is not a pair set name (1-40 of a-z, 0-9, - and _)")));
        }
    }
    let mut vary = Vec::new();
    match &r.vary {
        None => vary.push(context),
        Some(names) => {
            for name in names {
                let element = context_of(env, name).ok_or_else(|| {
                    here.at(
                        "vary",
                        format!("`{name}` is not a context of the {env} environment (it has {})", contexts(env)),
                    )
                })?;
                if vary.contains(&element) {
                    return Err(here.at("vary", format!("`{name}` is listed twice")));
                }
                vary.push(element);
            }
            if !vary.contains(&context) {
                return Err(here.at("vary", format!("must include the round's context `{context}`")));
            }
        }
    }
    vary.sort_by_key(|&e| env.context_index(e));
    Ok(PairSet { shared: r.pairs.clone(), vary })
}

/// Rounds that name the same pair set must ask the same pairs: same environment, same number of
/// queries, same varying context.
fn shared_pairs_agree(
    here: RoundAt,
    r: &RawRound,
    environment: Environment,
    pairs: &PairSet,
    earlier: &[Round],
) -> Result<(), Problem> {
    let Some(name) = &pairs.shared else { return Ok(()) };
    let Some(e) = earlier.iter().find(|e| e.pairs.shared.as_ref() == Some(name)) else { return Ok(()) };
    let problem = if e.environment != environment {
        format!("round `{}` shares `{name}` in the {} environment", e.id, e.environment)
    } else if e.queries != r.queries {
        format!("round `{}` shares `{name}` with {} queries, this one asks {}", e.id, e.queries, r.queries)
    } else if e.pairs.vary != pairs.vary {
        format!("round `{}` shares `{name}` varying {}", e.id, context_names(&e.pairs.vary))
    } else {
        return Ok(());
    };
    Err(here.at("pairs", format!("{problem}: rounds sharing pairs must agree")))
}

/// The scene objects a round leaves undrawn: never the one its feature is about, never the stove
/// while its heat varies (the stove shows the heat).
fn hidden(here: RoundAt, r: &RawRound, feature: BaseFeature, pairs: &PairSet) -> Result<Vec<SceneObject>, Problem> {
    let mut hidden = Vec::new();
    for name in r.hidden.iter().flatten() {
        let object: SceneObject = name.parse().map_err(|p| here.at("hidden", p))?;
        let about = match object {
            SceneObject::Laptop => feature == BaseFeature::Laptop,
            SceneObject::Stove => feature == BaseFeature::Stove,
            SceneObject::Human => matches!(feature, BaseFeature::Human | BaseFeature::Point),
        };
        if about {
            return Err(here.at("hidden", format!("`{name}` is what the round's feature `{feature}` is about")));
        }
        if object == SceneObject::Stove && pairs.vary.contains(&ContextElement::Heat) {
            return Err(here.at("hidden", "`stove` shows the heat, which varies in this round"));
        }
        if !hidden.contains(&object) {
            hidden.push(object);
        }
    }
    Ok(hidden)
}

/// The contexts a round's models are inspected in: the protocol's, snapped to the context's
/// discrete values, or a default spread of them.
fn inspection_contexts(here: RoundAt, r: &RawRound, context: ContextElement) -> Result<Vec<f64>, Problem> {
    let discrete = context.discrete_values();
    let Some(chosen) = &r.inspection_contexts else {
        return Ok(super::spread_out(&discrete, DEFAULT_INSPECTION_CONTEXTS));
    };
    let mut out: Vec<f64> = Vec::new();
    for &v in chosen {
        // Protocols write 2/7 as 0.286: a value within 0.01 of a discrete value is that value.
        let snapped = discrete.iter().copied().find(|d| (d - v).abs() < 0.01).ok_or_else(|| {
            let have: Vec<String> = discrete.iter().map(|d| format!("{d:.3}")).collect();
            here.at(
                "inspection_contexts",
                format!("{v} is not one of {context}'s discrete values ({})", have.join(", ")),
            )
        })?;
        if out.last().is_some_and(|&l| l >= snapped) {
            return Err(here.at("inspection_contexts", "must be strictly increasing"));
        }
        out.push(snapped);
    }
    if out.is_empty() {
        return Err(here.at("inspection_contexts", "needs at least one context"));
    }
    Ok(out)
}

/// The active strategies' names, comma-separated.
fn strategy_names() -> String {
    ActiveStrategy::ALL.map(|k| k.name()).join(", ")
}

/// `selection`, `strategy` and `warmup`: `None` for a uniform round.
fn selection(here: RoundAt, r: &RawRound, pairs: &PairSet) -> Result<Option<ActiveSelection>, Problem> {
    match (r.selection.as_deref().unwrap_or("uniform"), &r.strategy, r.warmup) {
        ("uniform", None, None) => Ok(None),
        ("uniform", _, _) => Err(here.at("selection", "`strategy` and `warmup` need `selection = \"active\"`")),
        ("active", strategy, warmup) => {
            let strategy = match strategy.as_deref().unwrap_or("information") {
                "uniform" => {
                    return Err(here.at("strategy", format!("an active round needs one of {}", strategy_names())));
                }
                name => ActiveStrategy::ALL.into_iter().find(|k| k.name() == name).ok_or_else(|| {
                    here.at("strategy", format!("`{name}` is not a selection strategy ({})", strategy_names()))
                })?,
            };
            let warmup = warmup.unwrap_or(DEFAULT_WARMUP.min(r.queries));
            if warmup < 2 || warmup > r.queries {
                return Err(here.at("warmup", format!("{warmup} is outside 2..={} (the round's queries)", r.queries)));
            }
            if pairs.shared.is_some() {
                return Err(
                    here.at("pairs", "an active round chooses each participant's pairs: it cannot share a pair set")
                );
            }
            Ok(Some(ActiveSelection { strategy, warmup }))
        }
        (other, _, _) => Err(here.at("selection", format!("`{other}` is neither `uniform` nor `active`"))),
    }
}

/// The most earlier participants `warm_start_minimum` may ask for.
const MAX_WARM_START_MINIMUM: usize = 10_000;

/// A round's `warm_start`, `warm_start_minimum`, `queries_after_warm_start` and
/// `warm_start_prior`.
fn warm_start(here: RoundAt, r: &RawRound) -> Result<Option<WarmStart>, Problem> {
    match r.warm_start.as_deref() {
        None => {
            let given = [
                ("warm_start_minimum", r.warm_start_minimum.is_some()),
                ("queries_after_warm_start", r.queries_after_warm_start.is_some()),
                ("warm_start_prior", r.warm_start_prior.is_some()),
            ];
            match given.iter().find(|g| g.1) {
                Some((key, _)) => Err(here.at(key, "needs `warm_start = \"population\"`")),
                None => Ok(None),
            }
        }
        Some("population") => {
            let minimum = r.warm_start_minimum.unwrap_or(WarmStart::DEFAULT_MINIMUM);
            if minimum == 0 || minimum > MAX_WARM_START_MINIMUM {
                return Err(here.at(
                    "warm_start_minimum",
                    format!("{minimum} is outside 1..={MAX_WARM_START_MINIMUM} (earlier participants)"),
                ));
            }
            if let Some(k) = r.queries_after_warm_start {
                if k >= r.queries {
                    return Err(here.at(
                        "queries_after_warm_start",
                        format!("{k} is not fewer than the round's {} queries", r.queries),
                    ));
                }
                if r.repeats.unwrap_or(0) > 0 {
                    return Err(here.at(
                        "queries_after_warm_start",
                        "cannot be used with `repeats`: repeats are placed over the whole round, which a warm-started participant does not reach",
                    ));
                }
                if !r.models_after.contains(&k) {
                    return Err(here.at(
                        "queries_after_warm_start",
                        format!(
                            "{k} is not one of models_after ({}): the last model a warm-started participant sees must be one everyone sees",
                            r.models_after.iter().map(|n| n.to_string()).collect::<Vec<_>>().join(", ")
                        ),
                    ));
                }
            }
            let prior = match r.warm_start_prior.as_deref() {
                None => WarmStartPrior::Pretrained,
                Some(name) => WarmStartPrior::ALL.into_iter().find(|k| k.name() == name).ok_or_else(|| {
                    here.at(
                        "warm_start_prior",
                        format!(
                            "`{name}` is not a kind of prior ({})",
                            WarmStartPrior::ALL.iter().map(|k| k.name()).collect::<Vec<_>>().join(", ")
                        ),
                    )
                })?,
            };
            Ok(Some(WarmStart { minimum, queries: r.queries_after_warm_start, prior }))
        }
        Some(other) => Err(here.at("warm_start", format!("`{other}` is not a warm start (expected population)"))),
    }
}

/// A round's `attention_checks`: each after a number of answers inside the round (never before
/// the first query nor after the last), in increasing order, asking for an answer by its name.
fn attention_checks(here: RoundAt, r: &RawRound, repeats: usize) -> Result<Vec<AttentionCheck>, Problem> {
    let asked = r.queries + repeats;
    let mut checks: Vec<AttentionCheck> = Vec::new();
    for (k, c) in r.attention_checks.iter().flatten().enumerate() {
        let key = format!("attention_checks[{k}]");
        if c.after == 0 || c.after >= asked {
            return Err(here.at(
                &format!("{key}.after"),
                format!(
                    "{} is outside 1..={} (a check comes between two of the round's {asked} queries)",
                    c.after,
                    asked - 1
                ),
            ));
        }
        if checks.last().is_some_and(|l| l.after >= c.after) {
            return Err(here.at(&format!("{key}.after"), "must be strictly increasing"));
        }
        let answer: attune_sim::Answer = c.answer.parse().map_err(|e| here.at(&format!("{key}.answer"), e))?;
        checks.push(AttentionCheck { after: c.after, answer });
    }
    Ok(checks)
}

/// `[comprehension]`: at least one question, each with two or more distinct options one of
/// which is its `answer`, and the tries the recruiter's rules ask for.
fn comprehension(raw: &RawComprehension) -> Result<ComprehensionQuiz, Problem> {
    let tries = raw.tries.unwrap_or(MIN_QUIZ_TRIES);
    if !(MIN_QUIZ_TRIES..=MAX_QUIZ_TRIES).contains(&tries) {
        return Err(at(
            "comprehension.tries",
            format!("{tries} is outside {MIN_QUIZ_TRIES}..={MAX_QUIZ_TRIES} (Prolific asks for at least two tries)"),
        ));
    }
    if raw.questions.is_empty() {
        return Err(at("comprehension.questions", "needs at least one question"));
    }
    let mut questions = Vec::new();
    for (i, q) in raw.questions.iter().enumerate() {
        let key = |k: &str| format!("comprehension.questions[{i}].{k}");
        if q.question.trim().is_empty() {
            return Err(at(key("question"), "must not be empty"));
        }
        if q.options.len() < 2 {
            return Err(at(key("options"), "needs at least two options"));
        }
        for (j, o) in q.options.iter().enumerate() {
            if o.trim().is_empty() {
                return Err(at(key("options"), format!("option {} is empty", j + 1)));
            }
            if q.options[..j].contains(o) {
                return Err(at(key("options"), format!("`{o}` is listed twice")));
            }
        }
        let correct = q
            .options
            .iter()
            .position(|o| *o == q.answer)
            .ok_or_else(|| at(key("answer"), format!("`{}` is not one of the options", q.answer)))?;
        questions.push(QuizQuestion { question: q.question.clone(), options: q.options.clone(), correct });
    }
    Ok(ComprehensionQuiz { questions, tries })
}

/// `[attention]`: a number of failures that some participant could reach.
fn attention(raw: Option<&RawAttention>, rounds: &[Round]) -> Result<AttentionRules, Problem> {
    let Some(n) = raw.and_then(|a| a.end_after_failures) else { return Ok(AttentionRules::default()) };
    let placed: usize = rounds.iter().map(|r| r.attention_checks.len()).sum();
    if n == 0 || n > placed {
        return Err(at(
            "attention.end_after_failures",
            format!("{n} is outside 1..={placed} (the attention checks the rounds place)"),
        ));
    }
    Ok(AttentionRules { end_after_failures: Some(n) })
}

/// `[counterbalance] round_orders`: each lists every round once, by id.
fn round_orders(raw: &[Vec<String>], rounds: &[Round]) -> Result<Vec<Vec<usize>>, Problem> {
    if raw.is_empty() {
        return Err(at("counterbalance.round_orders", "needs at least one order"));
    }
    let mut round_orders = Vec::new();
    for (i, order) in raw.iter().enumerate() {
        let key = format!("counterbalance.round_orders[{i}]");
        let mut idx = Vec::new();
        for id in order {
            let k =
                rounds.iter().position(|r| r.id == **id).ok_or_else(|| at(&key, format!("unknown round `{id}`")))?;
            if idx.contains(&k) {
                return Err(at(&key, format!("round `{id}` appears twice")));
            }
            idx.push(k);
        }
        if idx.len() != rounds.len() {
            return Err(at(&key, format!("must list every round once ({} of {})", idx.len(), rounds.len())));
        }
        round_orders.push(idx);
    }
    Ok(round_orders)
}

/// The `[quality]` rules, defaults where unsaid.
fn quality_rules(raw: Option<&RawQuality>) -> Result<QualityRules, Problem> {
    let mut rules = QualityRules::default();
    let Some(raw) = raw else { return Ok(rules) };
    if let Some(ms) = raw.min_answer_ms {
        if ms > 60_000 {
            return Err(at("quality.min_answer_ms", format!("{ms} is more than a minute (60000)")));
        }
        rules.min_answer_ms = i64::from(ms);
    }
    let share = |key: &str, v: Option<f64>, into: &mut f64| -> Result<(), Problem> {
        if let Some(v) = v {
            if !(0.0..=1.0).contains(&v) {
                return Err(at(format!("quality.{key}"), format!("{v} is not a share in 0..=1")));
            }
            *into = v;
        }
        Ok(())
    };
    share("max_fast_share", raw.max_fast_share, &mut rules.max_fast_share)?;
    share("min_repeat_agreement", raw.min_repeat_agreement, &mut rules.min_repeat_agreement)?;
    share("min_held_out_fit", raw.min_held_out_fit, &mut rules.min_held_out_fit)?;
    Ok(rules)
}

/// `[completion]`: a code per outcome (a protocol that names none still gives those who complete
/// a generated code, as before outcomes had codes) and the address to send participants back to.
fn completion(raw: Option<&RawCompletion>) -> Result<CompletionSettings, Problem> {
    let Some(raw) = raw else { return Ok(CompletionSettings::default()) };
    let redirect =
        raw.redirect.as_deref().map(RedirectTemplate::parse).transpose().map_err(|e| at("completion.redirect", e))?;
    let auto_redirect = match (raw.auto_redirect_seconds, &redirect) {
        (Some(_), None) => {
            return Err(at("completion.auto_redirect_seconds", "needs `completion.redirect`, the address to go to"));
        }
        (Some(s), Some(_)) if s > MAX_AUTO_REDIRECT_SECONDS => {
            return Err(at(
                "completion.auto_redirect_seconds",
                format!("at most {MAX_AUTO_REDIRECT_SECONDS} (0 shows the button only)"),
            ));
        }
        (Some(s), Some(_)) => Duration::from_secs(u64::from(s)),
        (None, Some(_)) => DEFAULT_AUTO_REDIRECT,
        (None, None) => Duration::ZERO,
    };
    let mut codes = CompletionSettings::default().codes;
    if let Some(c) = &raw.codes {
        let given = [
            (Outcome::Completed, &c.completed),
            (Outcome::Declined, &c.declined),
            (Outcome::ScreenedOut, &c.screened_out),
            (Outcome::TimedOut, &c.timed_out),
            (Outcome::FailedChecks, &c.failed_checks),
            (Outcome::Withdrawn, &c.withdrawn),
        ];
        for (outcome, code) in given {
            let Some(code) = code else { continue };
            let key = format!("completion.codes.{outcome}");
            let code = CompletionCode::parse(code).map_err(|e| at(&key, e))?;
            if outcome == Outcome::ScreenedOut && code == CompletionCode::Generated {
                return Err(at(
                    key,
                    "must be a fixed code: someone screened out never joins, so there is no record to keep a generated code with",
                ));
            }
            codes.insert(outcome, code);
        }
    }
    Ok(CompletionSettings { redirect, auto_redirect, codes })
}

fn context_names(elements: &[ContextElement]) -> String {
    elements.iter().map(|e| e.name()).collect::<Vec<_>>().join(" and ")
}

fn names(features: &[BaseFeature]) -> String {
    features.iter().map(|f| f.name()).collect::<Vec<_>>().join(", ")
}
