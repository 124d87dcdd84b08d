//! Experiment 2's separation error: how far the distance between two UAVs strays from
//! their nominal spacing. Both UAVs tick at 100 Hz on their own clocks, so each sample
//! of the first is paired with the nearest-in-time sample of the second.

use super::sample::FlightSample;

/// `(t_secs, | |p1 − p2| − spacing_m |)` at each sample of `a` (true time), paired with
/// the nearest-in-time sample of `b` (the later one on a tie). Empty if `b` is.
pub fn separation_errors(
    a: &[FlightSample],
    b: &[FlightSample],
    spacing_m: f64,
) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(a.len());
    let mut j = 0;
    for s in a {
        while j + 1 < b.len()
            && (b[j + 1].t_secs - s.t_secs).abs() <= (b[j].t_secs - s.t_secs).abs()
        {
            j += 1;
        }
        let Some(o) = b.get(j) else { break };
        let d = ((s.state[0] - o.state[0]).powi(2) + (s.state[1] - o.state[1]).powi(2)).sqrt();
        out.push((s.t_secs, (d - spacing_m).abs()));
    }
    out
}

/// RMS of the separation errors at `t_secs ≥ from_secs` (0 if there are none).
pub fn separation_rmse(errors: &[(f64, f64)], from_secs: f64) -> f64 {
    let (se, n) = errors
        .iter()
        .filter(|(t, _)| *t >= from_secs)
        .fold((0.0, 0usize), |(se, n), (_, e)| (se + e * e, n + 1));
    (se / n.max(1) as f64).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ncs::messages::FailsafeStatus;

    fn sample(t_secs: f64, x: f64, y: f64) -> FlightSample {
        FlightSample {
            t_secs,
            t_uav_secs: t_secs,
            state: [x, y, 0.0, 0.0],
            measured: [x, y, 0.0, 0.0],
            desired: [0.0; 4],
            command: [0.0; 2],
            failsafe: FailsafeStatus::Off,
        }
    }

    #[test]
    fn pairs_each_sample_with_the_nearest_in_time() {
        // UAV 1 at the origin at t = 0, 1, 2; UAV 2 sampled 0.3 s later each time, at
        // x = its time: the nearest samples are at 0.3, 1.3 and 2.3 s.
        let a: Vec<_> = (0..3).map(|i| sample(i as f64, 0.0, 0.0)).collect();
        let b: Vec<_> = (0..3)
            .map(|i| sample(i as f64 + 0.3, i as f64 + 0.3, 0.0))
            .collect();
        let e = separation_errors(&a, &b, 0.5);
        assert_eq!(e.len(), 3);
        for ((t, err), want) in e.iter().zip([0.2, 0.8, 1.8]) {
            assert!((err - want).abs() < 1e-12, "t {t}: {err} vs {want}");
        }
        // A tie goes to the later sample.
        let b = [sample(-0.5, 3.0, 0.0), sample(0.5, 4.0, 0.0)];
        assert_eq!(separation_errors(&a[..1], &b, 0.0), [(0.0, 4.0)]);
        assert!(separation_errors(&a, &[], 0.5).is_empty());
        // RMS over t ≥ 1 only.
        let rms = separation_rmse(&e, 1.0);
        assert!((rms - ((0.64 + 3.24) / 2.0f64).sqrt()).abs() < 1e-12);
        assert_eq!(separation_rmse(&[], 0.0), 0.0);
    }
}
