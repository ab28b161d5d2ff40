//! `--behaviours`: every attentive participant's two behaviours of a reward round, scored by
//! their own reward, and the comparison over participants.

use super::SimulateError;
use super::respondent::TrueReward;
use super::walk::Walker;
use super::wire::call;
use attune_sim::BaseFeature;
use reqwest::Method;
use serde_json::Value;
use std::collections::HashMap;

/// One participant's two behaviours in one context, scored by their own reward.
#[derive(Clone, Debug)]
pub struct BehaviourScore {
    /// The simulated participant's seed.
    pub participant: u64,
    /// Their participant number.
    pub number: i64,
    /// The reward round.
    pub round: String,
    /// The context's index in the round.
    pub context: usize,
    /// The context's values (the second 0 when it has one).
    pub values: [f64; 2],
    /// The calibrated reward's behaviour: its ground-truth return, min-max normalised in the set.
    pub calibrated: f64,
    /// The comparison's.
    pub comparison: f64,
    /// What the participant chose (`calibrated`, `comparison`, `equal`; empty if they did not).
    pub preferred: String,
}

/// (round, context) -> the set's trajectories, each a path of states.
type TrajectorySets = HashMap<(String, usize), Vec<Vec<Vec<f32>>>>;

/// Scores every attentive participant's behaviours: the study's trajectories (one export), each
/// participant's chosen trajectories and choices (the console's rewards route), and their own
/// reward ([`TrueReward`], from their seed).
pub(crate) async fn behaviour_scores(
    w: &Walker,
    token: &str,
    people: &[(u64, i64, bool)],
) -> Result<Vec<BehaviourScore>, SimulateError> {
    let sets = trajectory_sets(w, token).await?;
    let mut out = Vec::new();
    for &(seed, number, inattentive) in people {
        if inattentive {
            continue;
        }
        out.extend(participant_scores(w, token, seed, number, &sets).await?);
    }
    out.sort_by_key(|b| (b.number, b.round.clone(), b.context));
    Ok(out)
}

/// The study's trajectory sets, from its `trajectories.jsonl` export.
async fn trajectory_sets(w: &Walker, token: &str) -> Result<TrajectorySets, SimulateError> {
    let url = format!("{}/api/researcher/studies/{}/export/trajectories.jsonl", w.base, w.study);
    let res = w
        .client
        .get(&url)
        .bearer_auth(token)
        .send()
        .await
        .map_err(|source| SimulateError::Request { url: url.clone(), source })?;
    if !res.status().is_success() {
        return Err(SimulateError::Export { status: res.status(), url });
    }
    let text = res.text().await.map_err(|source| SimulateError::Read { url: url.clone(), source })?;
    let mut sets = TrajectorySets::new();
    for line in text.lines().filter(|l| !l.trim().is_empty()) {
        let v: Value = serde_json::from_str(line)
            .map_err(|source| SimulateError::Json { what: "a line of trajectories.jsonl", source })?;
        let round = v["round"].as_str().ok_or(SimulateError::TrajectoryLine("round"))?;
        let context = v["context"].as_u64().ok_or(SimulateError::TrajectoryLine("context"))?;
        let path: Vec<Vec<f32>> = serde_json::from_value(v["waypoints"].clone())
            .map_err(|source| SimulateError::Json { what: "a trajectory's waypoints", source })?;
        sets.entry((round.to_string(), context as usize)).or_default().push(path);
    }
    Ok(sets)
}

