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
//! let new = NewParticipant { study, token_hash: "token-hash", external_id: None, recruiter: Default::default(), join_key: None, resume_code: None,
//!                            max_participants: None, device: Some(attune_study::devices::Device::Desktop),
//!                            screen: Some("1440x900@2"), completion_code: "CODE",
//!                            idle_after_ms: 30 * 60 * 1000, pilot: false };
//! let p = store.create_participant(&new).await.unwrap();
//! let a = NewAnswer { participant: p.id, round: "stove".parse().unwrap(), query_index: 0, answer: attune_sim::Answer::Equal,
//!                     server_ms: 812, client_ms: Some(790), events: Vec::new() };
//! let first = store.record_answer(&a, &[]).await.unwrap();
//! let again = store.record_answer(&a, &[]).await.unwrap();
//! assert_eq!(first, again); // recorded once, the same acknowledgement
//! # });
//! ```
#![deny(missing_docs)]

mod answers;
mod audit;
mod choices;
pub mod credentials;
mod erasure;
mod error;
mod jobs;
mod migrate;
mod participants;
mod priors;
mod rewards;
mod studies;
mod tallies;
mod tokens;

// Test support (a throwaway PostgreSQL, helpers that move a store's clock or hold its writes):
// only with the `testing` feature, which the workspace's tests enable and nothing else should.
#[cfg(feature = "testing")]
pub mod testing;

pub use crate::answers::{AnswerRecord, NewAnswer, WRITE_QUEUE};
pub use crate::audit::{Actor, AuditAction, AuditEntry, UnknownAuditAction};
pub use crate::choices::QueryChoice;
pub use crate::credentials::{CredentialKey, KeyError};
pub use crate::erasure::{Erased, PARTICIPANT_TABLES};
pub use crate::error::StoreError;
pub use crate::jobs::{JobStatus, TrainingJob};
pub use crate::migrate::{Granted, Migrated, MigrationNeedsOwner, SERVER_PRIVILEGES, SchemaMigration};
pub use crate::participants::{
    Ending, Enrolment, NewParticipant, Participant, ParticipantId, RESUME_TRIES, RecruiterIds, Screening, Start,
    StudyId,
};
pub use crate::priors::PriorRecord;
pub use crate::tallies::{AnswerTime, ParticipantTally};
pub use crate::tokens::{ExternalIds, NewResearcherToken, ResearcherToken, Role, UnknownRole};

use crate::answers::{WriteOp, run_batcher};
use sqlx::any::AnyPoolOptions;
use sqlx::migrate::Migrator;
use sqlx::{AnyPool, Executor};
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

/// Milliseconds since the Unix epoch, by the system's clock.
pub fn now_ms() -> i64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_millis() as i64).unwrap_or(0)
}

/// What time it is for a store and everything that compares times with what it stamps (idleness,
/// time limits, leases, retries, token expiry): the system's clock, or a clock a test sets and
/// moves, so that half an hour of idleness takes no half hour and no rewriting of rows.
#[derive(Clone, Debug, Default)]
pub struct Clock(Option<std::sync::Arc<std::sync::atomic::AtomicI64>>);

impl Clock {
    /// The system's clock ([`now_ms`]).
    pub fn system() -> Clock {
        Clock(None)
    }

    /// A clock that reads `start_ms` until it is moved ([`Clock::advance`]).
    pub fn manual(start_ms: i64) -> Clock {
        Clock(Some(std::sync::Arc::new(std::sync::atomic::AtomicI64::new(start_ms))))
    }

    /// Milliseconds since the Unix epoch, by this clock.
    pub fn now_ms(&self) -> i64 {
        match &self.0 {
            None => now_ms(),
            Some(t) => t.load(std::sync::atomic::Ordering::SeqCst),
        }
    }

    /// Moves a manual clock `by_ms` on (every copy of it reads the new time); the system's
    /// clock is not moved, and says so by returning false.
    pub fn advance(&self, by_ms: i64) -> bool {
        match &self.0 {
            None => false,
            Some(t) => {
                t.fetch_add(by_ms, std::sync::atomic::Ordering::SeqCst);
                true
            }
        }
    }
}

