//! Closest approach of two moving points: between two time-parametrised paths (dense
//! sampling, a Lipschitz bound so no dip between samples is missed, golden-section
//! refinement) and between two points moving linearly (closed form).

use serde::{Deserialize, Serialize};

use super::distance_m;

/// Where two UAVs are closest.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Approach {
    /// When, s from the start of the interval searched.
    pub t_secs: f64,
    /// The distance there, m.
    pub distance_m: f64,
    /// Where the first UAV is, m.
    pub a_m: [f64; 2],
    /// Where the second UAV is, m.
    pub b_m: [f64; 2],
}

/// The first stretch of time in which two UAVs are closer than required.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Encounter {
    /// When the distance first drops below the required one, s from the start.
    pub first_below_secs: f64,
    /// The closest approach within that stretch.
    pub closest: Approach,
}

/// How to search `[0, duration_secs]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sampling {
    /// Length of the interval, s.
    pub duration_secs: f64,
    /// Largest sampling step, s (the step used divides the interval evenly).
    pub step_secs: f64,
    /// An upper bound on the rate the distance can change, m/s: the sum of both UAVs'
    /// largest speeds. It decides which intervals between samples are refined.
    pub relative_speed_bound_mps: f64,
}

/// Refinement stops when the bracket is this short, s.
const TIME_TOLERANCE_SECS: f64 = 1e-6;

/// The first stretch of `[0, duration]` in which `|a(t) − b(t)| < required_m`, and the
/// closest approach within it; `None` if the paths stay at least `required_m` apart.
///
/// The distance changes at most at `relative_speed_bound_mps`, so between samples
/// `d_i`, `d_{i+1}` that are `h` apart it cannot drop below `(d_i + d_{i+1} − v·h)/2`:
/// only intervals where that bound is below `required_m` are refined (golden section
/// on the interval), and none is skipped that could hide a dip. The times are exact to
/// `TIME_TOLERANCE_SECS` where the distance is unimodal within one step.
pub fn first_encounter(
    a: impl Fn(f64) -> [f64; 2],
    b: impl Fn(f64) -> [f64; 2],
    sampling: &Sampling,
    required_m: f64,
) -> Option<Encounter> {
    let at = |t: f64| {
        let (pa, pb) = (a(t), b(t));
        Approach {
            t_secs: t,
            distance_m: distance_m(pa, pb),
            a_m: pa,
            b_m: pb,
        }
    };
    let duration = sampling.duration_secs.max(0.0);
    let n = (duration / sampling.step_secs).ceil().max(1.0) as usize;
    let h = duration / n as f64;
    let dip = sampling.relative_speed_bound_mps.max(0.0) * h;
    let mut prev = at(0.0);
    if duration == 0.0 {
        return (prev.distance_m < required_m).then_some(Encounter {
            first_below_secs: 0.0,
            closest: prev,
        });
    }
    let mut found: Option<Encounter> = None;
    for i in 0..n {
        let t1 = if i + 1 == n {
            duration
        } else {
            (i + 1) as f64 * h
        };
        let next = at(t1);
        let lower_bound = 0.5 * (prev.distance_m + next.distance_m - dip);
        let below = if lower_bound < required_m {
            let inner = at(golden_section_min(
                |t| at(t).distance_m,
                prev.t_secs,
                next.t_secs,
            ));
            let closest = [prev, inner, next]
                .into_iter()
                .min_by(|x, y| x.distance_m.total_cmp(&y.distance_m))
                .unwrap_or(inner);
            (closest.distance_m < required_m).then_some(closest)
        } else {
            None
        };
        match (below, &mut found) {
            (Some(closest), None) => {
                let first_below_secs = if prev.distance_m < required_m {
                    prev.t_secs
                } else {
                    crossing_time(
                        |t| at(t).distance_m,
                        required_m,
                        prev.t_secs,
                        closest.t_secs,
                    )
                };
                found = Some(Encounter {
                    first_below_secs,
                    closest,
                });
            }
            (Some(closest), Some(e)) => {
                if closest.distance_m < e.closest.distance_m {
                    e.closest = closest;
                }
            }
            // The first stretch below has ended.
            (None, Some(_)) => break,
            (None, None) => {}
        }
        prev = next;
    }
    found
}

