//! The single writer task: every insert of the flight log goes through one bounded
//! channel to one task that writes batches in transactions.
//!
//! Why one writer: SQLite serialises writers anyway, and one transaction per batch
//! (instead of one per row) is what makes 10 Hz × N UAVs cheap. Why `try_send`: the
//! callers are control loops, and a slow disk must never delay a control tick, so a
//! full queue drops the record and counts it ([`LogWriter::dropped`]).

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use tokio::sync::{mpsc, oneshot};
use tokio::task::JoinHandle;

use super::db::Store;
use super::error::StoreError;
use super::records::{Event, Horizon, Sample};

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
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WriterSettings {
    /// Records the queue holds before `log` starts dropping. Default 8192: about
    /// 80 s of samples+horizons for 5 UAVs if the disk stalls completely.
    pub queue_capacity: usize,
    /// Largest number of records written in one transaction. Default 512.
    pub max_batch: usize,
}

impl Default for WriterSettings {
    fn default() -> Self {
        Self {
            queue_capacity: 8192,
            max_batch: 512,
        }
    }
}

enum WriterMsg {
    Record(LogRecord),
    Flush(oneshot::Sender<()>),
}

#[derive(Debug, Default)]
struct Counters {
    dropped: AtomicU64,
    written: AtomicU64,
    failed: AtomicU64,
}

/// The sending side of the flight log. Cheap to clone; the writer task ends when the
/// last clone is dropped, after writing everything queued.
#[derive(Debug, Clone)]
pub struct LogWriter {
    tx: mpsc::Sender<WriterMsg>,
    counters: Arc<Counters>,
}

/// The receiving side, handed to [`run_writer`].
pub struct WriterQueue {
    rx: mpsc::Receiver<WriterMsg>,
    counters: Arc<Counters>,
    max_batch: usize,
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
        let counters = Arc::new(Counters::default());
        (
            LogWriter {
                tx,
                counters: counters.clone(),
            },
            WriterQueue {
                rx,
                counters,
                max_batch: settings.max_batch.max(1),
            },
        )
    }

    /// Starts the writer task on the current tokio runtime.
    pub fn spawn(store: Store, settings: WriterSettings) -> (LogWriter, JoinHandle<()>) {
        let (writer, queue) = Self::channel(settings);
        let handle = tokio::spawn(run_writer(store, queue));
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
    loop {
        let Some(first) = queue.rx.recv().await else {
            break;
        };
        push(first, &mut batch, &mut flushes);
        // Take whatever else is already queued, up to the batch size.
        while batch.len() < queue.max_batch {
            match queue.rx.try_recv() {
                Ok(msg) => push(msg, &mut batch, &mut flushes),
                Err(_) => break,
            }
        }
        if !batch.is_empty() {
            let n = batch.len() as u64;
            match write_batch(&store, &batch).await {
                Ok(()) => queue.counters.written.fetch_add(n, Ordering::Relaxed),
                Err(e) => {
                    tracing::warn!(error = %e, records = n, "flight-log batch failed");
                    queue.counters.failed.fetch_add(n, Ordering::Relaxed)
                }
            };
            batch.clear();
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

async fn write_batch(store: &Store, batch: &[LogRecord]) -> Result<(), StoreError> {
    let mut tx = store.pool().begin().await?;
    for record in batch {
        match record {
            LogRecord::Sample(s) => {
                sqlx::query(
                    "INSERT INTO samples (flight_id, t_secs, x, y, vx, vy, ux, uy,
                                          tau_u_secs, tau_d_secs, desired_x, desired_y)
                     VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12)",
                )
                .bind(s.flight_id)
                .bind(s.t_secs)
                .bind(s.x)
                .bind(s.y)
                .bind(s.vx)
                .bind(s.vy)
                .bind(s.ux)
                .bind(s.uy)
                .bind(s.tau_u_secs)
                .bind(s.tau_d_secs)
                .bind(s.desired_x)
                .bind(s.desired_y)
                .execute(&mut *tx)
                .await?;
            }
            LogRecord::Horizon(h) => {
                let inputs =
                    serde_json::to_string(&h.inputs).map_err(|source| StoreError::CorruptJson {
                        column: "inputs",
                        source,
                    })?;
                let predicted = serde_json::to_string(&h.predicted).map_err(|source| {
                    StoreError::CorruptJson {
                        column: "predicted",
                        source,
                    }
                })?;
                sqlx::query(
                    "INSERT INTO horizons (flight_id, t_secs, seq, inputs, predicted)
                     VALUES (?1, ?2, ?3, ?4, ?5)",
                )
                .bind(h.flight_id)
                .bind(h.t_secs)
                .bind(h.seq)
                .bind(inputs)
                .bind(predicted)
                .execute(&mut *tx)
                .await?;
            }
            LogRecord::Event(e) => {
                sqlx::query(
                    "INSERT INTO events (flight_id, t_secs, kind, detail) VALUES (?1, ?2, ?3, ?4)",
                )
                .bind(e.flight_id)
                .bind(e.t_secs)
                .bind(&e.kind)
                .bind(e.detail.to_string())
                .execute(&mut *tx)
                .await?;
            }
        }
    }
    tx.commit().await?;
    Ok(())
}