/// Text column `column` read back as what it names (a round id, a strategy, a device) through
/// its `FromStr`. The store writes only parsed values, so one that does not parse is a row
/// something else wrote.
pub(crate) fn parsed<T>(row: &sqlx::any::AnyRow, column: &str) -> Result<T, sqlx::Error>
where
    T: std::str::FromStr,
    T::Err: std::error::Error + Send + Sync + 'static,
{
    use sqlx::Row;
    let text: String = row.try_get(column)?;
    text.parse().map_err(|e| sqlx::Error::ColumnDecode { index: column.into(), source: Box::new(e) })
}

/// A round id read back from `column` (see [`parsed`]).
pub(crate) fn round_of(row: &sqlx::any::AnyRow, column: &str) -> Result<attune_study::protocol::RoundId, sqlx::Error> {
    parsed(row, column)
}

/// A JSON column (a model, a reward, a prior) read back as its type; `what` names the record in
/// the error. Only this store writes them, from the same types, so one that does not read back
/// is corrupt.
pub(crate) fn json_of<T: serde::de::DeserializeOwned>(
    text: &str,
    what: impl std::fmt::Display,
) -> Result<T, StoreError> {
    serde_json::from_str(text).map_err(|e| StoreError::Corrupt(format!("{what}: {e}")))
}

/// A value as the JSON it is kept as. The types kept this way serialise plain data, so this
/// fails only on a bug (a map with non-text keys).
pub(crate) fn json_text<T: serde::Serialize>(value: &T, what: &str) -> Result<String, StoreError> {
    serde_json::to_string(value).map_err(|e| StoreError::Unavailable(format!("{what} as JSON: {e}")))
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
    /// What the credentials it stores are hashed and derived with (see [`credentials`]): never
    /// in the database itself.
    key: std::sync::Arc<CredentialKey>,
    /// Whether the key is the lab's own, given to the server (a key file named, or the
    /// environment), rather than one made beside the database or for this process: only then
    /// are the studies' pseudonym keys derived from it.
    lab_key: bool,
    /// What time it is for this store ([`Store::with_clock`]).
    clock: Clock,
}

/// How long [`Store::open`] waits for a PostgreSQL server to answer: sqlx's own default (30 s,
/// and longer while TCP retries) left a mistyped host silent for up to a minute.
pub const CONNECT_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(10);

/// A database URL fit to print or log: a password in the credentials (`user:PASSWORD@`) or in a
/// query parameter (`?password=`, `sslpassword=`, any key that names one) replaced by `***`.
pub fn redacted(url: &str) -> String {
    let (head, query) = match url.split_once('?') {
        Some((h, q)) => (h, Some(q)),
        None => (url, None),
    };
    let mut out = match head.split_once("://") {
        Some((scheme, rest)) => {
            // The credentials end at the last `@` before the host's path.
            let authority_end = rest.find('/').unwrap_or(rest.len());
            match rest[..authority_end].rfind('@').and_then(|at| rest[..at].split_once(':').map(|(u, _)| (u, at))) {
                Some((user, at)) => format!("{scheme}://{user}:***@{}", &rest[at + 1..]),
                None => head.to_string(),
            }
        }
        None => head.to_string(),
    };
    if let Some(q) = query {
        let params: Vec<String> = q
            .split('&')
            .map(|p| match p.split_once('=') {
                Some((k, _)) if k.to_ascii_lowercase().contains("pass") => format!("{k}=***"),
                _ => p.to_string(),
            })
            .collect();
        out.push('?');
        out.push_str(&params.join("&"));
    }
    out
}

/// Where a database URL points, `host:port` (the port as written, or PostgreSQL's 5432), with
/// nothing of the credentials.
fn host_and_port(url: &str) -> String {
    let rest = url.split_once("://").map_or(url, |(_, r)| r);
    let authority = &rest[..rest.find(['/', '?']).unwrap_or(rest.len())];
    let host = authority.rsplit_once('@').map_or(authority, |(_, h)| h);
    if host.contains(':') && !host.ends_with(']') { host.to_string() } else { format!("{host}:5432") }
}

impl Store {
    /// Connects to `url` (`sqlite://FILE` creates the file if missing, `sqlite::memory:` for a
    /// private in-memory database, `postgres://...`) and applies the migrations.
    pub async fn open(url: &str) -> Result<Store, StoreError> {
        Store::open_within(url, CONNECT_TIMEOUT).await
    }

