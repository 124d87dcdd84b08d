//! The flight log against real SQLite files: round trip, time windows, CSV export,
//! persistence across reopen, and the writer's never-blocking drop accounting.

// Helpers in this file are test code too (allow-unwrap-in-tests covers only #[test] fns).
#![allow(clippy::unwrap_used)]

use cloudpilot::store::writer::run_writer;
use cloudpilot::store::{
    Event, Horizon, LogRecord, LogWriter, NewFlight, Sample, Store, WriterSettings,
};

fn sample(flight_id: i64, i: usize) -> Sample {
    let t = i as f64 * 0.1;
    Sample {
        flight_id,
        t_secs: t,
        x: 0.5 * t.cos(),
        y: 0.5 * t.sin(),
        vx: -0.05 * (t + 0.05).sin(),
        vy: 0.05 * t.cos(),
        ux: 0.1 + t,
        uy: -0.2,
        tau_u_secs: (i > 0).then_some(0.05 * i as f64),
        tau_d_secs: None,
        desired_x: 0.5,
        desired_y: t / 3.0,
    }
}

fn new_flight(uav: &str) -> NewFlight {
    NewFlight {
        uav_id: uav.into(),
        started_at_unix_ms: 1_700_000_000_000,
        model: "nominal".into(),
        settings: serde_json::json!({ "horizon": 20, "dt_secs": 0.1 }),
    }
}

#[tokio::test]
async fn flights_round_trip_through_a_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("log.db");
    let store = Store::open(&path).await.unwrap();
    assert_eq!(store.journal_mode().await.unwrap(), "wal");
    let f1 = store.create_flight(&new_flight("a")).await.unwrap();
    let f2 = store.create_flight(&new_flight("b")).await.unwrap();
    let (log, task) = LogWriter::spawn(
        store.clone(),
        WriterSettings {
            queue_capacity: 1000,
            max_batch: 7,
            ..WriterSettings::default()
        },
    );
    let samples: Vec<Sample> = (0..50).map(|i| sample(f1, i)).collect();
    for s in &samples {
        assert!(log.log(LogRecord::Sample(*s)));
        assert!(log.log(LogRecord::Sample(sample(f2, 0))));
    }
    let horizon = Horizon {
        flight_id: f1,
        t_secs: 0.3,
        seq: 4,
        inputs: vec![[0.1, 0.2], [0.3, -0.4]],
        predicted: vec![[1.0, 2.0, 3.0, 4.0], [5.0, 6.0, 7.0, 8.0]],
    };
    let event = Event {
        flight_id: f1,
        t_secs: 1.0,
        kind: "command".into(),
        detail: serde_json::json!({ "command": "land" }),
    };
    assert!(log.log(LogRecord::Horizon(horizon.clone())));
    assert!(log.log(LogRecord::Event(event.clone())));
    log.flush().await.unwrap();
    assert_eq!(log.written(), 102);
    assert_eq!((log.dropped(), log.failed()), (0, 0));

    assert_eq!(store.samples(f1, None, None).await.unwrap(), samples);
    let window = store.samples(f1, Some(1.0), Some(2.0)).await.unwrap();
    let expected: Vec<Sample> = samples
        .iter()
        .copied()
        .filter(|s| s.t_secs >= 1.0 && s.t_secs <= 2.0)
        .collect();
    assert_eq!(window, expected);
    assert_eq!(window.len(), 11);
    assert_eq!(store.horizons(f1).await.unwrap(), vec![horizon]);
    assert_eq!(store.events(f1).await.unwrap(), vec![event]);

    // The CSV, built independently from the samples.
    let mut csv = String::from("t,x,y,vx,vy,ux,uy\n");
    for s in &samples {
        csv += &format!(
            "{},{},{},{},{},{},{}\n",
            s.t_secs, s.x, s.y, s.vx, s.vy, s.ux, s.uy
        );
    }
    assert_eq!(store.export_csv(f1).await.unwrap(), csv);
    // And it reads back to the stored numbers exactly.
    let row3: Vec<f64> = csv
        .lines()
        .nth(4)
        .unwrap()
        .split(',')
        .map(|v| v.parse().unwrap())
        .collect();
    assert_eq!(
        row3,
        vec![
            samples[3].t_secs,
            samples[3].x,
            samples[3].y,
            samples[3].vx,
            samples[3].vy,
            samples[3].ux,
            samples[3].uy
        ]
    );

    store.end_flight(f1, 1_700_000_060_000).await.unwrap();
    drop(log);
    task.await.unwrap();
    store.close().await;

    // A restarted service sees the same flights.
    let reopened = Store::open(&path).await.unwrap();
    let flights = reopened.list_flights().await.unwrap();
    assert_eq!(
        flights.iter().map(|f| f.id).collect::<Vec<_>>(),
        vec![f2, f1]
    );
    let f = reopened.get_flight(f1).await.unwrap().unwrap();
    assert_eq!(
        (f.uav_id.as_str(), f.sample_count, f.ended_at_unix_ms),
        ("a", 50, Some(1_700_000_060_000))
    );
    assert_eq!(f.settings["horizon"], 20);
    assert_eq!(
        reopened.get_flight(f2).await.unwrap().unwrap().sample_count,
        50
    );
    assert!(reopened.get_flight(999).await.unwrap().is_none());
}

