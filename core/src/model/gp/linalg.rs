//! Triangular solves with many right-hand sides, `L X = B` and `Lᵀ X = B` for a lower
//! `M × M` factor and an `M × N` block, the bulk of a likelihood-gradient evaluation
//! (`N` in the hundreds or thousands, `M` ≈ 50).
//!
//! Both are substitution column by column, written as `axpy`s on contiguous slices
//! (column-major: a column of `B` is contiguous, so is a column of `L`, and a row of
//! `L` is a column of the copy `Lᵀ`), which the compiler vectorises. nalgebra's generic
//! versions do the same arithmetic through strided views, ~5× slower here. `L X = B`
//! performs exactly nalgebra's operations; `Lᵀ X = B` subtracts the same products in a
//! different order (column-oriented rather than dot products), equal to rounding.
//!
//! On x86-64 CPUs with AVX2 the loops run compiled for AVX2 (wider vectors, no fused
//! multiply-adds, so bit for bit the same results as the baseline build).

use nalgebra::DMatrix;

/// Solves `L X = B` in place (`B ← L⁻¹ B`); `false` if a diagonal entry of `L` is zero
/// or not finite (nothing is guaranteed about `B` then).
pub(crate) fn solve_lower(l: &DMatrix<f64>, b: &mut DMatrix<f64>) -> bool {
    let m = l.nrows();
    debug_assert!(l.ncols() == m && b.nrows() == m);
    if !diagonal_ok(l) {
        return false;
    }
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2 (checked just above).
        unsafe { lower_avx2(l.as_slice(), b.as_mut_slice(), m) };
        return true;
    }
    lower(l.as_slice(), b.as_mut_slice(), m);
    true
}

/// Solves `Lᵀ X = B` in place (`B ← L⁻ᵀ B`); `false` if a diagonal entry of `L` is zero
/// or not finite.
pub(crate) fn solve_lower_tr(l: &DMatrix<f64>, b: &mut DMatrix<f64>) -> bool {
    let m = l.nrows();
    debug_assert!(l.ncols() == m && b.nrows() == m);
    if !diagonal_ok(l) {
        return false;
    }
    let u = l.transpose(); // column i of Lᵀ = row i of L, contiguous
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2 (checked just above).
        unsafe { upper_avx2(u.as_slice(), b.as_mut_slice(), m) };
        return true;
    }
    upper(u.as_slice(), b.as_mut_slice(), m);
    true
}

fn diagonal_ok(l: &DMatrix<f64>) -> bool {
    l.diagonal().iter().all(|d| *d != 0.0 && d.is_finite())
}

/// Columns of `B` solved together: each entry of `L` is loaded once per block.
const BLOCK: usize = 4;

/// Forward substitution on every column of `b` (column-major `m × n`) with the lower
/// triangle of `l` (column-major `m × m`), [`BLOCK`] columns at a time (each column
/// sees exactly the operations of a one-column substitution).
#[inline(always)]
fn lower(l: &[f64], b: &mut [f64], m: usize) {
    let mut blocks = b.chunks_exact_mut(m * BLOCK);
    for block in &mut blocks {
        let (x0, rest) = block.split_at_mut(m);
        let (x1, rest) = rest.split_at_mut(m);
        let (x2, x3) = rest.split_at_mut(m);
        for k in 0..m {
            let col = &l[k * m..(k + 1) * m];
            let d = col[k];
            let (a0, a1, a2, a3) = (x0[k] / d, x1[k] / d, x2[k] / d, x3[k] / d);
            (x0[k], x1[k], x2[k], x3[k]) = (a0, a1, a2, a3);
            let r = k + 1..m;
            for ((((li, y0), y1), y2), y3) in col[r.clone()]
                .iter()
                .zip(&mut x0[r.clone()])
                .zip(&mut x1[r.clone()])
                .zip(&mut x2[r.clone()])
                .zip(&mut x3[r])
            {
                *y0 -= li * a0;
                *y1 -= li * a1;
                *y2 -= li * a2;
                *y3 -= li * a3;
            }
        }
    }
    for x in blocks.into_remainder().chunks_exact_mut(m) {
        for k in 0..m {
            let col = &l[k * m..(k + 1) * m];
            let xk = x[k] / col[k];
            x[k] = xk;
            for (xi, li) in x[k + 1..].iter_mut().zip(&col[k + 1..]) {
                *xi -= li * xk;
            }
        }
    }
}

