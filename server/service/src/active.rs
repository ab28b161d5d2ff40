//! Active query selection in a study (a round's `selection = "active"`): each participant's next
//! pair is chosen from the round's candidate states by the answers they gave so far.
//!
//! The pair for new query `j + 1` is chosen in the background as soon as query `j` is served,
//! from the answers before `j` (query `j` itself is pending: not asked again, not learned from),
//! so it is ready while the participant looks at query `j`. Answering never waits for a choice:
//! the answer is stored and acknowledged as in any round. When the next query is served before
//! its choice is ready (a participant faster than the ensemble, or a restart), the server waits
//! at most [`FALLBACK_AFTER`] and then serves a uniform draw in its place, stored with
//! `fallback = true`. The first pair stored for a query is the one shown and trained on.

use crate::{ServiceError, Session, StudyRuntime, StudyService};
use attune_learn::Pair;
use attune_learn::selection::{QueryPool, SelectionConfig, Strategy, choose_after};
use attune_sim::SampledState;
use attune_store::{AnswerRecord, ParticipantId, QueryChoice};
use attune_study::protocol::{ActiveStrategy, QuerySlot};
use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// How long serving a query waits for its choice before a uniform draw stands in.
pub const FALLBACK_AFTER: Duration = Duration::from_millis(50);

/// The ensemble a study's choices train: fewer gradient steps than the experiments' (600, not
/// 1,500), so that 50 participants' choices on 2 cores are ready within a look at one query.
pub fn study_config(strategy: Strategy, warmup: usize) -> SelectionConfig {
    // `warmup` here is the answers the ensemble needs, not the round's warm-up queries.
    SelectionConfig { strategy, warmup, steps: 600, candidates: 200, ..SelectionConfig::new(strategy) }
}

/// The learning crate's strategy for a protocol's choice.
fn strategy(s: ActiveStrategy) -> Strategy {
    match s {
        ActiveStrategy::Disagreement => Strategy::Disagreement,
        ActiveStrategy::Information => Strategy::Information,
        ActiveStrategy::DeepBald => Strategy::DeepBald,
        ActiveStrategy::Epig => Strategy::Epig,
        ActiveStrategy::EpigDiverse => Strategy::EpigDiverse,
        ActiveStrategy::EpigMixed => Strategy::EpigMixed,
        ActiveStrategy::EpigContext => Strategy::EpigContext,
    }
}

/// (participant row id, round index, new query): one choice.
type ChoiceKey = (ParticipantId, usize, usize);

/// Choices being made, each with a flag set when it is stored.
#[derive(Clone)]
pub struct Choosing {
    running: Arc<Mutex<HashMap<ChoiceKey, tokio::sync::watch::Receiver<bool>>>>,
    /// At most one choice per core at once: more would only slow each one down.
    slots: Arc<tokio::sync::Semaphore>,
    parallel: u32,
    /// How long serving a query waits for its choice ([`FALLBACK_AFTER`] unless set).
    fallback_after: Duration,
}

impl Choosing {
    /// How many choices may run at once.
    pub fn parallel(&self) -> u32 {
        self.parallel
    }

    /// Takes every slot until the permit is dropped: choices started meanwhile wait (for tests
    /// and drills of a participant who outpaces the background choice).
    pub async fn hold_every_slot(&self) -> Option<tokio::sync::OwnedSemaphorePermit> {
        self.slots.clone().acquire_many_owned(self.parallel).await.ok()
    }

    /// Resolves once the choice of query `j` of round `round` for `participant` that is being
    /// made has ended (at once when none is): for tests and drills that must know a choice was
    /// made, not stood in for.
    pub async fn settled(&self, participant: ParticipantId, round: usize, j: usize) {
        let waiting = self.running.lock().ok().and_then(|r| r.get(&(participant, round, j)).cloned());
        if let Some(mut rx) = waiting {
            let _ = rx.wait_for(|&done| done).await;
        }
    }

    /// A registry allowing `parallel` choices at once, whose queries wait [`FALLBACK_AFTER`] for
    /// their choice.
    pub fn new(parallel: usize) -> Choosing {
        let parallel = parallel.clamp(1, 256);
        Choosing {
            running: Arc::default(),
            slots: Arc::new(tokio::sync::Semaphore::new(parallel)),
            parallel: parallel as u32,
            fallback_after: FALLBACK_AFTER,
        }
    }

