//! `attune simulate`: simulated participants walking a study over HTTP exactly as the browser
//! does, answering with the simulated human of `server/sim`. Used by the integration tests and as
//! the load generator.

use anyhow::{Context, anyhow, bail};
use attune_http::participant::{AnswerAck, CompletionAck, CurrentStep, Joined, QueryView, RewardQueryView};
use attune_http::researcher::{Models, Participants, Studies};
use attune_http::walk::{Move, Respondent, answer_body, next_move, reward_answer_body};
use attune_sim::{Answer, BaseFeature, Environment, Normalization, Rationality, SimulatedHuman, State, StateSet};
use attune_study::protocol::{ModelVariant, Questionnaire};
use attune_study::screen::{RoundInfo, StepScreen};
use clap::Args;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use reqwest::Method;
use serde_json::{Value, json};
use std::collections::HashMap;
use std::io::Write;
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// Arguments of `attune simulate`.
#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// The server, e.g. http://127.0.0.1:8080.
    #[arg(long)]
    pub url: String,
    /// The study's slug.
    #[arg(long)]
    pub study: String,
    /// Participants to simulate.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=100_000))]
    pub participants: u64,
    /// Seed of the simulated humans (participant i uses seed * 100000 + i).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Participants in flight at once (default: all).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=100_000))]
    pub concurrency: Option<u64>,
    /// `perfect` or a Bradley-Terry rationality beta.
    #[arg(long, default_value = "perfect", value_parser = super::experiment::parse_rationality)]
    pub rationality: Rationality,
    /// Appends every join (`external_id session_token (join) -1 -`) and every acknowledged answer
    /// (`external_id session_token round index answer`) to this file, flushed as they happen (the
    /// crash test compares it with the database).
    #[arg(long)]
    pub ack_log: Option<std::path::PathBuf>,
    /// Stop each participant after this many answers (to leave them mid-study).
    #[arg(long)]
    pub max_answers: Option<u64>,
    /// Mean time a participant looks at a query before answering (ms, uniform in 0.5x..1.5x);
    /// 0 answers as fast as the server allows (a stress test rather than a study).
    #[arg(long, default_value_t = 0)]
    pub think_ms: u64,
    /// How the Likert ratings and rankings are made: `random` (uniform, the default), or `fit`:
    /// each inspected model is rated by how well it orders states as the participant's own
    /// ground truth does (needs `--researcher-token`, to look up which model is shown where).
    #[arg(long, value_enum, default_value_t = RatingsBy::Random)]
    pub ratings: RatingsBy,
    /// A researcher token (for `--ratings fit`).
    #[arg(long, env = "ATTUNE_RESEARCHER_TOKEN")]
    pub researcher_token: Option<String>,
    /// This share of the participants (spread evenly through them) answers every query at
    /// random, with `-inattentive` at the end of their external id: how well the answer-quality
    /// flag finds them is printed at the end (with `--researcher-token`).
    #[arg(long, default_value_t = 0.0, value_parser = parse_share)]
    pub inattentive: f64,
    /// Whose preference each participant answers by: `general` (the ground truth of Appendix C,
    /// the same for everyone) or `personal`: per round, half of the participants hold the
    /// general preference and the others one of the paper's Appendix D variants (a context below
    /// which the feature does not matter, "on at all", a distance past which nothing changes),
    /// seeded per participant; ratings (`--ratings fit`) then judge models by the participant's
    /// own preference.
    #[arg(long, value_enum, default_value_t = PreferencesBy::General)]
    pub preferences: PreferencesBy,
    /// Walk pilot sessions, opened with `--researcher-token` (an owner's): marked `pilot`, they
    /// take no condition number or place and stay out of the analysis and the exports, so a
    /// researcher can try a study without touching its data.
    #[arg(long)]
    pub pilot: bool,
    /// With `--ratings fit`: write every inspected model's fit to its participant's own
    /// preference (before the rating noise) to this CSV (`participant, round, model, group,
    /// fit`; `participant` is the simulated participant's seed, the same person in every study
    /// walked with the same `--seed`).
    #[arg(long)]
    pub fits: Option<std::path::PathBuf>,
    /// With a reward round: score every attentive participant's two behaviours by their own
    /// reward (the ground-truth return of the trajectory each reward chose, min-max normalised
    /// within the context's set, as the paper's induced-trajectory metric scores it), print the
    /// comparison and write it to this CSV (`participant, number, round, context, context_1,
    /// context_2, calibrated, comparison, preferred`). Needs `--researcher-token` (an analyst's
    /// or owner's: the rewards and trajectories are looked up with it).
    #[arg(long)]
    pub behaviours: Option<std::path::PathBuf>,
}

/// How a simulated participant rates the models it inspects.
#[derive(Clone)]
enum Ratings {
    /// Uniformly at random: a load generator's ratings, and a null for the analysis.
    Random,
    /// By fit: within each of the round's inspection contexts, 1 less the mean absolute
    /// difference between the model's values and the participant's own preference over the
    /// environment's states; a model whose mean over the contexts is `a` is rated
    /// `1 + 6 (2a - 1)` on average, with noise (SD 0.75) per item,
    /// S2 reversed (it is negatively worded), and ranked by `a`. The questionnaires then follow a
    /// model of the participant's experience ([`Experience`]).
    Fit { token: String },
}

