//! The one error type of the store.

/// A storage failure.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// The URL names no supported database (the URL as given, its password redacted).
    #[error("unsupported database URL `{0}` (expected sqlite://FILE or postgres://...)")]
    UnsupportedUrl(String),
    /// The database server did not answer, or refused the connection.
    #[error("cannot connect to the database at {at}: {why}")]
    Connect {
        /// `host:port`.
        at: String,
        /// What the driver said.
        why: String,
    },
    /// The database could not be reached or a statement failed.
    #[error("database error: {0}")]
    Database(sqlx::Error),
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
    /// A stored record does not read back as what this server writes (a damaged database, or
    /// one written by something else).
    #[error("a stored record does not read back: {0}")]
    Corrupt(String),
    /// The study enrols no one else (its cap is reached, or it is closed).
    #[error("the study enrols no one else: {0}")]
    Full(String),
    /// The participant's part in the study has ended (they completed, declined, withdrew, ...):
    /// nothing more is stored for them. The database itself refuses (a trigger on every table
    /// that holds a participant's data), so a write that read their session before they ended
    /// cannot bring erased data back.
    #[error("the participant's part in the study has ended; nothing more is stored for them")]
    Ended,
}

/// What the end-of-participation triggers say when they refuse a write (see migration 0011).
const ENDED_MARK: &str = "attune: the participant's part in the study has ended";

impl From<sqlx::Error> for StoreError {
    fn from(e: sqlx::Error) -> StoreError {
        match &e {
            sqlx::Error::Database(db) if db.message().contains(ENDED_MARK) => StoreError::Ended,
            // SQLite's SQLITE_BUSY (and its extended codes, e.g. BUSY_SNAPSHOT; PostgreSQL's codes
            // are five characters): another process
            // held the write lock past the busy timeout, or a checkpoint was emptying the log
            // when this transaction wanted to write. Nothing was stored; a retry succeeds.
            sqlx::Error::Database(db)
                if db
                    .code()
                    .filter(|c| c.len() < 5)
                    .and_then(|c| c.parse::<i64>().ok())
                    .is_some_and(|c| c & 0xff == 5) =>
            {
                StoreError::Busy("the database was busy; nothing was stored: try again in a moment".into())
            }
            _ => StoreError::Database(e),
        }
    }
}
