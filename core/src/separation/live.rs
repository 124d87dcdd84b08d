//! The live check: every tick, each UAV's predicted horizon against its neighbours'.
//!
//! A horizon is the positions `p(t0 + i·dt)`, `i = 0..=H` (server clock): `x̂(k)`
//! followed by the MPC's `X(k)`. Between its points a UAV is taken to move linearly,
//! so two horizons are compared exactly on the union of their sample times (a horizon
//! with other stamps or another step is interpolated), from now to the end of the
//! shorter one. Neighbours come from a [`UniformGrid`] over the horizons' first
//! points whose cell is at least `2·reach + required + band`, `reach` the largest
//! displacement within any horizon: a pair farther apart than one cell cannot come
//! within `required + band` of each other, so only adjacent cells are compared.

use serde::{Deserialize, Serialize};

use crate::{Nanos, nanos_to_secs};

use super::approach::{linear_closest_sq, linear_first_below};
use super::grid::UniformGrid;
use super::{SeparationError, SeparationSettings, after, box_gap_m2, check_margin};

/// One UAV's predicted horizon this tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HorizonView<'a> {
    /// The UAV.
    pub uav_id: &'a str,
    /// Server time of `positions_m[0]`.
    pub t0_server_nanos: Nanos,
    /// Time between positions, s (the MPC step).
    pub dt_secs: f64,
    /// Predicted positions `[x, y]` at `t0 + i·dt`, m (at least one).
    pub positions_m: &'a [[f64; 2]],
    /// Its tracking-error margin, m.
    pub margin_m: f64,
    /// Its priority: of two UAVs in conflict the lower one yields (resolution).
    pub priority: i32,
}

impl HorizonView<'_> {
    /// Server time of the last position.
    pub fn end_server_nanos(&self) -> Nanos {
        after(self.t0_server_nanos, self.span_secs())
    }

    fn span_secs(&self) -> f64 {
        self.positions_m.len().saturating_sub(1) as f64 * self.dt_secs
    }

    /// The predicted position at `t_server_nanos`, interpolated linearly; before the
    /// first or after the last position, that position. The view must be valid.
    pub fn position_at(&self, t_server_nanos: Nanos) -> [f64; 2] {
        Track::new(self, self.t0_server_nanos)
            .at(nanos_to_secs(t_server_nanos - self.t0_server_nanos))
    }

    /// The largest distance of any position from the first, m.
    pub fn reach_m(&self) -> f64 {
        self.extent().0
    }

    /// The reach and the bounding box `[min, max]` of the positions.
    fn extent(&self) -> (f64, [[f64; 2]; 2]) {
        let p0 = self.positions_m.first().copied().unwrap_or([0.0; 2]);
        let (mut reach_m2, mut lo, mut hi) = (0.0_f64, p0, p0);
        // Plain comparisons: the positions are finite (`f64::min` pays for NaN).
        for p in self.positions_m {
            let (dx, dy) = (p[0] - p0[0], p[1] - p0[1]);
            let r2 = dx * dx + dy * dy;
            if r2 > reach_m2 {
                reach_m2 = r2;
            }
            for k in 0..2 {
                if p[k] < lo[k] {
                    lo[k] = p[k];
                }
                if p[k] > hi[k] {
                    hi[k] = p[k];
                }
            }
        }
        (reach_m2.sqrt(), [lo, hi])
    }

    /// Checks the horizon is usable.
    pub fn validate(&self) -> Result<(), SeparationError> {
        let invalid = |field, reason| SeparationError::InvalidInput {
            uav_id: self.uav_id.to_string(),
            field,
            reason,
        };
        if self.positions_m.is_empty() {
            return Err(invalid("positions_m", "needs at least one position"));
        }
        if !self
            .positions_m
            .iter()
            .all(|p| p[0].is_finite() && p[1].is_finite())
        {
            return Err(invalid("positions_m", "must be finite"));
        }
        if !(self.dt_secs.is_finite() && self.dt_secs > 0.0) {
            return Err(invalid("dt_secs", "must be finite and > 0"));
        }
        check_margin(self.uav_id, self.margin_m)
    }
}