/// A standard normal draw (Box-Muller): the rating noise.
fn standard_normal(rng: &mut ChaCha8Rng) -> f64 {
    let u: f64 = rng.random::<f64>().max(f64::MIN_POSITIVE);
    let v: f64 = rng.random();
    (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
}

/// What a run measured.
#[derive(Debug, Default)]
struct Tally {
    answers: usize,
    latencies_ms: Vec<f64>,
    /// From sending an answer to having the next query (the step, then the query itself), when
    /// the answer led to another query.
    next_query_ms: Vec<f64>,
    finished: usize,
    /// Queries whose states were a near tie under the answering participant's preference, of
    /// all answered by attentive participants.
    hard: (usize, usize),
    /// With `--ratings fit`: every inspected model's fit to its participant's own preference,
    /// before the rating noise.
    fits: Vec<ModelFit>,
    /// Every participant who joined: seed, number, inattentive.
    people: Vec<(u64, i64, bool)>,
}

/// How well one shown model agrees with its participant's own preference across the round's
/// contexts (see [`round_fits`]), as `--ratings fit` measured it before the rating noise.
#[derive(Clone, Debug)]
struct ModelFit {
    /// The simulated participant's seed: the same person (and preference) in every study run
    /// with the same `--seed`.
    participant: u64,
    round: String,
    /// `base` or the answers the model was trained on.
    model: String,
    /// `shared` (the general preference) or `variant`.
    group: &'static str,
    fit: f64,
}

/// The ground-truth feature a simulated participant answers a round's queries with.
struct Preference {
    normalization: Normalization,
    /// States of the environment (a rater compares models on them).
    states: Vec<State>,
}

fn preference(env: Environment) -> anyhow::Result<Preference> {
    let set = StateSet::sample(env, 2000, 0, 2, |_| {})?;
    Ok(Preference { normalization: set.normalization, states: set.states.iter().map(|s| s.state).collect() })
}

/// The index of `feature` among `env`'s features, as the ground truth orders them.
fn feature_index(env: Environment, feature: BaseFeature) -> anyhow::Result<usize> {
    env.features().iter().position(|&f| f == feature).ok_or_else(|| anyhow!("{env} has no feature {}", feature.name()))
}

/// Each shown model's fit for a round (in the order the participant sees them), looked up with
/// the researcher API: which models are shown, and the trained ones themselves.
async fn round_fits(
    w: &Walker,
    seed: u64,
    number: i64,
    round: &RoundInfo,
    token: &str,
    rng: &mut ChaCha8Rng,
) -> anyhow::Result<Vec<f64>> {
    let (base, study) = (&w.base, &w.study);
    let api = format!("{base}/api/researcher/studies/{study}");
    let round_id = &round.round.id;
    let studies: Studies =
        call(&w.client, Method::GET, format!("{base}/api/researcher/studies"), Some(token), None).await?;
    let rounds = &studies
        .studies
        .iter()
        .find(|s| s.slug == *study)
        .ok_or_else(|| anyhow!("the researcher API does not list study {study}"))?
        .rounds;
    let k = rounds.iter().position(|r| r.round.id == *round_id).ok_or_else(|| anyhow!("no round {round_id}"))?;
    let people: Participants = call(&w.client, Method::GET, format!("{api}/participants"), Some(token), None).await?;
    let me = people
        .participants
        .iter()
        .find(|p| p.number == number)
        .ok_or_else(|| anyhow!("participant {number} is not listed"))?;
    let skipped: Vec<ModelVariant> =
        me.skipped_models.iter().filter(|m| m.round == *round_id).map(|m| m.model).collect();
    let order = me
        .condition
        .as_ref()
        .and_then(|c| c.model_orders.get(k))
        .ok_or_else(|| anyhow!("participant {number} has no model order"))?;
    let shown: Vec<ModelVariant> = order.iter().copied().filter(|m| !skipped.contains(m)).collect();
    let models: Models =
        call(&w.client, Method::GET, format!("{api}/participants/{number}/models"), Some(token), None).await?;
    let env = round.round.environment;
    let index = feature_index(env, round.round.feature)?;
    let pref = w.prefs.get(&env).ok_or_else(|| anyhow!("no preference for {env}"))?;
    let truth = preference_of(w.personal, seed, env, index);
    // A person judges a model in the contexts the page lets them pick, by how close its colours
    // (values in [0, 1]) are to what they want there: 1 less the mean absolute difference from
    // their own preference over the states shown, averaged over the contexts. Within one context
    // most preferences are monotone in the base feature, so an ordering of pairs would find the
    // base feature perfect; closeness sees what calibration changes, how much the feature
    // matters in each context.
    let element = env
        .context_index(round.round.context)
        .ok_or_else(|| anyhow!("{env} has no context {}", round.round.context.name()))?;
    let contexts = if round.round.context_values.is_empty() { vec![0.5] } else { round.round.context_values.clone() };
    let mut networks: Vec<Option<attune_learn::CalibratedFeature>> = Vec::new();
    for model in &shown {
        networks.push(match model {
            ModelVariant::BaseFeature => None,
            ModelVariant::Trained(n) => {
                let stored = models
                    .models
                    .iter()
                    .find(|m| m.round == *round_id && m.n_answers == *n as i64)
                    .ok_or_else(|| anyhow!("no model {model} of round {round_id}"))?;
                let json = serde_json::to_string(&stored.model).context("a model")?;
                Some(attune_learn::CalibratedFeature::from_json(&json).map_err(|e| anyhow!("{e}"))?)
            }
        });
    }
    let mut per_model: Vec<Vec<f64>> = vec![Vec::new(); shown.len()];
    for &c in &contexts {
        let states: Vec<State> = pref
            .states
            .iter()
            .map(|s| {
                let mut s = *s;
                s.context[element] = c as f32;
                s
            })
            .collect();
        let truth_here: Vec<f64> =
            states.iter().map(|s| personal_value(&truth, &pref.normalization, index, s)).collect();
        for (k, network) in networks.iter().enumerate() {
            let values: Vec<f32> = match network {
                None => states.iter().map(|s| pref.normalization.normalized(s)[index] as f32).collect(),
                Some(cf) => cf.evaluate(&states),
            };
            let off: f64 =
                values.iter().zip(&truth_here).map(|(&v, &t)| (f64::from(v).clamp(0.0, 1.0) - t).abs()).sum();
            per_model[k].push(1.0 - off / truth_here.len().max(1) as f64);
        }
    }
    {
        let group = if truth.variant == attune_sim::Variant::General { "shared" } else { "variant" };
        let mut t = w.tally.lock().map_err(|_| anyhow!("tally lock poisoned"))?;
        for (model, a) in shown.iter().zip(&per_model) {
            let model = match model {
                ModelVariant::BaseFeature => "base".to_string(),
                ModelVariant::Trained(n) => n.to_string(),
            };
            let fit = a.iter().sum::<f64>() / a.len().max(1) as f64;
            t.fits.push(ModelFit { participant: seed, round: round_id.to_string(), model, group, fit });
        }
    }
    // a little noise in the judgement, as a person looking at a cloud of dots has
    let fits = per_model
        .iter()
        .map(|a| (a.iter().sum::<f64>() / a.len().max(1) as f64 + 0.02 * standard_normal(rng)).clamp(0.0, 1.0))
        .collect();
    Ok(fits)
}

/// Appends one line to the ack log, flushed at once (a killed server must not lose it).
fn log_line(log: &Option<Mutex<std::fs::File>>, line: &str) -> anyhow::Result<()> {
    if let Some(log) = log {
        let mut f = log.lock().map_err(|_| anyhow!("ack log lock poisoned"))?;
        f.write_all(line.as_bytes())?;
        f.flush()?;
    }
    Ok(())
}

/// One request of the walk; a refusal is an error naming the server's message.
async fn call<T: serde::de::DeserializeOwned>(
    client: &reqwest::Client,
    method: Method,
    url: String,
    token: Option<&str>,
    body: Option<Value>,
) -> anyhow::Result<T> {
    let mut req = client.request(method, &url);
    if let Some(t) = token {
        req = req.bearer_auth(t);
    }
    if let Some(b) = body {
        req = req.json(&b);
    }
    let res = req.send().await.with_context(|| format!("requesting {url}"))?;
    answer_of(res, &url).await
}

/// A response's JSON as `T`, or its refusal in one line (status and the server's message).
async fn answer_of<T: serde::de::DeserializeOwned>(res: reqwest::Response, url: &str) -> anyhow::Result<T> {
    let status = res.status();
    let bytes = res.bytes().await.with_context(|| format!("{url}: reading the answer"))?;
    if !status.is_success() {
        let message = serde_json::from_slice::<Value>(&bytes).ok();
        let message = message.as_ref().and_then(|v| v["message"].as_str()).unwrap_or("no message");
        bail!("{url}: {status}: {message}");
    }
    serde_json::from_slice(&bytes).with_context(|| format!("{url}: an answer not as documented"))
}

/// A join that waits as the join page does when the study has had its joins this minute (429
/// with `Retry-After`), up to five times: a simulated launch larger than the study's
/// `joins_per_minute` is let in over the minutes that takes, as real participants would be.
async fn join_as_the_page_does(client: &reqwest::Client, url: &str, join: &Value) -> anyhow::Result<Joined> {
    for _ in 0..5 {
        let res = client.post(url).json(join).send().await.with_context(|| format!("requesting {url}"))?;
        if res.status() == reqwest::StatusCode::TOO_MANY_REQUESTS {
            let wait = res
                .headers()
                .get(reqwest::header::RETRY_AFTER)
                .and_then(|v| v.to_str().ok())
                .and_then(|v| v.parse::<u64>().ok())
                .unwrap_or(10)
                .clamp(1, 60);
            tokio::time::sleep(std::time::Duration::from_secs(wait)).await;
            continue;
        }
        return answer_of(res, url).await;
    }
    bail!("{url}: still refused for the study's join rate after five waits")
}

/// How a simulated participant rates and ranks the models they inspect (`--ratings`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum RatingsBy {
    /// Uniformly at random.
    Random,
    /// By how well each model orders states as the participant's own ground truth does.
    Fit,
}

