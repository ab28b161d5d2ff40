//! `attune experiment warm-start --bundle BUNDLE.zip`: warm start judged on a study's own
//! answers, leaving one participant out at a time.
//!
//! There is no ground truth in a study, so each participant's own later answers are the test:
//! for every unflagged participant and uniform round, their answers are cut into the first k
//! (trained on) and the ones after the largest k (held out, the same for every k). A prior over
//! everyone else's answers to the round (never theirs) starts each kind of warm start; from
//! scratch and the population feature alone are scored beside them. A score is the share of
//! held-out answers other than `equal` whose order the feature gives. Active rounds' chosen
//! pairs are not in the bundle's shared pairs, so only their warm-up answers would count: they
//! are left out. Writes `bundle-agreement.csv` and `bundle-summary.md`.

use anyhow::{Context, bail};
use attune_learn::warm_start::{Contribution, PopulationPrior, PriorKind};
use attune_learn::{CalibratedFeature, InputSpace, Pair, TrainConfig};
use attune_report::{Bundle, BundleAnswer, csv_document};
use attune_sim::{Answer, State};
use attune_study::protocol::Protocol;
use attune_study::stats::mean_ci95;
use std::fmt::Write as _;
use std::path::Path;

/// One participant's answers to one round, in query order: pair index and answer.
type Sequence = Vec<(usize, Answer)>;

/// One score.
#[derive(Clone, Debug, PartialEq)]
pub struct Agreement {
    /// The participant left out.
    pub participant: i64,
    /// The round.
    pub round: String,
    /// `scratch`, `population` or a kind of prior.
    pub method: String,
    /// Their answers trained on.
    pub k: usize,
    /// Share of held-out answers (not `equal`) in the feature's order.
    pub agreement: f64,
    /// How many held-out answers that share is of.
    pub held_out: usize,
}

pub fn run(bundle: &Path, out: &Path, k: &[usize], threads: usize) -> anyhow::Result<()> {
    let open = || std::fs::File::open(bundle).with_context(|| format!("cannot open {}", bundle.display()));
    let Bundle { protocol, .. } = Bundle::read(open()?).with_context(|| format!("{}", bundle.display()))?;
    let (answers, flagged) = Bundle::answers(open()?).with_context(|| format!("{}", bundle.display()))?;
    let mut ks: Vec<usize> = k.to_vec();
    ks.sort_unstable();
    ks.dedup();
    if ks.is_empty() {
        bail!("--k: give at least one answer count");
    }
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let start = std::time::Instant::now();
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads.max(1)).build()?;
    let scores = pool.install(|| leave_one_out(&protocol, &answers, &flagged, &ks))?;
    if scores.is_empty() {
        bail!(
            "{}: no uniform round has two unflagged participants with more than {} answers",
            bundle.display(),
            ks.last().copied().unwrap_or(0)
        );
    }
    let took = format!("{:.0} s on {threads} threads", start.elapsed().as_secs_f64());
    let csv = csv_document(
        &["participant", "round", "method", "k", "agreement", "held_out"],
        scores.iter().map(|a| {
            vec![
                a.participant.to_string(),
                a.round.clone(),
                a.method.clone(),
                a.k.to_string(),
                a.agreement.to_string(),
                a.held_out.to_string(),
            ]
        }),
    );
    super::write_atomically(&out.join("bundle-agreement.csv"), csv?.as_bytes())?;
    let command = format!(
        "attune experiment warm-start --bundle {} --k {} --out {}",
        bundle.display(),
        ks.iter().map(|k| k.to_string()).collect::<Vec<_>>().join(","),
        out.display()
    );
    super::write_atomically(&out.join("bundle-summary.md"), summary(&scores, &ks, &command, &took).as_bytes())?;
    eprintln!("wrote bundle-agreement.csv and bundle-summary.md to {} ({took})", out.display());
    Ok(())
}

