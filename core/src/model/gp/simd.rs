//! The `O(M)` posterior-mean (and gradient) kernel of [`super::sparse::SparseGp`]: one
//! pass over the inducing inputs, `LANES` at a time.
//!
//! The inducing inputs are stored in chunks of [`LANES`] ([`Chunk`]: scaled by
//! `1/(√2 ℓ)`, so the ½ of the kernel is folded in, dimension-major within the chunk,
//! with their weights `σ_s² α_m`; the last chunk is padded with zero weights so the loop
//! has no remainder). Per lane the kernel accumulates `w_m = σ_s² α_m exp(−‖z_m − xs‖²)`
//! and `w_m (z_m − xs)_d` with `xs = x/(√2 ℓ)`; the lanes are summed in a fixed order at
//! the end.
//!
//! The vector paths evaluate `e^{−y}` with a degree-10 polynomial after the usual
//! `k ln 2` reduction (relative error ≤ 3e-13, tested), the portable path with
//! [`super::kernel::exp_nonpositive`] (degree 12, a few ulp).
//!
//! Three implementations of the same arithmetic, chosen at run time:
//! - x86-64 with AVX-512F: one 8-wide vector per chunk, fused multiply-adds;
//! - x86-64 with AVX2 and FMA: each chunk as two 4-wide halves, fused multiply-adds
//!   (lane for lane the same operations as the AVX-512 path, so the two agree bit for bit);
//! - portable (any target, or x86-64 without AVX2/FMA): plain `f64` code the compiler
//!   vectorises as far as the baseline allows (2-wide SSE2 on x86-64, ≈ 3–5× slower).
//!
//! All are deterministic (no data-dependent order). The portable path has its own exp
//! and rounds each multiply-add twice, so it agrees with the vector paths to ≈ 3e-13
//! relative, not bit for bit: a machine without AVX2+FMA predicts the same means and
//! Jacobians to ~12 digits.

use super::INPUT_DIM;
use super::kernel::exp_nonpositive;

/// Number of inducing inputs handled together (one 512-bit vector of `f64`).
pub(crate) const LANES: usize = 8;

/// `LANES` inducing inputs of one output.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[repr(C, align(64))]
pub(crate) struct Chunk {
    /// `u_{m,d} / (√2 ℓ_d)` for the chunk's `m`, per dimension `d`.
    pub z: [[f64; LANES]; INPUT_DIM],
    /// `σ_s² α_m`; 0 for the padding after the last inducing input.
    pub alpha: [f64; LANES],
}

/// `Σ_m w_m` at the scaled input `xs = x/(√2 ℓ)`.
pub(crate) fn mean(chunks: &[Chunk], xs: &[f64; INPUT_DIM]) -> f64 {
    #[cfg(target_arch = "x86_64")]
    match x86::level() {
        // SAFETY: the CPU supports the features of the kernel called (checked by `level`).
        x86::Level::Avx512 => return unsafe { x86::mean_avx512(chunks, xs) },
        x86::Level::Avx2Fma => return unsafe { x86::mean_avx2(chunks, xs) },
        x86::Level::Baseline => {}
    }
    portable::mean(chunks, xs)
}

/// `(Σ_m w_m, Σ_m w_m (z_m − xs))` at the scaled input `xs = x/(√2 ℓ)`.
pub(crate) fn mean_and_gradient(
    chunks: &[Chunk],
    xs: &[f64; INPUT_DIM],
) -> (f64, [f64; INPUT_DIM]) {
    #[cfg(target_arch = "x86_64")]
    match x86::level() {
        // SAFETY: the CPU supports the features of the kernel called (checked by `level`).
        x86::Level::Avx512 => return unsafe { x86::mean_and_gradient_avx512(chunks, xs) },
        x86::Level::Avx2Fma => return unsafe { x86::mean_and_gradient_avx2(chunks, xs) },
        x86::Level::Baseline => {}
    }
    portable::mean_and_gradient(chunks, xs)
}