/// Whose preference a simulated participant answers by (`--preferences`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum PreferencesBy {
    /// The ground truth of Appendix C, the same for everyone.
    General,
    /// Per round, half hold the general preference, the others one of Appendix D's variants.
    Personal,
}

fn parse_share(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if (0.0..=1.0).contains(&v) => Ok(v),
        _ => Err(format!("`{s}` is not a share in 0..=1")),
    }
}

/// Whether participant `i` of a run answers at random: spread evenly, `share` of them.
fn is_inattentive(i: u64, share: f64) -> bool {
    ((i + 1) as f64 * share).floor() > (i as f64 * share).floor()
}

/// The external id of a simulated participant.
fn external_id(seed: u64, inattentive: bool) -> String {
    if inattentive { format!("sim-{seed}-inattentive") } else { format!("sim-{seed}") }
}

/// What every simulated participant of a run shares.
struct Walker {
    client: reqwest::Client,
    base: String,
    study: String,
    human: SimulatedHuman,
    prefs: HashMap<Environment, Preference>,
    tally: Mutex<Tally>,
    ack_log: Option<Mutex<std::fs::File>>,
    max_answers: Option<u64>,
    think_ms: u64,
    ratings: Ratings,
    /// The researcher token pilot sessions are opened with, for `--pilot`.
    pilot_token: Option<String>,
    /// Whether participants hold personal preferences (`--preferences personal`).
    personal: bool,
}

/// The share of participants holding the general preference of a feature with personal
/// preferences: the paper's study found 6 of 12 (human) and 7 of 12 (stove).
const GENERAL_SHARE: f64 = 0.5;

/// Participant `seed`'s preference for feature `index` of `env`: the ground truth, or (with
/// personal preferences) their own variant of it, drawn from the seed, the environment and the
/// feature, so the same participant answers and rates by the same preference.
fn preference_of(personal: bool, seed: u64, env: Environment, index: usize) -> attune_sim::PersonalTruth {
    let feature = env.ground_truth()[index];
    if !personal {
        return attune_sim::PersonalTruth { feature, variant: attune_sim::Variant::General };
    }
    let env_code = Environment::ALL.iter().position(|&e| e == env).unwrap_or(0) as u64;
    let draw = seed.wrapping_mul(1_000_003).wrapping_add(env_code * 8 + index as u64);
    let variant = attune_sim::population(1, GENERAL_SHARE, 0.0, draw)[0];
    attune_sim::PersonalTruth { feature, variant }
}

/// A state's value under a personal preference of feature `index`.
fn personal_value(truth: &attune_sim::PersonalTruth, norm: &Normalization, index: usize, s: &State) -> f64 {
    let phi = norm.normalized(s)[index];
    let c = norm.env.context_index(truth.feature.context()).map(|k| f64::from(s.context[k])).unwrap_or(0.0);
    truth.value(phi, c)
}

/// A simulated participant's own reward over a reward round's environment, as
/// `attune experiment reward-round` draws it: weights in [-1, 1] from their seed over their own
/// preference of each feature the round's reward is over (their variant, with personal
/// preferences) and the base value of the others.
struct TrueReward {
    weights: [f64; 3],
    truths: Vec<(usize, attune_sim::PersonalTruth)>,
    norm: Normalization,
}

impl TrueReward {
    fn of(w: &Walker, seed: u64, env: Environment, taught: &[BaseFeature]) -> anyhow::Result<TrueReward> {
        let norm = w.prefs.get(&env).ok_or_else(|| anyhow!("no preference for {env}"))?.normalization;
        let truths = taught
            .iter()
            .map(|&f| {
                let i = feature_index(env, f)?;
                Ok((i, preference_of(w.personal, seed, env, i)))
            })
            .collect::<anyhow::Result<Vec<_>>>()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7e3a_12d5);
        let weights = std::array::from_fn(|_| rng.random_range(-1.0..=1.0));
        Ok(TrueReward { weights, truths, norm })
    }

    fn value(&self, s: &State) -> f64 {
        let base = self.norm.normalized(s);
        (0..3)
            .map(|i| {
                let v = match self.truths.iter().find(|t| t.0 == i) {
                    Some((_, truth)) => personal_value(truth, &self.norm, i, s),
                    None => base[i],
                };
                self.weights[i] * v
            })
            .sum()
    }

    /// The return of a path of states (STATE_LAYOUT arrays): the sum over its waypoints, as the
    /// paper's induced-trajectory metric sums a trajectory's reward.
    fn path_return(&self, path: &[Vec<f32>]) -> anyhow::Result<f64> {
        path.iter().map(|v| Ok(self.value(&state_of(v)?))).sum()
    }
}

fn state_of(v: &[f32]) -> anyhow::Result<State> {
    let a: &[f32; attune_sim::STATE_DIM] =
        v.try_into().map_err(|_| anyhow!("a state must have {} values", attune_sim::STATE_DIM))?;
    Ok(State::from_array(a))
}

