//! The per-stage box QP of box-DDP,
//!
//! ```text
//! min_δ  ½ δᵀ H δ + gᵀ δ    subject to  lower ≤ δ ≤ upper
//! ```
//!
//! in two dimensions, solved by the projected-Newton method of Tassa, Mansard & Todorov
//! (2014, Algorithm 3): Newton steps on the free subspace, a projected Armijo line search,
//! and a free set that is recomputed from the gradient at every iterate. On a 2-D box the
//! active set can change at most a few times, so it converges in ≤ 3–4 iterations.

use nalgebra::{Matrix2, Vector2};

/// A solved box QP: the minimiser and which coordinates are free (not held at a bound
/// by a gradient pointing out of the box). The feedback gains of the free coordinates
/// come from `H_ff`; clamped coordinates get zero gain.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct BoxQpSolution {
    /// The minimiser `δ`.
    pub delta: Vector2<f64>,
    /// `free[j]`: coordinate `j` is not clamped at the solution.
    pub free: [bool; 2],
}

/// Armijo fraction of the projected line search (Tassa et al. use 0.1).
const ARMIJO: f64 = 0.1;
/// Backtracking factor of the projected line search.
const SHRINK: f64 = 0.6;
/// Smallest step of the projected line search before giving up.
const MIN_STEP: f64 = 1e-22;

#[inline(always)]
fn clamp(v: &Vector2<f64>, lower: &Vector2<f64>, upper: &Vector2<f64>) -> Vector2<f64> {
    Vector2::new(
        v[0].clamp(lower[0], upper[0]),
        v[1].clamp(lower[1], upper[1]),
    )
}

#[inline(always)]
fn value(h: &Matrix2<f64>, g: &Vector2<f64>, d: &Vector2<f64>) -> f64 {
    0.5 * d.dot(&(h * d)) + g.dot(d)
}

/// The coordinates held at a bound by the gradient `grad` at `d`.
#[inline(always)]
fn clamped_set(
    d: &Vector2<f64>,
    grad: &Vector2<f64>,
    lower: &Vector2<f64>,
    upper: &Vector2<f64>,
) -> [bool; 2] {
    [0, 1].map(|j| (d[j] == lower[j] && grad[j] > 0.0) || (d[j] == upper[j] && grad[j] < 0.0))
}

/// The determinant of the symmetric 2×2 `h` if it is positive definite, else `None`:
/// Sylvester's criterion, with a relative threshold that rejects blocks that are
/// positive definite only by round-off.
#[inline(always)]
fn positive_definite_det(h: &Matrix2<f64>) -> Option<f64> {
    let det = h[(0, 0)] * h[(1, 1)] - h[(0, 1)] * h[(1, 0)];
    let scale = h[(0, 0)].abs().max(h[(1, 1)].abs());
    if h[(0, 0)] <= 0.0 || det <= 1e-14 * scale * scale {
        None
    } else {
        Some(det)
    }
}

/// Solves `H_ff s_f = r_f` on the free coordinates, `None` if `H_ff` is not positive
/// definite (the caller then raises the regularisation).
#[inline(always)]
pub(crate) fn solve_free(
    h: &Matrix2<f64>,
    free: [bool; 2],
    r: &Vector2<f64>,
) -> Option<Vector2<f64>> {
    match free {
        [true, true] => {
            let det = positive_definite_det(h)?;
            Some(Vector2::new(
                (h[(1, 1)] * r[0] - h[(0, 1)] * r[1]) / det,
                (h[(0, 0)] * r[1] - h[(1, 0)] * r[0]) / det,
            ))
        }
        [true, false] => (h[(0, 0)] > 0.0).then(|| Vector2::new(r[0] / h[(0, 0)], 0.0)),
        [false, true] => (h[(1, 1)] > 0.0).then(|| Vector2::new(0.0, r[1] / h[(1, 1)])),
        [false, false] => Some(Vector2::zeros()),
    }
}

/// `H_ff⁻¹` embedded in a 2×2 matrix (zero rows and columns for the clamped
/// coordinates), `None` if `H_ff` is not positive definite (the same test as
/// [`solve_free`]). The feedback gains of a stage are `−H_ff⁻¹ Q_ux`, four right-hand
/// sides with one factorisation.
#[inline(always)]
pub(crate) fn free_inverse(h: &Matrix2<f64>, free: [bool; 2]) -> Option<Matrix2<f64>> {
    match free {
        [true, true] => {
            let det = positive_definite_det(h)?;
            Some(Matrix2::new(h[(1, 1)], -h[(0, 1)], -h[(1, 0)], h[(0, 0)]) / det)
        }
        [true, false] => (h[(0, 0)] > 0.0).then(|| Matrix2::new(1.0 / h[(0, 0)], 0.0, 0.0, 0.0)),
        [false, true] => (h[(1, 1)] > 0.0).then(|| Matrix2::new(0.0, 0.0, 0.0, 1.0 / h[(1, 1)])),
        [false, false] => Some(Matrix2::zeros()),
    }
}

