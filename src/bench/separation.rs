//! The live separation check's cost per control tick (`cloudpilot bench`, printed next
//! to the MPC's solve times): one tick is what the service's monitor runs every 0.1 s,
//! `LiveChecker::check` over every UAV's predicted horizon plus `AlarmBook::update`.
//!
//! Two fleets of predicted horizons (H = 20 steps of 0.1 s, stamps spread over the last
//! 100 ms as sessions that do not tick in step give them, margins 0.1 m):
//!
//! - `grid`: the demo's layout, each UAV on its circle in its own cell
//!   ([`fleet_circle`]), the horizon sampled from the circle at the tick: a fleet that
//!   keeps its separation, as a real one;
//! - `dense`: every UAV hovering within a few centimetres of one point, every pair in
//!   conflict: the monitor's bound (`max_pairs_per_check`) is what limits the cost.
//!
//! Times are wall-clock per tick (`Instant`: this crate is the layer that owns clocks).

use std::time::Instant;

use serde::Serialize;

use crate::core::{Nanos, secs_to_nanos};
use crate::separation::SeparationError;
use crate::separation::SeparationSettings;
use crate::separation::alarm::AlarmBook;
use crate::separation::live::{HorizonView, LiveChecker};
use crate::uav::swarm::fleet_circle;

use super::timing::percentile_us;

/// Steps of a predicted horizon (the thesis's H).
const HORIZON_STEPS: usize = 20;
/// The MPC step, s.
const DT_SECS: f64 = 0.1;
/// Ticks run before the timed ones.
const WARMUP_TICKS: usize = 10;

/// One fleet's live-check cost.
#[derive(Debug, Clone, Serialize)]
pub struct LiveCheckTiming {
    /// `grid` (the demo's layout) or `dense` (every UAV on one point).
    pub layout: String,
    /// UAVs.
    pub uavs: usize,
    /// Timed ticks.
    pub ticks: usize,
    /// Median cost of one tick (check + alarms), µs.
    pub median_us: f64,
    /// 99th percentile, µs.
    pub p99_us: f64,
    /// Median cost of the check alone (without the alarms), µs.
    pub check_median_us: f64,
    /// Neighbouring pairs per tick (same or adjacent grid cells).
    pub near_pairs: usize,
    /// Pairs examined per tick (at most the bound).
    pub examined: usize,
    /// Pairs whose horizons were compared per tick (after the bounding boxes).
    pub compared: usize,
    /// Alarms up after the last tick.
    pub alarms_active: usize,
}

/// An owned predicted horizon.
struct Horizon {
    id: String,
    t0: Nanos,
    positions: Vec<[f64; 2]>,
}

/// The fleet's horizons at `now`: UAV `n` planned `(37 n mod 100)` ms ago.
fn horizons(layout: &str, uavs: usize, now: Nanos) -> Vec<Horizon> {
    (0..uavs)
        .map(|n| {
            let t0 = now - secs_to_nanos(((37 * n) % 100) as f64 * 1e-3);
            let positions = if layout == "dense" {
                let p = [0.01 * (n % 7) as f64, 0.01 * (n % 5) as f64];
                vec![p; HORIZON_STEPS + 1]
            } else {
                let (circle, _) = fleet_circle(n, uavs);
                let t = crate::core::nanos_to_secs(t0);
                (0..=HORIZON_STEPS)
                    .map(|i| {
                        let s = circle.sample(t + i as f64 * DT_SECS);
                        [s[0], s[1]]
                    })
                    .collect()
            };
            Horizon {
                id: format!("uav-{n:05}"),
                t0,
                positions,
            }
        })
        .collect()
}

/// Runs `ticks` timed ticks (after a warm-up) of the live check over `uavs` UAVs laid
/// out as `layout` (`grid` or `dense`), with the default settings.
pub fn measure_live_check(
    layout: &str,
    uavs: usize,
    ticks: usize,
) -> Result<LiveCheckTiming, SeparationError> {
    let settings = SeparationSettings::default();
    let mut checker = LiveChecker::new(settings)?;
    let mut alarms = AlarmBook::new(&settings)?;
    let mut times = Vec::with_capacity(ticks);
    let mut check_times = Vec::with_capacity(ticks);
    let mut last = (0, 0, 0);
    let start: Nanos = 1_000_000_000_000;
    for tick in 0..WARMUP_TICKS + ticks {
        let now = start + secs_to_nanos(tick as f64 * DT_SECS);
        // Built outside the timed part: the service's views are the sessions' own.
        let fleet = horizons(layout, uavs, now);
        let views: Vec<HorizonView<'_>> = fleet
            .iter()
            .map(|h| HorizonView {
                uav_id: &h.id,
                t0_server_nanos: h.t0,
                dt_secs: DT_SECS,
                positions_m: &h.positions,
                margin_m: 0.1,
                priority: 0,
            })
            .collect();
        let started = Instant::now();
        let report = checker.check(now, &views);
        let checked = started.elapsed();
        let events = alarms.update(now, &views, &report);
        let took = started.elapsed();
        std::hint::black_box(events);
        if tick >= WARMUP_TICKS {
            times.push(took);
            check_times.push(checked);
        }
        last = (report.near_pairs, report.examined, report.compared);
    }
    times.sort_unstable();
    check_times.sort_unstable();
    Ok(LiveCheckTiming {
        layout: layout.to_owned(),
        uavs,
        ticks,
        median_us: percentile_us(&times, 0.5),
        p99_us: percentile_us(&times, 0.99),
        check_median_us: percentile_us(&check_times, 0.5),
        near_pairs: last.0,
        examined: last.1,
        compared: last.2,
        alarms_active: alarms.active().count(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_grid_keeps_apart_and_the_dense_fleet_is_bounded() {
        let grid = measure_live_check("grid", 200, 3).unwrap();
        // The demo's layout: no alarm, and few neighbouring pairs per UAV.
        assert_eq!(grid.alarms_active, 0, "{grid:?}");
        assert!(grid.near_pairs < 5 * 200, "{grid:?}");
        let dense = measure_live_check("dense", 200, 3).unwrap();
        let bound = SeparationSettings::default().max_pairs_per_check;
        assert_eq!(dense.near_pairs, 200 * 199 / 2);
        assert_eq!((dense.examined, dense.compared), (bound, bound));
        assert!(dense.alarms_active >= bound, "{dense:?}");
    }
}