/// How close two horizons come.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PredictedApproach {
    /// When the distance first drops below `required_m`, server clock; `None` if it
    /// stays above (a near pair within the hysteresis band, not a loss).
    pub first_loss_server_nanos: Option<Nanos>,
    /// Time of the closest approach, server clock.
    pub closest_server_nanos: Nanos,
    /// The smallest predicted distance, m.
    pub min_distance_m: f64,
    /// The separation the pair needs, `d_min + both margins`, m.
    pub required_m: f64,
    /// Where the first UAV is at the closest approach, m.
    pub a_at_m: [f64; 2],
    /// Where the second UAV is at the closest approach, m.
    pub b_at_m: [f64; 2],
}

impl PredictedApproach {
    /// A predicted loss of separation.
    pub fn is_loss(&self) -> bool {
        self.first_loss_server_nanos.is_some()
    }

    /// The same approach seen from the other UAV.
    pub fn swapped(self) -> Self {
        Self {
            a_at_m: self.b_at_m,
            b_at_m: self.a_at_m,
            ..self
        }
    }
}

/// A near pair: views `a < b` (indices into the tick's views) and how close they come.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PairPrediction {
    /// Index of the first UAV's view.
    pub a: usize,
    /// Index of the second UAV's view.
    pub b: usize,
    /// How close they come.
    pub approach: PredictedApproach,
}

/// The outcome of one tick's check.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LiveReport {
    /// Every pair predicted closer than `required + near_band`, by `(a, b)`.
    pub pairs: Vec<PairPrediction>,
    /// Views left out because they are unusable (index, why); the rest were checked.
    pub skipped: Vec<(usize, SeparationError)>,
    /// Pairs whose horizons were compared (after the grid and their bounding boxes).
    pub compared: usize,
    /// Neighbouring pairs (same or adjacent grid cells) examined: at most
    /// [`BOX_TESTS_PER_COMPARED`] × `max_pairs_per_check`, of which at most
    /// `max_pairs_per_check` compared.
    pub examined: usize,
    /// Every neighbouring pair this check could have examined.
    pub near_pairs: usize,
    /// `None` if every neighbouring pair was examined; else the pairs examined, as the
    /// cyclic interval `[from, to)` of view-index pairs `(a, b)`, `a < b`, in
    /// lexicographic order (the round-robin of a fleet denser than the bound).
    pub window: Option<((usize, usize), (usize, usize))>,
}

impl LiveReport {
    /// Whether this check examined the pair of views `a` and `b` (in either order), so
    /// that its absence from `pairs` means it is clear. A pair outside the window was
    /// not looked at: nothing is known of it this tick.
    pub fn examined_pair(&self, a: usize, b: usize) -> bool {
        let Some((from, to)) = self.window else {
            return true;
        };
        let p = (a.min(b), a.max(b));
        if from < to {
            from <= p && p < to
        } else {
            p >= from || p < to
        }
    }

    /// Neighbouring pairs this check left for the next ones.
    pub fn deferred(&self) -> usize {
        self.near_pairs.saturating_sub(self.examined)
    }

    /// The predicted losses of separation.
    pub fn losses(&self) -> impl Iterator<Item = &PairPrediction> {
        self.pairs.iter().filter(|p| p.approach.is_loss())
    }
}

/// A horizon on the time axis of one comparison: `t` is seconds after its start.
struct Track<'a> {
    positions: &'a [[f64; 2]],
    /// The horizon's `t0` on that axis, s.
    off: f64,
    dt: f64,
    inv_dt: f64,
    last: usize,
}

impl<'a> Track<'a> {
    /// `view` (valid) on the axis starting at `start`.
    fn new(view: &HorizonView<'a>, start: Nanos) -> Self {
        Self {
            positions: view.positions_m,
            off: nanos_to_secs(view.t0_server_nanos - start),
            dt: view.dt_secs,
            inv_dt: 1.0 / view.dt_secs,
            last: view.positions_m.len().saturating_sub(1),
        }
    }

    fn end(&self) -> f64 {
        self.off + self.last as f64 * self.dt
    }