/// The lanes of a per-lane accumulator, summed pairwise in a fixed order.
#[inline(always)]
fn lane_sum(v: &[f64; LANES]) -> f64 {
    ((v[0] + v[4]) + (v[2] + v[6])) + ((v[1] + v[5]) + (v[3] + v[7]))
}

mod portable {
    use super::{Chunk, INPUT_DIM, LANES, exp_nonpositive, lane_sum};

    /// The chunk's weights `w` and differences `z − xs` (dimension-major).
    #[inline(always)]
    fn weights(chunk: &Chunk, xs: &[f64; INPUT_DIM]) -> ([f64; LANES], [[f64; LANES]; INPUT_DIM]) {
        let diff: [[f64; LANES]; INPUT_DIM] =
            std::array::from_fn(|d| std::array::from_fn(|l| chunk.z[d][l] - xs[d]));
        let w = std::array::from_fn(|l| {
            let r2 = diff[0][l] * diff[0][l]
                + diff[1][l] * diff[1][l]
                + diff[2][l] * diff[2][l]
                + diff[3][l] * diff[3][l];
            chunk.alpha[l] * exp_nonpositive(-r2)
        });
        (w, diff)
    }

    pub(super) fn mean(chunks: &[Chunk], xs: &[f64; INPUT_DIM]) -> f64 {
        let mut acc = [0.0; LANES];
        for chunk in chunks {
            let (w, _) = weights(chunk, xs);
            for l in 0..LANES {
                acc[l] += w[l];
            }
        }
        lane_sum(&acc)
    }

    pub(super) fn mean_and_gradient(
        chunks: &[Chunk],
        xs: &[f64; INPUT_DIM],
    ) -> (f64, [f64; INPUT_DIM]) {
        let mut acc_mean = [0.0; LANES];
        let mut acc_grad = [[0.0; LANES]; INPUT_DIM];
        for chunk in chunks {
            let (w, diff) = weights(chunk, xs);
            for l in 0..LANES {
                acc_mean[l] += w[l];
                for d in 0..INPUT_DIM {
                    acc_grad[d][l] += w[l] * diff[d][l];
                }
            }
        }
        (
            lane_sum(&acc_mean),
            std::array::from_fn(|d| lane_sum(&acc_grad[d])),
        )
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;

    use super::{Chunk, INPUT_DIM, LANES};

    const MAGIC: f64 = 6_755_399_441_055_744.0;
    const LN2_HI: f64 = 6.931_471_803_691_238e-1;
    const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
    /// `(−1)ⁿ/n!`, `n = 0..=10`: `e^{−s} = Σ Cₙ sⁿ` truncated at degree 10, whose error
    /// for `|s| ≤ ln2/2` is below `(ln2/2)¹¹/11! < 2.2e-13` (relative error ≤ 3e-13).
    const C: [f64; 11] = [
        1.0,
        -1.0,
        0.5,
        -1.0 / 6.0,
        1.0 / 24.0,
        -1.0 / 120.0,
        1.0 / 720.0,
        -1.0 / 5_040.0,
        1.0 / 40_320.0,
        -1.0 / 362_880.0,
        1.0 / 3_628_800.0,
    ];

    /// Which kernel the CPU can run.
    #[derive(Clone, Copy)]
    pub(super) enum Level {
        Avx512,
        Avx2Fma,
        Baseline,
    }

    /// The widest kernel the CPU supports (std caches the CPUID answers).
    #[inline(always)]
    pub(super) fn level() -> Level {
        if std::is_x86_feature_detected!("avx512f") {
            Level::Avx512
        } else if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            Level::Avx2Fma
        } else {
            Level::Baseline
        }
    }

