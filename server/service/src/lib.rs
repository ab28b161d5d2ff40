//! The study's services, under the routes and beside the CLI: the loaded studies
//! ([`StudyRuntime`]), a participant's progress read from the store, the background trainer, the
//! active choice of queries, reward rounds, warm starts, quality, the console's tallies, the
//! frames the render stream draws and the render queue that draws them.
//!
//! Nothing here knows HTTP: functions take the store, a study and plain data, and fail with
//! [`ServiceError`] (or a narrower error of their own), which `attune-http` turns into responses.
//! [`StudyService`] is what a server process holds of them: its handlers reach it through
//! `attune_http::AppState`.

#![deny(missing_docs)]

pub mod active;
pub mod console;
pub mod ending;
pub mod enrolment;
pub mod export;
pub mod frame_cache;
pub mod frames;
pub mod joins;
pub mod pseudonym;
pub mod quality;
pub mod rendering;
pub mod reward_round;
pub mod runtime;
pub mod trainer;
pub mod warm_start;

pub use runtime::{StartError, StudyRuntime};

use attune_store::{Participant, ParticipantId, Store, StoreError};
use attune_study::counterbalance::Condition;
use attune_study::flow::{Progress, RewardProgress, RoundProgress};
use attune_study::protocol::StudySlug;
use attune_study::step_key::StepKey;
use std::collections::HashMap;
use std::sync::Arc;
use tokio::sync::Notify;

/// Why a service could not do what it was asked.
#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    /// The store failed (or refused: a conflict, a participant whose part has ended).
    #[error(transparent)]
    Store(#[from] StoreError),
    /// What was asked for is not there yet (a reward round's rewards before they are learned).
    #[error("{0}")]
    NotReady(String),
    /// A stored record does not read back (a model, rewards): the server's fault, never the
    /// caller's.
    #[error("{0}")]
    Unreadable(String),
    /// A computation in the background failed (choosing a query).
    #[error("{0}")]
    Failed(String),
}

/// A participant's session: who they are, in which study, with which condition.
#[derive(Clone)]
pub struct Session {
    /// The stored participant.
    pub participant: Participant,
    /// Their study.
    pub study: Arc<StudyRuntime>,
    /// Their condition.
    pub condition: Condition,
}

/// What a server process holds of the studies it runs: the store, the loaded studies, the
/// trainer's signals, the render queue and the frames it drew, the queries being chosen.
#[derive(Clone)]
pub struct StudyService {
    /// The database.
    pub store: Store,
    /// Loaded studies by slug.
    pub studies: Arc<HashMap<StudySlug, Arc<StudyRuntime>>>,
    /// Wakes the trainer when jobs are queued.
    pub jobs_queued: Arc<Notify>,
    /// Signalled whenever a model is stored (break screens and tests wait on it).
    pub jobs_done: Arc<Notify>,
    /// The participant (row id) of each job that ended (a model stored, or failed for good):
    /// their event streams wake, no one else's.
    pub jobs_ended: tokio::sync::broadcast::Sender<ParticipantId>,
    /// The render thread, or why there is none.
    pub rendering: rendering::Rendering,
    /// Next queries of active rounds being chosen in the background.
    pub choosing: active::Choosing,
    /// Frames already drawn, for every viewer ([`frame_cache`]).
    pub frames: Arc<frame_cache::FrameCache>,
    /// Frames drawn ahead that may wait for idle render time, in each lane of the render queue
    /// but the behaviours' (0: none drawn ahead, behaviours included).
    pub draw_ahead: usize,
}

/// The frame cache's bound unless `serve --frame-cache-mb` says: 256 MB, about 5,000 live frames
/// of 50 KB.
pub const FRAME_CACHE_BYTES: u64 = 256 << 20;

impl StudyService {
    /// Loads every protocol into the store and takes back the jobs a stopped process left
    /// claimed (the trainer is started separately with [`trainer::spawn`]; rendering with
    /// [`StudyService::with_rendering`]).
    pub async fn new(
        store: Store,
        protocols: Vec<attune_study::protocol::Protocol>,
    ) -> Result<StudyService, StartError> {
        let prepared = protocols.into_iter().map(runtime::PreparedStudy::prepare).collect::<Result<Vec<_>, _>>()?;
        StudyService::from_prepared(store, prepared).await
    }

    /// The same, from studies already prepared ([`runtime::PreparedStudy::prepare`]): what is
    /// sampled from a protocol is the same for every store, so a process that opens many stores
    /// (the route tests) samples it once.
    pub async fn from_prepared(
        store: Store,
        prepared: Vec<runtime::PreparedStudy>,
    ) -> Result<StudyService, StartError> {
        let mut studies = HashMap::new();
        for p in prepared {
            let study = StudyRuntime::register(&store, p).await?;
            studies.insert(study.protocol.slug.clone(), Arc::new(study));
        }
        store.reclaim_abandoned_jobs().await?;
        Ok(StudyService {
            store,
            studies: Arc::new(studies),
            jobs_queued: Arc::new(Notify::new()),
            jobs_done: Arc::new(Notify::new()),
            jobs_ended: tokio::sync::broadcast::Sender::new(1024),
            rendering: rendering::Rendering::Unavailable("rendering was not started on this server".into()),
            choosing: active::Choosing::new(std::thread::available_parallelism().map_or(1, |n| n.get())),
            frames: Arc::new(frame_cache::FrameCache::new(FRAME_CACHE_BYTES)),
            draw_ahead: 64,
        })
    }

