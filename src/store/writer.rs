//! The single writer task: every insert of the flight log goes through one bounded
//! channel to one task that writes batches in transactions.
//!
//! Why one writer: SQLite serialises writers anyway, and one transaction per batch
//! (instead of one per row) is what makes 10 Hz × N UAVs cheap. Why `try_send`: the
//! callers are control loops, and a slow disk must never delay a control tick, so a
//! full queue drops the record and counts it ([`LogWriter::dropped`]).
//!
//! Flights start and end through the writer too ([`LogWriter::start_flight`],
//! [`LogWriter::end_flight`]), on a channel of their own that is never full (at most
//! a start and an end per session): a flight's id is allocated up front
//! ([`Store::allocate_flight_id`]), its row is written in the first transaction that
//! holds any of its records, ahead of them, so a slow or locked database delays the
//! flight's rows but loses none of them. A batch the database refuses because it is
//! busy or locked (another connection holding the write lock) is retried for up to
//! [`WriterSettings::retry_secs`].

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use sqlx::QueryBuilder;
use tokio::sync::{mpsc, oneshot};
use tokio::task::JoinHandle;

use super::db::{Store, insert_flight};
use super::error::StoreError;
use super::records::{Event, Horizon, HorizonEncoding, NewFlight, Sample, f64_le_blob};

/// One record for the flight log.
#[derive(Debug, Clone, PartialEq)]
pub enum LogRecord {
    /// A sample.
    Sample(Sample),
    /// A horizon sent to a UAV.
    Horizon(Horizon),
    /// An event.
    Event(Event),
}

/// Sizes of the writer's queue and batches.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WriterSettings {
    /// Records the queue holds before `log` starts dropping. Default 32 768: about
    /// 0.5 s of samples+horizons of 2 000 UAVs (30 rows/s each) if the disk stalls
    /// completely. The queue fills only while the writer lags; when it keeps up a
    /// record waits at most for the transaction in progress and its own.
    pub queue_capacity: usize,
    /// Largest number of records written in one transaction. Default 4096: a few
    /// tens of ms of multi-row inserts, so a crash loses well under 250 ms of rows.
    pub max_batch: usize,
    /// How long a batch refused with "database busy/locked" is retried, s. Default 60.
    pub retry_secs: f64,
}

impl Default for WriterSettings {
    fn default() -> Self {
        Self {
            queue_capacity: 32_768,
            max_batch: 4096,
            retry_secs: 60.0,
        }
    }
}

/// Rows per multi-row `INSERT` (at most 12 bound values each, far below SQLite's
/// limit of 32 766).
const ROWS_PER_STATEMENT: usize = 256;

enum WriterMsg {
    Record(LogRecord),
    Flush(oneshot::Sender<()>),
}

/// A flight's start or end, for the writer's own channel.
#[derive(Debug, Clone, PartialEq)]
enum FlightChange {
    Start { id: i64, flight: NewFlight },
    End { id: i64, ended_at_unix_ms: i64 },
}

#[derive(Debug, Default)]
struct Counters {
    dropped: AtomicU64,
    written: AtomicU64,
    failed: AtomicU64,
    last_error: std::sync::Mutex<Option<String>>,
}

/// The sending side of the flight log. Cheap to clone; the writer task ends when the
/// last clone is dropped, after writing everything queued.
#[derive(Debug, Clone)]
pub struct LogWriter {
    tx: mpsc::Sender<WriterMsg>,
    flights: mpsc::UnboundedSender<FlightChange>,
    counters: Arc<Counters>,
}

/// The receiving side, handed to [`run_writer`].
pub struct WriterQueue {
    rx: mpsc::Receiver<WriterMsg>,
    flights: mpsc::UnboundedReceiver<FlightChange>,
    counters: Arc<Counters>,
    max_batch: usize,
    retry: std::time::Duration,
}

/// The writer task has stopped (its queue is closed).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("the flight-log writer has stopped")]
pub struct WriterStopped;