    /// [`Store::open`], giving up on a PostgreSQL server that has not answered within `timeout`
    /// (a wrong host, a firewall that drops packets) with [`StoreError::Connect`].
    ///
    /// On PostgreSQL the migrator runs only when a migration the binary knows is missing from
    /// `_sqlx_migrations` (every one there, with its checksum: nothing to do), so a role that may
    /// not create tables opens a database its owner migrated (`attune migrate`); where it must
    /// run and that role may not, the error is a [`MigrationNeedsOwner`]. A database with a
    /// migration the binary does not know, or one that differs, is refused as sqlx refuses it.
    pub async fn open_within(url: &str, timeout: std::time::Duration) -> Result<Store, StoreError> {
        let (pool, backend) = Store::connect(url, timeout).await?;
        match backend {
            Backend::Sqlite => SQLITE_MIGRATIONS.run(&pool).await?,
            Backend::Postgres => {
                migrate::bring_up_to_date(&pool, backend).await?;
            }
        }
        Ok(Store::on(pool, backend))
    }

    /// A pool for `url`, and its backend; nothing migrated yet.
    async fn connect(url: &str, timeout: std::time::Duration) -> Result<(AnyPool, Backend), StoreError> {
        sqlx::any::install_default_drivers();
        let backend = if url.starts_with("sqlite:") {
            Backend::Sqlite
        } else if url.starts_with("postgres://") || url.starts_with("postgresql://") {
            Backend::Postgres
        } else {
            return Err(StoreError::UnsupportedUrl(redacted(url)));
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
                                // secure_delete: a deleted row's bytes are overwritten, not left in
                                // free pages (an erased participant must leave the file).
                                "PRAGMA journal_mode = WAL; PRAGMA synchronous = FULL; \
                                 PRAGMA foreign_keys = ON; PRAGMA busy_timeout = 10000; PRAGMA secure_delete = ON;",
                            )
                            .await?;
                            Ok(())
                        })
                    })
                    .connect(&url)
                    .await?
            }
            Backend::Postgres => AnyPoolOptions::new()
                .max_connections(16)
                .acquire_timeout(timeout)
                .connect(url)
                .await
                .map_err(|e| StoreError::Connect { at: host_and_port(url), why: e.to_string() })?,
        };
        Ok((pool, backend))
    }

    /// The store on `pool`, its schema up to date (SQLite's writes queued through one task).
    fn on(pool: AnyPool, backend: Backend) -> Store {
        let write_gate = (backend == Backend::Sqlite).then(|| std::sync::Arc::new(tokio::sync::Mutex::new(())));
        let batcher = write_gate.as_ref().map(|gate| {
            let (tx, rx) = tokio::sync::mpsc::channel(WRITE_QUEUE);
            tokio::spawn(run_batcher(pool.clone(), gate.clone(), rx));
            tx
        });
        Store {
            pool,
            backend,
            write_gate,
            batcher,
            key: std::sync::Arc::new(CredentialKey::ephemeral()),
            lab_key: false,
            clock: Clock::system(),
        }
    }

    /// This store, stamping and comparing times by `clock` rather than the system's.
    pub fn with_clock(self, clock: Clock) -> Store {
        Store { clock, ..self }
    }

    /// The store's clock, for whatever compares times with what it stamps.
    pub fn clock(&self) -> &Clock {
        &self.clock
    }

    /// Milliseconds since the Unix epoch, by the store's clock.
    pub fn now_ms(&self) -> i64 {
        self.clock.now_ms()
    }

    /// This store with the server's credential key instead of the ephemeral one [`Store::open`]
    /// gives (which suits tests and tools whose credentials need not outlive them); `lab_key`:
    /// the key is the lab's own, and the studies' pseudonym keys are derived from it. Resume
    /// codes stored as given before migration 0016 are hashed with it now, in one transaction.
    pub async fn keyed(self, key: CredentialKey, lab_key: bool) -> Result<Store, StoreError> {
        let store = Store { key: std::sync::Arc::new(key), lab_key, ..self };
        store.seal_legacy_resume_codes().await?;
        Ok(store)
    }

    /// The pseudonym key of study row `study` derived from the lab's own key, if the server was
    /// given one (see [`Store::keyed`]); `None`: the study's key kept in the database is used.
    pub fn lab_pseudonym_key(&self, study: StudyId) -> Option<String> {
        self.lab_key.then(|| self.key.derive(credentials::Purpose::PseudonymKey, &study.to_string()))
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
}