    /// The position at `t`, clamped to the horizon's span.
    fn at(&self, t: f64) -> [f64; 2] {
        let p = self.positions;
        if self.last == 0 {
            return p.first().copied().unwrap_or([f64::NAN; 2]);
        }
        let u = ((t - self.off) * self.inv_dt).clamp(0.0, self.last as f64);
        // `u ≥ 0`, so truncation is the floor.
        let i = (u as usize).min(self.last - 1);
        let f = u - i as f64;
        let (a, b) = (p[i], p[i + 1]);
        [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])]
    }

    /// Time of sample `k`; after the last sample, never.
    fn sample_time(&self, k: usize) -> f64 {
        if k > self.last {
            f64::INFINITY
        } else {
            self.off + k as f64 * self.dt
        }
    }
}

/// Walks a [`Track`] forward in time without float-to-int conversions: `next` is the
/// first sample strictly after the current time.
struct Cursor<'t, 'a> {
    track: &'t Track<'a>,
    next: usize,
}

/// Two times this close are one, s.
const SAME_TIME_SECS: f64 = 1e-9;

impl<'t, 'a> Cursor<'t, 'a> {
    /// At time 0 (≥ the track's `off`).
    fn new(track: &'t Track<'a>) -> Self {
        let mut next = (-track.off * track.inv_dt) as usize;
        while track.sample_time(next) <= SAME_TIME_SECS {
            next += 1;
        }
        Self { track, next }
    }

    /// The position at `t`, which is at most the next sample's time; on that sample,
    /// steps past it.
    fn advance_to(&mut self, t: f64) -> [f64; 2] {
        let tr = self.track;
        let p = tr.positions;
        if t >= tr.sample_time(self.next) - SAME_TIME_SECS {
            let at = p[self.next.min(tr.last)];
            self.next += 1;
            return at;
        }
        if self.next == 0 || self.next > tr.last {
            return p[self.next.min(tr.last)];
        }
        let i = self.next - 1;
        let f = ((t - tr.sample_time(i)) * tr.inv_dt).clamp(0.0, 1.0);
        let (a, b) = (p[i], p[i + 1]);
        [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])]
    }
}

/// How close `a` and `b` come from `from_server_nanos` to the end of the shorter
/// horizon, compared on the union of their sample times with linear motion between;
/// `None` if they stay at least `required + near_band` apart or do not overlap in time.
/// Both views must be valid.
pub fn predict_pair(
    a: &HorizonView<'_>,
    b: &HorizonView<'_>,
    from_server_nanos: Nanos,
    settings: &SeparationSettings,
) -> Option<PredictedApproach> {
    let required_m = settings.required_m(a.margin_m, b.margin_m);
    let start = from_server_nanos
        .max(a.t0_server_nanos)
        .max(b.t0_server_nanos);
    let (ta, tb) = (Track::new(a, start), Track::new(b, start));
    let end = ta.end().min(tb.end());
    if end < 0.0 {
        return None;
    }
    let (mut ca, mut cb) = (Cursor::new(&ta), Cursor::new(&tb));
    let relative = |pa: [f64; 2], pb: [f64; 2]| [pa[0] - pb[0], pa[1] - pb[1]];
    let mut t = 0.0;
    let mut r = relative(ca.advance_to(0.0), cb.advance_to(0.0));
    // Squared distances in the loop; one square root at the end.
    let (mut best_t, mut best_d2) = (0.0, r[0] * r[0] + r[1] * r[1]);
    let mut first_loss = (best_d2 < required_m * required_m).then_some(0.0);
    while t < end {
        let next = ta
            .sample_time(ca.next)
            .min(tb.sample_time(cb.next))
            .min(end);
        let r_next = relative(ca.advance_to(next), cb.advance_to(next));
        let (s, d2) = linear_closest_sq(r, r_next);
        if d2 < best_d2 {
            (best_t, best_d2) = (t + s * (next - t), d2);
        }
        // The step's closest point is below the required distance: it crosses it here.
        if first_loss.is_none() && d2 < required_m * required_m {
            first_loss = linear_first_below(r, r_next, required_m).map(|s| t + s * (next - t));
        }
        (t, r) = (next, r_next);
    }
    let best_d = best_d2.sqrt();
    if best_d >= required_m + settings.near_band_m {
        return None;
    }
    Some(PredictedApproach {
        first_loss_server_nanos: first_loss.map(|t| after(start, t)),
        closest_server_nanos: after(start, best_t),
        min_distance_m: best_d,
        required_m,
        a_at_m: ta.at(best_t),
        b_at_m: tb.at(best_t),
    })
}