    /// The 4-wide (`__m256d`) and 8-wide (`__m512d`) kernels, written once.
    macro_rules! kernel {
        (
            $feature:literal, $vec:ty, $width:literal,
            $mean:ident, $mean_and_gradient:ident,
            set1 = $set1:ident, setzero = $setzero:ident, load = $load:ident, add = $add:ident, sub = $sub:ident, mul = $mul:ident,
            min = $min:ident, fmadd = $fmadd:ident,
            fnmadd = $fnmadd:ident, set1_epi64 = $set1_epi64:ident,
            add_epi64 = $add_epi64:ident, slli_epi64 = $slli_epi64:ident,
            castpd_si = $castpd_si:ident, castsi_pd = $castsi_pd:ident $(,)?
        ) => {
            /// `e^{−y}` for `y ≥ 0` on a vector (clamped at `y = 708`, where it underflows
            /// anyway): `−y = k ln 2 − s` with `k = round(−y / ln 2)` by the magic-number
            /// trick, `e^{−s}` by its degree-10 Taylor polynomial in Estrin's form (a short
            /// dependency chain), `2^k` assembled in the exponent bits.
            #[target_feature(enable = $feature)]
            fn exp_neg(y: $vec) -> $vec {
                let c = |v: f64| $set1(v);
                let y = $min(y, c(708.0));
                let magic = c(MAGIC);
                let t = $fnmadd(y, c(std::f64::consts::LOG2_E), magic);
                let k = $sub(t, magic);
                let s = $fmadd(k, c(LN2_LO), $fmadd(k, c(LN2_HI), y));
                let s2 = $mul(s, s);
                let s4 = $mul(s2, s2);
                let s8 = $mul(s4, s4);
                let pair = |i: usize| $fmadd(c(C[i + 1]), s, c(C[i]));
                let b0 = $fmadd(pair(2), s2, pair(0));
                let b1 = $fmadd(pair(6), s2, pair(4));
                let b2 = $fmadd(c(C[10]), s2, pair(8));
                let p = $fmadd(b2, s8, $fmadd(b1, s4, b0));
                // 2^k in the exponent bits: t's low mantissa bits hold k (−1022 ≤ k ≤ 0).
                let bias = $set1_epi64(1023 - MAGIC.to_bits() as i64);
                let e = $slli_epi64::<52>($add_epi64($castpd_si(t), bias));
                $mul(p, $castsi_pd(e))
            }

            /// `(w, z − xs)` for lanes `offset..offset + width` of a chunk.
            #[target_feature(enable = $feature)]
            fn weights(
                chunk: &Chunk,
                offset: usize,
                xs: &[$vec; INPUT_DIM],
            ) -> ($vec, [$vec; INPUT_DIM]) {
                let load = |v: &[f64; LANES]| {
                    let lanes: &[f64; $width] = v[offset..offset + $width]
                        .try_into()
                        .unwrap_or(&[0.0; $width]);
                    // SAFETY: `lanes` is `$width` readable f64.
                    unsafe { $load(lanes.as_ptr()) }
                };
                let d: [$vec; INPUT_DIM] = std::array::from_fn(|j| $sub(load(&chunk.z[j]), xs[j]));
                let r2 = $fmadd(
                    d[3],
                    d[3],
                    $fmadd(d[2], d[2], $fmadd(d[1], d[1], $mul(d[0], d[0]))),
                );
                let e = exp_neg(r2);
                ($mul(load(&chunk.alpha), e), d)
            }

            /// Sums the per-lane accumulators (`LANES / width` vectors) in
            /// `lane_sum`'s order.
            #[target_feature(enable = $feature)]
            fn reduce(acc: &[$vec; LANES / $width]) -> f64 {
                sum_lanes(acc)
            }

            /// # Safety
            /// The CPU must support the target feature of this function.
            #[target_feature(enable = $feature)]
            pub(in crate::model::gp::simd) unsafe fn $mean(
                chunks: &[Chunk],
                xs: &[f64; INPUT_DIM],
            ) -> f64 {
                let xs = xs.map(|v| $set1(v));
                let mut acc = [$setzero(); LANES / $width];
                for chunk in chunks {
                    for (h, a) in acc.iter_mut().enumerate() {
                        let (w, _) = weights(chunk, h * $width, &xs);
                        *a = $add(*a, w);
                    }
                }
                reduce(&acc)
            }

            /// # Safety
            /// The CPU must support the target feature of this function.
            #[target_feature(enable = $feature)]
            pub(in crate::model::gp::simd) unsafe fn $mean_and_gradient(
                chunks: &[Chunk],
                xs: &[f64; INPUT_DIM],
            ) -> (f64, [f64; INPUT_DIM]) {
                let xs = xs.map(|v| $set1(v));
                let mut acc_mean = [$setzero(); LANES / $width];
                let mut acc_grad = [[$setzero(); LANES / $width]; INPUT_DIM];
                for chunk in chunks {
                    for h in 0..LANES / $width {
                        let (w, d) = weights(chunk, h * $width, &xs);
                        acc_mean[h] = $add(acc_mean[h], w);
                        for j in 0..INPUT_DIM {
                            acc_grad[j][h] = $fmadd(w, d[j], acc_grad[j][h]);
                        }
                    }
                }
                (
                    reduce(&acc_mean),
                    std::array::from_fn(|j| reduce(&acc_grad[j])),
                )
            }
        };
    }

