//! The [`Store`]: opening and migrating the database, creating and ending flights, and
//! the read queries.

use std::path::Path;
use std::str::FromStr;
use std::sync::Arc;
use std::sync::atomic::{AtomicI64, Ordering};
use std::time::Duration;

use sqlx::sqlite::{
    SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteSynchronous,
};

use super::error::StoreError;
use super::records::{self, Event, Flight, Horizon, NewFlight, Sample};

/// A handle to the flight-log database. Cheap to clone (it wraps a connection pool
/// and the flight-id counter every clone shares).
#[derive(Debug, Clone)]
pub struct Store {
    pool: SqlitePool,
    next_flight_id: Arc<AtomicI64>,
}

/// How long a connection waits for SQLite's write lock before failing, s. Writes
/// come from one writer task plus rare flight creation, so waits are short.
const BUSY_TIMEOUT_SECS: u64 = 5;

impl Store {
    /// Opens (creating if missing) the database file at `path`, switches it to WAL
    /// mode and applies the migrations.
    pub async fn open(path: impl AsRef<Path>) -> Result<Self, StoreError> {
        let options = SqliteConnectOptions::new()
            .filename(path)
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            // NORMAL is durable across application crashes in WAL mode; only a power
            // loss can lose the last transactions, which is fine for a flight log.
            .synchronous(SqliteSynchronous::Normal)
            .foreign_keys(true)
            .busy_timeout(Duration::from_secs(BUSY_TIMEOUT_SECS));
        Self::connect(options).await
    }

    /// Opens a private in-memory database (for tests and `--db :memory:`). One
    /// connection only: every in-memory connection would be its own database.
    pub async fn open_in_memory() -> Result<Self, StoreError> {
        let options = SqliteConnectOptions::from_str("sqlite::memory:")?.foreign_keys(true);
        let pool = SqlitePoolOptions::new()
            .max_connections(1)
            .min_connections(1)
            .idle_timeout(None)
            .max_lifetime(None)
            .connect_with(options)
            .await?;
        Self::ready(pool).await
    }

    async fn connect(options: SqliteConnectOptions) -> Result<Self, StoreError> {
        let pool = SqlitePoolOptions::new()
            .max_connections(4)
            .connect_with(options)
            .await?;
        Self::ready(pool).await
    }

    /// The SQLite journal mode in force (`"wal"` for a file database).
    pub async fn journal_mode(&self) -> Result<String, StoreError> {
        let (mode,): (String,) = sqlx::query_as("PRAGMA journal_mode")
            .fetch_one(&self.pool)
            .await?;
        Ok(mode)
    }

    /// Applies the migrations and reads where the flight ids continue.
    async fn ready(pool: SqlitePool) -> Result<Self, StoreError> {
        sqlx::migrate!("./migrations").run(&pool).await?;
        let (last,): (i64,) = sqlx::query_as("SELECT COALESCE(MAX(id), 0) FROM flights")
            .fetch_one(&pool)
            .await?;
        Ok(Self {
            pool,
            next_flight_id: Arc::new(AtomicI64::new(last + 1)),
        })
    }

    /// Closes the pool, waiting for connections to be returned.
    pub async fn close(&self) {
        self.pool.close().await;
    }

    /// A new flight id, without touching the database: a session starts recording at
    /// once and its flight row follows through the log writer
    /// ([`super::LogWriter::start_flight`]), so a slow database never delays control
    /// nor leaves a flight without an id. Ids are unique within this store; the store
    /// is the database's only writer.
    pub fn allocate_flight_id(&self) -> i64 {
        self.next_flight_id.fetch_add(1, Ordering::Relaxed)
    }

    /// Records the start of a flight now and returns its id.
    pub async fn create_flight(&self, flight: &NewFlight) -> Result<i64, StoreError> {
        let id = self.allocate_flight_id();
        insert_flight(&self.pool, id, flight).await?;
        Ok(id)
    }

