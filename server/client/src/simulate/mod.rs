//! Simulated participants walking a study over HTTP exactly as the browser does, answering with
//! the simulated human of `attune-sim`: the integration tests' participants and the load
//! generator (`attune simulate`).

mod behaviours;
mod fits;
mod respondent;
mod walk;
mod wire;

pub use crate::error::SimulateError;
pub use behaviours::{BehaviourScore, Behaviours};
pub use fits::ModelFit;
pub use walk::Ratings;

use crate::NewBar;
use crate::error::with_causes;
use attune_http::researcher::Participants;
use attune_sim::{Environment, Rationality, SimulatedHuman};
use indicatif::ProgressBar;
use reqwest::Method;
use respondent::{HARD_GAP, preference};
use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Instant;
use walk::{Tally, Walker, external_id, is_inattentive};

/// A run of simulated participants: who walks which study, and how they answer.
#[derive(Clone, Debug)]
pub struct Simulation {
    /// The server, e.g. `http://127.0.0.1:8080` (a trailing `/` is dropped).
    pub url: String,
    /// The study's slug.
    pub study: String,
    /// Participants to simulate.
    pub participants: u64,
    /// Seed of the simulated humans (participant i uses seed * 100000 + i).
    pub seed: u64,
    /// Participants in flight at once (`None`: all).
    pub concurrency: Option<u64>,
    /// How rationally the simulated humans answer.
    pub rationality: Rationality,
    /// Every join and acknowledged answer is appended to this file, flushed as they happen.
    pub ack_log: Option<PathBuf>,
    /// Stop each participant after this many answers.
    pub max_answers: Option<u64>,
    /// Mean time a participant looks at a query before answering (ms; 0: no waiting).
    pub think_ms: u64,
    /// How the Likert ratings and rankings are made.
    pub ratings: Ratings,
    /// This share of the participants, spread evenly, answers every query at random.
    pub inattentive: f64,
    /// Whether participants hold personal preferences (Appendix D's variants for half of them)
    /// rather than the general one.
    pub personal_preferences: bool,
    /// A researcher token to open pilot sessions with, instead of joining.
    pub pilot_token: Option<String>,
}

/// What a run of simulated participants did: its tallies, shown as the run's summary, and who
/// failed.
pub struct Walked {
    walker: Arc<Walker>,
    simulation: Simulation,
    elapsed: f64,
    failures: Vec<SimulateError>,
}

/// Walks `simulation.participants` simulated participants through the study, on a progress bar
/// of `new_bar`'s counting those who are done.
pub async fn simulate(simulation: &Simulation, new_bar: &NewBar) -> Result<Walked, SimulateError> {
    let walker = Arc::new(walker(simulation)?);
    let bar = new_bar(simulation.participants, &format!("simulating {} participants", simulation.study));
    let start = Instant::now();
    let failures = walk_everyone(&walker, simulation, &bar).await?;
    bar.finish_and_clear();
    Ok(Walked { walker, simulation: simulation.clone(), elapsed: start.elapsed().as_secs_f64(), failures })
}

/// What every participant of the run shares: the HTTP client, every environment's reference
/// states, the ack log.
fn walker(s: &Simulation) -> Result<Walker, SimulateError> {
    let client = reqwest::Client::builder().pool_max_idle_per_host(1024).build().map_err(SimulateError::Client)?;
    let mut prefs = HashMap::new();
    for env in Environment::ALL {
        prefs.insert(env, preference(env)?);
    }
    let ack_log = match &s.ack_log {
        Some(p) => Some(Mutex::new(
            std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(p)
                .map_err(|source| SimulateError::AckLog { path: p.clone(), source })?,
        )),
        None => None,
    };
    Ok(Walker {
        client,
        base: s.url.trim_end_matches('/').to_string(),
        study: s.study.clone(),
        human: SimulatedHuman { rationality: s.rationality, epsilon: SimulatedHuman::EPSILON },
        prefs,
        tally: Mutex::new(Tally::default()),
        ack_log,
        max_answers: s.max_answers,
        think_ms: s.think_ms,
        ratings: s.ratings.clone(),
        pilot_token: s.pilot_token.clone(),
        personal: s.personal_preferences,
    })
}