/// How a simulated participant fills in the study's pages: at random, or rating the models by
/// their fit (looked up before each Likert page and ranking, see [`round_fits`]).
struct SimulatedRespondent {
    rng: ChaCha8Rng,
    /// Answers every query and check at random (`--inattentive`).
    inattentive: bool,
    /// The fits of the models of the round being inspected, in the order shown.
    fits: Option<Vec<f64>>,
    /// Their own reward in the reward round being done, and the human who compares by it.
    reward: Option<(TrueReward, SimulatedHuman)>,
    /// Questionnaires from a model of the participant's experience (`--ratings fit`) rather
    /// than at random: see [`Experience`].
    experience: Option<Experience>,
}

/// What a simulated participant's questionnaires say, as a stated model rather than noise: one
/// disposition per person (`usability`, `workload`, standard normal, drawn from the seed) and
/// what the round they just answered was like, the share of its queries that were near ties under
/// their own preference (`hard`, see [`HARD_GAP`]; about 1% in the paper's study simulated).
/// SUS sits around the paper's 71 (SD 18 across people) and moves 5 points the other way for each
/// percent of near ties above or below 1%; each NASA-TLX subscale sits at the paper's mean for it,
/// moves by its SD with the person's workload, and mental demand, effort and frustration move 1
/// point with each percent of near ties above or below 1%. Items get normal noise (SD 0.5 of a
/// point) and are rounded into range.
#[derive(Clone, Copy, Debug)]
struct Experience {
    usability: f64,
    workload: f64,
    /// Hard queries and queries answered in the round under way (or last answered).
    hard: (usize, usize),
}

/// The share of near ties a round of the paper's study has for a simulated participant
/// (`scripts/simulated-study` prints it: 1.1% of 3,000 queries).
const TYPICAL_HARD: f64 = 0.01;

/// The paper's NASA-TLX per subscale, mean and SD over its 12 participants (Section 5).
const PAPER_TLX: [(f64, f64); 6] = [(8.0, 5.1), (1.8, 1.9), (9.6, 4.2), (13.8, 3.3), (8.0, 4.9), (4.1, 3.6)];

impl Experience {
    fn hard_share(&self) -> f64 {
        if self.hard.1 == 0 { 0.0 } else { self.hard.0 as f64 / self.hard.1 as f64 }
    }

    fn sus(&self, rng: &mut ChaCha8Rng) -> Vec<i64> {
        let score = (71.0 + 18.0 * self.usability - 500.0 * (self.hard_share() - TYPICAL_HARD)).clamp(0.0, 100.0);
        (0..10)
            .map(|i| {
                let agree = 1.0 + 4.0 * score / 100.0;
                let v = if i % 2 == 0 { agree } else { 6.0 - agree };
                (v + 0.5 * standard_normal(rng)).round().clamp(1.0, 5.0) as i64
            })
            .collect()
    }

    fn tlx(&self, rng: &mut ChaCha8Rng) -> Vec<i64> {
        let harder = 100.0 * (self.hard_share() - TYPICAL_HARD);
        PAPER_TLX
            .iter()
            .enumerate()
            .map(|(i, &(mean, sd))| {
                // mental demand, effort and frustration follow how hard the round was
                let hard = if matches!(i, 0 | 4 | 5) { harder } else { 0.0 };
                (mean + sd * self.workload + hard + 0.5 * standard_normal(rng)).round().clamp(0.0, 20.0) as i64
            })
            .collect()
    }
}

impl Respondent for SimulatedRespondent {
    fn attention_check(&mut self, prompt: &str) -> Answer {
        match self.inattentive {
            true => Answer::ALL[self.rng.random_range(0..3)],
            false => attune_study::checks::asked_in(prompt).unwrap_or(Answer::Equal),
        }
    }
    fn preference(&mut self, _: &RoundInfo) -> String {
        "Keep your distance when it matters more; otherwise I do not mind.".into()
    }
    fn questionnaire(&mut self, questionnaire: Questionnaire, items: usize, min: i64, max: i64) -> Vec<i64> {
        let modelled = match (self.experience, questionnaire) {
            (Some(e), Questionnaire::Sus) => e.sus(&mut self.rng),
            (Some(e), Questionnaire::NasaTlx) => e.tlx(&mut self.rng),
            (None, _) => Vec::new(),
        };
        if modelled.len() == items && modelled.iter().all(|v| (min..=max).contains(v)) {
            return modelled;
        }
        (0..items).map(|_| self.rng.random_range(min..=max)).collect()
    }
    fn likert(&mut self, _: &RoundInfo, position: usize, items: usize, min: i64, max: i64) -> Vec<i64> {
        match self.fits.as_ref().and_then(|f| f.get(position)).copied() {
            None => (0..items).map(|_| self.rng.random_range(min..=max)).collect(),
            Some(a) => (0..items)
                .map(|item| {
                    let noise = standard_normal(&mut self.rng) * 0.75;
                    let v = (1.0 + 6.0 * (2.0 * a - 1.0).clamp(0.0, 1.0) + noise).round().clamp(1.0, 7.0) as i64;
                    if item == 1 { 8 - v } else { v }
                })
                .collect(),
        }
    }
    fn behaviour(
        &mut self,
        _: &attune_study::screen::RewardRoundInfo,
        waypoints: &[Vec<Vec<f32>>],
        min: i64,
        max: i64,
    ) -> (Answer, Vec<i64>) {
        let returns: Option<Vec<f64>> = match (&self.reward, self.inattentive) {
            (Some((truth, _)), false) => waypoints.iter().map(|p| truth.path_return(p).ok()).collect(),
            _ => None,
        };
        let (Some(r), Some((_, human))) = (returns.filter(|r| r.len() == 2), &self.reward) else {
            let answer = Answer::ALL[self.rng.random_range(0..3)];
            return (answer, (0..waypoints.len()).map(|_| self.rng.random_range(min..=max)).collect());
        };
        // Which moved as they wanted: their comparison of the two returns, as of two states; how
        // well: 4 for a tie, up to 3 points either way by the gap relative to the returns' size.
        let answer = human.compare(r[0], r[1], &mut self.rng);
        let gap = (r[0] - r[1]) / (r[0].abs() + r[1].abs()).max(1e-9);
        let mid = f64::from((min + max) as i32) / 2.0;
        let half = f64::from((max - min) as i32) / 2.0;
        let rate = |d: f64| (mid + half * d).round().clamp(min as f64, max as f64) as i64;
        (answer, vec![rate(gap), rate(-gap)])
    }
    fn ranking(&mut self, _: &RoundInfo, models: usize) -> Vec<i64> {
        match self.fits.as_ref().filter(|f| f.len() == models) {
            None => {
                let mut ranks: Vec<i64> = (1..=models as i64).collect();
                rand::seq::SliceRandom::shuffle(ranks.as_mut_slice(), &mut self.rng);
                ranks
            }
            Some(f) => {
                // rank 1 = the best fit; ties broken by position
                let mut order: Vec<usize> = (0..models).collect();
                order.sort_by(|&a, &b| f[b].total_cmp(&f[a]).then(a.cmp(&b)));
                let mut ranks = vec![0i64; models];
                for (r, &i) in order.iter().enumerate() {
                    ranks[i] = r as i64 + 1;
                }
                ranks
            }
        }
    }
}

