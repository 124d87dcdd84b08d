//! The flight log's one error type.

/// Errors from the flight log. Their messages may name SQLite internals, so the
/// service logs them and answers a generic 500.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// The database could not be opened or a query failed.
    #[error("database error: {0}")]
    Database(#[from] sqlx::Error),
    /// The schema migration failed.
    #[error("migration failed: {0}")]
    Migrate(#[from] sqlx::migrate::MigrateError),
    /// A JSON column held something that does not parse (a corrupted row).
    #[error("corrupt JSON in column `{column}`: {source}")]
    CorruptJson {
        /// The column.
        column: &'static str,
        /// The parse error.
        source: serde_json::Error,
    },
    /// A binary column held a value of the wrong length (a corrupted row).
    #[error("corrupt value in column `{column}`")]
    CorruptBlob {
        /// The column.
        column: &'static str,
    },
}

impl StoreError {
    /// Whether the database refused because another connection holds its lock
    /// (SQLite's `BUSY` or `LOCKED`, any extended code): worth retrying.
    pub fn is_busy(&self) -> bool {
        match self {
            StoreError::Database(sqlx::Error::Database(e)) => e
                .code()
                .and_then(|c| c.parse::<i64>().ok())
                .is_some_and(|c| matches!(c & 0xff, 5 | 6)),
            _ => false,
        }
    }
}
