//! The background trainer: a bounded pool of workers that claim training jobs from the store and
//! train calibrated features on the participant's first N answers, off the request path.
//!
//! Jobs live in the database, so a restart resumes them and several server processes on one
//! PostgreSQL database share the queue. A worker leases the job it claims and renews the lease
//! while it trains: a job is taken back only when its lease expired (its process died), never
//! from a live process. A failed try is queued again after a backoff that doubles, up to
//! [`Training::tries`]; after the last the job is `failed` and the participant's flow skips that
//! model. Workers sleep on a notification when the queue is empty, with a slow poll for jobs
//! that other processes queue.

use crate::{StudyRuntime, StudyService};
use attune_learn::{CalibratedFeature, Pair, TrainConfig};
use attune_store::{Store, TrainingJob};
use attune_study::protocol::QuerySlot;
use std::sync::Arc;
use std::time::Duration;

/// How often an idle worker looks for jobs queued by another process.
pub const IDLE_POLL: Duration = Duration::from_secs(2);

/// Trains the model of one job: the answers to the round's first `n_answers` new queries become
/// labelled pairs over the states those queries asked (in an active round, the participant's
/// `choices`).
pub fn train_job(
    study: &StudyRuntime,
    job: &TrainingJob,
    answers: &[attune_store::AnswerRecord],
    choices: &[attune_store::QueryChoice],
) -> Result<CalibratedFeature, JobError> {
    let round = study
        .protocol
        .rounds
        .iter()
        .position(|r| r.id == job.round)
        .ok_or_else(|| JobError::Data(format!("unknown round `{}`", job.round)))?;
    let r = &study.protocol.rounds[round];
    let n = job.n_answers as usize;
    // The first n new queries' answers; repeats are quality checks, not training data.
    let slots = r.slots();
    let new_query = |a: &attune_store::AnswerRecord| match slots.get(a.query_index as usize) {
        Some(&QuerySlot::New(j)) if j < n => Some(j),
        _ => None,
    };
    let mut chosen: Vec<(usize, &attune_store::AnswerRecord)> =
        answers.iter().filter(|a| a.round == r.id).filter_map(|a| Some((new_query(a)?, a))).collect();
    chosen.sort_by_key(|&(j, _)| j);
    if chosen.len() < n {
        return Err(JobError::Data(format!("round `{}` has {} of the {n} answers the job needs", r.id, chosen.len())));
    }
    // Rows: state 1 and state 2 of each query, in query order.
    let mut states: Vec<attune_sim::State> = Vec::with_capacity(2 * n);
    for j in 0..n {
        let (a, b) = crate::active::new_query_pair(study, round, j, choices)
            .ok_or_else(|| JobError::Data(format!("round `{}`: no pair stored for query {j}", r.id)))?;
        states.extend([a.state, b.state]);
    }
    let inputs = study.inputs[round];
    let rows = inputs.calibrated_rows(r.feature_index, &states);
    let pairs = chosen
        .iter()
        .map(|&(j, a)| {
            let k = j as u32;
            Pair { first: 2 * k, second: 2 * k + 1, label: a.answer.label() as f32, head: 0 }
        })
        .collect::<Vec<Pair>>();
    let seed = study.protocol.seed ^ (job.participant.get() as u64).wrapping_mul(0x9E37_79B9) ^ job.n_answers as u64;
    let dataset =
        format!("study {} round {} participant {} first {n} answers", study.protocol.slug, r.id, job.participant);
    Ok(CalibratedFeature::train(inputs, r.feature_index, &rows, pairs, dataset, TrainConfig::CALIBRATED_FEATURE, seed))
}