/// One simulated participant, from the join to the completion code (or to `--max-answers`).
async fn participant(w: Arc<Walker>, seed: u64, inattentive: bool) -> anyhow::Result<()> {
    let id = external_id(seed, inattentive);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let experience = matches!(w.ratings, Ratings::Fit { .. }).then(|| Experience {
        usability: standard_normal(&mut rng),
        workload: standard_normal(&mut rng),
        hard: (0, 0),
    });
    let mut respondent = SimulatedRespondent { rng, inattentive, fits: None, reward: None, experience };
    let mut reward_of: Option<attune_study::protocol::RoundId> = None;
    let mut answering: Option<attune_study::protocol::RoundId> = None;
    // per round: the shown models' fits, looked up once
    let mut fits: HashMap<attune_study::protocol::RoundId, Vec<f64>> = HashMap::new();
    // A simulated participant sits at a desktop, which every shipped protocol accepts.
    let (token, number) = match &w.pilot_token {
        Some(researcher) => {
            let url = format!("{}/api/researcher/studies/{}/pilots", w.base, w.study);
            let pilot: attune_http::researcher::PilotSession =
                call(&w.client, Method::POST, url, Some(researcher), None).await?;
            (pilot.token, pilot.participant)
        }
        None => {
            let join = json!({ "external_id": id, "device": "desktop" });
            let url = format!("{}/api/studies/{}/join", w.base, w.study);
            let joined = join_as_the_page_does(&w.client, &url, &join).await?;
            (joined.token, joined.participant)
        }
    };
    log_line(&w.ack_log, &format!("{id} {token} (join) -1 -\n"))?;
    w.tally.lock().map_err(|_| anyhow!("tally lock poisoned"))?.people.push((seed, number, inattentive));
    let mut answered = 0u64;
    let mut answer_sent: Option<Instant> = None;
    loop {
        let url = format!("{}/api/session/step?wait_ms=10000", w.base);
        let step: CurrentStep = call(&w.client, Method::GET, url, Some(&token), None).await?;
        let step = step.step;
        if !matches!(step.screen, StepScreen::Query { .. }) {
            answer_sent = None;
        }
        if let (
            Ratings::Fit { token: researcher },
            StepScreen::Likert { round, .. } | StepScreen::Ranking { round, .. },
        ) = (&w.ratings, &step.screen)
        {
            let id = round.round.id.clone();
            if !fits.contains_key(&id) {
                let f = round_fits(&w, seed, number, round, researcher, &mut respondent.rng).await?;
                fits.insert(id.clone(), f);
            }
            respondent.fits = fits.get(&id).cloned();
        }
        if let StepScreen::RewardQuery { round, .. } | StepScreen::Behaviour { round, .. } = &step.screen
            && reward_of.as_ref() != Some(&round.id)
        {
            respondent.reward = Some((TrueReward::of(&w, seed, round.environment, &round.features)?, w.human));
            reward_of = Some(round.id.clone());
        }
        match next_move(&step, &mut respondent) {
            Move::AnswerReward => {
                if w.max_answers.is_some_and(|m| answered >= m) {
                    return Ok(());
                }
                let url = format!("{}/api/session/reward-query", w.base);
                let q: RewardQueryView = call(&w.client, Method::GET, url, Some(&token), None).await?;
                let answer = match (&respondent.reward, inattentive) {
                    (Some((truth, human)), false) => {
                        let [s1, s2] = q.states.as_slice() else {
                            bail!("a query has two states, not {}", q.states.len())
                        };
                        human.compare(truth.value(&state_of(s1)?), truth.value(&state_of(s2)?), &mut respondent.rng)
                    }
                    _ => Answer::ALL[respondent.rng.random_range(0..3)],
                };
                let body = reward_answer_body(&q, answer, respondent.rng.random_range(800..4000));
                let url = format!("{}/api/session/answer", w.base);
                let body = serde_json::to_value(&body).context("an answer")?;
                let ack: AnswerAck = call(&w.client, Method::POST, url, Some(&token), Some(body)).await?;
                answered += 1;
                let acked = &ack.answer;
                log_line(
                    &w.ack_log,
                    &format!("{id} {token} {} {} {}\n", acked.round, acked.query_index, acked.answer.name()),
                )?;
                w.tally.lock().map_err(|_| anyhow!("tally lock poisoned"))?.answers += 1;
            }
            Move::Complete(c) => {
                let body = serde_json::to_value(&c).context("a completion")?;
                let url = format!("{}/api/session/steps", w.base);
                let _: CompletionAck = call(&w.client, Method::POST, url, Some(&token), Some(body)).await?;
            }
            Move::Answer => {
                if w.max_answers.is_some_and(|m| answered >= m) {
                    return Ok(());
                }
                let url = format!("{}/api/session/query", w.base);
                let q: QueryView = call(&w.client, Method::GET, url, Some(&token), None).await?;
                if let Some(sent) = answer_sent.take() {
                    let ms = sent.elapsed().as_secs_f64() * 1e3;
                    w.tally.lock().map_err(|_| anyhow!("tally lock poisoned"))?.next_query_ms.push(ms);
                }
                let (answer, hard) = answer_query(&w, seed, &q, inattentive, &mut respondent.rng)?;
                if let Some(e) = respondent.experience.as_mut() {
                    if answering.as_ref() != Some(&q.round) {
                        e.hard = (0, 0);
                        answering = Some(q.round.clone());
                    }
                    e.hard = (e.hard.0 + usize::from(hard), e.hard.1 + 1);
                }
                if !inattentive {
                    let mut t = w.tally.lock().map_err(|_| anyhow!("tally lock poisoned"))?;
                    t.hard = (t.hard.0 + usize::from(hard), t.hard.1 + 1);
                }
                let body = answer_body(&q, answer, respondent.rng.random_range(800..4000));
                if w.think_ms > 0 {
                    let ms = respondent.rng.random_range(w.think_ms / 2..=w.think_ms * 3 / 2);
                    tokio::time::sleep(std::time::Duration::from_millis(ms)).await;
                }
                let t1 = Instant::now();
                answer_sent = Some(t1);
                let url = format!("{}/api/session/answer", w.base);
                let body = serde_json::to_value(&body).context("an answer")?;
                let ack: AnswerAck = call(&w.client, Method::POST, url, Some(&token), Some(body)).await?;
                let latency = t1.elapsed().as_secs_f64() * 1e3;
                answered += 1;
                let acked = &ack.answer;
                log_line(
                    &w.ack_log,
                    &format!("{id} {token} {} {} {}\n", acked.round, acked.query_index, acked.answer.name()),
                )?;
                let mut t = w.tally.lock().map_err(|_| anyhow!("tally lock poisoned"))?;
                t.answers += 1;
                t.latencies_ms.push(latency);
            }
            Move::Wait => {} // the next step request waits on the server for the models
            Move::Done { .. } => {
                w.tally.lock().map_err(|_| anyhow!("tally lock poisoned"))?.finished += 1;
                return Ok(());
            }
        }
    }
}