/// Every participant, `concurrency` at a time; the failures, in the participants' order.
async fn walk_everyone(
    walker: &Arc<Walker>,
    s: &Simulation,
    bar: &ProgressBar,
) -> Result<Vec<SimulateError>, SimulateError> {
    let limit = Arc::new(tokio::sync::Semaphore::new(s.concurrency.unwrap_or(s.participants) as usize));
    let mut tasks = Vec::new();
    for i in 0..s.participants {
        let permit = limit.clone().acquire_owned().await?;
        let (walker, bar) = (walker.clone(), bar.clone());
        let (seed, inattentive) = (s.seed * 100_000 + i, is_inattentive(i, s.inattentive));
        tasks.push(tokio::spawn(async move {
            let r = walk::participant(&walker, seed, inattentive).await;
            drop(permit);
            bar.inc(1);
            r
        }));
    }
    let mut failures = Vec::new();
    for t in tasks {
        if let Err(e) = t.await? {
            failures.push(e);
        }
    }
    Ok(failures)
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    attune_study::stats::quantile_sorted(sorted, p).unwrap_or(0.0)
}

impl Walked {
    /// The run's summary: throughput and latencies, the models' fits (`--ratings fit`) and the
    /// share of near ties.
    pub fn summary(&self) -> Result<String, SimulateError> {
        let t = self.walker.tally()?;
        let mut lat = t.latencies_ms.clone();
        lat.sort_by(f64::total_cmp);
        let mut out = format!(
            "participants {} (finished {}), answers {}, {:.0} answers/s over {:.1} s, answer latency p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms\n",
            self.simulation.participants,
            t.finished,
            t.answers,
            t.answers as f64 / self.elapsed,
            self.elapsed,
            percentile(&lat, 0.5),
            percentile(&lat, 0.99),
            lat.last().copied().unwrap_or(0.0)
        );
        let mut next = t.next_query_ms.clone();
        next.sort_by(f64::total_cmp);
        out.push_str(&format!(
            "answer to next query served: p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms ({} queries)\n",
            percentile(&next, 0.5),
            percentile(&next, 0.99),
            next.last().copied().unwrap_or(0.0),
            next.len()
        ));
        for line in fits::fit_lines(&t.fits) {
            out.push_str(&line);
            out.push('\n');
        }
        if t.hard.1 > 0 {
            out.push_str(&format!(
                "near ties (two states within {HARD_GAP} of each other, not equal) under the participants' preferences: {:.1}% of {} queries\n",
                100.0 * t.hard.0 as f64 / t.hard.1 as f64,
                t.hard.1
            ));
        }
        Ok(out)
    }

    /// Every inspected model's fit to its participant's own preference (`--ratings fit`), as the
    /// `--fits` CSV (`participant, round, model, group, fit`).
    pub fn fits_csv(&self) -> Result<String, SimulateError> {
        fits::fits_csv(&self.walker.tally()?.fits)
    }

    /// `Ok` if every participant walked to their end; else how many failed, and the first's error.
    pub fn all_walked(&self) -> Result<(), SimulateError> {
        match self.failures.first() {
            None => Ok(()),
            Some(e) => Err(SimulateError::Participants {
                failed: self.failures.len(),
                of: self.simulation.participants,
                first: with_causes(e),
            }),
        }
    }

    /// How the answer-quality flag sorted this run's participants (looked up with a researcher
    /// `token`): the share of random answerers flagged, and the share of the others flagged
    /// wrongly, in one line.
    pub async fn detection(&self, token: &str) -> Result<String, SimulateError> {
        let (w, s) = (&self.walker, &self.simulation);
        let url = format!("{}/api/researcher/studies/{}/participants", w.base, s.study);
        let all: Participants = wire::call(&w.client, Method::GET, url, Some(token), None).await?;
        let ours: HashMap<String, bool> = (0..s.participants)
            .map(|i| {
                let inattentive = is_inattentive(i, s.inattentive);
                (external_id(s.seed * 100_000 + i, inattentive), inattentive)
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
        Ok(format!(
            "answer quality: flagged {random_flagged} of {random} random answerers ({}), {attentive_flagged} of {attentive} others ({})",
            pct(random_flagged, random),
            pct(attentive_flagged, attentive)
        ))
    }

    /// Every attentive participant's two behaviours of each reward round, scored by their own
    /// reward (the rewards and trajectories looked up with a researcher `token`).
    pub async fn behaviours(&self, token: &str) -> Result<Behaviours, SimulateError> {
        let people = self.walker.tally()?.people.clone();
        Ok(Behaviours { scores: behaviours::behaviour_scores(&self.walker, token, &people).await? })
    }
}