    /// The same services, with a frame cache of at most `bytes`.
    pub fn with_frame_cache(self, bytes: u64) -> StudyService {
        StudyService { frames: Arc::new(frame_cache::FrameCache::new(bytes)), ..self }
    }

    /// The same services, drawing with `rendering`.
    pub fn with_rendering(self, rendering: rendering::Rendering) -> StudyService {
        StudyService { rendering, ..self }
    }

    /// The loaded study of a store row id.
    pub fn study_of(&self, id: attune_store::StudyId) -> Option<&Arc<StudyRuntime>> {
        self.studies.values().find(|s| s.id == id)
    }

    /// What the participant has completed, from the store.
    pub async fn progress(&self, s: &Session) -> Result<Progress, ServiceError> {
        let protocol = &s.study.protocol;
        let steps = self.store.completed_steps(s.participant.id).await?;
        let answers = self.store.answer_counts(s.participant.id).await?;
        let jobs = self.store.jobs(s.participant.id).await?;
        let mut p = Progress::new(protocol);
        for (key, payload) in &steps {
            match key {
                StepKey::Comprehension { .. } => {
                    p.quiz_tries += 1;
                    p.quiz_passed |= !payload.failed_check();
                }
                StepKey::AttentionCheck { .. } => p.failed_checks += usize::from(payload.failed_check()),
                _ => {}
            }
        }
        let keys: Vec<StepKey> = steps.into_iter().map(|(k, _)| k).collect();
        p.consent = keys.contains(&StepKey::Consent);
        p.instruction_pages = keys.iter().filter(|k| matches!(k, StepKey::Instructions { .. })).count();
        for (i, r) in protocol.rounds.iter().enumerate() {
            let of_round = || keys.iter().filter(|k| k.round() == Some(&r.id));
            let count = |f: fn(&StepKey) -> bool| of_round().filter(|k| f(k)).count();
            let of_round: Vec<&attune_store::TrainingJob> = jobs.iter().filter(|j| j.round == r.id).collect();
            let ended = |j: &&&attune_store::TrainingJob| {
                matches!(j.status, attune_store::JobStatus::Done | attune_store::JobStatus::Failed)
            };
            let warm = r.starts_warm(s.participant.earlier_completed);
            let full = r;
            let r = full.as_done(warm);
            let skipped = of_round
                .iter()
                .filter(|j| j.status == attune_store::JobStatus::Failed)
                .map(|j| attune_study::protocol::ModelVariant::Trained(j.n_answers as usize))
                .chain(
                    full.models_after
                        .iter()
                        .filter(|n| !r.models_after.contains(n))
                        .map(|&n| attune_study::protocol::ModelVariant::Trained(n)),
                )
                .collect();
            p.rounds[i] = RoundProgress {
                warm,
                preference: count(|k| matches!(k, StepKey::Preference { .. })) > 0,
                answered: answers.iter().find(|(round, _)| *round == r.id).map(|(_, n)| *n as usize).unwrap_or(0),
                checks: count(|k| matches!(k, StepKey::AttentionCheck { .. })),
                questionnaires: count(|k| matches!(k, StepKey::Questionnaire { .. })),
                models_ready: of_round.iter().filter(ended).count() >= r.models_after.len(),
                skipped,
                likert: count(|k| matches!(k, StepKey::Likert { .. })),
                ranking: count(|k| matches!(k, StepKey::Ranking { .. })) > 0,
            };
        }
        for (i, r) in protocol.reward_rounds.iter().enumerate() {
            let ended: Vec<&attune_store::TrainingJob> = jobs
                .iter()
                .filter(|j| j.round == r.id)
                .filter(|j| matches!(j.status, attune_store::JobStatus::Done | attune_store::JobStatus::Failed))
                .collect();
            p.rewards[i] = RewardProgress {
                answered: answers.iter().find(|(round, _)| *round == r.id).map(|(_, n)| *n as usize).unwrap_or(0),
                ready: !ended.is_empty(),
                failed: !ended.is_empty() && ended.iter().all(|j| j.status == attune_store::JobStatus::Failed),
                compared: keys
                    .iter()
                    .filter(|k| matches!(k, StepKey::Behaviour { round, .. } if *round == r.id))
                    .count(),
            };
        }
        Ok(p)
    }
}

/// A fresh random token (32 bytes from the OS-seeded generator, hex).
pub fn new_token() -> String {
    use rand::RngExt;
    let mut rng = rand::rng();
    (0..32).map(|_| format!("{:02x}", rng.random::<u8>())).collect()
}