/// Every participant's sequence per round (new queries with a shared pair, in query order).
fn sequences(protocol: &Protocol, answers: &[BundleAnswer], flagged: &[i64]) -> Vec<Vec<(i64, Sequence)>> {
    protocol
        .rounds
        .iter()
        .map(|r| {
            let mut rows: Vec<&BundleAnswer> = answers
                .iter()
                .filter(|a| a.round == r.id.as_str() && !a.repeat && !flagged.contains(&a.participant))
                .collect();
            rows.sort_by_key(|a| (a.participant, a.query_index));
            let mut out: Vec<(i64, Sequence)> = Vec::new();
            for a in rows {
                let Some(pair) = a.pair_index else { continue };
                match out.last_mut() {
                    Some((p, seq)) if *p == a.participant => seq.push((pair, a.answer)),
                    _ => out.push((a.participant, vec![(pair, a.answer)])),
                }
            }
            out
        })
        .collect()
}

fn leave_one_out(
    protocol: &Protocol,
    answers: &[BundleAnswer],
    flagged: &[i64],
    ks: &[usize],
) -> anyhow::Result<Vec<Agreement>> {
    use rayon::prelude::*;
    let max_k = ks.last().copied().unwrap_or(0);
    let by_round = sequences(protocol, answers, flagged);
    let mut tasks = Vec::new();
    let mut rounds = Vec::new();
    for (k, r) in protocol.rounds.iter().enumerate() {
        let people: Vec<&(i64, Sequence)> = by_round[k].iter().filter(|(_, s)| s.len() > max_k).collect();
        if r.selection.is_some() || people.len() < 2 {
            continue;
        }
        let pairs = protocol.query_pairs(k).with_context(|| format!("round `{}`'s pairs", r.id))?;
        let set = attune_service::StudyRuntime::reference_set(protocol, k)
            .with_context(|| format!("round `{}`'s reference states", r.id))?;
        let inputs = attune_service::StudyRuntime::inputs_over(&set);
        let states: Vec<State> = pairs.iter().flat_map(|(a, b)| [a.state, b.state]).collect();
        let rows = inputs.calibrated_rows(r.feature_index, &states);
        rounds.push((k, inputs, rows, people.iter().map(|p| (*p).clone()).collect::<Vec<_>>()));
    }
    for (slot, (_, _, _, people)) in rounds.iter().enumerate() {
        for person in 0..people.len() {
            tasks.push((slot, person));
        }
    }
    let parts: Vec<Vec<Agreement>> = tasks
        .par_iter()
        .map(|&(slot, person)| {
            let (k, inputs, rows, people) = &rounds[slot];
            one_person(protocol, *k, *inputs, rows, people, person, ks)
        })
        .collect::<anyhow::Result<_>>()?;
    Ok(parts.into_iter().flatten().collect())
}

/// A sequence as pairs over the round's rows (pair `i` is rows `2i` and `2i + 1`).
fn as_pairs(seq: &[(usize, Answer)]) -> Vec<Pair> {
    seq.iter()
        .map(|&(i, a)| Pair { first: 2 * i as u32, second: 2 * i as u32 + 1, label: a.label() as f32, head: 0 })
        .collect()
}

fn agreement(cf: &CalibratedFeature, rows: &[f32], held_out: &[(usize, Answer)]) -> (f64, usize) {
    let values = cf.evaluate_rows(rows);
    let scored: Vec<bool> = held_out
        .iter()
        .filter(|(_, a)| *a != Answer::Equal)
        .map(|&(i, a)| {
            let gap = values[2 * i] - values[2 * i + 1];
            (gap > 0.0 && a == Answer::State1) || (gap < 0.0 && a == Answer::State2)
        })
        .collect();
    if scored.is_empty() {
        return (0.0, 0);
    }
    (scored.iter().filter(|&&x| x).count() as f64 / scored.len() as f64, scored.len())
}