    /// The same registry, with serving a query waiting `wait` for its choice before a uniform
    /// draw stands in. `Duration::ZERO` serves what is stored at once: with
    /// [`Choosing::hold_every_slot`] and [`Choosing::settled`], a test says which of the two a
    /// query gets, instead of racing a timer.
    pub fn with_fallback_after(self, wait: Duration) -> Choosing {
        Choosing { fallback_after: wait, ..self }
    }
}

/// Candidate state `i` of round `round` (its pairs, two by two).
fn candidate(study: &StudyRuntime, round: usize, i: i64) -> Option<SampledState> {
    let pairs = study.pairs.get(round)?;
    let i = usize::try_from(i).ok()?;
    pairs.get(i / 2).map(|p| if i % 2 == 0 { p.0 } else { p.1 })
}

/// The candidate-state indices of new query `j`: the round's own pair during the warm-up (and in
/// a uniform round), the participant's stored choice after it.
pub fn new_query_states(study: &StudyRuntime, round: usize, j: usize, choices: &[QueryChoice]) -> Option<(i64, i64)> {
    let r = study.protocol.rounds.get(round)?;
    match r.selection {
        Some(sel) if j >= sel.warmup => {
            choices.iter().find(|c| c.round == r.id && c.query == j as i64).map(|c| c.states)
        }
        _ => Some((2 * j as i64, 2 * j as i64 + 1)),
    }
}

/// The two states of new query `j` for a participant with these choices.
pub fn new_query_pair(
    study: &StudyRuntime,
    round: usize,
    j: usize,
    choices: &[QueryChoice],
) -> Option<(SampledState, SampledState)> {
    let (a, b) = new_query_states(study, round, j, choices)?;
    Some((candidate(study, round, a)?, candidate(study, round, b)?))
}