impl LogWriter {
    /// A writer handle and its queue, without starting the task (tests use this to
    /// fill the queue before anything drains it).
    pub fn channel(settings: WriterSettings) -> (LogWriter, WriterQueue) {
        let (tx, rx) = mpsc::channel(settings.queue_capacity.max(1));
        let (flights_tx, flights_rx) = mpsc::unbounded_channel();
        let counters = Arc::new(Counters::default());
        let retry_secs = if settings.retry_secs.is_finite() {
            settings.retry_secs.clamp(0.0, 86_400.0)
        } else {
            0.0
        };
        (
            LogWriter {
                tx,
                flights: flights_tx,
                counters: counters.clone(),
            },
            WriterQueue {
                rx,
                flights: flights_rx,
                counters,
                max_batch: settings.max_batch.max(1),
                retry: std::time::Duration::from_secs_f64(retry_secs),
            },
        )
    }

    /// Starts the writer on a thread of its own (one of the current runtime's blocking
    /// threads, running a single-threaded runtime of its own), so that a busy service
    /// cannot delay its batches: on the shared runtime each of a batch's dozen awaits on
    /// SQLite's worker would queue behind every session's task, and under load a batch
    /// of 4096 rows would take seconds instead of tens of ms. The handle ends when the
    /// writer has written everything and every [`LogWriter`] is gone.
    pub fn spawn(store: Store, settings: WriterSettings) -> (LogWriter, JoinHandle<()>) {
        let (writer, queue) = Self::channel(settings);
        let counters = writer.counters.clone();
        let handle = tokio::task::spawn_blocking(move || {
            match tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
            {
                Ok(runtime) => runtime.block_on(run_writer(store, queue)),
                Err(e) => {
                    // Nothing drains the queue: every record is counted as dropped,
                    // which raises the dropped-rows fault.
                    tracing::error!(error = %e, "the flight-log writer could not start its runtime");
                    if let Ok(mut last) = counters.last_error.lock() {
                        *last = Some(format!("the writer could not start: {e}"));
                    }
                }
            }
        });
        (writer, handle)
    }

    /// Queues a record without ever waiting. Returns `false` (and counts a drop) if
    /// the queue is full or the writer has stopped.
    pub fn log(&self, record: LogRecord) -> bool {
        // SQLite stores NaN as NULL, which the NOT NULL columns refuse, and one bad
        // row would fail its whole batch: refuse it here instead.
        if let LogRecord::Sample(s) = &record
            && !sample_is_finite(s)
        {
            self.counters.failed.fetch_add(1, Ordering::Relaxed);
            return false;
        }
        match self.tx.try_send(WriterMsg::Record(record)) {
            Ok(()) => true,
            Err(_) => {
                self.counters.dropped.fetch_add(1, Ordering::Relaxed);
                false
            }
        }
    }

    /// Queues the start of flight `id` (from [`Store::allocate_flight_id`]); its row is
    /// written ahead of the flight's first records, and the UAV registry's row names
    /// it as the UAV's newest flight. Never waits and never drops; `false` if the
    /// writer has stopped.
    pub fn start_flight(&self, id: i64, flight: NewFlight) -> bool {
        self.flights
            .send(FlightChange::Start { id, flight })
            .is_ok()
    }

    /// Queues the end of flight `id`. Never waits and never drops; `false` if the
    /// writer has stopped.
    pub fn end_flight(&self, id: i64, ended_at_unix_ms: i64) -> bool {
        self.flights
            .send(FlightChange::End {
                id,
                ended_at_unix_ms,
            })
            .is_ok()
    }

    /// Waits until everything queued before this call has been written (or failed).
    /// Waits for queue space, so call it from shutdown paths, not control loops.
    pub async fn flush(&self) -> Result<(), WriterStopped> {
        let (done_tx, done_rx) = oneshot::channel();
        self.tx
            .send(WriterMsg::Flush(done_tx))
            .await
            .map_err(|_| WriterStopped)?;
        done_rx.await.map_err(|_| WriterStopped)
    }

    /// Records dropped because the queue was full (or the writer had stopped).
    pub fn dropped(&self) -> u64 {
        self.counters.dropped.load(Ordering::Relaxed)
    }