/// One participant's behaviours in every context of their reward rounds, by their own reward.
async fn participant_scores(
    w: &Walker,
    token: &str,
    seed: u64,
    number: i64,
    sets: &TrajectorySets,
) -> Result<Vec<BehaviourScore>, SimulateError> {
    let url = format!("{}/api/researcher/studies/{}/participants/{number}/rewards", w.base, w.study);
    let rewards: attune_service::reward_round::ParticipantRewards =
        call(&w.client, Method::GET, url, Some(token), None).await?;
    let mut out = Vec::new();
    for r in &rewards.rounds {
        let taught: Vec<BaseFeature> = r.calibrated.iter().flat_map(|c| c.reads.iter().map(|f| f.feature)).collect();
        let truth = TrueReward::of(&w.prefs, w.personal, seed, r.environment, &taught)?;
        for (c, ctx) in r.contexts.iter().enumerate() {
            let (Some(cal), Some(cmp)) = (&ctx.calibrated, &ctx.comparison) else { continue };
            let set = sets
                .get(&(r.round.clone(), c))
                .ok_or_else(|| SimulateError::NoTrajectories { round: r.round.clone(), context: c })?;
            let returns: Vec<f64> = set.iter().map(|p| truth.path_return(p)).collect::<Result<_, _>>()?;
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
    Ok(out)
}

/// Every attentive participant's behaviours, scored by their own reward (`--behaviours`); shown
/// as the comparison per context and over participants.
#[derive(Clone, Debug)]
pub struct Behaviours {
    /// By participant number, round and context.
    pub scores: Vec<BehaviourScore>,
}

impl Behaviours {
    /// The scores as the `--behaviours` CSV.
    pub fn csv(&self) -> Result<String, SimulateError> {
        Ok(attune_report::csv_document(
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
            self.scores.iter().map(|b| {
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
        )?)
    }
}

/// Per context and over participants, the calibrated against the comparison behaviour.
impl std::fmt::Display for Behaviours {
    fn fmt(&self, out: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let scores = &self.scores;
        let mut contexts: Vec<(String, usize, [f64; 2])> =
            scores.iter().map(|b| (b.round.clone(), b.context, b.values)).collect();
        contexts.dedup_by(|a, b| (a.0.as_str(), a.1) == (b.0.as_str(), b.1));
        contexts.sort_by(|a, b| (a.0.as_str(), a.1).cmp(&(b.0.as_str(), b.1)));
        contexts.dedup_by(|a, b| (a.0.as_str(), a.1) == (b.0.as_str(), b.1));
        let line = |out: &mut std::fmt::Formatter<'_>, what: &str, d: &[(f64, f64)], chose: (usize, usize)| {
            let diff: Vec<f64> = d.iter().map(|(c, b)| c - b).collect();
            let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
            let cal: Vec<f64> = d.iter().map(|x| x.0).collect();
            let cmp: Vec<f64> = d.iter().map(|x| x.1).collect();
            let wins = diff.iter().filter(|&&x| x > 0.0).count();
            let decided = diff.iter().filter(|&&x| x != 0.0).count();
            let interval = attune_study::stats::mean_ci95(&diff)
                .map(|(m, lo, hi)| format!("{m:+.3} [{lo:+.3}, {hi:+.3}]"))
                .unwrap_or_else(|| "-".into());
            writeln!(
                out,
                "  {what}: calibrated {:.3}, comparison {:.3}, difference {interval}, calibrated better for {wins} of {decided} (sign test p {:.3}); chosen: calibrated {} times, comparison {}",
                mean(&cal),
                mean(&cmp),
                attune_study::stats::sign_test(wins, decided),
                chose.0,
                chose.1
            )
        };
        let chose = |bs: &[&BehaviourScore]| {
            (
                bs.iter().filter(|b| b.preferred == "calibrated").count(),
                bs.iter().filter(|b| b.preferred == "comparison").count(),
            )
        };
        writeln!(out, "behaviours by each participant's own reward (ground-truth return, normalised in the set):")?;
        for (round, c, v) in &contexts {
            let here: Vec<&BehaviourScore> = scores.iter().filter(|b| &b.round == round && b.context == *c).collect();
            let d: Vec<(f64, f64)> = here.iter().map(|b| (b.calibrated, b.comparison)).collect();
            line(out, &format!("{round} context {c} ({:.3}, {:.3})", v[0], v[1]), &d, chose(&here))?;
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
        line(out, "per participant, over their contexts", &d, chose(&all))
    }
}