/// Trains one job of a warm-started participant: their first `n_answers` answers, from the
/// round's population prior over their crowd. With no crowd left (everyone who completed was
/// flagged, or erased since), from fresh weights, as the model's provenance then says.
async fn warm_job(
    store: &Store,
    study: &Arc<StudyRuntime>,
    round: usize,
    w: attune_study::protocol::WarmStart,
    job: &TrainingJob,
    answers: &[attune_store::AnswerRecord],
    choices: &[attune_store::QueryChoice],
) -> Result<CalibratedFeature, JobError> {
    let r = &study.protocol.rounds[round];
    let n = job.n_answers as usize;
    let (states, labels) = crate::warm_start::round_answers(study, round, answers, choices)
        .ok_or_else(|| JobError::Data(format!("round `{}`: a query's pair is not stored", r.id)))?;
    if labels.len() < n {
        return Err(JobError::Data(format!("round `{}` has {} of the {n} answers the job needs", r.id, labels.len())));
    }
    let crowd = crate::warm_start::crowd(store, study, round, job.participant).await?;
    let seed = study.protocol.seed ^ (job.participant.get() as u64).wrapping_mul(0x9E37_79B9) ^ job.n_answers as u64;
    if crowd.is_empty() {
        let (study, job, answers, choices) = (study.clone(), job.clone(), answers.to_vec(), choices.to_vec());
        return tokio::task::spawn_blocking(move || train_job(&study, &job, &answers, &choices))
            .await
            .map_err(JobError::panicked("training"))?;
    }
    let data = Arc::new(crate::warm_start::layout(study, round, &crowd, &states[..2 * n], &labels[..n]));
    let prior =
        crate::warm_start::prior(store, study, round, crate::warm_start::kind_of(w.prior), data.clone()).await?;
    tokio::task::spawn_blocking(move || {
        prior.warm_start(&data.rows, data.own.clone(), TrainConfig::CALIBRATED_FEATURE, seed)
    })
    .await
    .map_err(JobError::panicked("training"))
}

/// How the trainer runs.
#[derive(Clone, Debug)]
pub struct Training {
    /// Worker tasks (each trains one job at a time on the blocking pool).
    pub workers: usize,
    /// Tries per job before it is `failed` for good.
    pub tries: u32,
    /// Wait before the first retry; each later retry waits twice as long as the one before.
    pub backoff: Duration,
    /// How long a claimed job stays this worker's without a renewal; renewed every third of it.
    pub lease: Duration,
    /// Fails the first this many tries of every job on purpose (`ATTUNE_INJECT_TRAINING_FAULT`):
    /// for tests and drills of what participants and researchers see when training fails.
    pub injected_failures: u32,
}

impl Training {
    /// The defaults: 4 tries, retries after 1 s, 2 s and 4 s, a 30 s lease.
    pub fn with_workers(workers: usize) -> Training {
        Training {
            workers: workers.max(1),
            tries: 4,
            backoff: Duration::from_secs(1),
            lease: Duration::from_secs(30),
            injected_failures: 0,
        }
    }

    /// When the try after `attempts` failed tries is due, or `None` after the last try.
    pub fn retry_at_ms(&self, attempts: i64, now_ms: i64) -> Option<i64> {
        if attempts >= i64::from(self.tries) {
            return None;
        }
        let doublings = attempts.saturating_sub(1).clamp(0, 20) as u32;
        Some(now_ms + (self.backoff.as_millis() as i64).saturating_mul(1 << doublings))
    }
}

/// The running trainer: [`Trainer::stop`] lets its workers finish the job in hand and stop.
pub struct Trainer {
    workers: Vec<tokio::task::JoinHandle<()>>,
    /// Each worker's name, the holder named by its claims.
    names: Vec<String>,
    /// One permit a worker, held by its claim while the claim is in flight (see [`claim`]).
    claims: Arc<tokio::sync::Semaphore>,
    store: Store,
    /// `Some(deadline)` once stopping: a job still in training then is given back.
    stop: Arc<tokio::sync::watch::Sender<Option<tokio::time::Instant>>>,
}

/// How long a stopping worker takes at most to give its job back after the deadline.
const RELEASE_GRACE: Duration = Duration::from_secs(2);

/// How long the last give-back of a stopping trainer may take (one write per worker).
const LAST_RELEASE: Duration = Duration::from_secs(10);

impl Trainer {
    /// Stops claiming jobs and waits up to `within` for the jobs being trained; a job still in
    /// hand after that is given back to the queue at once, its try not counted, so another
    /// process trains it now instead of after the lease and it is still tried once.
    ///
    /// Workers that have not ended by then (a store slow under load, a claim that was in flight
    /// when the stop came) are cancelled, and whatever job is still claimed in their names is
    /// given back, so that a drained stop never leaves a job to wait out its lease. A claim in
    /// flight is not cancelled with its worker: the database would still commit a statement
    /// already sent, after the give-back. The give-back waits for such claims to end.
    pub async fn stop(mut self, within: Duration) {
        self.stop.send_replace(Some(tokio::time::Instant::now() + within));
        let all = futures_util::future::join_all(self.workers.iter_mut());
        if tokio::time::timeout(within + RELEASE_GRACE, all).await.is_ok() {
            return;
        }
        for w in &self.workers {
            w.abort();
        }
        for w in self.workers.iter_mut() {
            let _ = w.await;
        }
        let store = self.store.clone();
        let names = std::mem::take(&mut self.names);
        let claims = self.claims.clone();
        let released = tokio::time::timeout(LAST_RELEASE, async move {
            // Every claim has ended (committed or not) once all their permits are back.
            let _no_claim_in_flight = claims.acquire_many(names.len() as u32).await;
            let mut n = 0;
            for name in &names {
                match store.release_jobs_of(name).await {
                    Ok(k) => n += k,
                    Err(e) => tracing::warn!(worker = %name, error = %e, "giving jobs back failed; their leases will"),
                }
            }
            n
        })
        .await;
        match released {
            Ok(0) => {}
            Ok(n) => tracing::info!(jobs = n, "workers that did not stop in time gave their jobs back"),
            Err(_) => tracing::warn!("giving jobs back took too long; their leases will"),
        }
    }
}