/// Minimises the box QP from the starting point `start` (clamped into the box first).
/// `None` if the Hessian restricted to the free coordinates is not positive definite.
/// `lower ≤ upper` is the caller's invariant (here always `lower ≤ 0 ≤ upper`, since the
/// current input is inside the box).
///
/// Fast path first: if `H` is positive definite and the unconstrained minimiser
/// `−H⁻¹ g` lies strictly inside the box, it is the (unique) solution with both
/// coordinates free, whatever the start; most stages of a solve end here.
#[inline(always)]
pub(crate) fn solve_box_qp(
    h: &Matrix2<f64>,
    g: &Vector2<f64>,
    lower: &Vector2<f64>,
    upper: &Vector2<f64>,
    start: &Vector2<f64>,
    max_iterations: usize,
) -> Option<BoxQpSolution> {
    if let Some(newton) = solve_free(h, [true, true], g) {
        let d = -newton;
        if (0..2).all(|j| lower[j] < d[j] && d[j] < upper[j]) {
            return Some(BoxQpSolution {
                delta: d,
                free: [true, true],
            });
        }
    }
    let mut d = clamp(start, lower, upper);
    let mut v = value(h, g, &d);
    // Gradient tolerance relative to the problem's scale: below it the free-subspace
    // Newton step is round-off.
    let tol = 1e-13 * (1.0 + g.amax());
    for _ in 0..max_iterations {
        let grad = g + h * d;
        let clamped = clamped_set(&d, &grad, lower, upper);
        let free = [!clamped[0], !clamped[1]];
        if clamped == [true, true] {
            break;
        }
        let free_grad_norm = (0..2)
            .filter(|&j| free[j])
            .map(|j| grad[j].abs())
            .fold(0.0, f64::max);
        if free_grad_norm < tol {
            break;
        }
        // Newton step on the free coordinates with the clamped ones held where they are
        // (Tassa et al.'s `grad_clamped = g + H (d ⊙ clamped)`).
        let held = Vector2::new(
            if clamped[0] { d[0] } else { 0.0 },
            if clamped[1] { d[1] } else { 0.0 },
        );
        let grad_held = g + h * held;
        let newton = solve_free(h, free, &grad_held)?;
        let mut search = Vector2::zeros();
        for j in 0..2 {
            if free[j] {
                search[j] = -newton[j] - d[j];
            }
        }
        let slope = search.dot(&grad);
        if slope >= 0.0 {
            // No descent left at round-off level.
            break;
        }
        let mut step = 1.0;
        let mut accepted = false;
        while step > MIN_STEP {
            let candidate = clamp(&(d + search * step), lower, upper);
            let vc = value(h, g, &candidate);
            if (vc - v) / (step * slope) >= ARMIJO {
                d = candidate;
                v = vc;
                accepted = true;
                break;
            }
            step *= SHRINK;
        }
        if !accepted {
            break;
        }
    }
    let grad = g + h * d;
    let clamped = clamped_set(&d, &grad, lower, upper);
    let free = [!clamped[0], !clamped[1]];
    // The caller factors H_ff for the gains; make sure it can.
    solve_free(h, free, &Vector2::zeros())?;
    Some(BoxQpSolution { delta: d, free })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Brute-force reference: the minimum over a fine grid refined around the best point.
    fn grid_min(h: &Matrix2<f64>, g: &Vector2<f64>, lo: &Vector2<f64>, hi: &Vector2<f64>) -> f64 {
        let (mut best, mut bx, mut by) = (f64::INFINITY, 0.0, 0.0);
        let (mut x0, mut x1, mut y0, mut y1) = (lo[0], hi[0], lo[1], hi[1]);
        for _ in 0..6 {
            let n = 60;
            for i in 0..=n {
                for j in 0..=n {
                    let d = Vector2::new(
                        x0 + (x1 - x0) * i as f64 / n as f64,
                        y0 + (y1 - y0) * j as f64 / n as f64,
                    );
                    let val = value(h, g, &d);
                    if val < best {
                        (best, bx, by) = (val, d[0], d[1]);
                    }
                }
            }
            let (wx, wy) = ((x1 - x0) / 10.0, (y1 - y0) / 10.0);
            (x0, x1) = ((bx - wx).max(lo[0]), (bx + wx).min(hi[0]));
            (y0, y1) = ((by - wy).max(lo[1]), (by + wy).min(hi[1]));
        }
        best
    }

    #[test]
    fn matches_brute_force_for_interior_and_clamped_minima() {
        let h = Matrix2::new(2.0, 0.7, 0.7, 1.0);
        let lo = Vector2::new(-0.5, -0.3);
        let hi = Vector2::new(0.4, 0.6);
        for g in [
            Vector2::new(0.1, -0.2), // interior
            Vector2::new(-3.0, 0.1), // x at upper
            Vector2::new(5.0, 5.0),  // both at lower
            Vector2::new(-1.0, 2.0), // mixed
        ] {
            let sol = solve_box_qp(&h, &g, &lo, &hi, &Vector2::zeros(), 20).unwrap();
            let reference = grid_min(&h, &g, &lo, &hi);
            assert!(
                (value(&h, &g, &sol.delta) - reference).abs() < 1e-9,
                "g = {g}: {} vs {reference}",
                value(&h, &g, &sol.delta)
            );
            // KKT: free coordinates have zero gradient, clamped ones push outward.
            let grad = g + h * sol.delta;
            for j in 0..2 {
                if sol.free[j] {
                    assert!(grad[j].abs() < 1e-10);
                } else if sol.delta[j] == hi[j] {
                    assert!(grad[j] < 0.0);
                } else {
                    assert_eq!(sol.delta[j], lo[j]);
                    assert!(grad[j] > 0.0);
                }
            }
        }
    }

    #[test]
    fn reports_indefinite_hessians() {
        let h = Matrix2::new(1.0, 2.0, 2.0, 1.0);
        let g = Vector2::new(0.01, 0.01);
        let lo = Vector2::new(-1.0, -1.0);
        let hi = Vector2::new(1.0, 1.0);
        assert!(solve_box_qp(&h, &g, &lo, &hi, &Vector2::zeros(), 20).is_none());
    }
}