/// Chooses new query `j` of an active round from the answers to the new queries before `j - 1`,
/// with query `j - 1` pending; `fallback` draws uniformly instead.
pub fn choose_for(
    study: &StudyRuntime,
    round: usize,
    participant: ParticipantId,
    j: usize,
    answers: &[AnswerRecord],
    choices: &[QueryChoice],
    fallback: bool,
) -> Result<QueryChoice, String> {
    let r = &study.protocol.rounds[round];
    let sel = r.selection.ok_or_else(|| format!("round `{}` is not active", r.id))?;
    let states: Vec<attune_sim::State> = study.pairs[round].iter().flat_map(|(a, b)| [a.state, b.state]).collect();
    let rows = study.inputs[round].calibrated_rows(r.feature_index, &states);
    let eligible: Vec<usize> = (0..states.len()).collect();
    let pool = QueryPool { rows: &rows, eligible: &eligible };
    let slots = r.slots();
    let mut answered = Vec::new();
    for a in answers.iter().filter(|a| a.round == r.id) {
        if let Some(&QuerySlot::New(k)) = slots.get(a.query_index as usize)
            && k + 1 < j
            && let Some((x, y)) = new_query_states(study, round, k, choices)
        {
            answered.push(Pair { first: x as u32, second: y as u32, label: a.answer.label() as f32, head: 0 });
        }
    }
    let pending: Vec<(u32, u32)> = j
        .checked_sub(1)
        .and_then(|k| new_query_states(study, round, k, choices))
        .map(|(x, y)| (x as u32, y as u32))
        .into_iter()
        .collect();
    // The warm-up is the round's own pairs; from then on the ensemble learns from whatever
    // answers there are (one fewer than the query's index: the last one is pending).
    let config = study_config(if fallback { Strategy::Uniform } else { strategy(sel.strategy) }, 2);
    let seed =
        study.protocol.seed ^ (participant.get() as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ ((round as u64) << 48);
    let chosen = choose_after(&pool, &answered, &pending, &config, 1, seed).map_err(|e| e.to_string())?;
    let c = chosen.first().ok_or_else(|| format!("round `{}`: no candidate pair left to ask", r.id))?;
    Ok(QueryChoice {
        round: r.id.clone(),
        query: j as i64,
        states: (i64::from(c.first), i64::from(c.second)),
        strategy: c.strategy,
        score: c.score,
        fallback,
        chosen_ms: attune_store::now_ms(),
    })
}

/// Starts choosing new query `j` of an active round in the background, unless it is chosen,
/// being chosen, in the warm-up or past the round's end.
pub fn choose_in_background(app: &StudyService, s: &Session, round: usize, j: usize) {
    let r = &s.study.protocol.rounds[round];
    let Some(sel) = r.selection else { return };
    if j < sel.warmup || j >= r.queries {
        return;
    }
    let key = (s.participant.id, round, j);
    let tx = {
        let Ok(mut running) = app.choosing.running.lock() else { return };
        if running.contains_key(&key) {
            return;
        }
        let (tx, rx) = tokio::sync::watch::channel(false);
        running.insert(key, rx);
        tx
    };
    let (app, study, participant) = (app.clone(), s.study.clone(), s.participant.id);
    tokio::spawn(async move {
        let result: Result<(), String> = async {
            let choices = app.store.choices(participant).await.map_err(|e| e.to_string())?;
            if new_query_states(&study, round, j, &choices).is_some() {
                return Ok(());
            }
            let _slot = app.choosing.slots.acquire().await.map_err(|e| e.to_string())?;
            let answers = app.store.answers(participant).await.map_err(|e| e.to_string())?;
            let chosen = tokio::task::spawn_blocking(move || {
                choose_for(&study, round, participant, j, &answers, &choices, false)
            })
            .await
            .map_err(|e| e.to_string())??;
            app.store.record_choice(participant, &chosen).await.map_err(|e| e.to_string())?;
            Ok(())
        }
        .await;
        if let Err(e) = result {
            tracing::warn!(participant = participant.get(), round, query = j, "choosing the next query failed: {e}");
        }
        if let Ok(mut running) = app.choosing.running.lock() {
            running.remove(&key);
        }
        tx.send_replace(true);
    });
}

/// The participant's choices, with new query `j` of an active round chosen: the stored choice,
/// the one being made (waited for up to [`FALLBACK_AFTER`], or what the registry was given with
/// [`Choosing::with_fallback_after`]), or a uniform draw in its place.
pub async fn ensure_chosen(
    app: &StudyService,
    s: &Session,
    round: usize,
    j: usize,
) -> Result<Vec<QueryChoice>, ServiceError> {
    let choices = app.store.choices(s.participant.id).await?;
    if new_query_states(&s.study, round, j, &choices).is_some() {
        return Ok(choices);
    }
    let waiting = app.choosing.running.lock().ok().and_then(|r| r.get(&(s.participant.id, round, j)).cloned());
    if let Some(mut rx) = waiting {
        let _ = tokio::time::timeout(app.choosing.fallback_after, rx.wait_for(|&done| done)).await;
        let choices = app.store.choices(s.participant.id).await?;
        if new_query_states(&s.study, round, j, &choices).is_some() {
            return Ok(choices);
        }
    }
    let answers = app.store.answers(s.participant.id).await?;
    let fallback = choose_for(&s.study, round, s.participant.id, j, &answers, &choices, true)
        .map_err(|e| ServiceError::Failed(format!("choosing query {j} of round {round}: {e}")))?;
    app.store.record_choice(s.participant.id, &fallback).await?;
    Ok(app.store.choices(s.participant.id).await?)
}

/// The two states an attention check placed after `after` answers of round `round` shows: those
/// of the round's last query answered before it, which the participant has already looked at (a
/// check asks for attention to its question, not for a judgement of new states).
pub async fn check_pair(
    store: &attune_store::Store,
    s: &Session,
    round: usize,
    after: usize,
) -> Result<(attune_sim::State, attune_sim::State), ServiceError> {
    let r = &s.study.protocol.rounds[round];
    let choices = match r.selection {
        Some(_) => store.choices(s.participant.id).await?,
        None => Vec::new(),
    };
    let index = after.saturating_sub(1);
    let (s1, s2) = s
        .study
        .pair_at(round, index, &choices)
        .ok_or_else(|| ServiceError::Failed(format!("round `{}` has no query {index} to show with a check", r.id)))?;
    Ok((s1.state, s2.state))
}
