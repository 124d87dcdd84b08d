//! [`RerunSink`]: streams [`UavFrame`]s and [`DesiredPath`]s to rerun (an `.rrd` file or a
//! running viewer) from one dedicated logger thread.
//!
//! # What is logged
//!
//! Every entity is under `uav/{id}/` (the id is one path part, escaped by rerun if it holds
//! `/` or spaces), on the timeline [`TIMELINE`] (a duration, seconds since the start of the
//! flight or the experiment's virtual time):
//!
//! | entity path | archetype | when |
//! |---|---|---|
//! | `uav/{id}/desired_path` | `LineStrips2D` | each [`DesiredPath`] |
//! | `uav/{id}/flown_path` | `LineStrips2D` (the whole track so far) | every `flown_path_every_n_frames` frames, and at shutdown |
//! | `uav/{id}/position` | `Points2D` (labelled with the id; red in failsafe) | each frame |
//! | `uav/{id}/reference` | `Points2D` (where the trajectory wants the UAV now) | each frame |
//! | `uav/{id}/horizon` | `LineStrips2D` (the predicted horizon X(k); empty if none) | each frame |
//! | `uav/{id}/tau_u_secs` | `Scalars` | each frame that has τu |
//! | `uav/{id}/tau_d_secs` | `Scalars` | each frame that has τd |
//! | `uav/{id}/tracking_error_m` | `Scalars` | each frame |
//! | `uav/{id}/failsafe` | `Scalars` (0 or 1) | each frame |

use std::collections::HashMap;
use std::time::Duration;

use re_sdk::{EntityPath, EntityPathPart, RecordingStream, RecordingStreamBuilder};
use re_sdk_types::archetypes::{LineStrips2D, Points2D, Scalars};
use re_sdk_types::components::Color;

use super::error::VizError;
use super::frame::{DesiredPath, UavFrame};
use super::logger::{Backend, LoggerThread, Msg};
use super::sink::VizSink;
use super::target::RerunTarget;

/// The name of the rerun timeline everything is logged on (a duration in seconds).
pub const TIMELINE: &str = "flight_time";

/// The rerun application id the recordings carry.
pub const APPLICATION_ID: &str = "cloudpilot";

/// Settings of a [`RerunSink`].
#[derive(Debug, Clone, PartialEq)]
pub struct RerunSettings {
    /// Messages the queue to the logger thread holds before new ones are dropped (and
    /// counted). A frame per UAV per tick: 8192 is ~80 s of 10 UAVs at 10 Hz.
    pub queue_capacity: usize,
    /// Points of each UAV's flown path kept (the oldest are forgotten), count.
    /// 6000 is 10 minutes at 10 Hz.
    pub flown_path_max_points: usize,
    /// The flown path is re-logged whole every this many frames of that UAV (it grows, so
    /// logging it every frame would make the file grow with the square of the flight).
    /// 5 is 2 Hz at 10 Hz frames; at least 1.
    pub flown_path_every_n_frames: u32,
    /// How long shutdown waits for rerun to take pending data, seconds (a viewer that has
    /// gone away would otherwise hold shutdown forever). Typical 10.
    pub flush_timeout_secs: f64,
}

impl Default for RerunSettings {
    fn default() -> Self {
        Self {
            queue_capacity: 8192,
            flown_path_max_points: 6000,
            flown_path_every_n_frames: 5,
            flush_timeout_secs: 10.0,
        }
    }
}

impl RerunSettings {
    /// Checks the settings once, before anything is opened.
    pub fn validate(&self) -> Result<(), VizError> {
        if self.queue_capacity == 0 {
            return Err(VizError::Settings(
                "queue_capacity must be at least 1".into(),
            ));
        }
        if self.flown_path_max_points < 2 {
            return Err(VizError::Settings(
                "flown_path_max_points must be at least 2 (a line needs two points)".into(),
            ));
        }
        if self.flown_path_every_n_frames == 0 {
            return Err(VizError::Settings(
                "flown_path_every_n_frames must be at least 1".into(),
            ));
        }
        if Duration::try_from_secs_f64(self.flush_timeout_secs).is_err() {
            return Err(VizError::Settings(format!(
                "flush_timeout_secs must be finite and >= 0, got {}",
                self.flush_timeout_secs
            )));
        }
        Ok(())
    }
}

