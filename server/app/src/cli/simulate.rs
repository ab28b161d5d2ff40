//! `attune simulate`: simulated participants walking a study over HTTP exactly as the browser
//! does, answering with the simulated human of `server/sim`. Used by the integration tests and as
//! the load generator.

use anyhow::{Context, anyhow, bail};
use attune_sim::{Answer, Environment, Normalization, Rationality, SimulatedHuman, State, StateSet};
use clap::Args;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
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
    #[arg(long, default_value = "random", value_parser = ["random", "fit"])]
    pub ratings: String,
    /// A researcher token (for `--ratings fit`).
    #[arg(long, env = "ATTUNE_RESEARCHER_TOKEN")]
    pub researcher_token: Option<String>,
    /// This share of the participants (spread evenly through them) answers every query at
    /// random, with `-inattentive` at the end of their external id: how well the answer-quality
    /// flag finds them is printed at the end (with `--researcher-token`).
    #[arg(long, default_value_t = 0.0, value_parser = parse_share)]
    pub inattentive: f64,
}

/// How a simulated participant rates the models it inspects.
#[derive(Clone)]
enum Ratings {
    /// Uniformly at random: a load generator's ratings, and a null for the analysis.
    Random,
    /// By fit: a model that orders random state pairs of the round as the participant's ground
    /// truth does in a fraction `a` of them is rated `1 + 6 (2a - 1)` on average, with noise (SD
    /// 0.75) per item, S2 reversed (it is negatively worded), and ranked by `a`.
    Fit { token: String },
}

