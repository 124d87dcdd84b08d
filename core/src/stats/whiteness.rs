//! Whiteness of a residual series: the Ljung–Box portmanteau test.

use serde::{Deserialize, Serialize};

use super::descriptive::mean;
use super::distributions::normal_upper_tail;

/// Whiteness test of one residual component.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LjungBox {
    /// `Q = n(n+2) Σ ρ_k²/(n−k)`.
    pub q: f64,
    /// Number of lags (degrees of freedom).
    pub lags: usize,
    /// Approximate p-value (Wilson–Hilferty χ² approximation); small = not white.
    pub p_value: f64,
}

/// Ljung–Box test of `series` with `lags` lags.
pub fn ljung_box(series: &[f64], lags: usize) -> LjungBox {
    let n = series.len();
    let lags = lags.min(n.saturating_sub(2)).max(1);
    let m = mean(series.iter().copied());
    let c0: f64 = series.iter().map(|x| (x - m) * (x - m)).sum();
    let mut q = 0.0;
    if c0 > 0.0 && n > lags + 1 {
        for k in 1..=lags {
            let ck: f64 = (k..n).map(|i| (series[i] - m) * (series[i - k] - m)).sum();
            let rho = ck / c0;
            q += rho * rho / (n - k) as f64;
        }
        q *= (n * (n + 2)) as f64;
    }
    // Wilson–Hilferty: (Q/k)^(1/3) is close to normal with mean 1 − 2/(9k).
    let k = lags as f64;
    let s = (2.0 / (9.0 * k)).sqrt();
    let z = ((q / k).cbrt() - (1.0 - 2.0 / (9.0 * k))) / s;
    LjungBox {
        q,
        lags,
        p_value: normal_upper_tail(z),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    #[test]
    fn ljung_box_accepts_white_noise_and_rejects_an_ar1() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let normal = Normal::new(0.0, 1.0).unwrap();
        let white: Vec<f64> = (0..2000).map(|_| normal.sample(&mut rng)).collect();
        let lb = ljung_box(&white, 10);
        assert!(lb.p_value > 0.01, "{lb:?}");
        let mut ar = vec![0.0; 2000];
        for i in 1..ar.len() {
            ar[i] = 0.5 * ar[i - 1] + white[i];
        }
        let lb = ljung_box(&ar, 10);
        assert!(lb.p_value < 1e-6 && lb.q > 300.0, "{lb:?}");
    }
}