/// A [`VizSink`] that streams to rerun from one dedicated thread.
///
/// `frame` and `desired_path` only `try_send` into a bounded queue: when the logger thread
/// falls behind, messages are dropped and counted ([`VizSink::dropped_messages`]), never
/// waited for. [`VizSink::shutdown`] (or drop) logs what is queued, flushes and closes the
/// file or connection, and joins the thread.
#[derive(Debug)]
pub struct RerunSink {
    target: RerunTarget,
    logger: LoggerThread,
}

impl RerunSink {
    /// Opens the stream (creates the file, or starts connecting to the viewer) and starts
    /// the logger thread. Fails on bad settings, a file that cannot be created, or a URL
    /// rerun refuses. Connecting does not wait for a viewer: rerun buffers until one answers.
    pub fn open(target: &RerunTarget, settings: RerunSettings) -> Result<Self, VizError> {
        settings.validate()?;
        let open_err = |err: re_sdk::RecordingStreamError| VizError::Open {
            target: target.to_string(),
            reason: err.to_string(),
        };
        // `enabled(true)`: the operator asked for rerun explicitly, so the `RERUN`
        // environment variable must not silently turn it off.
        let builder = RecordingStreamBuilder::new(APPLICATION_ID).enabled(true);
        let rec = match target {
            RerunTarget::Save(path) => builder.save(path).map_err(open_err)?,
            RerunTarget::Connect(url) => builder.connect_grpc_opts(url).map_err(open_err)?,
        };
        let backend = RerunBackend::new(rec, &settings);
        let logger = LoggerThread::spawn(backend, settings.queue_capacity, "viz-rerun")?;
        Ok(Self {
            target: target.clone(),
            logger,
        })
    }

    /// Where this sink streams to.
    pub fn target(&self) -> &RerunTarget {
        &self.target
    }
}

impl VizSink for RerunSink {
    fn frame(&self, frame: UavFrame) {
        self.logger.offer(Msg::Frame(frame));
    }

    fn desired_path(&self, path: DesiredPath) {
        self.logger.offer(Msg::Path(path));
    }

    fn dropped_messages(&self) -> u64 {
        self.logger.dropped()
    }

    fn shutdown(&self) -> Result<(), VizError> {
        self.logger.shutdown()
    }
}

/// Records `paths`, then `frames`, into an `.rrd` held in memory and returns its bytes: a
/// stored flight's export. The same backend as [`RerunSink`] (entity paths, timeline,
/// colours, flown path), run on the calling thread (rerun's current time is per thread, so
/// the caller must not be a task that can move between threads mid-call: use a blocking
/// thread). `recording_name` is what the viewer lists the recording as.
pub fn rrd_bytes(
    recording_name: &str,
    paths: Vec<DesiredPath>,
    frames: Vec<UavFrame>,
    settings: &RerunSettings,
) -> Result<Vec<u8>, VizError> {
    settings.validate()?;
    let (rec, storage) = RecordingStreamBuilder::new(APPLICATION_ID)
        .enabled(true)
        .recording_name(recording_name)
        .memory()
        .map_err(|err| VizError::Open {
            target: "memory".to_owned(),
            reason: err.to_string(),
        })?;
    let mut backend = RerunBackend::new(rec, settings);
    for p in paths {
        backend.desired_path(p);
    }
    for f in frames {
        backend.frame(f);
    }
    backend.finish()?;
    storage
        .drain_as_bytes()
        .map_err(|err| VizError::Flush(err.to_string()))
}

/// The entity paths of one UAV, built once (ids are escaped by rerun, not by us).
struct UavPaths {
    desired_path: EntityPath,
    flown_path: EntityPath,
    position: EntityPath,
    reference: EntityPath,
    horizon: EntityPath,
    tau_u_secs: EntityPath,
    tau_d_secs: EntityPath,
    tracking_error_m: EntityPath,
    failsafe: EntityPath,
}

