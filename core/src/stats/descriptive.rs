//! Descriptive statistics of series: mean, Pearson correlation, autocorrelation.

/// The mean of `xs` (0 for none).
pub fn mean(xs: impl IntoIterator<Item = f64>) -> f64 {
    let (s, n) = xs
        .into_iter()
        .fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 { 0.0 } else { s / n as f64 }
}

/// Pearson correlation of two equally long series (0 if either is constant).
pub fn correlation(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    if n < 3 {
        return 0.0;
    }
    let ma = mean(a[..n].iter().copied());
    let mb = mean(b[..n].iter().copied());
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for i in 0..n {
        let (da, db) = (a[i] - ma, b[i] - mb);
        sab += da * db;
        saa += da * da;
        sbb += db * db;
    }
    if saa <= 0.0 || sbb <= 0.0 {
        0.0
    } else {
        sab / (saa * sbb).sqrt()
    }
}

/// Lag-`k` autocorrelation of `xs` (0 if constant or too short).
pub fn autocorrelation(xs: &[f64], k: usize) -> f64 {
    let n = xs.len();
    if n <= k + 1 {
        return 0.0;
    }
    let m = mean(xs.iter().copied());
    let c0: f64 = xs.iter().map(|x| (x - m) * (x - m)).sum();
    if c0 <= 0.0 {
        return 0.0;
    }
    let ck: f64 = (k..n).map(|i| (xs[i] - m) * (xs[i - k] - m)).sum();
    ck / c0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn correlation_of_a_line_is_one() {
        let a: Vec<f64> = (0..10).map(f64::from).collect();
        let b: Vec<f64> = a.iter().map(|x| 3.0 - 2.0 * x).collect();
        assert!((correlation(&a, &b) + 1.0).abs() < 1e-12);
    }

    #[test]
    fn autocorrelation_of_an_alternating_series_is_minus_one_at_lag_one() {
        let a: Vec<f64> = (0..200)
            .map(|i| if i % 2 == 0 { 1.0 } else { -1.0 })
            .collect();
        assert!((autocorrelation(&a, 1) + 1.0).abs() < 0.01);
        assert!((autocorrelation(&a, 2) - 1.0).abs() < 0.02);
        assert_eq!(mean([1.0, 2.0, 6.0]), 3.0);
        assert_eq!(mean(std::iter::empty()), 0.0);
    }
}
