//! The exact GP against hand-computed closed forms (1 and 2 training points).

use cloudpilot_core::model::gp::GpInput;
use cloudpilot_core::model::gp::dense::DenseGp;
use cloudpilot_core::model::gp::kernel::Hyperparameters;

fn hyper() -> Hyperparameters {
    Hyperparameters {
        signal_variance: 0.7,
        length_scales: [0.5, 1.0, 2.0, 0.8],
        noise_variance: 0.05,
    }
}

/// k(a, b) written out independently of the kernel module.
fn k_by_hand(h: &Hyperparameters, a: &GpInput, b: &GpInput) -> f64 {
    let mut s = 0.0;
    for d in 0..4 {
        s += ((a[d] - b[d]) / h.length_scales[d]).powi(2);
    }
    h.signal_variance * (-0.5 * s).exp()
}

#[test]
fn one_point_posterior_and_evidence_match_closed_form() {
    let h = hyper();
    let x1 = GpInput::new(0.1, -0.2, 0.3, 0.0);
    let y1 = 0.4;
    let gp = DenseGp::fit(&[x1], &[y1], h).unwrap();
    let xs = GpInput::new(0.3, 0.1, -0.2, 0.5);
    let k = k_by_hand(&h, &xs, &x1);
    let s = h.signal_variance + h.noise_variance;
    let (mean, var) = gp.predict(&xs);
    assert!((mean - k * y1 / s).abs() < 1e-14);
    assert!((var - (h.signal_variance - k * k / s)).abs() < 1e-14);
    let lml = -0.5 * y1 * y1 / s - 0.5 * s.ln() - 0.5 * (2.0 * std::f64::consts::PI).ln();
    assert!((gp.log_marginal_likelihood() - lml).abs() < 1e-14);
    // At the training point itself the variance is σ_s² σ_n² / (σ_s² + σ_n²).
    let (_, var_at) = gp.predict(&x1);
    assert!((var_at - h.signal_variance * h.noise_variance / s).abs() < 1e-14);
}

#[test]
fn two_point_posterior_and_evidence_match_closed_form() {
    let h = hyper();
    let x = [
        GpInput::new(0.0, 0.0, 0.1, 0.2),
        GpInput::new(0.4, -0.3, 0.0, 0.1),
    ];
    let y = [0.25, -0.1];
    let gp = DenseGp::fit(&x, &y, h).unwrap();
    // C = K + σ_n² I = [[a, b], [b, a]], C⁻¹ = [[a, −b], [−b, a]] / (a² − b²).
    let a = h.signal_variance + h.noise_variance;
    let b = k_by_hand(&h, &x[0], &x[1]);
    let det = a * a - b * b;
    let alpha = [(a * y[0] - b * y[1]) / det, (-b * y[0] + a * y[1]) / det];
    let xs = GpInput::new(0.2, -0.1, 0.05, 0.3);
    let k = [k_by_hand(&h, &xs, &x[0]), k_by_hand(&h, &xs, &x[1])];
    let mean = k[0] * alpha[0] + k[1] * alpha[1];
    let quad_k = (a * k[0] * k[0] - 2.0 * b * k[0] * k[1] + a * k[1] * k[1]) / det;
    let (m, v) = gp.predict(&xs);
    assert!((m - mean).abs() < 1e-13, "{m} vs {mean}");
    assert!((v - (h.signal_variance - quad_k)).abs() < 1e-13);
    let quad_y = y[0] * alpha[0] + y[1] * alpha[1];
    let lml = -0.5 * quad_y - 0.5 * det.ln() - (2.0 * std::f64::consts::PI).ln();
    assert!((gp.log_marginal_likelihood() - lml).abs() < 1e-13);
}

#[test]
fn rejects_bad_hyperparameters_and_mismatched_data() {
    let x = [GpInput::zeros()];
    let mut h = hyper();
    h.noise_variance = 0.0;
    assert!(DenseGp::fit(&x, &[1.0], h).is_err());
    assert!(DenseGp::fit(&x, &[1.0, 2.0], hyper()).is_err());
    assert!(DenseGp::fit(&x, &[f64::NAN], hyper()).is_err());
}