/// A standard normal draw (Box-Muller): the rating noise.
fn standard_normal(rng: &mut ChaCha8Rng) -> f64 {
    let u: f64 = rng.random::<f64>().max(f64::MIN_POSITIVE);
    let v: f64 = rng.random();
    (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
}

/// Pairs a simulated participant compares a model's values on.
const FIT_PAIRS: usize = 1000;

/// The fraction of `FIT_PAIRS` random pairs of `states` that `values` orders as `truth` does
/// (pairs `truth` cannot order are left out).
fn fit(values: &[f32], truth: &[f64], rng: &mut ChaCha8Rng) -> f64 {
    let n = values.len().min(truth.len());
    let pairs: Vec<(usize, usize)> = (0..FIT_PAIRS).map(|_| (rng.random_range(0..n), rng.random_range(0..n))).collect();
    attune_learn::reward_accuracy(values, truth, &pairs).unwrap_or(0.5)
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

/// Each shown model's fit for a round (in the order the participant sees them), looked up with
/// the researcher API: which models are shown, and the trained ones themselves.
#[allow(clippy::too_many_arguments)]
async fn round_fits(
    client: &reqwest::Client,
    base: &str,
    study: &str,
    number: i64,
    round: &Value,
    token: &str,
    prefs: &HashMap<String, Preference>,
    rng: &mut ChaCha8Rng,
) -> anyhow::Result<Vec<f64>> {
    use reqwest::Method;
    let api = format!("{base}/api/researcher/studies/{study}");
    let round_id = round["id"].as_str().unwrap_or("");
    let studies = call(client, Method::GET, format!("{base}/api/researcher/studies"), Some(token), None).await?;
    let rounds = studies["studies"]
        .as_array()
        .and_then(|a| a.iter().find(|s| s["slug"] == study))
        .and_then(|s| s["rounds"].as_array())
        .ok_or_else(|| anyhow!("the researcher API does not list study {study}"))?;
    let k = rounds.iter().position(|r| r["id"] == round_id).ok_or_else(|| anyhow!("no round {round_id}"))?;
    let people = call(client, Method::GET, format!("{api}/participants"), Some(token), None).await?;
    let me = people["participants"]
        .as_array()
        .and_then(|a| a.iter().find(|p| p["number"] == number))
        .ok_or_else(|| anyhow!("participant {number} is not listed"))?;
    let skipped: Vec<&str> = me["skipped_models"]
        .as_array()
        .into_iter()
        .flatten()
        .filter(|m| m["round"] == round_id)
        .filter_map(|m| m["model"].as_str())
        .collect();
    let shown: Vec<String> = me["condition"]["model_orders"][k]
        .as_array()
        .ok_or_else(|| anyhow!("participant {number} has no model order"))?
        .iter()
        .filter_map(|m| m.as_str())
        .filter(|m| !skipped.contains(m))
        .map(str::to_string)
        .collect();
    let models = call(client, Method::GET, format!("{api}/participants/{number}/models"), Some(token), None).await?;
    let env: Environment = round["environment"].as_str().unwrap_or("").parse().map_err(|e| anyhow!("{e}"))?;
    let feature = round["feature"].as_str().unwrap_or("");
    let index =
        env.features().iter().position(|f| f.name() == feature).ok_or_else(|| anyhow!("unknown feature {feature}"))?;
    let pref = prefs.get(env.name()).ok_or_else(|| anyhow!("no preference for {env}"))?;
    let truth: Vec<f64> = pref.states.iter().map(|s| pref.normalization.ground_truth(s)[index]).collect();
    let mut fits = Vec::new();
    for name in &shown {
        let values: Vec<f32> = match name.strip_prefix("trained_").and_then(|n| n.parse::<i64>().ok()) {
            None => pref.states.iter().map(|s| pref.normalization.normalized(s)[index] as f32).collect(),
            Some(n) => {
                let model = models["models"]
                    .as_array()
                    .and_then(|a| a.iter().find(|m| m["round"] == round_id && m["n_answers"] == n))
                    .ok_or_else(|| anyhow!("no model {name} of round {round_id}"))?;
                let json = serde_json::to_string(&model["model"]).context("a model")?;
                attune_learn::CalibratedFeature::from_json(&json).map_err(|e| anyhow!("{e}"))?.evaluate(&pref.states)
            }
        };
        fits.push(fit(&values, &truth, rng));
    }
    Ok(fits)
}

/// Appends one line to the ack log, flushed at once (a killed server must not lose it).
fn log_line(log: &Option<Arc<Mutex<std::fs::File>>>, line: &str) -> anyhow::Result<()> {
    if let Some(log) = log {
        let mut f = log.lock().map_err(|_| anyhow!("ack log lock poisoned"))?;
        f.write_all(line.as_bytes())?;
        f.flush()?;
    }
    Ok(())
}

async fn call(
    client: &reqwest::Client,
    method: reqwest::Method,
    url: String,
    token: Option<&str>,
    body: Option<Value>,
) -> anyhow::Result<Value> {
    let mut req = client.request(method, &url);
    if let Some(t) = token {
        req = req.bearer_auth(t);
    }
    if let Some(b) = body {
        req = req.json(&b);
    }
    let res = req.send().await.with_context(|| format!("requesting {url}"))?;
    let status = res.status();
    let value: Value = res.json().await.unwrap_or(Value::Null);
    if !status.is_success() {
        bail!("{url}: {status}: {}", value["message"].as_str().unwrap_or("no message"));
    }
    Ok(value)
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

#[allow(clippy::too_many_arguments)]
async fn participant(
    client: reqwest::Client,
    base: String,
    study: String,
    seed: u64,
    human: SimulatedHuman,
    prefs: Arc<HashMap<String, Preference>>,
    tally: Arc<Mutex<Tally>>,
    ack_log: Option<Arc<Mutex<std::fs::File>>>,
    max_answers: Option<u64>,
    think_ms: u64,
    ratings: Ratings,
    inattentive: bool,
) -> anyhow::Result<()> {
    use reqwest::Method;
    let id = external_id(seed, inattentive);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    // per round: the shown models' fits, looked up once
    let mut fits: HashMap<String, Vec<f64>> = HashMap::new();
    let joined = call(
        &client,
        Method::POST,
        format!("{base}/api/studies/{study}/join"),
        None,
        // A simulated participant sits at a desktop, which every shipped protocol accepts.
        Some(json!({ "external_id": id, "device": "desktop" })),
    )
    .await?;
    let token = joined["token"].as_str().ok_or_else(|| anyhow!("join gave no token"))?.to_string();
    let number = joined["participant"].as_i64().ok_or_else(|| anyhow!("join gave no participant number"))?;
    log_line(&ack_log, &format!("{id} {token} (join) -1 -\n"))?;
    let steps = format!("{base}/api/session/steps");
    let complete = |body: Value| call(&client, Method::POST, steps.clone(), Some(&token), Some(body));
    let mut answered = 0u64;
    let mut answer_sent: Option<Instant> = None;
    loop {
        let v =
            call(&client, Method::GET, format!("{base}/api/session/step?wait_ms=10000"), Some(&token), None).await?;
        let step = &v["step"];
        let kind = step["kind"].as_str().unwrap_or("").to_string();
        if kind != "query" {
            answer_sent = None;
        }
        match kind.as_str() {
            "consent" | "instructions" => {
                complete(json!({ "kind": kind })).await?;
            }
            "preference" => {
                let text = "Keep your distance when it matters more; otherwise I do not mind.";
                complete(json!({ "kind": kind, "text": text })).await?;
            }
            "query" => {
                if max_answers.is_some_and(|m| answered >= m) {
                    return Ok(());
                }
                let q = call(&client, Method::GET, format!("{base}/api/session/query"), Some(&token), None).await?;
                if let Some(sent) = answer_sent.take() {
                    let ms = sent.elapsed().as_secs_f64() * 1e3;
                    tally.lock().map_err(|_| anyhow!("tally lock poisoned"))?.next_query_ms.push(ms);
                }
                let env: Environment = q["environment"].as_str().unwrap_or("").parse().map_err(|e| anyhow!("{e}"))?;
                let states: Vec<State> = q["states"]
                    .as_array()
                    .ok_or_else(|| anyhow!("query without states"))?
                    .iter()
                    .map(|s| {
                        let v: Vec<f32> = s
                            .as_array()
                            .map(|a| a.iter().filter_map(|x| x.as_f64()).map(|x| x as f32).collect())
                            .unwrap_or_default();
                        let a: [f32; attune_sim::STATE_DIM] =
                            v.try_into().map_err(|_| anyhow!("a state must have 23 values"))?;
                        Ok(State::from_array(&a))
                    })
                    .collect::<anyhow::Result<_>>()?;
                let feature = q["feature"].as_str().unwrap_or("");
                let index = env
                    .features()
                    .iter()
                    .position(|f| f.name() == feature)
                    .ok_or_else(|| anyhow!("unknown feature {feature}"))?;
                let norm = &prefs.get(env.name()).ok_or_else(|| anyhow!("no preference for {env}"))?.normalization;
                let answer = if inattentive {
                    Answer::ALL[rng.random_range(0..3)].name()
                } else {
                    human.answer_feature_query(norm, index, &states[0], &states[1], &mut rng).name()
                };
                let body = json!({ "round": q["round"], "index": q["index"], "answer": answer, "client_ms": rng.random_range(800..4000), "events": [] });
                if think_ms > 0 {
                    let ms = rng.random_range(think_ms / 2..=think_ms * 3 / 2);
                    tokio::time::sleep(std::time::Duration::from_millis(ms)).await;
                }
                let t1 = Instant::now();
                answer_sent = Some(t1);
                let ack =
                    call(&client, Method::POST, format!("{base}/api/session/answer"), Some(&token), Some(body)).await?;
                let latency = t1.elapsed().as_secs_f64() * 1e3;
                answered += 1;
                let acked = &ack["answer"];
                let line = format!(
                    "{id} {token} {} {} {}\n",
                    acked["round"].as_str().unwrap_or(""),
                    acked["query_index"],
                    acked["answer"].as_str().unwrap_or("")
                );
                log_line(&ack_log, &line)?;
                let mut t = tally.lock().map_err(|_| anyhow!("tally lock poisoned"))?;
                t.answers += 1;
                t.latencies_ms.push(latency);
            }
            "questionnaire" => {
                let n = step["items"].as_array().map(|a| a.len()).unwrap_or(0);
                let (lo, hi) = (step["min"].as_i64().unwrap_or(1), step["max"].as_i64().unwrap_or(5));
                let values: Vec<i64> = (0..n).map(|_| rng.random_range(lo..=hi)).collect();
                complete(json!({ "kind": kind, "values": values })).await?;
            }
            "break" => {} // the next step request waits on the server for the models
            "likert" | "ranking" => {
                let shown = match &ratings {
                    Ratings::Random => None,
                    Ratings::Fit { token: researcher } => {
                        let id = step["round"]["id"].as_str().unwrap_or("").to_string();
                        if !fits.contains_key(&id) {
                            let f = round_fits(
                                &client,
                                &base,
                                &study,
                                number,
                                &step["round"],
                                researcher,
                                &prefs,
                                &mut rng,
                            )
                            .await?;
                            fits.insert(id.clone(), f);
                        }
                        fits.get(&id).cloned()
                    }
                };
                let values: Vec<i64> = if kind == "likert" {
                    let position = step["position"].as_u64().unwrap_or(0) as usize;
                    match shown.as_ref().and_then(|f| f.get(position)) {
                        None => (0..4).map(|_| rng.random_range(1..=7)).collect(),
                        Some(&a) => (0..4)
                            .map(|item| {
                                let noise = standard_normal(&mut rng) * 0.75;
                                let v = (1.0 + 6.0 * (2.0 * a - 1.0).clamp(0.0, 1.0) + noise).round().clamp(1.0, 7.0)
                                    as i64;
                                if item == 1 { 8 - v } else { v }
                            })
                            .collect(),
                    }
                } else {
                    let k = step["models"].as_array().map(|a| a.len()).unwrap_or(0);
                    match shown.filter(|f| f.len() == k) {
                        None => {
                            let mut ranks: Vec<i64> = (1..=k as i64).collect();
                            rand::seq::SliceRandom::shuffle(ranks.as_mut_slice(), &mut rng);
                            ranks
                        }
                        Some(f) => {
                            // rank 1 = the best fit; ties broken by position
                            let mut order: Vec<usize> = (0..k).collect();
                            order.sort_by(|&a, &b| f[b].total_cmp(&f[a]).then(a.cmp(&b)));
                            let mut ranks = vec![0i64; k];
                            for (r, &i) in order.iter().enumerate() {
                                ranks[i] = r as i64 + 1;
                            }
                            ranks
                        }
                    }
                };
                complete(json!({ "kind": kind, "values": values })).await?;
            }
            "done" => {
                tally.lock().map_err(|_| anyhow!("tally lock poisoned"))?.finished += 1;
                return Ok(());
            }
            other => bail!("unexpected step `{other}`"),
        }
    }
}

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
        prefs.insert(env.name().to_string(), preference(env)?);
    }
    let prefs = Arc::new(prefs);
    let tally = Arc::new(Mutex::new(Tally::default()));
    let ack_log = match &args.ack_log {
        Some(p) => Some(Arc::new(Mutex::new(
            std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(p)
                .with_context(|| format!("cannot open {}", p.display()))?,
        ))),
        None => None,
    };
    let human = SimulatedHuman { rationality: args.rationality, epsilon: SimulatedHuman::EPSILON };
    let ratings = match (args.ratings.as_str(), &args.researcher_token) {
        ("fit", Some(token)) => Ratings::Fit { token: token.clone() },
        ("fit", None) => bail!("--ratings fit needs --researcher-token (to look up which model is shown where)"),
        _ => Ratings::Random,
    };
    let limit = Arc::new(tokio::sync::Semaphore::new(args.concurrency.unwrap_or(args.participants) as usize));
    let bar = super::progress_bar(args.participants, &format!("simulating {} participants", args.study));
    let start = Instant::now();
    let mut tasks = Vec::new();
    for i in 0..args.participants {
        let permit = limit.clone().acquire_owned().await.context("the concurrency limit closed")?;
        let fut = participant(
            client.clone(),
            base.clone(),
            args.study.clone(),
            args.seed * 100_000 + i,
            human,
            prefs.clone(),
            tally.clone(),
            ack_log.clone(),
            args.max_answers,
            args.think_ms,
            ratings.clone(),
            is_inattentive(i, args.inattentive),
        );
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
        let t = tally.lock().map_err(|_| anyhow!("tally lock poisoned"))?;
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
    }
    if let Some(e) = failures.first() {
        bail!("{} of {} participants failed; first: {e:#}", failures.len(), args.participants);
    }
    if let Some(token) = &args.researcher_token {
        detection(&client, &base, &args, token).await?;
    }
    Ok(())
}

/// Prints how the answer-quality flag sorted this run's participants: the share of random
/// answerers flagged, and the share of the others flagged wrongly.
async fn detection(client: &reqwest::Client, base: &str, args: &SimulateArgs, token: &str) -> anyhow::Result<()> {
    let url = format!("{base}/api/researcher/studies/{}/participants", args.study);
    let all = call(client, reqwest::Method::GET, url, Some(token), None).await?;
    let ours: HashMap<String, bool> = (0..args.participants)
        .map(|i| {
            let inattentive = is_inattentive(i, args.inattentive);
            (external_id(args.seed * 100_000 + i, inattentive), inattentive)
        })
        .collect();
    let (mut random, mut random_flagged, mut attentive, mut attentive_flagged) = (0, 0, 0, 0);
    for p in all["participants"].as_array().into_iter().flatten() {
        let Some(&inattentive) = p["external_id"].as_str().and_then(|id| ours.get(id)) else { continue };
        let flagged = p["quality"]["flagged"].as_bool().unwrap_or(false);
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