    /// Records written to the database.
    pub fn written(&self) -> u64 {
        self.counters.written.load(Ordering::Relaxed)
    }

    /// Why the last failed batch failed (the database's words), if one did.
    pub fn last_error(&self) -> Option<String> {
        self.counters.last_error.lock().ok().and_then(|e| e.clone())
    }

    /// Records lost because their batch's transaction failed, or refused because a
    /// sample held a non-finite number.
    pub fn failed(&self) -> u64 {
        self.counters.failed.load(Ordering::Relaxed)
    }
}

/// The writer task: drains the queue in batches of up to `max_batch` records, one
/// transaction per batch, until every [`LogWriter`] is dropped.
pub async fn run_writer(store: Store, mut queue: WriterQueue) {
    let mut batch: Vec<LogRecord> = Vec::with_capacity(queue.max_batch);
    let mut flushes: Vec<oneshot::Sender<()>> = Vec::new();
    let mut changes: Vec<FlightChange> = Vec::new();
    loop {
        tokio::select! {
            msg = queue.rx.recv() => match msg {
                Some(msg) => push(msg, &mut batch, &mut flushes),
                None => {
                    // Every handle is gone: write the last starts and ends, then stop.
                    while let Ok(change) = queue.flights.try_recv() {
                        changes.push(change);
                    }
                    if !changes.is_empty() {
                        write_with_retry(&store, &queue, &changes, &[]).await;
                    }
                    break;
                }
            },
            Some(change) = queue.flights.recv() => changes.push(change),
        }
        // Take whatever else is already queued, up to the batch size.
        while batch.len() < queue.max_batch {
            match queue.rx.try_recv() {
                Ok(msg) => push(msg, &mut batch, &mut flushes),
                Err(_) => break,
            }
        }
        // After the records: a record's flight start was queued before the record,
        // so it is taken now at the latest and written ahead of it.
        while let Ok(change) = queue.flights.try_recv() {
            changes.push(change);
        }
        if !batch.is_empty() || !changes.is_empty() {
            let n = batch.len() as u64;
            let started = std::time::Instant::now();
            let ok = write_with_retry(&store, &queue, &changes, &batch).await;
            tracing::debug!(
                records = n,
                flights = changes.len(),
                ms = started.elapsed().as_secs_f64() * 1e3,
                queued = queue.rx.len(),
                "flight-log batch written"
            );
            if ok {
                queue.counters.written.fetch_add(n, Ordering::Relaxed);
            } else {
                queue.counters.failed.fetch_add(n, Ordering::Relaxed);
            }
            batch.clear();
            changes.clear();
        }
        for done in flushes.drain(..) {
            // The flusher may have given up waiting; nothing to do then.
            let _ = done.send(());
        }
    }
}

fn sample_is_finite(s: &Sample) -> bool {
    [
        s.t_secs,
        s.x,
        s.y,
        s.vx,
        s.vy,
        s.ux,
        s.uy,
        s.desired_x,
        s.desired_y,
    ]
    .iter()
    .chain(s.tau_u_secs.iter())
    .chain(s.tau_d_secs.iter())
    .all(|v| v.is_finite())
}

fn push(msg: WriterMsg, batch: &mut Vec<LogRecord>, flushes: &mut Vec<oneshot::Sender<()>>) {
    match msg {
        WriterMsg::Record(r) => batch.push(r),
        WriterMsg::Flush(done) => flushes.push(done),
    }
}

