//! Live GP learning: background refits of each session's residual GP, swapped in
//! between two ticks.
//!
//! Each session owns a [`GpLearner`]: the measured telemetry window
//! ([`OnlineData`], pure core) and at most one refit in flight. A due refit snapshots
//! the window's training pairs and runs on the shared [`RefitPool`] — a few plain
//! worker threads, so a fit (up to a second of CPU) never holds a tokio worker or the
//! blocking pool the MPC solves run on. The fitted model comes back through a channel
//! the session polls at its next tick; the session task, the only owner of the
//! session, installs it with `Session::set_model`, so a tick always plans with one
//! whole model (the swap is atomic with respect to planning). A full pool means the
//! refit is skipped and retried when next due; nothing waits.
//!
//! A refit is swapped in only if it predicts better than the model flying: the refit
//! procedure is first run on the window without its newest block and compared with
//! the current model on that block by the adoption gate (`ncs::learning`,
//! `model::adoption`); only if it passes is the GP refitted on the whole window and
//! installed. A refit that fails is reported as rejected, with the reason, and the
//! session keeps its model.
//!
//! Turning learning off drops the refit in flight (its result is ignored) and flies
//! the base model again; turning it on refits as soon as the window holds
//! `min_secs` of data (the window is filled whether or not learning is on).

use std::sync::mpsc::{Receiver, SyncSender, TryRecvError, sync_channel};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use serde::Serialize;

use crate::core::nanos_to_secs;
use crate::model::Dynamics;
use crate::model::adoption::{Adoption, compare_on_held_out};
use crate::model::gp::training::fit_residual_gp;
use crate::model::learned::LearnedModel;
use crate::model::{Input, State};
use crate::ncs::learning::{OnlineData, OnlineSettings};
use crate::ncs::session_events::LogSample;

type Job = Box<dyn FnOnce() + Send>;

/// A fixed set of worker threads running GP fits.
pub struct RefitPool {
    tx: SyncSender<Job>,
    workers: usize,
}

impl std::fmt::Debug for RefitPool {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RefitPool")
            .field("workers", &self.workers)
            .finish()
    }
}

/// The pool's queue was full; try again later.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PoolBusy;

impl RefitPool {
    /// `workers` threads (≥ 1) and room for `queue` waiting fits. The threads end when
    /// the pool is dropped and the queue is drained.
    pub fn new(workers: usize, queue: usize) -> std::io::Result<Arc<Self>> {
        let workers = workers.max(1);
        let (tx, rx) = sync_channel::<Job>(queue);
        let rx = Arc::new(Mutex::new(rx));
        for i in 0..workers {
            let rx = Arc::clone(&rx);
            std::thread::Builder::new()
                .name(format!("gp-refit-{i}"))
                .spawn(move || {
                    loop {
                        // Hold the lock only to take a job, not while running it.
                        let job = match rx.lock() {
                            Ok(guard) => guard.recv(),
                            Err(_) => return,
                        };
                        match job {
                            Ok(job) => job(),
                            Err(_) => return,
                        }
                    }
                })?;
        }
        Ok(Arc::new(Self { tx, workers }))
    }

    fn submit(&self, job: Job) -> Result<(), PoolBusy> {
        self.tx.try_send(job).map_err(|_| PoolBusy)
    }
}

/// Live-learning configuration shared by every session of a server.
#[derive(Debug, Clone)]
pub struct LearningConfig {
    /// Window, schedule and fit settings.
    pub settings: OnlineSettings,
    /// Where fits run.
    pub pool: Arc<RefitPool>,
    /// Whether new sessions start with learning on.
    pub start_enabled: bool,
}

/// What the last refit did, for events and status.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RefitReport {
    /// Whether the refit was swapped in.
    pub adopted: bool,
    /// The gate's decision on the held-out block.
    pub adoption: Adoption,
    /// Training pairs (model steps) the fit used: the whole window if adopted, the
    /// window without the held-out block if rejected.
    pub pairs: usize,
    /// Inducing inputs.
    pub inducing: usize,
    /// Wall-clock time of the fit, s.
    pub fit_secs: f64,
    /// Telemetry time span the pairs came from, s.
    pub span_secs: f64,
}