/// A simulated participant's answer to a query (the simulated human's by their preference, or,
/// inattentive, any) and whether it was hard for them (the two states within 0.1 of each other).
fn answer_query(
    w: &Walker,
    seed: u64,
    q: &QueryView,
    inattentive: bool,
    rng: &mut ChaCha8Rng,
) -> anyhow::Result<(Answer, bool)> {
    if inattentive {
        return Ok((Answer::ALL[rng.random_range(0..3)], false));
    }
    let states: Vec<State> = q
        .states
        .iter()
        .map(|v| {
            let a: &[f32; attune_sim::STATE_DIM] =
                v.as_slice().try_into().map_err(|_| anyhow!("a state must have {} values", attune_sim::STATE_DIM))?;
            Ok(State::from_array(a))
        })
        .collect::<anyhow::Result<_>>()?;
    let [s1, s2] = states.as_slice() else { bail!("a query has two states, not {}", states.len()) };
    let index = feature_index(q.environment, q.feature)?;
    let norm =
        &w.prefs.get(&q.environment).ok_or_else(|| anyhow!("no preference for {}", q.environment))?.normalization;
    let truth = preference_of(w.personal, seed, q.environment, index);
    let (v1, v2) = (personal_value(&truth, norm, index, s1), personal_value(&truth, norm, index, s2));
    let gap = (v1 - v2).abs();
    Ok((w.human.compare(v1, v2, rng), gap > SimulatedHuman::EPSILON && gap < HARD_GAP))
}

/// Two states closer than this under a participant's preference (but not equal) make a query
/// hard for them: a near tie they must look closely to decide.
const HARD_GAP: f64 = 0.05;

fn percentile(sorted: &[f64], p: f64) -> f64 {
    attune_study::stats::quantile_sorted(sorted, p).unwrap_or(0.0)
}

pub fn run(args: SimulateArgs) -> anyhow::Result<()> {
    let runtime = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    runtime.block_on(simulate(args))
}

async fn simulate(args: SimulateArgs) -> anyhow::Result<()> {
    let base = args.url.trim_end_matches('/').to_string();
    let client = reqwest::Client::builder().pool_max_idle_per_host(1024).build().context("building the HTTP client")?;
    let mut prefs = HashMap::new();
    for env in Environment::ALL {
        prefs.insert(env, preference(env)?);
    }
    let ack_log = match &args.ack_log {
        Some(p) => Some(Mutex::new(
            std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(p)
                .with_context(|| format!("cannot open {}", p.display()))?,
        )),
        None => None,
    };
    let human = SimulatedHuman { rationality: args.rationality, epsilon: SimulatedHuman::EPSILON };
    let ratings = match (args.ratings, &args.researcher_token) {
        (RatingsBy::Fit, Some(token)) => Ratings::Fit { token: token.clone() },
        (RatingsBy::Fit, None) => {
            bail!("--ratings fit needs --researcher-token (to look up which model is shown where)")
        }
        (RatingsBy::Random, _) => Ratings::Random,
    };
    let pilot_token = match (args.pilot, &args.researcher_token) {
        (true, Some(token)) => Some(token.clone()),
        (true, None) => bail!("--pilot needs --researcher-token (an owner's: pilot sessions are opened with it)"),
        (false, _) => None,
    };
    let walker = Arc::new(Walker {
        client: client.clone(),
        base: base.clone(),
        study: args.study.clone(),
        human,
        prefs,
        tally: Mutex::new(Tally::default()),
        ack_log,
        max_answers: args.max_answers,
        think_ms: args.think_ms,
        ratings,
        pilot_token,
        personal: args.preferences == PreferencesBy::Personal,
    });
    let limit = Arc::new(tokio::sync::Semaphore::new(args.concurrency.unwrap_or(args.participants) as usize));
    let bar = super::progress_bar(args.participants, &format!("simulating {} participants", args.study));
    let start = Instant::now();
    let mut tasks = Vec::new();
    for i in 0..args.participants {
        let permit = limit.clone().acquire_owned().await.context("the concurrency limit closed")?;
        let fut = participant(walker.clone(), args.seed * 100_000 + i, is_inattentive(i, args.inattentive));
        let bar = bar.clone();
        tasks.push(tokio::spawn(async move {
            let r = fut.await;
            drop(permit);
            bar.inc(1);
            r
        }));
    }
    let mut failures = Vec::new();
    for t in tasks {
        if let Err(e) = t.await.context("a participant task panicked")? {
            failures.push(e);
        }
    }
    bar.finish_and_clear();
    let elapsed = start.elapsed().as_secs_f64();
    {
        let t = walker.tally.lock().map_err(|_| anyhow!("tally lock poisoned"))?;
        let mut lat = t.latencies_ms.clone();
        lat.sort_by(f64::total_cmp);
        println!(
            "participants {} (finished {}), answers {}, {:.0} answers/s over {:.1} s, answer latency p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
            args.participants,
            t.finished,
            t.answers,
            t.answers as f64 / elapsed,
            elapsed,
            percentile(&lat, 0.5),
            percentile(&lat, 0.99),
            lat.last().copied().unwrap_or(0.0)
        );
        let mut next = t.next_query_ms.clone();
        next.sort_by(f64::total_cmp);
        println!(
            "answer to next query served: p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms ({} queries)",
            percentile(&next, 0.5),
            percentile(&next, 0.99),
            next.last().copied().unwrap_or(0.0),
            next.len()
        );
        print_fits(&t.fits);
        if let Some(path) = &args.fits {
            let csv = attune_report::csv_document(
                &["participant", "round", "model", "group", "fit"],
                t.fits.iter().map(|f| {
                    vec![
                        f.participant.to_string(),
                        f.round.clone(),
                        f.model.clone(),
                        f.group.to_string(),
                        f.fit.to_string(),
                    ]
                }),
            );
            std::fs::write(path, csv?).with_context(|| format!("cannot write {}", path.display()))?;
        }
        if t.hard.1 > 0 {
            println!(
                "near ties (two states within {HARD_GAP} of each other, not equal) under the participants' preferences: {:.1}% of {} queries",
                100.0 * t.hard.0 as f64 / t.hard.1 as f64,
                t.hard.1
            );
        }
    }
    if let Some(e) = failures.first() {
        bail!("{} of {} participants failed; first: {e:#}", failures.len(), args.participants);
    }
    if let Some(token) = &args.researcher_token {
        detection(&client, &base, &args, token).await?;
    }
    if let Some(path) = &args.behaviours {
        let Some(token) = &args.researcher_token else {
            bail!("--behaviours needs --researcher-token (the rewards and trajectories are looked up with it)")
        };
        let people = walker.tally.lock().map_err(|_| anyhow!("tally lock poisoned"))?.people.clone();
        let scores = behaviour_scores(&walker, token, &people).await?;
        print_behaviours(&scores);
        let csv = attune_report::csv_document(
            &[
                "participant",
                "number",
                "round",
                "context",
                "context_1",
                "context_2",
                "calibrated",
                "comparison",
                "preferred",
            ],
            scores.iter().map(|b| {
                vec![
                    b.participant.to_string(),
                    b.number.to_string(),
                    b.round.clone(),
                    b.context.to_string(),
                    b.values[0].to_string(),
                    b.values[1].to_string(),
                    b.calibrated.to_string(),
                    b.comparison.to_string(),
                    b.preferred.clone(),
                ]
            }),
        );
        super::write_atomically(path, csv?.as_bytes())?;
    }
    Ok(())
}