impl UavPaths {
    fn new(uav_id: &str) -> Self {
        let path = |leaf: &str| {
            EntityPath::from(vec![
                EntityPathPart::new("uav"),
                EntityPathPart::new(uav_id),
                EntityPathPart::new(leaf),
            ])
        };
        Self {
            desired_path: path("desired_path"),
            flown_path: path("flown_path"),
            position: path("position"),
            reference: path("reference"),
            horizon: path("horizon"),
            tau_u_secs: path("tau_u_secs"),
            tau_d_secs: path("tau_d_secs"),
            tracking_error_m: path("tracking_error_m"),
            failsafe: path("failsafe"),
        }
    }
}

/// What the logger thread remembers about one UAV.
struct UavTrack {
    paths: UavPaths,
    color: Color,
    /// The flown path so far (at most `flown_path_max_points`), metres.
    flown: std::collections::VecDeque<[f32; 2]>,
    /// Frames since the flown path was last logged.
    frames_since_flown: u32,
    /// Time of the newest frame, seconds (for the final flown-path log at shutdown).
    last_t_secs: f64,
}

/// Ten distinct colours (matplotlib's tab10), one per UAV in order of first appearance.
const PALETTE: [[u8; 3]; 10] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [127, 127, 127],
    [188, 189, 34],
    [23, 190, 207],
    [214, 39, 40],
];

/// Colour of a UAV's position marker while it is in failsafe.
const FAILSAFE_COLOR: [u8; 3] = [230, 0, 0];

/// Radius of the position and reference markers, metres (scene units).
const MARKER_RADIUS_M: f32 = 0.08;

/// The rerun side of the logger thread.
struct RerunBackend {
    rec: RecordingStream,
    flown_path_max_points: usize,
    flown_path_every_n_frames: u32,
    flush_timeout: Duration,
    uavs: HashMap<String, UavTrack>,
    /// Log calls rerun refused, and the first reason (reported by `finish`).
    log_errors: u64,
    first_log_error: Option<String>,
}

/// rerun stores 2-D positions as `f32`: centimetre precision over kilometres is plenty.
fn xy32(p: [f64; 2]) -> [f32; 2] {
    [p[0] as f32, p[1] as f32]
}

impl RerunBackend {
    fn new(rec: RecordingStream, settings: &RerunSettings) -> Self {
        Self {
            rec,
            flown_path_max_points: settings.flown_path_max_points,
            flown_path_every_n_frames: settings.flown_path_every_n_frames,
            flush_timeout: Duration::try_from_secs_f64(settings.flush_timeout_secs)
                .unwrap_or(Duration::from_secs(10)),
            uavs: HashMap::new(),
            log_errors: 0,
            first_log_error: None,
        }
    }

    fn track(&mut self, uav_id: &str) -> &mut UavTrack {
        let n = self.uavs.len();
        self.uavs.entry(uav_id.to_owned()).or_insert_with(|| {
            let [r, g, b] = PALETTE[n % PALETTE.len()];
            UavTrack {
                paths: UavPaths::new(uav_id),
                color: Color::from_rgb(r, g, b),
                flown: std::collections::VecDeque::new(),
                frames_since_flown: 0,
                last_t_secs: 0.0,
            }
        })
    }

    /// Records the outcome of one log call (rerun fails only on serialisation problems).
    fn note(&mut self, result: re_sdk::RecordingStreamResult<()>) {
        if let Err(err) = result {
            self.log_errors += 1;
            self.first_log_error.get_or_insert_with(|| err.to_string());
        }
    }

    fn log_flown(rec: &RecordingStream, track: &UavTrack) -> re_sdk::RecordingStreamResult<()> {
        let strip: Vec<[f32; 2]> = track.flown.iter().copied().collect();
        rec.log(
            track.paths.flown_path.clone(),
            &LineStrips2D::new([strip]).with_colors([track.color]),
        )
    }
}

