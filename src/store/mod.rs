//! The flight log: SQLite (WAL mode) through sqlx, with the schema in `migrations/`
//! (embedded with `sqlx::migrate!`, applied on open).
//!
//! - [`Store`]: open/migrate, create and end flights, and the read queries
//!   (flights, samples in a time window, horizons, events, CSV export).
//! - [`writer`]: the single writer task that batches inserts in transactions, fed by
//!   a bounded channel whose [`LogWriter::log`] never blocks (drops are counted).
//! - [`registry`]: the UAV registry (ids, hashed tokens, assignments, newest
//!   flight), read at start so registrations survive a restart.
//! - [`records`]: the row types; [`StoreError`]: the one error type.
//! - [`import`]: [`Store::import_flights`]: imported flights with their
//!   [`FlightSource`], all samples in one transaction, in batches.
//!
//! [`Store`] is the one surface the service talks to (flights, samples, registry):
//! another database would go behind the same methods.
//!
//! Queries are runtime-checked (`sqlx::query_as` + `FromRow`), so building needs no
//! `DATABASE_URL`.

mod db;
mod error;
pub mod import;
pub mod records;
pub mod registry;
pub mod writer;

pub use db::Store;
pub use error::StoreError;
pub use import::ImportedFlight;
pub use records::{Event, Flight, FlightSource, Horizon, NewFlight, Sample};
pub use registry::{UavRecord, UavRegistration};
pub use writer::{LogRecord, LogWriter, WriterSettings};