/// Why one try of a training job made nothing. Its words are what the job keeps as its error,
/// which the console and the `jobs` export show.
#[derive(Debug, thiserror::Error)]
pub enum JobError {
    /// The store failed.
    #[error(transparent)]
    Store(#[from] attune_store::StoreError),
    /// What the job trains on is not all there: its study, round, answers or pairs.
    #[error("{0}")]
    Data(String),
    /// A population prior could not be trained or named.
    #[error(transparent)]
    Prior(#[from] attune_learn::warm_start::WarmStartError),
    /// The training task panicked (`what` was being trained).
    #[error("{what} panicked: {why}")]
    Panicked {
        /// What: "training", "training the prior", "reward training".
        what: &'static str,
        /// The panic, as the task's join error gives it.
        why: String,
    },
    /// A failure the server was told to make (`ATTUNE_INJECT_TRAINING_FAULT`), for tests of
    /// retries.
    #[error("an injected fault (ATTUNE_INJECT_TRAINING_FAULT={limit}): try {attempt} fails on purpose")]
    Injected {
        /// The first this many tries fail.
        limit: u32,
        /// This try.
        attempt: i64,
    },
}

impl JobError {
    /// A training task that ended in a panic.
    pub(crate) fn panicked(what: &'static str) -> impl FnOnce(tokio::task::JoinError) -> JobError {
        move |e| JobError::Panicked { what, why: e.to_string() }
    }
}

/// What one try of a job made, to be stored by its kind.
enum Trained {
    /// A calibrated feature, for `models` (boxed, as the rewards are: a try's outcome is
    /// moved between tasks, and either is hundreds of bytes).
    Feature(Box<CalibratedFeature>),
    /// A reward round's rewards and behaviours, for `rewards`, with the study and the round,
    /// whose animations are drawn ahead once stored.
    Reward {
        /// What the round learned (boxed: it is many times a feature's size).
        outcome: Box<attune_learn::reward_round::RoundRewards>,
        /// The study.
        study: Arc<StudyRuntime>,
        /// Index of the reward round.
        round: usize,
    },
}

/// One try of a job: what it made, or why it made nothing.
async fn try_job(
    app: &StudyService,
    store: &Store,
    job: &TrainingJob,
    training: &Training,
) -> Result<Trained, JobError> {
    if job.attempts <= i64::from(training.injected_failures) {
        return Err(JobError::Injected { limit: training.injected_failures, attempt: job.attempts });
    }
    let id = store.participants_study(job.participant).await?;
    let study = app
        .studies
        .values()
        .find(|s| s.id == id)
        .cloned()
        .ok_or_else(|| JobError::Data("the participant's study is not loaded".into()))?;
    let answers = store.answers(job.participant).await?;
    if let Some(k) = crate::reward_round::reward_round(&study.protocol, &job.round) {
        let outcome = crate::reward_round::reward_job(store, &study, k, job, &answers).await?;
        return Ok(Trained::Reward { outcome: Box::new(outcome), study, round: k });
    }
    let choices = store.choices(job.participant).await?;
    let round = study.protocol.rounds.iter().position(|r| r.id == job.round);
    let person = store.participant_by_id(job.participant).await?;
    if let (Some(round), Some(person)) = (round, person) {
        let r = &study.protocol.rounds[round];
        if let Some(w) = r.warm_start.filter(|_| r.starts_warm(person.earlier_completed)) {
            return warm_job(store, &study, round, w, job, &answers, &choices)
                .await
                .map(|m| Trained::Feature(Box::new(m)));
        }
    }
    let job = job.clone();
    tokio::task::spawn_blocking(move || train_job(&study, &job, &answers, &choices))
        .await
        .map_err(JobError::panicked("training"))?
        .map(|m| Trained::Feature(Box::new(m)))
}

/// Trains one claimed job, renewing its lease meanwhile, and stores the outcome; gives the job
/// back untrained when the trainer stops and its deadline passes first.
async fn run_one(
    app: &StudyService,
    store: &Store,
    job: TrainingJob,
    worker: &str,
    training: &Training,
    stopped: &mut tokio::sync::watch::Receiver<Option<tokio::time::Instant>>,
) {
    let lease_ms = training.lease.as_millis() as i64;
    let trained = try_job(app, store, &job, training);
    tokio::pin!(trained);
    let mut heartbeat = tokio::time::interval(training.lease / 3);
    heartbeat.tick().await;
    // Far enough to never fire until a stop sets the deadline.
    let deadline = tokio::time::sleep(Duration::from_secs(365 * 24 * 3600));
    tokio::pin!(deadline);
    let mut watching = true;
    let outcome = loop {
        tokio::select! {
            outcome = &mut trained => break outcome,
            changed = stopped.changed(), if watching => {
                match (changed, *stopped.borrow()) {
                    (Ok(()), Some(at)) => deadline.as_mut().reset(at),
                    (Ok(()), None) => {}
                    // The trainer's handle is gone without a stop: train on.
                    (Err(_), _) => watching = false,
                }
            }
            () = &mut deadline => {
                tracing::info!(job = job.id, "stopping before the job was trained; giving it back");
                if let Err(e) = store.release_job(&job, worker).await {
                    tracing::warn!(job = job.id, error = %e, "giving a job back failed; its lease will");
                }
                return;
            }
            _ = heartbeat.tick() => {
                match store.renew_lease(&job, worker, lease_ms).await {
                    Ok(true) => {}
                    // Too slow: another worker took the job; its outcome is the one that counts.
                    Ok(false) => {
                        tracing::warn!(job = job.id, "the lease expired while training; leaving the job to its new holder");
                        return;
                    }
                    Err(e) => tracing::warn!(job = job.id, error = %e, "renewing a lease failed"),
                }
            }
        }
    };
    let (participant, round, n_answers) = (job.participant, &job.round, job.n_answers);
    let error = match outcome {
        Ok(made) => {
            let stored = match &made {
                Trained::Feature(model) => store.finish_job(&job, model).await,
                Trained::Reward { outcome, .. } => store.finish_reward_job(&job, outcome).await,
            };
            // The break is the time to draw the participant's animations, before they ask.
            if let (Ok(()), Trained::Reward { outcome, study, round }) = (&stored, &made) {
                crate::reward_round::draw_behaviours_ahead(app, study, *round, outcome);
            }
            match stored {
                Ok(()) => {
                    tracing::debug!(job = job.id, participant = participant.get(), %round, n_answers, "model stored");
                    app.jobs_done.notify_waiters();
                    let _ = app.jobs_ended.send(participant);
                    return;
                }
                // What the try made is lost: a failed try, retried after its backoff, rather
                // than a job left claimed until its lease runs out.
                Err(e) => format!("storing what the try made failed: {e}"),
            }
        }
        Err(error) => error.to_string(),
    };
    let retry = training.retry_at_ms(job.attempts, store.now_ms());
    match retry {
        Some(_) => {
            tracing::warn!(job = job.id, participant = participant.get(), %round, n_answers, attempts = job.attempts, %error, "training failed; retrying")
        }
        None => {
            tracing::error!(job = job.id, participant = participant.get(), %round, n_answers, attempts = job.attempts, %error, "training failed for good; the participant skips this model")
        }
    }
    if let Err(e) = store.fail_job(&job, &error, retry).await {
        tracing::error!(job = job.id, error = %e, "recording a failed try failed; its lease will give the job back");
    }
    // A job failed for good ends the participant's wait as a stored model does.
    if retry.is_none() {
        app.jobs_done.notify_waiters();
        let _ = app.jobs_ended.send(participant);
    } else {
        app.jobs_queued.notify_one();
    }
}

/// Claims the next due job for `worker` in a task of its own, holding one of `claims`' permits
/// until the claim has ended: cancelling the worker then leaves the claim to finish, and
/// [`Trainer::stop`] knows when no claim of its workers can still commit.
async fn claim(
    store: &Store,
    worker: &str,
    lease_ms: i64,
    claims: &Arc<tokio::sync::Semaphore>,
) -> Result<Option<TrainingJob>, String> {
    let permit = claims.clone().acquire_owned().await.map_err(|e| e.to_string())?;
    let (store, worker) = (store.clone(), worker.to_string());
    let claimed = tokio::spawn(async move {
        let _in_flight = permit;
        store.claim_job(&worker, lease_ms).await
    });
    match claimed.await {
        Ok(claimed) => claimed.map_err(|e| e.to_string()),
        Err(e) => Err(format!("the claim's task ended: {e}")),
    }
}

/// Starts the trainer's workers.
pub fn spawn(app: StudyService, training: Training) -> Trainer {
    let stop = Arc::new(tokio::sync::watch::Sender::new(None));
    // Unique across processes and restarts: a lease names its holder.
    let names: Vec<String> = (0..training.workers.max(1))
        .map(|w| format!("{}-{:08x}-{w}", std::process::id(), rand::random::<u32>()))
        .collect();
    let claims = Arc::new(tokio::sync::Semaphore::new(names.len()));
    let workers = names
        .iter()
        .cloned()
        .map(|name| {
            let app = app.clone();
            let training = training.clone();
            // Each worker holds the sender too: dropping the `Trainer` handle (as tests do) must
            // not read as a stop.
            let stop = stop.clone();
            let mut stopped = stop.subscribe();
            let claims = claims.clone();
            tokio::spawn(async move {
                let _keep = stop;
                let store = app.store.clone();
                let lease_ms = training.lease.as_millis() as i64;
                loop {
                    if stopped.borrow().is_some() {
                        return;
                    }
                    // Register interest before looking, so a job queued in between still wakes us.
                    let notified = app.jobs_queued.notified();
                    let idle = match claim(&store, &name, lease_ms, &claims).await {
                        Ok(Some(job)) => {
                            run_one(&app, &store, job, &name, &training, &mut stopped).await;
                            continue;
                        }
                        // A retry this process queued is due after a backoff: look again by then.
                        Ok(None) => IDLE_POLL.min(training.backoff),
                        Err(e) => {
                            tracing::error!(error = %e, "claiming a training job failed");
                            IDLE_POLL
                        }
                    };
                    tokio::select! {
                        _ = tokio::time::timeout(idle, notified) => {}
                        _ = stopped.changed() => return,
                    }
                }
            })
        })
        .collect();
    let store = app.store.clone();
    Trainer { workers, names, claims, store, stop }
}

#[cfg(test)]
mod tests {
    use super::*;
    use attune_store::JobStatus;

    /// The give-back of a stop that had to cancel its workers relies on this: a claim cut off
    /// with its worker still ends (here it commits, once the store lets writes through), and its
    /// permit says when, so that nothing claimed in the worker's name is left to its lease.
    #[tokio::test]
    async fn a_claim_cut_off_with_its_worker_still_ends_and_is_then_given_back() {
        let dir = tempfile::tempdir().expect("a scratch folder");
        let store = Store::open(&format!("sqlite://{}", dir.path().join("attune.db").display())).await.unwrap();
        let study = store.ensure_study("demo", "Demo", 7, "p").await.unwrap();
        let p = store.create_participant(&attune_store::testing::newcomer(study, "h")).await.unwrap();
        store.enqueue_job(p.id, &"stove".parse().unwrap(), 5).await.unwrap();

        // The store is slow: the claim waits for its write.
        let held = attune_store::testing::hold_writes(&store).await;
        let claims = Arc::new(tokio::sync::Semaphore::new(1));
        let worker = tokio::spawn({
            let (store, claims) = (store.clone(), claims.clone());
            async move { claim(&store, "worker-0", 60_000, &claims).await }
        });
        while claims.available_permits() == 1 {
            tokio::task::yield_now().await;
        }
        worker.abort();
        assert!(worker.await.unwrap_err().is_cancelled());
        assert_eq!(claims.available_permits(), 0, "the worker is gone, its claim is not");

        drop(held);
        let _ended = claims.acquire_many(1).await.unwrap();
        let job = store.jobs(p.id).await.unwrap().remove(0);
        assert_eq!(
            (job.status, job.claimed_by.as_deref(), job.attempts),
            (JobStatus::Running, Some("worker-0"), 1),
            "it committed after its worker was cancelled"
        );
        assert_eq!(store.release_jobs_of("worker-0").await.unwrap(), 1, "and is given back");
        let again = store.claim_job("worker-1", 60_000).await.unwrap().expect("the job is due at once");
        assert_eq!((again.id, again.attempts), (job.id, 1), "its try not counted");
    }
}
