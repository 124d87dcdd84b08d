//! The one dedicated logger thread, fed by a [`queue`](super::queue) that never blocks.
//!
//! Why a thread of its own: rerun keeps the "current time" per thread, and tokio moves tasks
//! between worker threads, so logging from tasks would stamp data with another task's time.
//! And `RecordingStream::log` and its drop can block (back-pressure from a slow file or
//! network), which must never reach a control tick. So callers only `try_send`; this
//! thread owns the backend and is the only one that ever talks to rerun.

use std::sync::atomic::Ordering;
use std::sync::{Mutex, PoisonError};
use std::thread::JoinHandle;

use super::error::VizError;
use super::frame::{DesiredPath, UavFrame};
use super::queue::{self, DropSender};

/// What the logger thread does with the messages; the rerun one in production, a stalling
/// one in tests.
pub(crate) trait Backend: Send + 'static {
    /// Logs one frame.
    fn frame(&mut self, frame: UavFrame);
    /// Logs one desired path.
    fn desired_path(&mut self, path: DesiredPath);
    /// Writes out everything and closes; may block.
    fn finish(self) -> Result<(), VizError>;
}

/// A message to the logger thread.
#[derive(Debug)]
pub(crate) enum Msg {
    Frame(UavFrame),
    Path(DesiredPath),
    Shutdown,
}

/// The handle on a running logger thread. Dropping it shuts the thread down (blocking).
#[derive(Debug)]
pub(crate) struct LoggerThread {
    tx: DropSender<Msg>,
    /// `None` once shut down. A mutex (not `&mut self`) because the sink is shared behind an
    /// `Arc`; only `shutdown` takes it, never the logging path.
    handle: Mutex<Option<JoinHandle<Result<(), VizError>>>>,
}

impl LoggerThread {
    /// Starts the thread with a queue of `capacity` messages.
    pub(crate) fn spawn<B: Backend>(
        mut backend: B,
        capacity: usize,
        thread_name: &str,
    ) -> Result<Self, VizError> {
        let (tx, rx) = queue::bounded::<Msg>(capacity);
        let dropped = tx.counter();
        let handle = std::thread::Builder::new()
            .name(thread_name.to_owned())
            .spawn(move || {
                for msg in rx.iter() {
                    match msg {
                        Msg::Frame(frame) => backend.frame(frame),
                        Msg::Path(path) => backend.desired_path(path),
                        Msg::Shutdown => break,
                    }
                }
                // Whatever raced in behind the shutdown message is not logged: count it.
                let late = rx.try_iter().count() as u64;
                dropped.fetch_add(late, Ordering::Relaxed);
                // From here on senders see a closed queue (and count their drops) while
                // the backend flushes.
                drop(rx);
                backend.finish()
            })
            .map_err(VizError::Spawn)?;
        Ok(Self {
            tx,
            handle: Mutex::new(Some(handle)),
        })
    }

    /// Queues a message for the thread, or drops and counts it. Never blocks.
    pub(crate) fn offer(&self, msg: Msg) {
        self.tx.offer(msg);
    }

    /// Messages dropped so far (queue full, or thread gone).
    pub(crate) fn dropped(&self) -> u64 {
        self.tx.dropped()
    }

    /// Stops the thread after it has logged everything queued before this call, and waits
    /// for the backend to finish. Idempotent; only the first call reports the outcome.
    pub(crate) fn shutdown(&self) -> Result<(), VizError> {
        let handle = self
            .handle
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .take();
        let Some(handle) = handle else {
            return Ok(());
        };
        // Blocking is fine here (not a control path). It fails only if the thread has
        // already died, which `join` then reports.
        let _ = self.tx.send_blocking(Msg::Shutdown);
        handle.join().map_err(|_| VizError::LoggerPanicked)?
    }
}

impl Drop for LoggerThread {
    fn drop(&mut self) {
        // Errors are reported by an explicit `shutdown`; a drop can only make sure the file
        // is complete.
        let _ = self.shutdown();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::mpsc::{Receiver, Sender, channel};
    use std::sync::{Arc, Mutex};

    /// Blocks inside its first `frame` until released, and records what it logged.
    struct Stalling {
        entered: Sender<()>,
        release: Receiver<()>,
        stalled_once: bool,
        logged: Arc<Mutex<Vec<f64>>>,
        finished: Arc<Mutex<bool>>,
    }

    impl Backend for Stalling {
        fn frame(&mut self, frame: UavFrame) {
            if !self.stalled_once {
                self.stalled_once = true;
                self.entered.send(()).expect("test holds the receiver");
                self.release.recv().expect("test releases the backend");
            }
            self.logged.lock().expect("no panics").push(frame.t_secs);
        }
        fn desired_path(&mut self, _path: DesiredPath) {}
        fn finish(self) -> Result<(), VizError> {
            *self.finished.lock().expect("no panics") = true;
            Ok(())
        }
    }

    fn frame(t_secs: f64) -> UavFrame {
        UavFrame {
            uav_id: "a".to_owned(),
            t_secs,
            desired_xy: [0.0, 0.0],
            position_xy: [0.0, 0.0],
            horizon_xy: vec![],
            tau_u_secs: None,
            tau_d_secs: None,
            tracking_error_m: 0.0,
            failsafe: false,
        }
    }

    #[test]
    fn stalled_logger_makes_senders_drop_and_count_not_block() {
        let (entered_tx, entered_rx) = channel();
        let (release_tx, release_rx) = channel();
        let logged = Arc::new(Mutex::new(Vec::new()));
        let finished = Arc::new(Mutex::new(false));
        let backend = Stalling {
            entered: entered_tx,
            release: release_rx,
            stalled_once: false,
            logged: Arc::clone(&logged),
            finished: Arc::clone(&finished),
        };
        let capacity = 3;
        let logger = LoggerThread::spawn(backend, capacity, "viz-test").expect("spawn");

        // Frame 0 is taken by the thread, which then stalls inside the backend.
        logger.offer(Msg::Frame(frame(0.0)));
        entered_rx.recv().expect("backend entered");
        // The queue takes `capacity` more; the rest must be dropped, without blocking
        // (a blocking send would deadlock this test, since the backend is stalled).
        for i in 1..=10 {
            logger.offer(Msg::Frame(frame(f64::from(i))));
        }
        assert_eq!(logger.dropped(), 10 - capacity as u64);

        release_tx.send(()).expect("backend waits");
        logger.shutdown().expect("clean shutdown");
        assert_eq!(*logged.lock().expect("no panics"), [0.0, 1.0, 2.0, 3.0]);
        assert!(*finished.lock().expect("no panics"));

        // After shutdown, frames are dropped and counted too.
        logger.offer(Msg::Frame(frame(11.0)));
        assert_eq!(logger.dropped(), 10 - capacity as u64 + 1);
        // A second shutdown is a no-op.
        logger.shutdown().expect("idempotent");
    }
}