/// What [`GpLearner::poll`] found.
pub enum LearnerEvent {
    /// A refit finished: fly this model from now on.
    Installed {
        /// Base + the new GP.
        model: Arc<dyn Dynamics>,
        /// How the fit went.
        report: RefitReport,
    },
    /// A refit did not predict the held-out block better than the model flying; that
    /// model stays.
    Rejected {
        /// The gate's numbers and reason.
        report: RefitReport,
    },
    /// A refit failed; the model in use stays.
    Failed {
        /// Why.
        reason: String,
    },
}

/// A finished refit: the model to install (if adopted) and its report.
type FitResult = Result<(Option<LearnedModel>, RefitReport), String>;

/// One session's learner (see the module docs).
pub struct GpLearner {
    config: LearningConfig,
    base: Arc<dyn Dynamics>,
    /// The model flying, the one a refit must beat.
    current: Arc<dyn Dynamics>,
    data: OnlineData,
    enabled: bool,
    pending: Option<Receiver<FitResult>>,
    last: Option<RefitReport>,
    refits: u64,
    refits_rejected: u64,
    rejected: u64,
}

impl GpLearner {
    /// A learner refitting residuals against `base`.
    pub fn new(config: LearningConfig, base: Arc<dyn Dynamics>) -> Result<Self, String> {
        let data = OnlineData::new(config.settings).map_err(|e| e.to_string())?;
        Ok(Self {
            enabled: config.start_enabled,
            config,
            current: Arc::clone(&base),
            base,
            data,
            pending: None,
            last: None,
            refits: 0,
            refits_rejected: 0,
            rejected: 0,
        })
    }

    /// Whether learning is on.
    pub fn enabled(&self) -> bool {
        self.enabled
    }

    /// The window, schedule and fit settings.
    pub fn settings(&self) -> &OnlineSettings {
        &self.config.settings
    }

    /// The base model (what flies when learning is off).
    pub fn base(&self) -> &Arc<dyn Dynamics> {
        &self.base
    }

    /// The last refit that finished, adopted or rejected.
    pub fn last_refit(&self) -> Option<&RefitReport> {
        self.last.as_ref()
    }

    /// Refits that were rejected by the gate so far.
    pub fn refits_rejected(&self) -> u64 {
        self.refits_rejected
    }

    /// Adopted (installed) refits so far.
    pub fn refits(&self) -> u64 {
        self.refits
    }

    /// Samples refused (non-finite, duplicate or reordered).
    pub fn rejected(&self) -> u64 {
        self.rejected
    }

    /// A measured sample: the state at `t_secs` of the UAV's clock and the input it
    /// applied from then on.
    pub fn observe(&mut self, t_secs: f64, state: State, input: Input) {
        if self.data.push(t_secs, state, input).is_err() {
            self.rejected += 1;
        }
    }

    /// A session's log sample: its state and mean applied input, on the UAV's clock
    /// (which, unlike the server-clock placement, does not move with the offset estimate).
    pub fn on_sample(&mut self, sample: &LogSample) {
        self.observe(
            nanos_to_secs(sample.stamp_uav_nanos),
            State::from(sample.state),
            Input::from(sample.input),
        );
    }

    /// Turns learning on or off. Off drops any refit in flight.
    pub fn set_enabled(&mut self, enabled: bool) {
        if enabled && !self.enabled {
            self.data.reset_schedule();
        }
        if !enabled {
            self.pending = None;
        }
        if enabled != self.enabled {
            // Either way the base flies now (the caller restores it when turning off).
            self.current = Arc::clone(&self.base);
        }
        self.enabled = enabled;
    }