/// Writes one batch, retrying while the database is busy or locked, up to the queue's
/// retry time; `false` if it failed (logged).
async fn write_with_retry(
    store: &Store,
    queue: &WriterQueue,
    changes: &[FlightChange],
    batch: &[LogRecord],
) -> bool {
    let deadline = tokio::time::Instant::now() + queue.retry;
    let mut wait = std::time::Duration::from_millis(50);
    loop {
        match write_batch(store, changes, batch).await {
            Ok(()) => return true,
            Err(e) if e.is_busy() && tokio::time::Instant::now() + wait < deadline => {
                tracing::warn!(error = %e, records = batch.len(), "flight-log batch waits: the database is busy");
                tokio::time::sleep(wait).await;
                wait = (wait * 2).min(std::time::Duration::from_secs(1));
            }
            Err(e) => {
                tracing::error!(error = %e, records = batch.len(), flights = changes.len(), "flight-log batch failed");
                if let Ok(mut last) = queue.counters.last_error.lock() {
                    *last = Some(e.to_string());
                }
                return false;
            }
        }
    }
}

async fn write_batch(
    store: &Store,
    changes: &[FlightChange],
    batch: &[LogRecord],
) -> Result<(), StoreError> {
    let mut tx = store.pool().begin().await?;
    for change in changes {
        match change {
            FlightChange::Start { id, flight } => {
                insert_flight(&mut *tx, *id, flight).await?;
                sqlx::query("UPDATE uavs SET last_flight_id = ?1, model = ?2 WHERE id = ?3")
                    .bind(id)
                    .bind(&flight.model)
                    .bind(&flight.uav_id)
                    .execute(&mut *tx)
                    .await?;
            }
            FlightChange::End {
                id,
                ended_at_unix_ms,
            } => {
                sqlx::query("UPDATE flights SET ended_at_unix_ms = ?1 WHERE id = ?2")
                    .bind(ended_at_unix_ms)
                    .bind(id)
                    .execute(&mut *tx)
                    .await?;
            }
        }
    }
    // Each table's rows in multi-row statements (in the batch's order within the
    // table): one statement per chunk instead of one round trip to SQLite per row.
    let mut samples = Vec::new();
    let mut horizons = Vec::new();
    let mut events = Vec::new();
    for record in batch {
        match record {
            LogRecord::Sample(s) => samples.push(s),
            LogRecord::Horizon(h) => horizons.push(h),
            LogRecord::Event(e) => events.push(e),
        }
    }
    for chunk in samples.chunks(ROWS_PER_STATEMENT) {
        let mut q = QueryBuilder::new(
            "INSERT INTO samples (flight_id, t_secs, x, y, vx, vy, ux, uy,
                                  tau_u_secs, tau_d_secs, desired_x, desired_y) ",
        );
        q.push_values(chunk, |mut row, s| {
            row.push_bind(s.flight_id)
                .push_bind(s.t_secs)
                .push_bind(s.x)
                .push_bind(s.y)
                .push_bind(s.vx)
                .push_bind(s.vy)
                .push_bind(s.ux)
                .push_bind(s.uy)
                .push_bind(s.tau_u_secs)
                .push_bind(s.tau_d_secs)
                .push_bind(s.desired_x)
                .push_bind(s.desired_y);
        });
        q.build().execute(&mut *tx).await?;
    }
    for chunk in horizons.chunks(ROWS_PER_STATEMENT) {
        let mut q = QueryBuilder::new(
            "INSERT INTO horizons (flight_id, t_secs, seq, inputs, predicted, encoding) ",
        );
        // Each BLOB is encoded straight into its bound value (a `Vec` moves in).
        q.push_values(chunk, |mut row, h| {
            row.push_bind(h.flight_id)
                .push_bind(h.t_secs)
                .push_bind(h.seq)
                .push_bind(f64_le_blob(&h.inputs))
                .push_bind(f64_le_blob(&h.predicted))
                .push_bind(HorizonEncoding::F64Le as i64);
        });
        q.build().execute(&mut *tx).await?;
    }
    for chunk in events.chunks(ROWS_PER_STATEMENT) {
        let mut q = QueryBuilder::new("INSERT INTO events (flight_id, t_secs, kind, detail) ");
        q.push_values(chunk, |mut row, e| {
            row.push_bind(e.flight_id)
                .push_bind(e.t_secs)
                .push_bind(e.kind.as_str())
                .push_bind(e.detail.to_string());
        });
        q.build().execute(&mut *tx).await?;
    }
    tx.commit().await?;
    Ok(())
}