/// One participant's two behaviours in one context, scored by their own reward.
#[derive(Clone, Debug)]
struct BehaviourScore {
    participant: u64,
    number: i64,
    round: String,
    context: usize,
    values: [f64; 2],
    /// The calibrated reward's behaviour: its ground-truth return, min-max normalised in the set.
    calibrated: f64,
    /// The comparison's.
    comparison: f64,
    /// What the participant chose (`calibrated`, `comparison`, `equal`; empty if they did not).
    preferred: String,
}

/// Scores every attentive participant's behaviours: the study's trajectories (one export), each
/// participant's chosen trajectories and choices (the console's rewards route), and their own
/// reward ([`TrueReward`], from their seed).
async fn behaviour_scores(w: &Walker, token: &str, people: &[(u64, i64, bool)]) -> anyhow::Result<Vec<BehaviourScore>> {
    let url = format!("{}/api/researcher/studies/{}/export/trajectories.jsonl", w.base, w.study);
    let res = w.client.get(&url).bearer_auth(token).send().await.with_context(|| format!("requesting {url}"))?;
    if !res.status().is_success() {
        bail!("{url}: {}", res.status());
    }
    let text = res.text().await.with_context(|| format!("{url}: reading the answer"))?;
    // (round, context) -> the set's trajectories, each a path of states
    let mut sets: HashMap<(String, usize), Vec<Vec<Vec<f32>>>> = HashMap::new();
    for line in text.lines().filter(|l| !l.trim().is_empty()) {
        let v: Value = serde_json::from_str(line).context("a line of trajectories.jsonl")?;
        let round = v["round"].as_str().ok_or_else(|| anyhow!("trajectories.jsonl: a line without a round"))?;
        let context = v["context"].as_u64().ok_or_else(|| anyhow!("trajectories.jsonl: a line without a context"))?;
        let path: Vec<Vec<f32>> = serde_json::from_value(v["waypoints"].clone()).context("a trajectory's waypoints")?;
        sets.entry((round.to_string(), context as usize)).or_default().push(path);
    }
    let mut out = Vec::new();
    for &(seed, number, inattentive) in people {
        if inattentive {
            continue;
        }
        let url = format!("{}/api/researcher/studies/{}/participants/{number}/rewards", w.base, w.study);
        let rewards: attune_service::reward_round::ParticipantRewards =
            call(&w.client, Method::GET, url, Some(token), None).await?;
        for r in &rewards.rounds {
            let taught: Vec<BaseFeature> =
                r.calibrated.iter().flat_map(|c| c.reads.iter().map(|f| f.feature)).collect();
            let truth = TrueReward::of(w, seed, r.environment, &taught)?;
            for (c, ctx) in r.contexts.iter().enumerate() {
                let (Some(cal), Some(cmp)) = (&ctx.calibrated, &ctx.comparison) else { continue };
                let set = sets
                    .get(&(r.round.clone(), c))
                    .ok_or_else(|| anyhow!("no trajectories of {} context {c}", r.round))?;
                let returns: Vec<f64> = set.iter().map(|p| truth.path_return(p)).collect::<anyhow::Result<_>>()?;
                let (lo, hi) = returns.iter().fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
                let score = |i: usize| if hi > lo { (returns[i] - lo) / (hi - lo) } else { 1.0 };
                let values = [ctx.context_values[0].value, ctx.context_values.get(1).map_or(0.0, |v| v.value)];
                let preferred = ctx.choice.as_ref().map(|ch| match ch.preferred {
                    attune_study::step_payload::BehaviourChoice::Calibrated => "calibrated",
                    attune_study::step_payload::BehaviourChoice::Comparison => "comparison",
                    attune_study::step_payload::BehaviourChoice::Equal => "equal",
                });
                out.push(BehaviourScore {
                    participant: seed,
                    number,
                    round: r.round.clone(),
                    context: c,
                    values,
                    calibrated: score(cal.chosen),
                    comparison: score(cmp.chosen),
                    preferred: preferred.unwrap_or_default().to_string(),
                });
            }
        }
    }
    out.sort_by_key(|b| (b.number, b.round.clone(), b.context));
    Ok(out)
}