#[tokio::test]
async fn a_full_queue_drops_and_counts_instead_of_blocking() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path().join("log.db")).await.unwrap();
    let flight = store.create_flight(&new_flight("a")).await.unwrap();
    // No writer drains the queue yet: it fills after 4 records. `log` is a plain
    // (non-async) call, so it cannot wait for space; it must refuse and count.
    let (log, queue) = LogWriter::channel(WriterSettings {
        queue_capacity: 4,
        max_batch: 512,
        ..WriterSettings::default()
    });
    let accepted: Vec<bool> = (0..10)
        .map(|i| log.log(LogRecord::Sample(sample(flight, i))))
        .collect();
    assert_eq!(
        accepted,
        [
            true, true, true, true, false, false, false, false, false, false
        ]
    );
    assert_eq!(log.dropped(), 6);

    let task = tokio::spawn(run_writer(store.clone(), queue));
    log.flush().await.unwrap();
    let stored = store.samples(flight, None, None).await.unwrap();
    assert_eq!(
        stored,
        (0..4).map(|i| sample(flight, i)).collect::<Vec<_>>()
    );
    assert_eq!((log.written(), log.dropped()), (4, 6));
    drop(log);
    task.await.unwrap();
}

#[tokio::test]
async fn a_non_finite_sample_is_refused_without_losing_its_batch() {
    let store = Store::open_in_memory().await.unwrap();
    let flight = store.create_flight(&new_flight("a")).await.unwrap();
    let (log, task) = LogWriter::spawn(store.clone(), WriterSettings::default());
    let mut bad = sample(flight, 1);
    bad.vx = f64::NAN;
    assert!(log.log(LogRecord::Sample(sample(flight, 0))));
    assert!(!log.log(LogRecord::Sample(bad)));
    assert!(log.log(LogRecord::Sample(sample(flight, 2))));
    log.flush().await.unwrap();
    assert_eq!(log.failed(), 1);
    let t: Vec<f64> = store
        .samples(flight, None, None)
        .await
        .unwrap()
        .iter()
        .map(|s| s.t_secs)
        .collect();
    assert_eq!(t, vec![0.0, 0.2]);
    drop(log);
    task.await.unwrap();
}

/// Holds the database's write lock from another connection: the disk is stalled for
/// the writer until [`release`] (SQLite's busy wait, then the writer's retries).
async fn stall(path: &std::path::Path) -> sqlx::SqliteConnection {
    use sqlx::Connection;
    let url = format!("sqlite://{}", path.display());
    let mut other = sqlx::SqliteConnection::connect(&url).await.unwrap();
    sqlx::query("BEGIN EXCLUSIVE")
        .execute(&mut other)
        .await
        .unwrap();
    other
}