    /// Records the end of a flight.
    pub async fn end_flight(
        &self,
        flight_id: i64,
        ended_at_unix_ms: i64,
    ) -> Result<(), StoreError> {
        sqlx::query("UPDATE flights SET ended_at_unix_ms = ?1 WHERE id = ?2")
            .bind(ended_at_unix_ms)
            .bind(flight_id)
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    /// All flights, newest first.
    pub async fn list_flights(&self) -> Result<Vec<Flight>, StoreError> {
        let rows: Vec<records::FlightRow> = sqlx::query_as(FLIGHT_SELECT_ORDERED)
            .fetch_all(&self.pool)
            .await?;
        rows.into_iter().map(Flight::try_from).collect()
    }

    /// One flight, or `None` if there is no flight with this id.
    pub async fn get_flight(&self, flight_id: i64) -> Result<Option<Flight>, StoreError> {
        let row: Option<records::FlightRow> = sqlx::query_as(
            "SELECT f.id, f.uav_id, f.started_at_unix_ms, f.ended_at_unix_ms, f.model, f.settings,
                    (SELECT COUNT(*) FROM samples s WHERE s.flight_id = f.id) AS sample_count,
                    f.source
             FROM flights f WHERE f.id = ?1",
        )
        .bind(flight_id)
        .fetch_optional(&self.pool)
        .await?;
        row.map(Flight::try_from).transpose()
    }

    /// A flight's samples with `from_secs <= t_secs <= to_secs`, in time order.
    /// `None` bounds are open.
    pub async fn samples(
        &self,
        flight_id: i64,
        from_secs: Option<f64>,
        to_secs: Option<f64>,
    ) -> Result<Vec<Sample>, StoreError> {
        let rows = sqlx::query_as(
            "SELECT flight_id, t_secs, x, y, vx, vy, ux, uy, tau_u_secs, tau_d_secs,
                    desired_x, desired_y
             FROM samples
             WHERE flight_id = ?1 AND t_secs >= ?2 AND t_secs <= ?3
             ORDER BY t_secs, rowid",
        )
        .bind(flight_id)
        .bind(from_secs.unwrap_or(f64::MIN))
        .bind(to_secs.unwrap_or(f64::MAX))
        .fetch_all(&self.pool)
        .await?;
        Ok(rows)
    }

    /// A flight's horizons, in time order.
    pub async fn horizons(&self, flight_id: i64) -> Result<Vec<Horizon>, StoreError> {
        let rows: Vec<records::HorizonRow> = sqlx::query_as(
            "SELECT flight_id, t_secs, seq, inputs, predicted, encoding FROM horizons
             WHERE flight_id = ?1 ORDER BY t_secs, rowid",
        )
        .bind(flight_id)
        .fetch_all(&self.pool)
        .await?;
        rows.into_iter().map(Horizon::try_from).collect()
    }

    /// A flight's events, in time order.
    pub async fn events(&self, flight_id: i64) -> Result<Vec<Event>, StoreError> {
        let rows: Vec<records::EventRow> = sqlx::query_as(
            "SELECT flight_id, t_secs, kind, detail FROM events
             WHERE flight_id = ?1 ORDER BY t_secs, rowid",
        )
        .bind(flight_id)
        .fetch_all(&self.pool)
        .await?;
        rows.into_iter().map(Event::try_from).collect()
    }

    /// A flight's samples in the flight CSV format (`t,x,y,vx,vy,ux,uy`, one row per
    /// sample, time in s since the flight started).
    pub async fn export_csv(&self, flight_id: i64) -> Result<String, StoreError> {
        let samples = self.samples(flight_id, None, None).await?;
        Ok(records::samples_to_csv(&samples))
    }

    /// The pool, for the writer task.
    pub(crate) fn pool(&self) -> &SqlitePool {
        &self.pool
    }
}

/// Inserts the row of flight `id` (on the pool or inside the writer's transaction).
pub(crate) async fn insert_flight<'e, E>(
    executor: E,
    id: i64,
    flight: &NewFlight,
) -> Result<(), StoreError>
where
    E: sqlx::Executor<'e, Database = sqlx::Sqlite>,
{
    sqlx::query(
        "INSERT INTO flights (id, uav_id, started_at_unix_ms, model, settings)
         VALUES (?1, ?2, ?3, ?4, ?5)",
    )
    .bind(id)
    .bind(&flight.uav_id)
    .bind(flight.started_at_unix_ms)
    .bind(&flight.model)
    .bind(flight.settings.to_string())
    .execute(executor)
    .await?;
    Ok(())
}

const FLIGHT_SELECT_ORDERED: &str =
    "SELECT f.id, f.uav_id, f.started_at_unix_ms, f.ended_at_unix_ms, f.model, f.settings,
            (SELECT COUNT(*) FROM samples s WHERE s.flight_id = f.id) AS sample_count,
            f.source
     FROM flights f ORDER BY f.id DESC";