impl Backend for RerunBackend {
    fn frame(&mut self, f: UavFrame) {
        // rerun cannot place a non-finite time on the timeline; such a frame is a bug
        // upstream, and dropping it here keeps the rest of the recording intact.
        if !f.t_secs.is_finite() {
            return;
        }
        let every_n = self.flown_path_every_n_frames;
        let max_points = self.flown_path_max_points;
        let rec = self.rec.clone();
        rec.set_duration_secs(TIMELINE, f.t_secs);

        let track = self.track(&f.uav_id);
        track.last_t_secs = f.t_secs;
        let pos = xy32(f.position_xy);
        if track.flown.len() >= max_points {
            track.flown.pop_front();
        }
        track.flown.push_back(pos);
        track.frames_since_flown += 1;

        let marker = if f.failsafe {
            let [r, g, b] = FAILSAFE_COLOR;
            Color::from_rgb(r, g, b)
        } else {
            track.color
        };
        let mut results = Vec::with_capacity(9);
        results.push(
            rec.log(
                track.paths.position.clone(),
                &Points2D::new([pos])
                    .with_colors([marker])
                    .with_radii([MARKER_RADIUS_M])
                    .with_labels([f.uav_id.as_str()]),
            ),
        );
        results.push(
            rec.log(
                track.paths.reference.clone(),
                &Points2D::new([xy32(f.desired_xy)])
                    .with_colors([track.color])
                    .with_radii([MARKER_RADIUS_M / 2.0]),
            ),
        );
        let horizon: Vec<Vec<[f32; 2]>> = if f.horizon_xy.is_empty() {
            Vec::new()
        } else {
            vec![f.horizon_xy.iter().copied().map(xy32).collect()]
        };
        results.push(rec.log(
            track.paths.horizon.clone(),
            &LineStrips2D::new(horizon).with_colors([track.color]),
        ));
        if let Some(tau) = f.tau_u_secs {
            results.push(rec.log(track.paths.tau_u_secs.clone(), &Scalars::new([tau])));
        }
        if let Some(tau) = f.tau_d_secs {
            results.push(rec.log(track.paths.tau_d_secs.clone(), &Scalars::new([tau])));
        }
        results.push(rec.log(
            track.paths.tracking_error_m.clone(),
            &Scalars::new([f.tracking_error_m]),
        ));
        results.push(rec.log(
            track.paths.failsafe.clone(),
            &Scalars::new([if f.failsafe { 1.0 } else { 0.0 }]),
        ));
        if track.frames_since_flown >= every_n && track.flown.len() >= 2 {
            track.frames_since_flown = 0;
            results.push(Self::log_flown(&rec, track));
        }
        for r in results {
            self.note(r);
        }
    }

    fn desired_path(&mut self, p: DesiredPath) {
        if !p.t_secs.is_finite() {
            return;
        }
        let rec = self.rec.clone();
        rec.set_duration_secs(TIMELINE, p.t_secs);
        let track = self.track(&p.uav_id);
        let strip: Vec<[f32; 2]> = p.points.iter().copied().map(xy32).collect();
        let result = rec.log(
            track.paths.desired_path.clone(),
            &LineStrips2D::new([strip]).with_colors([track.color]),
        );
        self.note(result);
    }

    fn finish(mut self) -> Result<(), VizError> {
        // Log the tail of every flown path, so the file ends with the whole track.
        let rec = self.rec.clone();
        let mut results = Vec::new();
        for track in self.uavs.values() {
            if track.frames_since_flown > 0 && track.flown.len() >= 2 {
                rec.set_duration_secs(TIMELINE, track.last_t_secs);
                results.push(Self::log_flown(&rec, track));
            }
        }
        for r in results {
            self.note(r);
        }
        let flushed = rec.flush_with_timeout(self.flush_timeout);
        // Dropping the last handle finalises the stream (for a file: the footer).
        drop(rec);
        drop(self.rec);
        flushed.map_err(|err| VizError::Flush(err.to_string()))?;
        match self.first_log_error {
            Some(first) => Err(VizError::Log {
                count: self.log_errors,
                first,
            }),
            None => Ok(()),
        }
    }
}