    /// `((v0 + v4) + (v2 + v6)) + ((v1 + v5) + (v3 + v7))` of the 4 lanes
    /// `[v0 + v4, v1 + v5, v2 + v6, v3 + v7]`: `lane_sum`'s order, by halving.
    #[target_feature(enable = "avx2")]
    fn sum_halves(t: __m256d) -> f64 {
        let q = _mm_add_pd(_mm256_castpd256_pd128(t), _mm256_extractf128_pd::<1>(t));
        _mm_cvtsd_f64(_mm_add_sd(q, _mm_unpackhi_pd(q, q)))
    }

    mod avx2 {
        use super::*;

        /// The two 4-lane halves of an 8-lane accumulator, summed in `lane_sum`'s order.
        #[target_feature(enable = "avx2,fma")]
        fn sum_lanes(acc: &[__m256d; 2]) -> f64 {
            sum_halves(_mm256_add_pd(acc[0], acc[1]))
        }

        kernel!(
            "avx2,fma",
            __m256d,
            4,
            mean_avx2,
            mean_and_gradient_avx2,
            set1 = _mm256_set1_pd,
            setzero = _mm256_setzero_pd,
            load = _mm256_loadu_pd,
            add = _mm256_add_pd,
            sub = _mm256_sub_pd,
            mul = _mm256_mul_pd,
            min = _mm256_min_pd,
            fmadd = _mm256_fmadd_pd,
            fnmadd = _mm256_fnmadd_pd,
            set1_epi64 = _mm256_set1_epi64x,
            add_epi64 = _mm256_add_epi64,
            slli_epi64 = _mm256_slli_epi64,
            castpd_si = _mm256_castpd_si256,
            castsi_pd = _mm256_castsi256_pd,
        );
    }

    mod avx512 {
        use super::*;

        /// An 8-lane accumulator summed in `lane_sum`'s order.
        #[target_feature(enable = "avx512f")]
        fn sum_lanes(acc: &[__m512d; 1]) -> f64 {
            let v = acc[0];
            sum_halves(_mm256_add_pd(
                _mm512_castpd512_pd256(v),
                _mm512_extractf64x4_pd::<1>(v),
            ))
        }

        kernel!(
            "avx512f",
            __m512d,
            8,
            mean_avx512,
            mean_and_gradient_avx512,
            set1 = _mm512_set1_pd,
            setzero = _mm512_setzero_pd,
            load = _mm512_loadu_pd,
            add = _mm512_add_pd,
            sub = _mm512_sub_pd,
            mul = _mm512_mul_pd,
            min = _mm512_min_pd,
            fmadd = _mm512_fmadd_pd,
            fnmadd = _mm512_fnmadd_pd,
            set1_epi64 = _mm512_set1_epi64,
            add_epi64 = _mm512_add_epi64,
            slli_epi64 = _mm512_slli_epi64,
            castpd_si = _mm512_castpd_si512,
            castsi_pd = _mm512_castsi512_pd,
        );
    }