    /// Collects a finished refit, then starts the next one if it is due. Call once per
    /// tick; never blocks.
    pub fn poll(&mut self) -> Option<LearnerEvent> {
        let event = match self.pending.as_ref().map(Receiver::try_recv) {
            Some(Ok(Ok((Some(model), report)))) => {
                self.pending = None;
                self.last = Some(report.clone());
                self.refits += 1;
                let model: Arc<dyn Dynamics> = Arc::new(model);
                self.current = Arc::clone(&model);
                Some(LearnerEvent::Installed { model, report })
            }
            Some(Ok(Ok((None, report)))) => {
                self.pending = None;
                self.last = Some(report.clone());
                self.refits_rejected += 1;
                Some(LearnerEvent::Rejected { report })
            }
            Some(Ok(Err(reason))) => {
                self.pending = None;
                Some(LearnerEvent::Failed { reason })
            }
            Some(Err(TryRecvError::Disconnected)) => {
                self.pending = None;
                Some(LearnerEvent::Failed {
                    reason: "the refit worker stopped".into(),
                })
            }
            Some(Err(TryRecvError::Empty)) | None => None,
        };
        if self.enabled && self.pending.is_none() && self.data.refit_due() {
            self.start();
        }
        event
    }

    fn start(&mut self) {
        let split = self
            .data
            .held_out_split(self.base.as_ref())
            .and_then(|split| Ok((split, self.data.training_data(self.base.as_ref())?)));
        let ((fit_part, held_out), all) = match split {
            Ok(d) => d,
            Err(e) => {
                tracing::warn!(error = %e, "could not build GP training data");
                self.data.mark_refit();
                return;
            }
        };
        let settings = self.config.settings;
        let base = Arc::clone(&self.base);
        let current = Arc::clone(&self.current);
        let span_secs = self.data.span_secs();
        let (tx, rx) = sync_channel(1);
        let job: Job = Box::new(move || {
            let started = Instant::now();
            let result = (|| -> Result<(Option<LearnedModel>, RefitReport), String> {
                let gp = |data| fit_residual_gp(data, &settings.gp).map_err(|e| e.to_string());
                let check = LearnedModel::new(Arc::clone(&base), Some(gp(&fit_part)?.gp));
                let adoption =
                    compare_on_held_out(current.as_ref(), &check, &held_out, &settings.adoption);
                let report = |adoption, pairs: usize| RefitReport {
                    adopted: false,
                    adoption,
                    pairs,
                    inducing: settings.gp.inducing.min(pairs),
                    fit_secs: started.elapsed().as_secs_f64(),
                    span_secs,
                };
                if !adoption.adopt {
                    return Ok((None, report(adoption, fit_part.len())));
                }
                // The procedure passed on data it had not seen: install it fitted on
                // the whole window, the newest block included.
                let model = LearnedModel::new(base, Some(gp(&all)?.gp));
                let mut report = report(adoption, all.len());
                report.adopted = true;
                Ok((Some(model), report))
            })();
            // The session may have turned learning off meanwhile: nobody listens.
            let _ = tx.send(result);
        });
        if self.config.pool.submit(job).is_ok() {
            self.pending = Some(rx);
            self.data.mark_refit();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::nominal::{NominalModel, NominalParams};

    fn learner(start_enabled: bool) -> GpLearner {
        let config = LearningConfig {
            settings: OnlineSettings {
                min_secs: 5.0,
                ..OnlineSettings::default()
            },
            pool: RefitPool::new(1, 4).unwrap(),
            start_enabled,
        };
        let base = NominalModel::new(NominalParams::default(), 0.1).unwrap();
        GpLearner::new(config, Arc::new(base)).unwrap()
    }

    /// 20 Hz samples of a plant whose velocity settles 30 % slower than the base
    /// model's (a hidden time constant), under a varying input.
    fn feed(l: &mut GpLearner, secs: f64) {
        let truth = NominalModel::new(
            NominalParams {
                tau_x_secs: 0.4,
                tau_y_secs: 0.4,
            },
            0.05,
        )
        .unwrap();
        let mut x = State::zeros();
        for k in 0..(secs * 20.0) as usize {
            let t = k as f64 * 0.05;
            let u = Input::new(0.5 * (0.7 * t).sin(), 0.4 * (0.45 * t).cos());
            l.observe(t, x, u);
            x = truth.step(&x, &u);
        }
    }

    /// 20 Hz samples from `from_secs` for `secs` of a plant with time constant `tau`
    /// from state `x`; returns the state reached.
    fn feed_plant(l: &mut GpLearner, from_secs: f64, secs: f64, tau: f64, mut x: State) -> State {
        let truth = NominalModel::new(
            NominalParams {
                tau_x_secs: tau,
                tau_y_secs: tau,
            },
            0.05,
        )
        .unwrap();
        for k in 0..(secs * 20.0).round() as usize {
            let t = from_secs + k as f64 * 0.05;
            let u = Input::new(0.5 * (0.7 * t).sin(), 0.4 * (0.45 * t).cos());
            l.observe(t, x, u);
            x = truth.step(&x, &u);
        }
        x
    }

    #[test]
    fn a_refit_the_newest_telemetry_contradicts_is_rejected_and_the_model_stays() {
        let mut l = learner(true);
        // 20 s of a slower plant, then the plant becomes the base model exactly: a GP of
        // the old regime predicts the newest block worse than the base flying now.
        let x = feed_plant(&mut l, 0.0, 20.0, 0.4, State::zeros());
        feed_plant(&mut l, 20.0, 6.5, 0.3, x);
        let LearnerEvent::Rejected { report } = wait_for_event(&mut l) else {
            panic!("a refit of the old regime was adopted");
        };
        assert!(!report.adopted && !report.adoption.adopt, "{report:?}");
        assert!(report.adoption.gain < 0.0, "{:?}", report.adoption);
        assert!(
            report.adoption.reason.starts_with("no better"),
            "{}",
            report.adoption.reason
        );
        assert!(report.adoption.windows >= 20, "{:?}", report.adoption);
        assert_eq!((l.refits(), l.refits_rejected()), (0, 1));
        assert_eq!(l.last_refit(), Some(&report));

        // The same flight without the change: the refit is adopted.
        let mut l = learner(true);
        feed_plant(&mut l, 0.0, 26.5, 0.4, State::zeros());
        let LearnerEvent::Installed { report, .. } = wait_for_event(&mut l) else {
            panic!("the refit was not installed");
        };
        assert!(
            report.adopted && report.adoption.p_value < 0.05,
            "{report:?}"
        );
        assert_eq!((l.refits(), l.refits_rejected()), (1, 0));
    }

    fn wait_for_event(l: &mut GpLearner) -> LearnerEvent {
        for _ in 0..600 {
            if let Some(e) = l.poll() {
                return e;
            }
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        panic!("no refit finished within 6 s");
    }

    #[test]
    fn a_refit_installs_a_model_that_predicts_the_plant_better() {
        let mut l = learner(true);
        feed(&mut l, 20.0);
        let LearnerEvent::Installed { model, report } = wait_for_event(&mut l) else {
            panic!("the refit failed");
        };
        assert!(report.pairs > 150, "{report:?}");
        assert_eq!(l.refits(), 1);
        // One-step velocity error on a fresh transition: learned ≪ base.
        let truth = NominalModel::new(
            NominalParams {
                tau_x_secs: 0.4,
                tau_y_secs: 0.4,
            },
            0.1,
        )
        .unwrap();
        let x = State::new(0.0, 0.0, 0.1, -0.2);
        let u = Input::new(0.4, 0.1);
        let want = truth.step(&x, &u);
        let base_err = (l.base().step(&x, &u) - want).norm();
        let gp_err = (model.step(&x, &u) - want).norm();
        assert!(gp_err < 0.2 * base_err, "gp {gp_err} vs base {base_err}");
        assert_eq!(model.name(), "nominal+gp");
    }

    #[test]
    fn nothing_is_fitted_while_learning_is_off_and_off_drops_the_refit() {
        let mut l = learner(false);
        feed(&mut l, 20.0);
        for _ in 0..20 {
            assert!(l.poll().is_none());
        }
        l.set_enabled(true);
        assert!(l.poll().is_none(), "the refit only starts here");
        l.set_enabled(false);
        std::thread::sleep(std::time::Duration::from_millis(1500));
        assert!(
            l.poll().is_none(),
            "a dropped refit must not install a model"
        );
        assert_eq!(l.refits(), 0);
    }

    #[test]
    fn bad_samples_are_counted_not_kept() {
        let mut l = learner(true);
        l.observe(1.0, State::zeros(), Input::zeros());
        l.observe(1.0, State::zeros(), Input::zeros());
        l.observe(2.0, State::new(f64::NAN, 0.0, 0.0, 0.0), Input::zeros());
        assert_eq!(l.rejected(), 2);
    }
}