/// The minimiser of `f` on `[lo, hi]`, assuming one minimum there.
fn golden_section_min(f: impl Fn(f64) -> f64, mut lo: f64, mut hi: f64) -> f64 {
    let ratio = 0.5 * (5f64.sqrt() - 1.0);
    let mut x1 = hi - ratio * (hi - lo);
    let mut x2 = lo + ratio * (hi - lo);
    let (mut f1, mut f2) = (f(x1), f(x2));
    while hi - lo > TIME_TOLERANCE_SECS {
        if f1 <= f2 {
            hi = x2;
            x2 = x1;
            f2 = f1;
            x1 = hi - ratio * (hi - lo);
            f1 = f(x1);
        } else {
            lo = x1;
            x1 = x2;
            f1 = f2;
            x2 = lo + ratio * (hi - lo);
            f2 = f(x2);
        }
    }
    0.5 * (lo + hi)
}

/// The time in `[above, below]` where `d` drops below `level`, by bisection, given
/// `d(above) ≥ level > d(below)`.
fn crossing_time(d: impl Fn(f64) -> f64, level: f64, mut above: f64, mut below: f64) -> f64 {
    while below - above > TIME_TOLERANCE_SECS {
        let mid = 0.5 * (above + below);
        if d(mid) < level {
            below = mid;
        } else {
            above = mid;
        }
    }
    below
}

/// Two points moving linearly over one step: their relative position goes from `r0` to
/// `r1`. Returns the fraction `s ∈ [0, 1]` of the step where they are closest and the
/// distance there.
pub fn linear_closest(r0: [f64; 2], r1: [f64; 2]) -> (f64, f64) {
    let (s, d2) = linear_closest_sq(r0, r1);
    (s, d2.sqrt())
}