    pub(super) use avx2::{mean_and_gradient_avx2, mean_avx2};
    pub(super) use avx512::{mean_and_gradient_avx512, mean_avx512};
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chunks(m: usize) -> Vec<Chunk> {
        let mut out = vec![Chunk::default(); m.div_ceil(LANES)];
        for i in 0..m {
            let c = &mut out[i / LANES];
            for d in 0..INPUT_DIM {
                c.z[d][i % LANES] = ((i * 7 + d * 3) % 11) as f64 / 5.0 - 1.0;
            }
            c.alpha[i % LANES] = ((i * 5) % 9) as f64 / 4.0 - 1.0;
        }
        out
    }

    /// The reference: the definition with `f64::exp`, summed in plain order.
    fn reference(chunks: &[Chunk], xs: &[f64; INPUT_DIM]) -> (f64, [f64; INPUT_DIM]) {
        let (mut m, mut g) = (0.0, [0.0; INPUT_DIM]);
        for c in chunks {
            for l in 0..LANES {
                let d: [f64; INPUT_DIM] = std::array::from_fn(|j| c.z[j][l] - xs[j]);
                let w = c.alpha[l] * (-d.iter().map(|v| v * v).sum::<f64>()).exp();
                m += w;
                for j in 0..INPUT_DIM {
                    g[j] += w * d[j];
                }
            }
        }
        (m, g)
    }

    #[test]
    fn dispatched_and_portable_kernels_match_the_definition() {
        let c = chunks(50);
        let scale: f64 = c.iter().flat_map(|c| c.alpha.iter()).map(|a| a.abs()).sum();
        for k in 0..40 {
            let xs: [f64; INPUT_DIM] =
                std::array::from_fn(|d| ((k * 13 + d * 7) % 17) as f64 / 6.0 - 1.4);
            let (m_ref, g_ref) = reference(&c, &xs);
            for (m, g) in [
                mean_and_gradient(&c, &xs),
                portable::mean_and_gradient(&c, &xs),
            ] {
                assert!((m - m_ref).abs() <= 1e-14 * scale, "{m} vs {m_ref}");
                for j in 0..INPUT_DIM {
                    assert!(
                        (g[j] - g_ref[j]).abs() <= 1e-14 * scale,
                        "{g:?} vs {g_ref:?}"
                    );
                }
            }
            assert!((mean(&c, &xs) - m_ref).abs() <= 1e-14 * scale);
            assert!((portable::mean(&c, &xs) - m_ref).abs() <= 1e-14 * scale);
            #[cfg(target_arch = "x86_64")]
            if std::is_x86_feature_detected!("avx512f")
                && std::is_x86_feature_detected!("avx2")
                && std::is_x86_feature_detected!("fma")
            {
                // SAFETY: the features were just detected.
                let (a, b) = unsafe {
                    (
                        x86::mean_and_gradient_avx2(&c, &xs),
                        x86::mean_and_gradient_avx512(&c, &xs),
                    )
                };
                assert_eq!(a, b, "the AVX2 and AVX-512 kernels agree bit for bit");
            }
        }
    }

    /// The dispatched kernel's exp, through a single inducing input with unit weight:
    /// `mean = e^{−y}` at `‖z − xs‖² = y`.
    #[test]
    fn dispatched_exp_is_accurate_to_3e_13() {
        let mut worst: f64 = 0.0;
        for i in 0..=20_000 {
            let y = 700.0 * (i as f64 / 20_000.0).powi(3);
            let mut chunk = Chunk::default();
            chunk.z[0][0] = y.sqrt();
            chunk.alpha[0] = 1.0;
            let got = mean(&[chunk], &[0.0; INPUT_DIM]);
            let want = (-(y.sqrt() * y.sqrt())).exp();
            worst = worst.max((got - want).abs() / want);
        }
        assert!(worst <= 3e-13, "worst relative error {worst}");
        let mut far = Chunk::default();
        far.z[0][0] = 1e3;
        far.alpha[0] = 1.0;
        assert!(mean(&[far], &[0.0; INPUT_DIM]) <= 1e-300);
    }
}
