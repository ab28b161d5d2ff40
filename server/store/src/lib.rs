//! Persistence for attune: studies, participants, answers, step completions, training jobs and
//! models, with sqlx.
//!
//! SQLite is the default (a file created on first start, WAL journal, `synchronous = FULL` so
//! that a committed answer survives a crash before the server acknowledges it); PostgreSQL is used
//! when the URL says `postgres://`. Both run the same SQL through sqlx's `Any` driver (`$N`
//! placeholders, `ON CONFLICT`, `RETURNING` mean the same on both); only the DDL differs, in one
//! numbered migration set per backend under `migrations/`, embedded and applied by [`Store::open`].
//!
//! ```
//! # tokio::runtime::Runtime::new().unwrap().block_on(async {
//! use attune_store::{NewAnswer, NewParticipant, Store};
//! let store = Store::open("sqlite::memory:").await.unwrap();
//! let study = store.ensure_study("demo", "Demo", 7, "[study]").await.unwrap();
//! let new = NewParticipant { study, token_hash: "token-hash", external_id: None, join_key: None, max_participants: None, device: Some("desktop"),
//!                            screen: Some("1440x900@2"), condition: "{}", completion_code: "CODE",
//!                            idle_after_ms: 30 * 60 * 1000 };
//! let p = store.create_participant(&new).await.unwrap();
//! let a = NewAnswer { participant: p.id, round: "stove".into(), query_index: 0, answer: attune_sim::Answer::Equal,
//!                     server_ms: 812, client_ms: Some(790), events: "[]".into() };
//! let first = store.record_answer(&a, &[]).await.unwrap();
//! let again = store.record_answer(&a, &[]).await.unwrap();
//! assert_eq!(first, again); // recorded once, the same acknowledgement
//! # });
//! ```
#![deny(missing_docs)]

pub mod testing;

use attune_sim::Answer;
use sqlx::any::{AnyPoolOptions, AnyRow};
use sqlx::migrate::Migrator;
use sqlx::{AnyPool, Executor, Row};
use std::time::{SystemTime, UNIX_EPOCH};

static SQLITE_MIGRATIONS: Migrator = sqlx::migrate!("../../migrations/sqlite");
static POSTGRES_MIGRATIONS: Migrator = sqlx::migrate!("../../migrations/postgres");

/// Which database a store talks to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Backend {
    /// An SQLite file (or memory).
    Sqlite,
    /// A PostgreSQL server.
    Postgres,
}

/// A storage failure.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// The URL names no supported database.
    #[error("unsupported database URL `{0}` (expected sqlite://FILE or postgres://...)")]
    UnsupportedUrl(String),
    /// The database could not be reached or a statement failed.
    #[error("database error: {0}")]
    Database(#[from] sqlx::Error),
    /// Applying the migrations failed.
    #[error("migration failed: {0}")]
    Migration(#[from] sqlx::migrate::MigrateError),
    /// A write could not be committed (the batch failed, or the store is shutting down).
    #[error("the write was not stored: {0}")]
    Unavailable(String),
    /// A record exists with different content (e.g. a second, different answer to one query).
    #[error("conflict: {0}")]
    Conflict(String),
    /// The write queue is full: the server takes no more writes for a moment (the client
    /// retries; nothing of the refused write was stored).
    #[error("{0}")]
    Busy(String),
    /// The study enrols no one else (its cap is reached, or it is closed).
    #[error("the study enrols no one else: {0}")]
    Full(String),
}

/// Milliseconds since the Unix epoch.
pub fn now_ms() -> i64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_millis() as i64).unwrap_or(0)
}

/// A participant to add: everything [`Store::create_participant`] stores but the join number.
#[derive(Clone, Copy, Debug)]
pub struct NewParticipant<'a> {
    /// The study's row id.
    pub study: i64,
    /// The session token's hash (the token itself is never stored).
    pub token_hash: &'a str,
    /// An id given in the join link (e.g. a Prolific id); unique within the study: joining
    /// again with it resumes the participant it enrolled.
    pub external_id: Option<&'a str>,
    /// A key the joining client made for this join: repeating the join with it (a retry after a
    /// lost response) returns the participant it enrolled.
    pub join_key: Option<&'a str>,
    /// The most participants the study enrols (`Some(0)`: no one new); a join that would enrol
    /// beyond it fails with [`StoreError::Full`], one that resumes still succeeds.
    pub max_participants: Option<i64>,
    /// The kind of device (desktop, tablet, phone), as the page reported it.
    pub device: Option<&'a str>,
    /// The screen, `WIDTHxHEIGHT@DENSITY` in CSS pixels, as the page reported it.
    pub screen: Option<&'a str>,
    /// The assigned condition, as JSON.
    pub condition: &'a str,
    /// Shown when the participant finishes.
    pub completion_code: &'a str,
    /// How long a participant may go without a request before their condition number is given
    /// to the next one to join (ms): those who finish stay balanced when others drop out.
    pub idle_after_ms: i64,
}

/// A researcher token to store.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NewResearcherToken<'a> {
    /// The token's hash (the token itself is shown once and never stored).
    pub token_hash: &'a str,
    /// Who or where it is used.
    pub label: &'a str,
    /// The one study it reaches (by slug); `None`: every study.
    pub study: Option<&'a str>,
    /// When it stops working (ms since the epoch); `None`: never.
    pub expires_ms: Option<i64>,
}

/// A researcher token as stored: never the token, only what it may do.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ResearcherToken {
    /// Row id, what `revoke` takes.
    pub id: i64,
    /// Who or where it is used.
    pub label: String,
    /// The one study it reaches; `None`: every study.
    pub study: Option<String>,
    /// When it was made.
    pub created_ms: i64,
    /// When it stops working.
    pub expires_ms: Option<i64>,
    /// When it was revoked.
    pub revoked_ms: Option<i64>,
}

impl ResearcherToken {
    /// Why it does not work at `now_ms`, or `None` when it does.
    pub fn refusal_at(&self, now_ms: i64) -> Option<&'static str> {
        if self.revoked_ms.is_some() {
            Some("this researcher token was revoked")
        } else if self.expires_ms.is_some_and(|e| now_ms >= e) {
            Some("this researcher token has expired")
        } else {
            None
        }
    }

    /// Whether it reaches the study `slug`.
    pub fn reaches(&self, slug: &str) -> bool {
        self.study.as_deref().is_none_or(|s| s == slug)
    }
}