fn one_person(
    protocol: &Protocol,
    k: usize,
    inputs: InputSpace,
    rows: &[f32],
    people: &[(i64, Sequence)],
    person: usize,
    ks: &[usize],
) -> anyhow::Result<Vec<Agreement>> {
    let r = &protocol.rounds[k];
    let (number, seq) = &people[person];
    let max_k = ks.last().copied().unwrap_or(0);
    let held_out = &seq[max_k..];
    let contributions: Vec<Contribution> =
        people.iter().map(|(n, s)| Contribution { participant: n.to_string(), pairs: as_pairs(s) }).collect();
    let dataset = format!("bundle {} round {}", protocol.slug, r.id);
    let config = TrainConfig::CALIBRATED_FEATURE;
    let seed = protocol.seed ^ (*number as u64).wrapping_mul(0x9E37_79B9);
    let me = number.to_string();
    let mut out = Vec::new();
    let mut push = |method: &str, k: usize, (agreement, held): (f64, usize)| {
        out.push(Agreement {
            participant: *number,
            round: r.id.to_string(),
            method: method.to_string(),
            k,
            agreement,
            held_out: held,
        })
    };
    for (i, kind) in PriorKind::ALL.into_iter().enumerate() {
        let prior = PopulationPrior::train(
            kind,
            inputs,
            r.feature_index,
            rows,
            &contributions,
            Some(&me),
            dataset.clone(),
            config,
            seed,
        )?;
        for &k in ks {
            let cf = prior.warm_start(rows, as_pairs(&seq[..k]), config, seed ^ k as u64);
            push(kind.name(), k, agreement(&cf, rows, held_out));
        }
        if i == 0 {
            let alone = agreement(&prior.feature, rows, held_out);
            for &k in ks {
                push("population", k, alone);
            }
        }
    }
    for &k in ks {
        let cf = CalibratedFeature::train(
            inputs,
            r.feature_index,
            rows,
            as_pairs(&seq[..k]),
            dataset.clone(),
            config,
            seed ^ k as u64,
        );
        push("scratch", k, agreement(&cf, rows, held_out));
    }
    Ok(out)
}

/// Mean agreement per round, method and k over participants, with 95% intervals.
pub fn summary(scores: &[Agreement], ks: &[usize], command: &str, took: &str) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# Warm start on a study's answers, one participant left out at a time\n\n`{command}` ({took}).\n\nShare of each participant's held-out answers (after their first {} answers of the round, `equal` left out) in the order of a feature trained on their first k answers: from a prior over everyone else's answers (each kind), from scratch, or the prior's population feature alone. Mean over participants [95% interval].\n",
        ks.last().copied().unwrap_or(0)
    );
    let mut rounds: Vec<&str> = scores.iter().map(|a| a.round.as_str()).collect();
    rounds.dedup();
    let methods = ["pretrained", "meta", "outputs", "scratch", "population"];
    let head: Vec<String> = ks.iter().map(|k| format!("k {k}")).collect();
    let _ = writeln!(
        s,
        "<!-- bundle: bundle-agreement.csv -->\n| round | method | participants | {} |\n|---|---|---|{}",
        head.join(" | "),
        "---|".repeat(ks.len())
    );
    for round in rounds {
        for method in methods {
            let cells: Vec<String> = ks
                .iter()
                .map(|&k| {
                    let v: Vec<f64> = scores
                        .iter()
                        .filter(|a| a.round == round && a.method == method && a.k == k && a.held_out > 0)
                        .map(|a| a.agreement)
                        .collect();
                    match mean_ci95(&v) {
                        Some((m, lo, hi)) => format!("{m:.3} [{lo:.3}, {hi:.3}]"),
                        None => "-".into(),
                    }
                })
                .collect();
            let n = scores.iter().filter(|a| a.round == round && a.method == method && a.k == ks[0]).count();
            let _ = writeln!(s, "| {round} | {method} | {n} | {} |", cells.join(" | "));
        }
    }
    let _ = writeln!(s, "<!-- /bundle -->");
    s
}