/// Prints, per context and over participants, the calibrated against the comparison behaviour.
fn print_behaviours(scores: &[BehaviourScore]) {
    let mut contexts: Vec<(String, usize, [f64; 2])> =
        scores.iter().map(|b| (b.round.clone(), b.context, b.values)).collect();
    contexts.dedup_by(|a, b| (a.0.as_str(), a.1) == (b.0.as_str(), b.1));
    contexts.sort_by(|a, b| (a.0.as_str(), a.1).cmp(&(b.0.as_str(), b.1)));
    contexts.dedup_by(|a, b| (a.0.as_str(), a.1) == (b.0.as_str(), b.1));
    let line = |what: &str, d: &[(f64, f64)], chose: (usize, usize)| {
        let diff: Vec<f64> = d.iter().map(|(c, b)| c - b).collect();
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
        let cal: Vec<f64> = d.iter().map(|x| x.0).collect();
        let cmp: Vec<f64> = d.iter().map(|x| x.1).collect();
        let wins = diff.iter().filter(|&&x| x > 0.0).count();
        let decided = diff.iter().filter(|&&x| x != 0.0).count();
        let interval = attune_study::stats::mean_ci95(&diff)
            .map(|(m, lo, hi)| format!("{m:+.3} [{lo:+.3}, {hi:+.3}]"))
            .unwrap_or_else(|| "-".into());
        println!(
            "  {what}: calibrated {:.3}, comparison {:.3}, difference {interval}, calibrated better for {wins} of {decided} (sign test p {:.3}); chosen: calibrated {} times, comparison {}",
            mean(&cal),
            mean(&cmp),
            attune_study::stats::sign_test(wins, decided),
            chose.0,
            chose.1
        );
    };
    let chose = |bs: &[&BehaviourScore]| {
        (
            bs.iter().filter(|b| b.preferred == "calibrated").count(),
            bs.iter().filter(|b| b.preferred == "comparison").count(),
        )
    };
    println!("behaviours by each participant's own reward (ground-truth return, normalised in the set):");
    for (round, c, v) in &contexts {
        let here: Vec<&BehaviourScore> = scores.iter().filter(|b| &b.round == round && b.context == *c).collect();
        let d: Vec<(f64, f64)> = here.iter().map(|b| (b.calibrated, b.comparison)).collect();
        line(&format!("{round} context {c} ({:.3}, {:.3})", v[0], v[1]), &d, chose(&here));
    }
    // per participant: the mean over their contexts
    let mut numbers: Vec<i64> = scores.iter().map(|b| b.number).collect();
    numbers.sort_unstable();
    numbers.dedup();
    let d: Vec<(f64, f64)> = numbers
        .iter()
        .map(|n| {
            let of: Vec<&BehaviourScore> = scores.iter().filter(|b| b.number == *n).collect();
            let k = of.len() as f64;
            (of.iter().map(|b| b.calibrated).sum::<f64>() / k, of.iter().map(|b| b.comparison).sum::<f64>() / k)
        })
        .collect();
    let all: Vec<&BehaviourScore> = scores.iter().collect();
    line("per participant, over their contexts", &d, chose(&all));
}

/// Prints, per round and model, the mean fit of the inspected models to their participants' own
/// preferences, over everyone and per group.
fn print_fits(fits: &[ModelFit]) {
    let mut keys: Vec<(String, String)> = fits.iter().map(|f| (f.round.clone(), f.model.clone())).collect();
    keys.sort_by(|a, b| {
        a.0.cmp(&b.0).then(a.1.parse::<u32>().unwrap_or(u32::MAX).cmp(&b.1.parse().unwrap_or(u32::MAX)))
    });
    keys.dedup();
    for (round, model) in keys {
        let mean = |group: Option<&str>| {
            let v: Vec<f64> = fits
                .iter()
                .filter(|f| f.round == round && f.model == model && group.is_none_or(|g| f.group == g))
                .map(|f| f.fit)
                .collect();
            if v.is_empty() {
                "-".to_string()
            } else {
                format!("{:.3} (n {})", v.iter().sum::<f64>() / v.len() as f64, v.len())
            }
        };
        println!(
            "fit to own preference: round {round}, model {model}: {}; shared {}; variant {}",
            mean(None),
            mean(Some("shared")),
            mean(Some("variant"))
        );
    }
}

/// Prints how the answer-quality flag sorted this run's participants: the share of random
/// answerers flagged, and the share of the others flagged wrongly.
async fn detection(client: &reqwest::Client, base: &str, args: &SimulateArgs, token: &str) -> anyhow::Result<()> {
    let url = format!("{base}/api/researcher/studies/{}/participants", args.study);
    let all: Participants = call(client, Method::GET, url, Some(token), None).await?;
    let ours: HashMap<String, bool> = (0..args.participants)
        .map(|i| {
            let inattentive = is_inattentive(i, args.inattentive);
            (external_id(args.seed * 100_000 + i, inattentive), inattentive)
        })
        .collect();
    let (mut random, mut random_flagged, mut attentive, mut attentive_flagged) = (0, 0, 0, 0);
    for p in &all.participants {
        let Some(&inattentive) = p.external_id.as_deref().and_then(|id| ours.get(id)) else { continue };
        let flagged = p.quality.flagged;
        if inattentive {
            random += 1;
            random_flagged += usize::from(flagged);
        } else {
            attentive += 1;
            attentive_flagged += usize::from(flagged);
        }
    }
    let pct =
        |a: usize, b: usize| if b == 0 { "-".to_string() } else { format!("{:.0}%", 100.0 * a as f64 / b as f64) };
    println!(
        "answer quality: flagged {random_flagged} of {random} random answerers ({}), {attentive_flagged} of {attentive} others ({})",
        pct(random_flagged, random),
        pct(attentive_flagged, attentive)
    );
    Ok(())
}

#[cfg(test)]
mod experience_tests {
    use super::*;

    #[test]
    fn personal_preferences_are_seeded_and_about_half_general() {
        let general = preference_of(false, 5, Environment::Utensil, 0);
        assert_eq!(general.variant, attune_sim::Variant::General);
        let people: Vec<attune_sim::Variant> =
            (0..200).map(|seed| preference_of(true, seed, Environment::Utensil, 0).variant).collect();
        let again: Vec<attune_sim::Variant> =
            (0..200).map(|seed| preference_of(true, seed, Environment::Utensil, 0).variant).collect();
        assert_eq!(people, again, "the same participant holds the same preference");
        let shared = people.iter().filter(|v| **v == attune_sim::Variant::General).count();
        assert!((70..=130).contains(&shared), "{shared} of 200 hold the general preference");
    }

    #[test]
    fn a_harder_round_reads_as_less_usable_and_more_demanding() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let easy = Experience { usability: 0.0, workload: 0.0, hard: (0, 100) };
        let hard = Experience { hard: (5, 100), ..easy };
        let mean = |v: Vec<i64>| v.iter().sum::<i64>() as f64 / v.len() as f64;
        let sus = |e: &Experience, rng: &mut ChaCha8Rng| {
            (0..50).map(|_| attune_study::analysis::sus_score(&e.sus(rng)).unwrap()).sum::<f64>() / 50.0
        };
        assert!(sus(&easy, &mut rng) > sus(&hard, &mut rng) + 20.0);
        let mental = |e: &Experience, rng: &mut ChaCha8Rng| mean((0..50).map(|_| e.tlx(rng)[0]).collect());
        assert!(mental(&hard, &mut rng) > mental(&easy, &mut rng) + 4.0);
        // at the paper's disposition and a typical round, SUS is about the paper's 71
        let typical = Experience { hard: (1, 100), ..easy };
        assert!((sus(&typical, &mut rng) - 71.0).abs() < 4.0);
    }
}