async fn release(mut other: sqlx::SqliteConnection) {
    use sqlx::Connection;
    sqlx::query("COMMIT").execute(&mut other).await.unwrap();
    other.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_throttled_writer_loses_no_row_of_a_fleet_larger_than_its_queue() {
    const FLEET: usize = 60;
    const ROUNDS: usize = 30;
    const ROWS_PER_ROUND: usize = 4;
    const QUEUE: usize = 256;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("log.db");
    let store = Store::open(&path).await.unwrap();
    let mut flights = Vec::new();
    for n in 0..FLEET {
        flights.push(
            store
                .create_flight(&new_flight(&format!("u{n}")))
                .await
                .unwrap(),
        );
    }
    let (log, task) = LogWriter::spawn(
        store.clone(),
        WriterSettings {
            queue_capacity: QUEUE,
            ..WriterSettings::default()
        },
    );
    // Every round the disk stalls while each UAV logs a few rows (a round's rows fit
    // the queue), then it catches up. Over the run the fleet logs many times what
    // the queue holds, and the writer's batches and busy retries keep every row.
    const { assert!(FLEET * ROWS_PER_ROUND < QUEUE && FLEET * ROWS_PER_ROUND * ROUNDS > 20 * QUEUE) };
    for round in 0..ROUNDS {
        let lock = stall(&path).await;
        for k in 0..ROWS_PER_ROUND {
            for &f in &flights {
                assert!(log.log(LogRecord::Sample(sample(f, round * ROWS_PER_ROUND + k))));
            }
        }
        release(lock).await;
        log.flush().await.unwrap();
    }
    let rows = (FLEET * ROUNDS * ROWS_PER_ROUND) as u64;
    assert_eq!((log.written(), log.dropped(), log.failed()), (rows, 0, 0));
    for &f in &flights {
        let stored = store.samples(f, None, None).await.unwrap();
        let expected: Vec<Sample> = (0..ROUNDS * ROWS_PER_ROUND).map(|i| sample(f, i)).collect();
        assert_eq!(stored, expected, "flight {f}");
    }
    drop(log);
    task.await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_writer_that_cannot_keep_up_raises_the_dropped_rows_alarm() {
    use cloudpilot::service::faults::{FaultKind, Faults, watch_log_writer};
    const QUEUE: usize = 64;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("log.db");
    let store = Store::open(&path).await.unwrap();
    let flight = store.create_flight(&new_flight("a")).await.unwrap();
    // The writer holds at most one batch of 16 while the disk is stalled.
    let (log, task) = LogWriter::spawn(
        store.clone(),
        WriterSettings {
            queue_capacity: QUEUE,
            max_batch: 16,
            ..WriterSettings::default()
        },
    );
    let (announced_tx, mut announced) = tokio::sync::mpsc::unbounded_channel();
    let faults = Faults::new(move |f| {
        let _ = announced_tx.send(f.clone());
    });
    let cancel = tokio_util::sync::CancellationToken::new();
    let watch = tokio::spawn(watch_log_writer(
        log.clone(),
        faults.clone(),
        std::time::Duration::from_millis(20),
        cancel.clone(),
    ));
    // The disk stalls while more rows come than the queue (and the one batch the
    // writer holds) can take: the rest are dropped, counted and announced.
    let lock = stall(&path).await;
    let accepted = (0..4 * QUEUE)
        .filter(|&i| log.log(LogRecord::Sample(sample(flight, i))))
        .count();
    assert!(accepted < 4 * QUEUE, "all {accepted} rows accepted");
    let dropped = log.dropped();
    assert_eq!(dropped as usize, 4 * QUEUE - accepted);
    let fault = announced.recv().await.unwrap();
    assert_eq!(fault.kind, FaultKind::LogDropped, "{fault:?}");
    assert!(
        fault
            .detail
            .contains(&format!("{dropped} flight-log records dropped")),
        "{}",
        fault.detail
    );
    let (total, recent) = faults.snapshot();
    assert_eq!((total, recent[0].kind), (1, FaultKind::LogDropped));
    // What was accepted is written once the disk is back.
    release(lock).await;
    log.flush().await.unwrap();
    assert_eq!(log.written() as usize, accepted);
    assert_eq!(
        store.samples(flight, None, None).await.unwrap().len(),
        accepted
    );
    cancel.cancel();
    watch.await.unwrap();
    drop(log);
    task.await.unwrap();
}

#[tokio::test]
async fn horizons_are_stored_as_f64_blobs_and_rows_from_before_still_read() {
    use sqlx::Connection;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("log.db");
    let store = Store::open(&path).await.unwrap();
    let flight = store.create_flight(&new_flight("a")).await.unwrap();
    // Values a text round trip or a narrower float would change.
    let awkward = [
        0.1,
        0.1 + 0.2,
        -0.0,
        1e-300,
        f64::MAX,
        f64::MIN_POSITIVE / 3.0,
    ];
    let horizon = Horizon {
        flight_id: flight,
        t_secs: 0.3,
        seq: 4,
        inputs: awkward.chunks(2).map(|c| [c[0], c[1]]).collect(),
        predicted: vec![[awkward[0], awkward[1], awkward[2], awkward[3]]; 3],
    };
    let (log, task) = LogWriter::spawn(store.clone(), WriterSettings::default());
    assert!(log.log(LogRecord::Horizon(horizon.clone())));
    log.flush().await.unwrap();
    drop(log);
    task.await.unwrap();

    let bits = |h: &Horizon| {
        let i: Vec<u64> = h.inputs.iter().flatten().map(|v| v.to_bits()).collect();
        let p: Vec<u64> = h.predicted.iter().flatten().map(|v| v.to_bits()).collect();
        (i, p)
    };
    let read = store.horizons(flight).await.unwrap();
    assert_eq!(read.len(), 1);
    assert_eq!(
        bits(&read[0]),
        bits(&horizon),
        "every bit back, -0.0 included"
    );

    // What SQLite holds, read by SQLite itself: BLOBs of 16 and 32 bytes per step,
    // little-endian IEEE 754 (0.1 is 0x3FB999999999999A).
    let mut raw = sqlx::SqliteConnection::connect(&format!("sqlite://{}", path.display()))
        .await
        .unwrap();
    let (kind, inputs_len, predicted_len, encoding, first): (String, i64, i64, i64, String) =
        sqlx::query_as(
            "SELECT typeof(inputs), length(inputs), length(predicted), encoding,
                    hex(substr(inputs, 1, 8)) FROM horizons",
        )
        .fetch_one(&mut raw)
        .await
        .unwrap();
    assert_eq!(kind, "blob");
    assert_eq!((inputs_len, predicted_len), (3 * 16, 3 * 32));
    assert_eq!(encoding, 1);
    assert_eq!(first, "9A9999999999B93F");

    // A row as written before migration 0011: JSON text, `encoding` at its default.
    sqlx::query(
        "INSERT INTO horizons (flight_id, t_secs, seq, inputs, predicted)
         VALUES (?1, 0.5, 5, '[[0.1,0.2]]', '[[1.0,2.0,3.0,4.0]]')",
    )
    .bind(flight)
    .execute(&mut raw)
    .await
    .unwrap();
    let read = store.horizons(flight).await.unwrap();
    assert_eq!(read.len(), 2);
    assert_eq!(read[1].inputs, vec![[0.1, 0.2]]);
    assert_eq!(read[1].predicted, vec![[1.0, 2.0, 3.0, 4.0]]);

    // A BLOB that is not a whole number of steps is a corrupt row, said so.
    sqlx::query(
        "INSERT INTO horizons (flight_id, t_secs, seq, inputs, predicted, encoding)
         VALUES (?1, 0.7, 6, x'00010203040506', x'', 1)",
    )
    .bind(flight)
    .execute(&mut raw)
    .await
    .unwrap();
    let err = store.horizons(flight).await.unwrap_err();
    assert!(err.to_string().contains("`inputs`"), "{err}");
    raw.close().await.unwrap();
    store.close().await;
}