/// What a join did: enrolled a new participant or resumed one.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Enrolment {
    /// The participant.
    pub participant: Participant,
    /// True when the join's key or external id named a participant already enrolled.
    pub resumed: bool,
}

/// A participant as stored.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Participant {
    /// Row id.
    pub id: i64,
    /// The study's row id.
    pub study: i64,
    /// Join order within the study (0-based).
    pub number: i64,
    /// What the counterbalancing is keyed on: the smallest number no participant who finished
    /// or is still active holds, when they joined (see [`Store::enrol`]).
    pub condition_number: i64,
    /// An id given in the join link (e.g. a Prolific id).
    pub external_id: Option<String>,
    /// The assigned condition, as JSON.
    pub condition: String,
    /// Shown when the participant finishes.
    pub completion_code: String,
    /// When they joined.
    pub joined_ms: i64,
    /// When they finished.
    pub finished_ms: Option<i64>,
    /// The kind of device joined from (desktop, tablet, phone), as the page reported it.
    pub device: Option<String>,
    /// The screen joined from, `WIDTHxHEIGHT@DENSITY` in CSS pixels, as the page reported it.
    pub screen: Option<String>,
}

/// An answer to submit.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NewAnswer {
    /// Participant row id.
    pub participant: i64,
    /// Round id.
    pub round: String,
    /// Query index within the round.
    pub query_index: i64,
    /// Which state the participant chose.
    pub answer: Answer,
    /// Response time measured by the server, from serving the query to the answer (ms).
    pub server_ms: i64,
    /// Response time the browser reported (ms).
    pub client_ms: Option<i64>,
    /// Interaction events as JSON (state switches, camera moves).
    pub events: String,
}

/// A stored answer: the acknowledgement returned to the participant.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct AnswerRecord {
    /// Row id.
    pub id: i64,
    /// Round id.
    pub round: String,
    /// Query index.
    pub query_index: i64,
    /// The answer.
    pub answer: Answer,
    /// Server-measured response time (ms).
    pub server_ms: i64,
    /// Client-reported response time (ms).
    pub client_ms: Option<i64>,
    /// When it was stored.
    pub answered_ms: i64,
    /// Interaction events as JSON, as submitted: exported, not echoed in the acknowledgement.
    #[serde(skip)]
    pub events: String,
}

/// A pair chosen for a participant's query by active selection (see migration 0006).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct QueryChoice {
    /// Round id.
    pub round: String,
    /// The new query it is for (0-based among the round's new queries).
    pub query: i64,
    /// State 1 and state 2, as indices into the round's candidate states.
    pub states: (i64, i64),
    /// The strategy that chose it (`uniform` for a fallback).
    pub strategy: String,
    /// Its score under the strategy (none for a uniform draw).
    pub score: Option<f64>,
    /// Whether a uniform draw stood in because the strategy had not chosen in time.
    pub fallback: bool,
    /// When it was stored.
    pub chosen_ms: i64,
}

/// A training job.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TrainingJob {
    /// Row id.
    pub id: i64,
    /// Participant row id.
    pub participant: i64,
    /// Round id.
    pub round: String,
    /// Train on the round's first `n_answers` answers.
    pub n_answers: i64,
    /// Where it stands.
    pub status: JobStatus,
    /// How many times it was claimed.
    pub attempts: i64,
    /// The last try's error (kept when a retry is queued, cleared when the job is done).
    pub error: Option<String>,
    /// Who holds it while it runs: the worker that claimed it.
    pub claimed_by: Option<String>,
}

/// Where a training job stands; stored as its [`JobStatus::name`].
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum JobStatus {
    /// Waiting for a trainer.
    Queued,
    /// Claimed by a trainer.
    Running,
    /// The model is stored.
    Done,
    /// Training failed; the error is stored with the job.
    Failed,
}

impl JobStatus {
    /// Every status.
    pub const ALL: [JobStatus; 4] = [JobStatus::Queued, JobStatus::Running, JobStatus::Done, JobStatus::Failed];

    /// The stored and exported name (the same as its serde name).
    pub fn name(self) -> &'static str {
        match self {
            JobStatus::Queued => "queued",
            JobStatus::Running => "running",
            JobStatus::Done => "done",
            JobStatus::Failed => "failed",
        }
    }
}

impl std::str::FromStr for JobStatus {
    type Err = String;
    fn from_str(s: &str) -> Result<JobStatus, String> {
        JobStatus::ALL.into_iter().find(|j| j.name() == s).ok_or_else(|| format!("`{s}` is not a job status"))
    }
}

/// The database.
#[derive(Clone, Debug)]
pub struct Store {
    pool: AnyPool,
    backend: Backend,
    /// SQLite allows one writer at a time and makes the others sleep in its busy handler (1 ms,
    /// 2 ms, 5 ms, ... 100 ms): queueing writers here instead, in order, keeps write latency at
    /// the cost of the writes themselves. `None` for PostgreSQL, which has row locks.
    write_gate: Option<std::sync::Arc<tokio::sync::Mutex<()>>>,
    /// SQLite only: answers and serving times go through one task that commits every write
    /// waiting in one transaction (group commit: one sync for many acknowledgements).
    batcher: Option<tokio::sync::mpsc::Sender<WriteOp>>,
}

fn answer_from(row: &AnyRow) -> Result<AnswerRecord, sqlx::Error> {
    Ok(AnswerRecord {
        id: row.try_get("id")?,
        round: row.try_get("round")?,
        query_index: row.try_get("query_index")?,
        answer: {
            let text: String = row.try_get("answer")?;
            text.parse().map_err(|e| sqlx::Error::ColumnDecode { index: "answer".into(), source: Box::new(e) })?
        },
        server_ms: row.try_get("server_ms")?,
        client_ms: row.try_get("client_ms")?,
        answered_ms: row.try_get("answered_ms")?,
        events: row.try_get("events")?,
    })
}

fn participant_from(row: &AnyRow) -> Result<Participant, sqlx::Error> {
    Ok(Participant {
        id: row.try_get("id")?,
        study: row.try_get("study_id")?,
        number: row.try_get("number")?,
        condition_number: row.try_get("condition_number")?,
        external_id: row.try_get("external_id")?,
        condition: row.try_get("condition_json")?,
        completion_code: row.try_get("completion_code")?,
        joined_ms: row.try_get("joined_ms")?,
        finished_ms: row.try_get("finished_ms")?,
        device: row.try_get("device")?,
        screen: row.try_get("screen")?,
    })
}

