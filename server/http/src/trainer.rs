//! The background trainer: a bounded pool of workers that claim training jobs from the store and
//! train calibrated features on the participant's first N answers, off the request path.
//!
//! Jobs live in the database, so a restart resumes them ([`Store::requeue_running`] at start-up)
//! and several server processes on one PostgreSQL database share the queue (each job is claimed
//! once). Workers sleep on a notification when the queue is empty, with a slow poll for jobs that
//! other processes queue.

use crate::{AppState, StudyRuntime};
use attune_learn::{CalibratedFeature, Pair, TrainConfig};
use attune_store::{Store, TrainingJob};
use std::time::Duration;

/// How often an idle worker looks for jobs queued by another process.
pub const IDLE_POLL: Duration = Duration::from_secs(2);

/// Trains the model of one job: the round's first `n_answers` answers become labelled pairs over
/// the round's query states.
pub fn train_job(
    study: &StudyRuntime,
    job: &TrainingJob,
    answers: &[attune_store::AnswerRecord],
) -> Result<CalibratedFeature, String> {
    let round = study
        .protocol
        .rounds
        .iter()
        .position(|r| r.id == job.round)
        .ok_or_else(|| format!("unknown round `{}`", job.round))?;
    let r = &study.protocol.rounds[round];
    let n = job.n_answers as usize;
    let mut chosen: Vec<&attune_store::AnswerRecord> =
        answers.iter().filter(|a| a.round == r.id && (a.query_index as usize) < n).collect();
    chosen.sort_by_key(|a| a.query_index);
    if chosen.len() < n {
        return Err(format!("round `{}` has {} of the {n} answers the job needs", r.id, chosen.len()));
    }
    // Rows: state 1 and state 2 of each query, in query order.
    let states: Vec<attune_sim::State> = study.pairs[round][..n].iter().flat_map(|(a, b)| [a.state, b.state]).collect();
    let inputs = study.inputs[round];
    let rows = inputs.calibrated_rows(r.feature_index, &states);
    let pairs = chosen
        .iter()
        .map(|a| {
            let k = a.query_index as u32;
            Pair { first: 2 * k, second: 2 * k + 1, label: a.answer.label() as f32, head: 0 }
        })
        .collect::<Vec<Pair>>();
    let seed = study.protocol.seed ^ (job.participant as u64).wrapping_mul(0x9E37_79B9) ^ job.n_answers as u64;
    let dataset =
        format!("study {} round {} participant {} first {n} answers", study.protocol.slug, r.id, job.participant);
    Ok(CalibratedFeature::train(inputs, r.feature_index, &rows, pairs, dataset, TrainConfig::CALIBRATED_FEATURE, seed))
}

async fn run_one(app: &AppState, store: &Store, job: TrainingJob) {
    let participant = job.participant;
    let study = match store.participants_study(participant).await {
        Ok(id) => app.studies.values().find(|s| s.id == id).cloned(),
        Err(_) => None,
    };
    let Some(study) = study else {
        let _ = store.fail_job(&job, "the participant's study is not loaded").await;
        return;
    };
    let answers = match store.answers(participant).await {
        Ok(a) => a,
        Err(e) => {
            let _ = store.fail_job(&job, &e.to_string()).await;
            return;
        }
    };
    let job2 = job.clone();
    let trained = tokio::task::spawn_blocking(move || {
        train_job(&study, &job2, &answers).and_then(|m| m.to_json().map_err(|e| e.to_string()))
    })
    .await;
    match trained {
        Ok(Ok(model)) => {
            match store.finish_job(&job, &model).await {
                Ok(_) => {
                    tracing::debug!(job = job.id, participant, round = %job.round, n_answers = job.n_answers, "model stored")
                }
                Err(e) => tracing::error!(job = job.id, error = %e, "storing the model failed"),
            }
            app.jobs_done.notify_waiters();
        }
        Ok(Err(e)) => {
            tracing::error!(job = job.id, participant, round = %job.round, error = %e, "training failed");
            let _ = store.fail_job(&job, &e).await;
        }
        Err(e) => {
            tracing::error!(job = job.id, participant, round = %job.round, error = %e, "training panicked");
            let _ = store.fail_job(&job, &format!("training panicked: {e}")).await;
        }
    }
}

/// Starts `workers` trainer tasks.
pub fn spawn(app: AppState, workers: usize) {
    for w in 0..workers.max(1) {
        let app = app.clone();
        let name = format!("{}-{w}", std::process::id());
        tokio::spawn(async move {
            let store = app.store.clone();
            loop {
                // Register interest before looking, so a job queued in between still wakes us.
                let notified = app.jobs_queued.notified();
                match store.claim_job(&name).await {
                    Ok(Some(job)) => run_one(&app, &store, job).await,
                    Ok(None) => {
                        let _ = tokio::time::timeout(IDLE_POLL, notified).await;
                    }
                    Err(e) => {
                        tracing::error!(error = %e, "claiming a training job failed");
                        let _ = tokio::time::timeout(IDLE_POLL, notified).await;
                    }
                }
            }
        });
    }
}