/// Back substitution on every column of `b` with the upper triangle of `u`
/// (column-major `m × m`), [`BLOCK`] columns at a time.
#[inline(always)]
fn upper(u: &[f64], b: &mut [f64], m: usize) {
    let mut blocks = b.chunks_exact_mut(m * BLOCK);
    for block in &mut blocks {
        let (x0, rest) = block.split_at_mut(m);
        let (x1, rest) = rest.split_at_mut(m);
        let (x2, x3) = rest.split_at_mut(m);
        for k in (0..m).rev() {
            let col = &u[k * m..(k + 1) * m];
            let d = col[k];
            let (a0, a1, a2, a3) = (x0[k] / d, x1[k] / d, x2[k] / d, x3[k] / d);
            (x0[k], x1[k], x2[k], x3[k]) = (a0, a1, a2, a3);
            for ((((ui, y0), y1), y2), y3) in col[..k]
                .iter()
                .zip(&mut x0[..k])
                .zip(&mut x1[..k])
                .zip(&mut x2[..k])
                .zip(&mut x3[..k])
            {
                *y0 -= ui * a0;
                *y1 -= ui * a1;
                *y2 -= ui * a2;
                *y3 -= ui * a3;
            }
        }
    }
    for x in blocks.into_remainder().chunks_exact_mut(m) {
        for k in (0..m).rev() {
            let col = &u[k * m..(k + 1) * m];
            let xk = x[k] / col[k];
            x[k] = xk;
            for (xi, ui) in x[..k].iter_mut().zip(&col[..k]) {
                *xi -= ui * xk;
            }
        }
    }
}

/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn lower_avx2(l: &[f64], b: &mut [f64], m: usize) {
    lower(l, b, m)
}

/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn upper_avx2(u: &[f64], b: &mut [f64], m: usize) {
    upper(u, b, m)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn factor(m: usize) -> DMatrix<f64> {
        let a = DMatrix::from_fn(m, m, |i, j| ((i * 7 + j * 3) % 5) as f64 / 7.0);
        let spd = &a * a.transpose() + DMatrix::identity(m, m) * 0.5;
        spd.cholesky().unwrap().unpack()
    }

    #[test]
    fn match_nalgebra() {
        let l = factor(13);
        let b = DMatrix::from_fn(13, 11, |i, j| (i as f64 - 4.0) * 0.3 + j as f64 * 0.1);
        let mut ours = b.clone();
        assert!(solve_lower(&l, &mut ours));
        let mut theirs = b.clone();
        assert!(l.solve_lower_triangular_mut(&mut theirs));
        assert_eq!(ours, theirs, "the same operations as nalgebra's");
        let mut ours = b.clone();
        assert!(solve_lower_tr(&l, &mut ours));
        let mut theirs = b.clone();
        assert!(l.tr_solve_lower_triangular_mut(&mut theirs));
        assert!((ours - theirs).amax() < 1e-12);
        let mut portable = b.clone();
        upper(l.transpose().as_slice(), portable.as_mut_slice(), 13);
        let mut dispatched = b.clone();
        assert!(solve_lower_tr(&l, &mut dispatched));
        assert_eq!(
            portable, dispatched,
            "AVX2 and baseline builds agree bit for bit"
        );
        let mut singular = l.clone();
        singular[(3, 3)] = 0.0;
        assert!(!solve_lower(&singular, &mut b.clone()));
        assert!(!solve_lower_tr(&singular, &mut b.clone()));
    }
}