fn job_from(row: &AnyRow) -> Result<TrainingJob, sqlx::Error> {
    let status: String = row.try_get("status")?;
    Ok(TrainingJob {
        id: row.try_get("id")?,
        participant: row.try_get("participant_id")?,
        round: row.try_get("round")?,
        n_answers: row.try_get("n_answers")?,
        status: status.parse().map_err(|e: String| sqlx::Error::Decode(e.into()))?,
        attempts: row.try_get("attempts")?,
        error: row.try_get("error")?,
        claimed_by: row.try_get("claimed_by")?,
    })
}

const ANSWER_COLUMNS: &str = "id, round, query_index, answer, server_ms, client_ms, events, answered_ms";
const PARTICIPANT_COLUMNS: &str = "id, study_id, number, condition_number, external_id, condition_json, completion_code, joined_ms, finished_ms, device, screen";
const RESEARCHER_TOKEN_COLUMNS: &str = "id, label, study_slug, created_ms, expires_ms, revoked_ms";

fn researcher_token_from(row: &AnyRow) -> Result<ResearcherToken, sqlx::Error> {
    Ok(ResearcherToken {
        id: row.try_get("id")?,
        label: row.try_get("label")?,
        study: row.try_get("study_slug")?,
        created_ms: row.try_get("created_ms")?,
        expires_ms: row.try_get("expires_ms")?,
        revoked_ms: row.try_get("revoked_ms")?,
    })
}

const JOB_COLUMNS: &str = "id, participant_id, round, n_answers, status, attempts, error, claimed_by";

/// A query's first serving, to record.
struct Served {
    participant: i64,
    round: String,
    query_index: i64,
    at_ms: i64,
}

type Reply<T> = tokio::sync::oneshot::Sender<Result<T, StoreError>>;

/// A write the SQLite batcher commits together with the others waiting.
enum WriteOp {
    Answer(NewAnswer, Vec<i64>, Reply<AnswerRecord>),
    Served(Served, Reply<i64>),
}

type Tx = sqlx::Transaction<'static, sqlx::Any>;

async fn served_in(tx: &mut Tx, op: &Served) -> Result<i64, StoreError> {
    sqlx::query(
        "INSERT INTO queries_served (participant_id, round, query_index, served_ms) VALUES ($1, $2, $3, $4) \
         ON CONFLICT (participant_id, round, query_index) DO NOTHING",
    )
    .bind(op.participant)
    .bind(&op.round)
    .bind(op.query_index)
    .bind(op.at_ms)
    .execute(&mut **tx)
    .await?;
    let row = sqlx::query(
        "SELECT served_ms FROM queries_served WHERE participant_id = $1 AND round = $2 AND query_index = $3",
    )
    .bind(op.participant)
    .bind(&op.round)
    .bind(op.query_index)
    .fetch_one(&mut **tx)
    .await?;
    Ok(row.try_get("served_ms")?)
}

async fn answer_in(tx: &mut Tx, a: &NewAnswer, jobs: &[i64]) -> Result<AnswerRecord, StoreError> {
    let inserted = sqlx::query(&format!(
        "INSERT INTO answers (participant_id, round, query_index, answer, server_ms, client_ms, events, answered_ms) \
         VALUES ($1, $2, $3, $4, $5, $6, $7, $8) ON CONFLICT (participant_id, round, query_index) DO NOTHING \
         RETURNING {ANSWER_COLUMNS}"
    ))
    .bind(a.participant)
    .bind(&a.round)
    .bind(a.query_index)
    .bind(a.answer.name())
    .bind(a.server_ms)
    .bind(a.client_ms)
    .bind(&a.events)
    .bind(now_ms())
    .fetch_optional(&mut **tx)
    .await?;
    let record = match inserted {
        Some(row) => answer_from(&row)?,
        None => {
            let row = sqlx::query(&format!(
                "SELECT {ANSWER_COLUMNS} FROM answers WHERE participant_id = $1 AND round = $2 AND query_index = $3"
            ))
            .bind(a.participant)
            .bind(&a.round)
            .bind(a.query_index)
            .fetch_one(&mut **tx)
            .await?;
            let existing = answer_from(&row)?;
            if existing.answer != a.answer {
                return Err(StoreError::Conflict(format!(
                    "query {} of round `{}` was already answered `{}`",
                    a.query_index,
                    a.round,
                    existing.answer.name()
                )));
            }
            existing
        }
    };
    for &n in jobs {
        sqlx::query(
            "INSERT INTO training_jobs (participant_id, round, n_answers, status, created_ms) VALUES ($1, $2, $3, 'queued', $4) \
             ON CONFLICT (participant_id, round, n_answers) DO NOTHING",
        )
        .bind(a.participant)
        .bind(&a.round)
        .bind(n)
        .bind(now_ms())
        .execute(&mut **tx)
        .await?;
    }
    Ok(record)
}

/// Writes waiting for the SQLite batcher before new ones are refused with [`StoreError::Busy`]:
/// memory stays bounded under any load, and a refused client retries instead of waiting on a
/// queue that grows (at the ~5,000 commits a second a batch of 256 sustains, about 2 s of work).
pub const WRITE_QUEUE: usize = 8192;

/// Most writes committed in one SQLite transaction.
const MAX_BATCH: usize = 256;