/// [`linear_closest`] with the squared distance, m².
pub fn linear_closest_sq(r0: [f64; 2], r1: [f64; 2]) -> (f64, f64) {
    let d = [r1[0] - r0[0], r1[1] - r0[1]];
    let dd = d[0] * d[0] + d[1] * d[1];
    let s = if dd > 0.0 {
        (-(r0[0] * d[0] + r0[1] * d[1]) / dd).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (x, y) = (r0[0] + s * d[0], r0[1] + s * d[1]);
    (s, x * x + y * y)
}

/// The first fraction `s ∈ [0, 1]` of a linear step (relative position `r0 → r1`) at
/// which the distance is below `level`, or `None` if it never is.
pub fn linear_first_below(r0: [f64; 2], r1: [f64; 2], level: f64) -> Option<f64> {
    let c = r0[0] * r0[0] + r0[1] * r0[1] - level * level;
    if c < 0.0 {
        return Some(0.0);
    }
    let d = [r1[0] - r0[0], r1[1] - r0[1]];
    let a = d[0] * d[0] + d[1] * d[1];
    let b = 2.0 * (r0[0] * d[0] + r0[1] * d[1]);
    let disc = b * b - 4.0 * a * c;
    if a <= 0.0 || disc <= 0.0 {
        return None;
    }
    // The smaller root of a s² + b s + c = 0 (c ≥ 0, so both roots share b's sign).
    let s = (-b - disc.sqrt()) / (2.0 * a);
    (0.0..=1.0).contains(&s).then_some(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sampling(duration_secs: f64, v: f64) -> Sampling {
        Sampling {
            duration_secs,
            step_secs: 0.02,
            relative_speed_bound_mps: v,
        }
    }

    #[test]
    fn a_straight_pass_has_its_closed_form_closest_approach() {
        // b passes a at offset 0.3 m at t = 4.0 s, speed 0.5 m/s.
        let a = |_t: f64| [0.0, 0.0];
        let b = |t: f64| [-2.0 + 0.5 * t, 0.3];
        let e = first_encounter(a, b, &sampling(10.0, 0.5), 0.5).unwrap();
        assert!((e.closest.t_secs - 4.0).abs() < 1e-5, "{e:?}");
        assert!((e.closest.distance_m - 0.3).abs() < 1e-9);
        // |b − a| = 0.5 when (0.5t − 2)² = 0.16, t = 4 − 0.8.
        assert!((e.first_below_secs - 3.2).abs() < 1e-5, "{e:?}");
        assert!(first_encounter(a, b, &sampling(10.0, 0.5), 0.3).is_none());
    }

    #[test]
    fn a_dip_between_two_samples_is_not_missed() {
        // A fast pass: 20 m/s, closest 0.1 m at t = 0.51, between samples 0.50 and 0.52
        // where the distance is 0.224 m; a plain sample minimum would say 0.224.
        let a = |_t: f64| [0.0, 0.0];
        let b = |t: f64| [20.0 * (t - 0.51), 0.1];
        let e = first_encounter(a, b, &sampling(1.0, 20.0), 0.15).unwrap();
        assert!((e.closest.distance_m - 0.1).abs() < 1e-6, "{e:?}");
        assert!((e.closest.t_secs - 0.51).abs() < 1e-5);
    }

    #[test]
    fn only_the_first_stretch_below_is_reported() {
        // Two passes, at t = 2 (0.2 m) and t = 6 (0.05 m): the first one is reported.
        let a = |_t: f64| [0.0, 0.0];
        let b = |t: f64| {
            let x = if t < 4.0 { t - 2.0 } else { t - 6.0 };
            [x, if t < 4.0 { 0.2 } else { 0.05 }]
        };
        let e = first_encounter(a, b, &sampling(8.0, 1.0), 0.5).unwrap();
        assert!((e.closest.t_secs - 2.0).abs() < 1e-5, "{e:?}");
        assert!((e.closest.distance_m - 0.2).abs() < 1e-9);
    }

    #[test]
    fn the_linear_closed_forms_match_dense_sampling() {
        let cases = [
            ([1.0, 0.5], [-1.0, 0.2]),
            ([0.3, 0.0], [0.9, 0.1]),
            ([2.0, -1.0], [-0.5, 1.5]),
            ([0.2, 0.2], [0.2, 0.2]),
        ];
        for (r0, r1) in cases {
            let at = |s: f64| [r0[0] + s * (r1[0] - r0[0]), r0[1] + s * (r1[1] - r0[1])];
            let n = 100_000;
            let (mut best_s, mut best_d) = (0.0, f64::INFINITY);
            for i in 0..=n {
                let s = i as f64 / n as f64;
                let p = at(s);
                let d = p[0].hypot(p[1]);
                if d < best_d {
                    (best_s, best_d) = (s, d);
                }
            }
            let (s, d) = linear_closest(r0, r1);
            assert!((d - best_d).abs() < 1e-8, "{r0:?} {r1:?}");
            assert!((s - best_s).abs() < 1e-4 || r0 == r1, "{r0:?} {r1:?}");
            for level in [0.1, 0.5, 1.0, 3.0] {
                let dense = (0..=n).map(|i| i as f64 / n as f64).find(|s| {
                    let p = at(*s);
                    p[0].hypot(p[1]) < level
                });
                match (linear_first_below(r0, r1, level), dense) {
                    (Some(x), Some(y)) => assert!((x - y).abs() < 1e-4, "{r0:?} {r1:?} {level}"),
                    (None, None) => {}
                    other => panic!("{r0:?} {r1:?} {level}: {other:?}"),
                }
            }
        }
    }
}