/// Neighbouring pairs a check may visit per pair it may compare: a box test costs a
/// few ns, a comparison a few µs.
pub const BOX_TESTS_PER_COMPARED: usize = 16;

/// The live check. Keeps its buffers between ticks, so a tick allocates only its report.
#[derive(Debug, Clone)]
pub struct LiveChecker {
    settings: SeparationSettings,
    grid: UniformGrid,
    valid: Vec<usize>,
    boxes: Vec<[[f64; 2]; 2]>,
    /// Where the next check's round-robin starts: a pair of view indices.
    cursor: (usize, usize),
}

impl LiveChecker {
    /// A checker with `settings`.
    pub fn new(settings: SeparationSettings) -> Result<Self, SeparationError> {
        settings.validate()?;
        Ok(Self {
            settings,
            grid: UniformGrid::new(),
            valid: Vec::new(),
            boxes: Vec::new(),
            cursor: (0, 0),
        })
    }

    /// The settings.
    pub fn settings(&self) -> &SeparationSettings {
        &self.settings
    }

    /// Checks every pair of `views` that could come within `required + near_band` from
    /// `now_server_nanos` on, at most `max_pairs_per_check` of them: when there are
    /// more, the check goes on where the previous one stopped (pairs in lexicographic
    /// order of their view indices, so pass the views in a stable order, e.g. by id).
    /// Unusable views are skipped and named in the report.
    pub fn check(&mut self, now_server_nanos: Nanos, views: &[HorizonView<'_>]) -> LiveReport {
        let mut report = LiveReport::default();
        self.valid.clear();
        self.boxes.clear();
        let (mut max_reach, mut max_margin) = (0.0_f64, 0.0_f64);
        for (i, v) in views.iter().enumerate() {
            match v.validate() {
                Ok(()) => {
                    let (reach, bounds) = v.extent();
                    max_reach = max_reach.max(reach);
                    max_margin = max_margin.max(v.margin_m);
                    self.valid.push(i);
                    self.boxes.push(bounds);
                }
                Err(e) => report.skipped.push((i, e)),
            }
        }
        let s = &self.settings;
        let cell_m = 2.0 * max_reach + s.required_m(max_margin, max_margin) + s.near_band_m;
        self.grid
            .rebuild(self.valid.iter().map(|&i| views[i].positions_m[0]), cell_m);
        let (valid, boxes) = (&self.valid, &self.boxes);
        // The cursor in view indices, mapped onto this check's valid views.
        let position = |view: usize| valid.partition_point(|&v| v < view);
        let from = (position(self.cursor.0), position(self.cursor.1));
        report.near_pairs = self.grid.near_pair_count();
        // The bound counts the pairs compared; pairs pruned by their boxes cost little,
        // and at most `BOX_TESTS_PER_COMPARED` times the bound are visited.
        let max_visits = s.max_pairs_per_check.saturating_mul(BOX_TESTS_PER_COMPARED);
        let visit = self
            .grid
            .visit_pairs_from(from, s.max_pairs_per_check, max_visits, |p, q| {
                let (va, vb) = (&views[valid[p]], &views[valid[q]]);
                // Every position of a horizon, interpolated or not, is inside its box.
                let within = s.required_m(va.margin_m, vb.margin_m) + s.near_band_m;
                if box_gap_m2(&boxes[p], &boxes[q]) >= within * within {
                    return false;
                }
                report.compared += 1;
                if let Some(approach) = predict_pair(va, vb, now_server_nanos, s) {
                    report.pairs.push(PairPrediction {
                        a: valid[p],
                        b: valid[q],
                        approach,
                    });
                }
                true
            });
        report.examined = visit.visited;
        let view_of = |p: usize| valid.get(p).copied().unwrap_or(views.len());
        let to = (view_of(visit.next.0), view_of(visit.next.1));
        if !visit.complete {
            let from = (view_of(from.0), view_of(from.1));
            report.window = Some((from, to));
        }
        self.cursor = to;
        report.pairs.sort_by_key(|p| (p.a, p.b));
        report
    }
}