/// The SQLite batcher: takes every write waiting, runs them in one transaction, syncs once, then
/// answers each. A write's own conflict is its answer alone; a failed commit fails the batch.
async fn run_batcher(
    pool: AnyPool,
    gate: std::sync::Arc<tokio::sync::Mutex<()>>,
    mut rx: tokio::sync::mpsc::Receiver<WriteOp>,
) {
    while let Some(first) = rx.recv().await {
        let mut ops = vec![first];
        while ops.len() < MAX_BATCH {
            match rx.try_recv() {
                Ok(op) => ops.push(op),
                Err(_) => break,
            }
        }
        let _gate = gate.lock().await;
        let mut tx = match pool.begin().await {
            Ok(tx) => tx,
            Err(e) => {
                fail_all(ops, &e.to_string());
                continue;
            }
        };
        // Each write, its outcome, and the answer's row id for the events written after it.
        type Done = (WriteOp, Result<Option<AnswerRecord>, StoreError>, Option<i64>);
        let mut done: Vec<Done> = Vec::with_capacity(ops.len());
        for op in ops {
            match &op {
                WriteOp::Answer(a, jobs, _) => {
                    let r = answer_in(&mut tx, a, jobs).await.map(Some);
                    done.push((op, r, None));
                }
                WriteOp::Served(s, _) => {
                    let r = served_in(&mut tx, s).await;
                    let (res, t) = match r {
                        Ok(t) => (Ok(None), Some(t)),
                        Err(e) => (Err(e), None),
                    };
                    done.push((op, res, t));
                }
            }
        }
        if let Err(e) = tx.commit().await {
            fail_all(done.into_iter().map(|(op, ..)| op).collect(), &e.to_string());
            continue;
        }
        for (op, result, served) in done {
            match op {
                WriteOp::Answer(_, _, reply) => {
                    let _ = reply
                        .send(result.and_then(|r| r.ok_or_else(|| StoreError::Unavailable("no answer record".into()))));
                }
                WriteOp::Served(_, reply) => {
                    let _ = reply.send(result.map(|_| served.unwrap_or(0)));
                }
            }
        }
    }
}

/// Hands a write to the batcher, or refuses it at once when the queue is full.
fn queue(tx: &tokio::sync::mpsc::Sender<WriteOp>, op: WriteOp) -> Result<(), StoreError> {
    tx.try_send(op).map_err(|e| match e {
        tokio::sync::mpsc::error::TrySendError::Full(_) => {
            StoreError::Busy(format!("{WRITE_QUEUE} writes are waiting to be stored; try again in a moment"))
        }
        tokio::sync::mpsc::error::TrySendError::Closed(_) => {
            StoreError::Unavailable("the store is shutting down".into())
        }
    })
}

fn fail_all(ops: Vec<WriteOp>, error: &str) {
    for op in ops {
        let e = StoreError::Unavailable(format!("the batch failed to commit: {error}"));
        match op {
            WriteOp::Answer(_, _, reply) => {
                let _ = reply.send(Err(e));
            }
            WriteOp::Served(_, reply) => {
                let _ = reply.send(Err(e));
            }
        }
    }
}

impl Store {
    /// Connects to `url` (`sqlite://FILE` creates the file if missing, `sqlite::memory:` for a
    /// private in-memory database, `postgres://...`) and applies the migrations.
    pub async fn open(url: &str) -> Result<Store, StoreError> {
        sqlx::any::install_default_drivers();
        let backend = if url.starts_with("sqlite:") {
            Backend::Sqlite
        } else if url.starts_with("postgres://") || url.starts_with("postgresql://") {
            Backend::Postgres
        } else {
            return Err(StoreError::UnsupportedUrl(url.to_string()));
        };
        let pool = match backend {
            Backend::Sqlite => {
                let memory = url.contains(":memory:");
                let url = if memory || url.contains("mode=") {
                    url.to_string()
                } else {
                    format!("{url}{}mode=rwc", if url.contains('?') { "&" } else { "?" })
                };
                AnyPoolOptions::new()
                    // An in-memory database lives in one connection.
                    .max_connections(if memory { 1 } else { 8 })
                    .after_connect(|conn, _| {
                        Box::pin(async move {
                            conn.execute(
                                "PRAGMA journal_mode = WAL; PRAGMA synchronous = FULL; \
                                 PRAGMA foreign_keys = ON; PRAGMA busy_timeout = 10000;",
                            )
                            .await?;
                            Ok(())
                        })
                    })
                    .connect(&url)
                    .await?
            }
            Backend::Postgres => AnyPoolOptions::new().max_connections(16).connect(url).await?,
        };
        match backend {
            Backend::Sqlite => SQLITE_MIGRATIONS.run(&pool).await?,
            Backend::Postgres => POSTGRES_MIGRATIONS.run(&pool).await?,
        }
        let write_gate = (backend == Backend::Sqlite).then(|| std::sync::Arc::new(tokio::sync::Mutex::new(())));
        let batcher = write_gate.as_ref().map(|gate| {
            let (tx, rx) = tokio::sync::mpsc::channel(WRITE_QUEUE);
            tokio::spawn(run_batcher(pool.clone(), gate.clone(), rx));
            tx
        });
        Ok(Store { pool, backend, write_gate, batcher })
    }

