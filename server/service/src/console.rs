//! What the researcher's console polls every few seconds, computed once per change: a
//! participant's progress, skipped models and answer quality are kept with the tally of rows
//! they were computed from, and recomputed only when a new tally differs; the study's response
//! times are extended by the answers stored since, not read again.
//!
//! A poll of a study with 500 participants then costs two reads of the participants' rows and
//! the work for whoever changed since the last poll, rather than every participant's answers,
//! models and quality (see BENCHMARKS.md, `attune bench console`).

use crate::{ServiceError, Session, StudyRuntime, StudyService};
use attune_store::{JobStatus, Participant, ParticipantId, ParticipantTally, TrainingJob};
use attune_study::flow::Progress;
use attune_study::protocol::ModelVariant;
use attune_study::quality::ParticipantQuality;
use attune_study::stats::Summary;
use attune_study::step_key::StepKey;
use attune_study::step_payload::StepPayload;
use std::collections::HashMap;
use std::sync::{Arc, Mutex, PoisonError};

/// What the console shows of one participant, as of one revision of their rows.
#[derive(Debug)]
pub struct Digest {
    /// What they have completed.
    pub progress: Progress,
    /// Their training jobs, in the order queued.
    pub jobs: Vec<TrainingJob>,
    /// The steps they completed, with what they entered (the analysis reads them).
    pub steps: Vec<(StepKey, StepPayload)>,
    /// Their answers' quality.
    pub quality: ParticipantQuality,
    /// When they answered each round's queries (the analysis's time per round).
    pub spans: Vec<attune_study::results::RoundSpan>,
}

impl Digest {
    /// Per round, the models they skip because training failed for good, with the error.
    pub fn skipped(&self) -> impl Iterator<Item = (&str, ModelVariant, &str)> {
        self.jobs.iter().filter(|j| j.status == JobStatus::Failed).map(|j| {
            (j.round.as_str(), ModelVariant::Trained(j.n_answers as usize), j.error.as_deref().unwrap_or_default())
        })
    }
}

/// One participant as the console sees them now.
#[derive(Clone, Debug)]
pub struct Seen {
    /// Their row.
    pub participant: Participant,
    /// How much they have stored, and when they were last active.
    pub tally: ParticipantTally,
    /// What was computed from those rows.
    pub digest: Arc<Digest>,
}

/// Response times seen so far, per round (in protocol order).
#[derive(Debug, Default)]
struct Times {
    /// Answers counted.
    answers: i64,
    /// The newest answer counted.
    last_answer: i64,
    /// Per round: server times and browser times, ms.
    rounds: HashMap<String, (Vec<f64>, Vec<f64>)>,
    /// Their summaries.
    summaries: RoundSummaries,
}

/// Per round (by id), the summaries of the server's and the browser's response times.
pub type RoundSummaries = HashMap<String, (Option<Summary>, Option<Summary>)>;

/// The console's memory of a study (one per study, shared by every researcher).
#[derive(Debug, Default)]
pub struct ConsoleCache {
    digests: Mutex<HashMap<ParticipantId, Seen>>,
    times: Mutex<Times>,
}

impl ConsoleCache {
    /// Every participant of the study with their digest, in join order: recomputed for those
    /// whose rows (or participant row) changed since the last call, kept for the rest.
    pub async fn participants(&self, app: &StudyService, s: &Arc<StudyRuntime>) -> Result<Vec<Seen>, ServiceError> {
        // Tallies first: a digest computed after them is at least as new as the tally it is
        // kept with, so a change after this point shows as a different tally next time.
        let tallies: HashMap<ParticipantId, ParticipantTally> =
            app.store.tallies(s.id).await?.into_iter().map(|t| (t.participant, t)).collect();
        let people = app.store.participants(s.id).await?;
        let mut out = Vec::with_capacity(people.len());
        for p in people {
            // A participant who joined between the two queries is shown next time.
            let Some(&tally) = tallies.get(&p.id) else { continue };
            let kept = {
                let digests = self.digests.lock().unwrap_or_else(PoisonError::into_inner);
                digests
                    .get(&p.id)
                    .filter(|was| was.participant == p && was.tally.same_rows(&tally))
                    .map(|was| Arc::clone(&was.digest))
            };
            let digest = match kept {
                Some(d) => d,
                None => {
                    let d = Arc::new(digest(app, s, &p).await?);
                    self.digests
                        .lock()
                        .unwrap_or_else(PoisonError::into_inner)
                        .insert(p.id, Seen { participant: p.clone(), tally, digest: Arc::clone(&d) });
                    d
                }
            };
            out.push(Seen { participant: p, tally, digest });
        }
        // Participants no longer in the store (erased) are forgotten.
        self.digests.lock().unwrap_or_else(PoisonError::into_inner).retain(|id, _| tallies.contains_key(id));
        Ok(out)
    }

    /// Per round (by id), the summaries of the server's and the browser's response times of
    /// every answer so far. The answers stored since the last call are read and added, and the
    /// summaries recomputed, only when there are any; everything is read again only when
    /// answers went away (a participant erased).
    pub async fn response_times(&self, app: &StudyService, s: &StudyRuntime) -> Result<RoundSummaries, ServiceError> {
        let tallies = app.store.tallies(s.id).await?;
        let answers: i64 = tallies.iter().map(|t| t.answers).sum();
        let (after, counted) = {
            let mut times = self.times.lock().unwrap_or_else(PoisonError::into_inner);
            if answers == times.answers {
                return Ok(times.summaries.clone());
            }
            if answers < times.answers {
                *times = Times::default();
            }
            (times.last_answer, times.answers)
        };
        let mut new = app.store.answer_times(s.id, after).await?;
        if after > 0 && counted + (new.len() as i64) < answers {
            // Fewer new answers than the tallies count: one committed after a later one (row ids
            // are handed out before commit on PostgreSQL) and was passed over. Read them all.
            new = app.store.answer_times(s.id, 0).await?;
            *self.times.lock().unwrap_or_else(PoisonError::into_inner) = Times::default();
        }
        let mut times = self.times.lock().unwrap_or_else(PoisonError::into_inner);
        for a in new {
            // Another poll may have added these already.
            if a.id <= times.last_answer {
                continue;
            }
            let (server, client) = times.rounds.entry(a.round.to_string()).or_default();
            server.push(a.server_ms as f64);
            client.extend(a.client_ms.map(|c| c as f64));
            times.last_answer = a.id;
            times.answers += 1;
        }
        times.summaries = times
            .rounds
            .iter()
            .map(|(r, (server, client))| (r.clone(), (Summary::of(server), Summary::of(client))))
            .collect();
        Ok(times.summaries.clone())
    }
}

/// A participant's digest from their rows.
async fn digest(app: &StudyService, s: &Arc<StudyRuntime>, p: &Participant) -> Result<Digest, ServiceError> {
    let condition = attune_study::counterbalance::Condition::assign(&s.protocol, p.condition_number as u32);
    let session = Session { participant: p.clone(), study: Arc::clone(s), condition };
    let progress = app.progress(&session).await?;
    let jobs = app.store.jobs(p.id).await?;
    let steps = app.store.completed_steps(p.id).await?;
    let answers = app.store.answers(p.id).await?;
    let quality = crate::quality::participant_quality(&app.store, s, p, &answers, &steps).await?;
    let spans = attune_study::results::RoundSpan::of_answers(
        p.number,
        answers.iter().map(|a| (a.round.as_str(), a.server_ms, a.answered_ms)),
    );
    Ok(Digest { progress, jobs, steps, quality, spans })
}