    /// Waits for the write gate (SQLite only).
    async fn gate(&self) -> Option<tokio::sync::MutexGuard<'_, ()>> {
        match &self.write_gate {
            Some(g) => Some(g.lock().await),
            None => None,
        }
    }

    /// The backend in use.
    pub fn backend(&self) -> Backend {
        self.backend
    }

    /// The study's row id, inserting it if new. A study stored with another protocol takes the
    /// new one while no one has joined it (a protocol edited before the study starts, or
    /// updated with attune); once someone has, it is a conflict: changing a protocol under
    /// participants would make their data mean something else.
    pub async fn ensure_study(&self, slug: &str, title: &str, seed: u64, protocol: &str) -> Result<i64, StoreError> {
        let _gate = self.gate().await;
        sqlx::query(
            "INSERT INTO studies (slug, title, seed, protocol, created_ms) VALUES ($1, $2, $3, $4, $5) \
             ON CONFLICT (slug) DO NOTHING",
        )
        .bind(slug)
        .bind(title)
        // Seeds are u64; stored as the same 64 bits in a signed column.
        .bind(seed as i64)
        .bind(protocol)
        .bind(now_ms())
        .execute(&self.pool)
        .await?;
        let row =
            sqlx::query("SELECT id, protocol FROM studies WHERE slug = $1").bind(slug).fetch_one(&self.pool).await?;
        let stored: String = row.try_get("protocol")?;
        let id: i64 = row.try_get("id")?;
        if stored != protocol {
            let joined: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM participants WHERE study_id = $1")
                .bind(id)
                .fetch_one(&self.pool)
                .await?;
            if joined > 0 {
                return Err(StoreError::Conflict(format!(
                    "study `{slug}` has {joined} participants under another version of its protocol: give the \
                     changed protocol a new slug, or serve the version they joined (protocol.toml in the study's \
                     bundle)"
                )));
            }
            sqlx::query("UPDATE studies SET title = $1, seed = $2, protocol = $3 WHERE id = $4")
                .bind(title)
                .bind(seed as i64)
                .bind(protocol)
                .bind(id)
                .execute(&self.pool)
                .await?;
        }
        Ok(id)
    }

    /// Adds a participant with the next join number of the study.
    pub async fn create_participant(&self, new: &NewParticipant<'_>) -> Result<Participant, StoreError> {
        Ok(self.enrol(new).await?.participant)
    }

    /// Enrols a participant, or resumes the one this join's key or external id enrolled before:
    /// then its session token becomes `new.token_hash` (the old token stops working) and
    /// nothing else about it changes, its number and condition least of all.
    ///
    /// A new participant's condition number is the smallest that no participant of the study
    /// holds who finished or made a request in the last `idle_after_ms`: a participant who drops
    /// out gives their condition to the next one to join, so the participants who finish fill
    /// the counterbalancing scheme in order, as if no one had dropped out.
    pub async fn enrol(&self, new: &NewParticipant<'_>) -> Result<Enrolment, StoreError> {
        let NewParticipant {
            study,
            token_hash,
            external_id,
            join_key,
            max_participants,
            device,
            screen,
            condition,
            completion_code,
            idle_after_ms,
        } = *new;
        let _gate = self.gate().await;
        // A join reads who holds which condition number and then inserts: the two must not
        // interleave with another join of the study. SQLite serialises writers (and the gate
        // above serialises this process); PostgreSQL takes a transaction-scoped lock on the study.
        let mut tx = self.pool.begin().await?;
        if self.backend == Backend::Postgres {
            sqlx::query("SELECT pg_advisory_xact_lock($1)").bind(study).execute(&mut *tx).await?;
        }
        // A join's own key names the participant it made, so it wins over the external id.
        if join_key.is_some() || external_id.is_some() {
            let found = sqlx::query(&format!(
                "SELECT {PARTICIPANT_COLUMNS} FROM participants WHERE study_id = $1 AND (join_key = $2 OR external_key = $3) \
                 ORDER BY CASE WHEN join_key = $2 THEN 0 ELSE 1 END LIMIT 1"
            ))
            .bind(study)
            .bind(join_key)
            .bind(external_id)
            .fetch_optional(&mut *tx)
            .await?;
            if let Some(row) = found {
                let participant = participant_from(&row)?;
                sqlx::query("UPDATE participants SET token_hash = $1 WHERE id = $2")
                    .bind(token_hash)
                    .bind(participant.id)
                    .execute(&mut *tx)
                    .await?;
                tx.commit().await?;
                return Ok(Enrolment { participant, resumed: true });
            }
        }
        let row = sqlx::query("SELECT COUNT(*) AS n FROM participants WHERE study_id = $1")
            .bind(study)
            .fetch_one(&mut *tx)
            .await?;
        let enrolled: i64 = row.try_get("n")?;
        if let Some(cap) = max_participants
            && enrolled >= cap
        {
            return Err(StoreError::Full(format!("{enrolled} participants enrolled, at most {cap}")));
        }
        let since = now_ms() - idle_after_ms;
        let held = sqlx::query(
            "SELECT condition_number FROM participants p WHERE study_id = $1 AND (finished_ms IS NOT NULL OR joined_ms > $2 \
             OR EXISTS (SELECT 1 FROM answers a WHERE a.participant_id = p.id AND a.answered_ms > $2) \
             OR EXISTS (SELECT 1 FROM step_completions c WHERE c.participant_id = p.id AND c.completed_ms > $2) \
             OR EXISTS (SELECT 1 FROM queries_served q WHERE q.participant_id = p.id AND q.served_ms > $2))",
        )
        .bind(study)
        .bind(since)
        .fetch_all(&mut *tx)
        .await?;
        let held: std::collections::HashSet<i64> =
            held.iter().map(|r| r.try_get("condition_number")).collect::<Result<_, _>>()?;
        let condition_number = (0..).find(|n| !held.contains(n)).unwrap_or(0);
        let row = sqlx::query(&format!(
            "INSERT INTO participants (study_id, number, condition_number, token_hash, external_id, external_key, join_key, condition_json, completion_code, joined_ms, device, screen) \
             SELECT $1, COALESCE(MAX(number) + 1, 0), $2, $3, $4, $4, $5, $6, $7, $8, $9, $10 FROM participants WHERE study_id = $1 \
             RETURNING {PARTICIPANT_COLUMNS}"
        ))
        .bind(study)
        .bind(condition_number)
        .bind(token_hash)
        .bind(external_id)
        .bind(join_key)
        .bind(condition)
        .bind(completion_code)
        .bind(now_ms())
        .bind(device)
        .bind(screen)
        .fetch_one(&mut *tx)
        .await?;
        let participant = participant_from(&row)?;
        tx.commit().await?;
        Ok(Enrolment { participant, resumed: false })
    }

    /// Replaces a participant's condition (it depends on the join number, known after insert).
    pub async fn set_condition(&self, participant: i64, condition: &str) -> Result<(), StoreError> {
        let _gate = self.gate().await;
        sqlx::query("UPDATE participants SET condition_json = $1 WHERE id = $2")
            .bind(condition)
            .bind(participant)
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    /// The study row id of a participant.
    pub async fn participants_study(&self, participant: i64) -> Result<i64, StoreError> {
        let row = sqlx::query("SELECT study_id FROM participants WHERE id = $1")
            .bind(participant)
            .fetch_one(&self.pool)
            .await?;
        Ok(row.try_get("study_id")?)
    }

    /// Marks a participant finished (the first time only).
    pub async fn finish_participant(&self, participant: i64) -> Result<(), StoreError> {
        let _gate = self.gate().await;
        sqlx::query("UPDATE participants SET finished_ms = $1 WHERE id = $2 AND finished_ms IS NULL")
            .bind(now_ms())
            .bind(participant)
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    /// The participant holding a session token (by its hash).
    pub async fn participant_by_token(&self, token_hash: &str) -> Result<Option<Participant>, StoreError> {
        let row = sqlx::query(&format!("SELECT {PARTICIPANT_COLUMNS} FROM participants WHERE token_hash = $1"))
            .bind(token_hash)
            .fetch_optional(&self.pool)
            .await?;
        Ok(row.as_ref().map(participant_from).transpose()?)
    }

    /// Every participant of a study, in join order.
    pub async fn participants(&self, study: i64) -> Result<Vec<Participant>, StoreError> {
        let rows =
            sqlx::query(&format!("SELECT {PARTICIPANT_COLUMNS} FROM participants WHERE study_id = $1 ORDER BY number"))
                .bind(study)
                .fetch_all(&self.pool)
                .await?;
        Ok(rows.iter().map(participant_from).collect::<Result<_, _>>()?)
    }

    /// When each participant of a study last did anything the server saw (joined, was served a
    /// query, answered, completed a step), by participant row id, ms since the epoch.
    pub async fn last_active(&self, study: i64) -> Result<std::collections::HashMap<i64, i64>, StoreError> {
        let rows = sqlx::query(
            "SELECT p.id, p.joined_ms, \
             (SELECT MAX(a.answered_ms) FROM answers a WHERE a.participant_id = p.id) AS answered, \
             (SELECT MAX(c.completed_ms) FROM step_completions c WHERE c.participant_id = p.id) AS completed, \
             (SELECT MAX(q.served_ms) FROM queries_served q WHERE q.participant_id = p.id) AS served \
             FROM participants p WHERE p.study_id = $1",
        )
        .bind(study)
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| {
                let mut last: i64 = r.try_get("joined_ms")?;
                for column in ["answered", "completed", "served"] {
                    if let Some(t) = r.try_get::<Option<i64>, _>(column)? {
                        last = last.max(t);
                    }
                }
                Ok((r.try_get("id")?, last))
            })
            .collect()
    }

    /// One participant of a study by join order (`number`), if there is one.
    pub async fn participant_by_number(&self, study: i64, number: i64) -> Result<Option<Participant>, StoreError> {
        let row =
            sqlx::query(&format!("SELECT {PARTICIPANT_COLUMNS} FROM participants WHERE study_id = $1 AND number = $2"))
                .bind(study)
                .bind(number)
                .fetch_optional(&self.pool)
                .await?;
        Ok(row.as_ref().map(participant_from).transpose()?)
    }

    /// Records that a query was served at `at_ms`; a query served again keeps its first time,
    /// which is returned (the server measures response times from it).
    pub async fn mark_served(
        &self,
        participant: i64,
        round: &str,
        query_index: i64,
        at_ms: i64,
    ) -> Result<i64, StoreError> {
        // Served before (a reload, or the answer after its query): a read, no write.
        if let Some(t) = self.served_at(participant, round, query_index).await? {
            return Ok(t);
        }
        let op = Served { participant, round: round.to_string(), query_index, at_ms };
        match &self.batcher {
            Some(tx) => {
                let (reply, rx) = tokio::sync::oneshot::channel();
                queue(tx, WriteOp::Served(op, reply))?;
                rx.await.map_err(|_| StoreError::Unavailable("the store is shutting down".into()))?
            }
            None => {
                let mut tx = self.pool.begin().await?;
                let r = served_in(&mut tx, &op).await?;
                tx.commit().await?;
                Ok(r)
            }
        }
    }

    async fn served_at(&self, participant: i64, round: &str, query_index: i64) -> Result<Option<i64>, StoreError> {
        let row = sqlx::query(
            "SELECT served_ms FROM queries_served WHERE participant_id = $1 AND round = $2 AND query_index = $3",
        )
        .bind(participant)
        .bind(round)
        .bind(query_index)
        .fetch_optional(&self.pool)
        .await?;
        Ok(row.map(|r| r.try_get("served_ms")).transpose()?)
    }

    /// Stores an answer, once: the same answer again returns the first acknowledgement; a
    /// different answer to an answered query is a [`StoreError::Conflict`]. `jobs` are the
    /// training jobs this answer completes (answer counts of the round's models), queued in the
    /// same transaction, so a crash never keeps the answer and loses its jobs. The transaction is
    /// committed (and, on SQLite, synced) before this returns.
    pub async fn record_answer(&self, a: &NewAnswer, jobs: &[i64]) -> Result<AnswerRecord, StoreError> {
        match &self.batcher {
            Some(tx) => {
                let (reply, rx) = tokio::sync::oneshot::channel();
                queue(tx, WriteOp::Answer(a.clone(), jobs.to_vec(), reply))?;
                rx.await.map_err(|_| StoreError::Unavailable("the store is shutting down".into()))?
            }
            None => {
                let mut tx = self.pool.begin().await?;
                let r = answer_in(&mut tx, a, jobs).await?;
                tx.commit().await?;
                Ok(r)
            }
        }
    }

    /// A participant's answers, by round and query index.
    pub async fn answers(&self, participant: i64) -> Result<Vec<AnswerRecord>, StoreError> {
        let rows = sqlx::query(&format!(
            "SELECT {ANSWER_COLUMNS} FROM answers WHERE participant_id = $1 ORDER BY round, query_index"
        ))
        .bind(participant)
        .fetch_all(&self.pool)
        .await?;
        Ok(rows.iter().map(answer_from).collect::<Result<_, _>>()?)
    }

    /// How many answers a participant has given in each round (what deciding the step needs,
    /// without reading the answers and their interaction events).
    pub async fn answer_counts(&self, participant: i64) -> Result<Vec<(String, i64)>, StoreError> {
        let rows = sqlx::query(
            "SELECT round, COUNT(*) AS n FROM answers WHERE participant_id = $1 GROUP BY round ORDER BY round",
        )
        .bind(participant)
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(|r| Ok((r.try_get("round")?, r.try_get("n")?))).collect()
    }

    /// Records that a participant completed a step (consent, a page, a questionnaire) with its
    /// payload; returns `false` when it was already recorded (the first payload is kept).
    pub async fn complete_step(&self, participant: i64, step: &str, payload: &str) -> Result<bool, StoreError> {
        let _gate = self.gate().await;
        let r = sqlx::query(
            "INSERT INTO step_completions (participant_id, step, payload, completed_ms) VALUES ($1, $2, $3, $4) \
             ON CONFLICT (participant_id, step) DO NOTHING",
        )
        .bind(participant)
        .bind(step)
        .bind(payload)
        .bind(now_ms())
        .execute(&self.pool)
        .await?;
        Ok(r.rows_affected() == 1)
    }

    /// The steps a participant completed, with payloads, in completion order.
    pub async fn completed_steps(&self, participant: i64) -> Result<Vec<(String, String)>, StoreError> {
        let rows = sqlx::query(
            "SELECT step, payload FROM step_completions WHERE participant_id = $1 ORDER BY completed_ms, step",
        )
        .bind(participant)
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(|r| Ok((r.try_get("step")?, r.try_get("payload")?))).collect()
    }

    /// Stores the pair chosen for a participant's query unless one is stored already; returns
    /// the stored one (the first choice wins, so a late background choice never replaces the
    /// pair a participant was shown).
    pub async fn record_choice(&self, participant: i64, choice: &QueryChoice) -> Result<QueryChoice, StoreError> {
        {
            let _gate = self.gate().await;
            sqlx::query(
                "INSERT INTO query_choices (participant_id, round, query, first_state, second_state, strategy, score, fallback, chosen_ms) \
                 VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9) ON CONFLICT (participant_id, round, query) DO NOTHING",
            )
            .bind(participant)
            .bind(&choice.round)
            .bind(choice.query)
            .bind(choice.states.0)
            .bind(choice.states.1)
            .bind(&choice.strategy)
            .bind(choice.score)
            .bind(i64::from(choice.fallback))
            .bind(choice.chosen_ms)
            .execute(&self.pool)
            .await?;
        }
        self.choices(participant)
            .await?
            .into_iter()
            .find(|c| c.round == choice.round && c.query == choice.query)
            .ok_or_else(|| StoreError::Unavailable("a stored choice did not read back".into()))
    }

    /// The pairs chosen for a participant's queries, by round and query.
    pub async fn choices(&self, participant: i64) -> Result<Vec<QueryChoice>, StoreError> {
        let rows = sqlx::query(
            "SELECT round, query, first_state, second_state, strategy, score, fallback, chosen_ms FROM query_choices \
             WHERE participant_id = $1 ORDER BY round, query",
        )
        .bind(participant)
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| {
                Ok(QueryChoice {
                    round: r.try_get("round")?,
                    query: r.try_get("query")?,
                    states: (r.try_get("first_state")?, r.try_get("second_state")?),
                    strategy: r.try_get("strategy")?,
                    score: r.try_get("score")?,
                    fallback: r.try_get::<i64, _>("fallback")? != 0,
                    chosen_ms: r.try_get("chosen_ms")?,
                })
            })
            .collect::<Result<_, sqlx::Error>>()
            .map_err(StoreError::from)
    }

    /// Queues a training job (once per participant, round and answer count).
    pub async fn enqueue_job(&self, participant: i64, round: &str, n_answers: i64) -> Result<(), StoreError> {
        let _gate = self.gate().await;
        sqlx::query(
            "INSERT INTO training_jobs (participant_id, round, n_answers, status, created_ms) VALUES ($1, $2, $3, 'queued', $4) \
             ON CONFLICT (participant_id, round, n_answers) DO NOTHING",
        )
        .bind(participant)
        .bind(round)
        .bind(n_answers)
        .bind(now_ms())
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    /// Claims the oldest job that is due for `worker` and leases it for `lease_ms`: a queued job
    /// whose retry time has come, or a running one whose lease expired (its process died). Each
    /// job is claimed by one worker, also with several server processes on one PostgreSQL
    /// database; a job whose holder renews its lease ([`Store::renew_lease`]) is never taken.
    pub async fn claim_job(&self, worker: &str, lease_ms: i64) -> Result<Option<TrainingJob>, StoreError> {
        let _gate = self.gate().await;
        let due = "(status = 'queued' AND (retry_at_ms IS NULL OR retry_at_ms <= $2)) \
                   OR (status = 'running' AND (lease_until_ms IS NULL OR lease_until_ms < $2))";
        let pick = match self.backend {
            // Row locks let concurrent claimers skip each other's rows.
            Backend::Postgres => {
                format!("SELECT id FROM training_jobs WHERE {due} ORDER BY id LIMIT 1 FOR UPDATE SKIP LOCKED")
            }
            // SQLite serialises writers; the check in the UPDATE makes the claim atomic.
            Backend::Sqlite => format!("SELECT id FROM training_jobs WHERE {due} ORDER BY id LIMIT 1"),
        };
        let sql = format!(
            "UPDATE training_jobs SET status = 'running', claimed_by = $1, claimed_ms = $2, lease_until_ms = $3, \
             attempts = attempts + 1 WHERE id = ({pick}) AND ({due}) RETURNING {JOB_COLUMNS}"
        );
        let now = now_ms();
        let row = sqlx::query(&sql).bind(worker).bind(now).bind(now + lease_ms).fetch_optional(&self.pool).await?;
        Ok(row.as_ref().map(job_from).transpose()?)
    }

    /// SQLite only: ends the leases of running jobs, so that a server restarted after a crash
    /// trains them at once instead of after their lease. A SQLite database is served by one
    /// process (it is a file on one machine), so a job running there at start-up belongs to a
    /// process that is gone. On PostgreSQL, where several live processes share the queue, this
    /// does nothing: only an expired lease gives a job back. Returns the jobs taken back.
    pub async fn reclaim_abandoned_jobs(&self) -> Result<u64, StoreError> {
        if self.backend != Backend::Sqlite {
            return Ok(0);
        }
        let _gate = self.gate().await;
        let r = sqlx::query("UPDATE training_jobs SET lease_until_ms = 0 WHERE status = 'running'")
            .execute(&self.pool)
            .await?;
        Ok(r.rows_affected())
    }

    /// Extends the lease of a running job its worker still holds; `false` when the job is no
    /// longer the worker's (its lease expired and another worker took it, or it ended).
    pub async fn renew_lease(&self, job: &TrainingJob, worker: &str, lease_ms: i64) -> Result<bool, StoreError> {
        let _gate = self.gate().await;
        let r = sqlx::query(
            "UPDATE training_jobs SET lease_until_ms = $1 WHERE id = $2 AND claimed_by = $3 AND status = 'running'",
        )
        .bind(now_ms() + lease_ms)
        .bind(job.id)
        .bind(worker)
        .execute(&self.pool)
        .await?;
        Ok(r.rows_affected() == 1)
    }

    /// Gives a running job back to the queue at once (its worker is stopping before it could
    /// train it); the try does not count.
    pub async fn release_job(&self, job: &TrainingJob, worker: &str) -> Result<(), StoreError> {
        let _gate = self.gate().await;
        sqlx::query(
            "UPDATE training_jobs SET status = 'queued', claimed_by = NULL, lease_until_ms = NULL, \
             attempts = attempts - 1 WHERE id = $1 AND claimed_by = $2 AND status = 'running'",
        )
        .bind(job.id)
        .bind(worker)
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    /// Stores a job's model and marks the job done, in one transaction.
    pub async fn finish_job(&self, job: &TrainingJob, model: &str) -> Result<(), StoreError> {
        let _gate = self.gate().await;
        let mut tx = self.pool.begin().await?;
        sqlx::query(
            "INSERT INTO models (job_id, participant_id, round, n_answers, model, created_ms) VALUES ($1, $2, $3, $4, $5, $6) \
             ON CONFLICT (job_id) DO NOTHING",
        )
        .bind(job.id)
        .bind(job.participant)
        .bind(&job.round)
        .bind(job.n_answers)
        .bind(model)
        .bind(now_ms())
        .execute(&mut *tx)
        .await?;
        sqlx::query(
            "UPDATE training_jobs SET status = 'done', finished_ms = $1, error = NULL, lease_until_ms = NULL WHERE id = $2",
        )
            .bind(now_ms())
            .bind(job.id)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        Ok(())
    }

    /// Records a failed try: the job is queued again for `retry_at_ms` (`Some`), or, after its
    /// last try (`None`), `failed` for good. The error is kept with the job either way.
    pub async fn fail_job(&self, job: &TrainingJob, error: &str, retry_at_ms: Option<i64>) -> Result<(), StoreError> {
        let _gate = self.gate().await;
        let q = match retry_at_ms {
            Some(at) => sqlx::query(
                "UPDATE training_jobs SET status = 'queued', claimed_by = NULL, lease_until_ms = NULL, retry_at_ms = $1, \
                 error = $2 WHERE id = $3 AND status = 'running'",
            )
            .bind(at),
            None => sqlx::query(
                "UPDATE training_jobs SET status = 'failed', finished_ms = $1, lease_until_ms = NULL, error = $2 \
                 WHERE id = $3 AND status = 'running'",
            )
            .bind(now_ms()),
        };
        q.bind(error).bind(job.id).execute(&self.pool).await?;
        Ok(())
    }

    /// A participant's jobs.
    pub async fn jobs(&self, participant: i64) -> Result<Vec<TrainingJob>, StoreError> {
        let rows =
            sqlx::query(&format!("SELECT {JOB_COLUMNS} FROM training_jobs WHERE participant_id = $1 ORDER BY id"))
                .bind(participant)
                .fetch_all(&self.pool)
                .await?;
        Ok(rows.iter().map(job_from).collect::<Result<_, _>>()?)
    }

    /// A stored model's JSON, by participant, round and answer count.
    pub async fn model(&self, participant: i64, round: &str, n_answers: i64) -> Result<Option<String>, StoreError> {
        let row = sqlx::query("SELECT model FROM models WHERE participant_id = $1 AND round = $2 AND n_answers = $3")
            .bind(participant)
            .bind(round)
            .bind(n_answers)
            .fetch_optional(&self.pool)
            .await?;
        Ok(row.map(|r| r.try_get("model")).transpose()?)
    }

    /// A participant's models: round, answer count and the model JSON.
    pub async fn models(&self, participant: i64) -> Result<Vec<(String, i64, String)>, StoreError> {
        let rows = sqlx::query(
            "SELECT round, n_answers, model FROM models WHERE participant_id = $1 ORDER BY round, n_answers",
        )
        .bind(participant)
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(|r| Ok((r.try_get("round")?, r.try_get("n_answers")?, r.try_get("model")?))).collect()
    }

    /// Stores a researcher token's hash: reaching every study, never expiring.
    pub async fn add_researcher_token(&self, token_hash: &str, label: &str) -> Result<(), StoreError> {
        let new = NewResearcherToken { token_hash, label, study: None, expires_ms: None };
        self.create_researcher_token(&new).await.map(|_| ())
    }

    /// Stores a researcher token's hash with its scope and expiry.
    pub async fn create_researcher_token(&self, new: &NewResearcherToken<'_>) -> Result<ResearcherToken, StoreError> {
        let _gate = self.gate().await;
        let row = sqlx::query(&format!(
            "INSERT INTO researcher_tokens (token_hash, label, created_ms, study_slug, expires_ms) VALUES ($1, $2, $3, $4, $5) \
             RETURNING {RESEARCHER_TOKEN_COLUMNS}"
        ))
        .bind(new.token_hash)
        .bind(new.label)
        .bind(now_ms())
        .bind(new.study)
        .bind(new.expires_ms)
        .fetch_one(&self.pool)
        .await?;
        Ok(researcher_token_from(&row)?)
    }

    /// The researcher token with this hash, valid or not.
    pub async fn researcher_token(&self, token_hash: &str) -> Result<Option<ResearcherToken>, StoreError> {
        let row =
            sqlx::query(&format!("SELECT {RESEARCHER_TOKEN_COLUMNS} FROM researcher_tokens WHERE token_hash = $1"))
                .bind(token_hash)
                .fetch_optional(&self.pool)
                .await?;
        Ok(row.as_ref().map(researcher_token_from).transpose()?)
    }

    /// Every researcher token, oldest first.
    pub async fn researcher_tokens(&self) -> Result<Vec<ResearcherToken>, StoreError> {
        let rows = sqlx::query(&format!("SELECT {RESEARCHER_TOKEN_COLUMNS} FROM researcher_tokens ORDER BY id"))
            .fetch_all(&self.pool)
            .await?;
        Ok(rows.iter().map(researcher_token_from).collect::<Result<_, _>>()?)
    }

    /// Revokes a token from now on; `false` when there is no token `id` or it was revoked before.
    pub async fn revoke_researcher_token(&self, id: i64) -> Result<bool, StoreError> {
        let _gate = self.gate().await;
        let r = sqlx::query("UPDATE researcher_tokens SET revoked_ms = $1 WHERE id = $2 AND revoked_ms IS NULL")
            .bind(now_ms())
            .bind(id)
            .execute(&self.pool)
            .await?;
        Ok(r.rows_affected() == 1)
    }

    /// The slugs of the studies this database holds.
    pub async fn study_slugs(&self) -> Result<Vec<String>, StoreError> {
        let rows = sqlx::query("SELECT slug FROM studies ORDER BY slug").fetch_all(&self.pool).await?;
        Ok(rows.iter().map(|r| r.try_get("slug")).collect::<Result<_, _>>()?)
    }
}
