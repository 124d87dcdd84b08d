//! FITC and VFE: agreement with the exact GP when U = X, with the independently
//! computed closed-form fixture (core/tests/fixtures/gp_reference.py) when M < N, and
//! analytic gradients against central differences.

use cloudpilot_core::model::gp::dense::DenseGp;
use cloudpilot_core::model::gp::kernel::{Hyperparameters, LogHyper, N_HYPER};
use cloudpilot_core::model::gp::residual::ResidualGp;
use cloudpilot_core::model::gp::sparse::{
    SparseGp, log_marginal_likelihood, log_marginal_likelihood_with_gradient,
};
use cloudpilot_core::model::gp::{GpInput, SparseMethod};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;

const METHODS: [SparseMethod; 2] = [SparseMethod::Fitc, SparseMethod::Vfe];

fn dataset(n: usize, seed: u64) -> (Vec<GpInput>, Vec<f64>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let xs: Vec<GpInput> = (0..n)
        .map(|_| GpInput::from_fn(|_, _| rng.random_range(-0.6..0.6)))
        .collect();
    let ys = xs
        .iter()
        .map(|x| {
            0.3 * (3.0 * x[0]).sin() * (2.0 * x[2]).cos()
                + 0.2 * x[1] * x[3]
                + 0.01 * rng.random_range(-1.0..1.0)
        })
        .collect();
    (xs, ys)
}

fn hyper() -> Hyperparameters {
    Hyperparameters {
        signal_variance: 0.05,
        length_scales: [0.4, 0.7, 0.5, 1.1],
        noise_variance: 1e-3,
    }
}

#[test]
fn inducing_equal_to_training_points_reproduces_the_exact_gp() {
    let (xs, ys) = dataset(60, 1);
    let (tests, _) = dataset(25, 2);
    let dense = DenseGp::fit(&xs, &ys, hyper()).unwrap();
    for method in METHODS {
        let sparse = SparseGp::fit(&xs, &ys, &xs, hyper(), method).unwrap();
        for t in tests.iter().chain(&xs[..5]) {
            let (m_d, v_d) = dense.predict(t);
            let (m_s, v_s) = sparse.predict(t);
            assert!(
                (m_d - m_s).abs() < 1e-6,
                "{method}: mean {m_s} vs exact {m_d}"
            );
            assert!(
                (v_d - v_s).abs() < 1e-6,
                "{method}: var {v_s} vs exact {v_d}"
            );
            let (m_g, _) = sparse.mean_and_gradient(t);
            assert!((m_g - m_s).abs() < 1e-12);
        }
        let lml_dense = dense.log_marginal_likelihood();
        assert!(
            (sparse.log_marginal_likelihood() - lml_dense).abs() < 1e-4 * lml_dense.abs().max(1.0),
            "{method}: lml {} vs exact {lml_dense}",
            sparse.log_marginal_likelihood()
        );
    }
}

#[derive(Deserialize)]
struct Fixture {
    inputs: Vec<[f64; 4]>,
    targets: Vec<f64>,
    inducing: Vec<[f64; 4]>,
    test_inputs: Vec<[f64; 4]>,
    cases: Vec<Case>,
}

#[derive(Deserialize)]
struct Case {
    method: String,
    signal_variance: f64,
    length_scales: [f64; 4],
    noise_variance: f64,
    log_marginal_likelihood: f64,
    test_mean: Vec<f64>,
    test_variance: Vec<f64>,
}

fn to_inputs(v: &[[f64; 4]]) -> Vec<GpInput> {
    v.iter().map(|a| GpInput::from_column_slice(a)).collect()
}

#[test]
fn sparse_likelihood_and_predictions_match_the_independent_fixture() {
    let fixture: Fixture =
        serde_json::from_str(include_str!("fixtures/gp_reference.json")).expect("fixture parses");
    let xs = to_inputs(&fixture.inputs);
    let us = to_inputs(&fixture.inducing);
    let ts = to_inputs(&fixture.test_inputs);
    assert!(us.len() < xs.len());
    assert_eq!(fixture.cases.len(), 6);
    for case in &fixture.cases {
        let method: SparseMethod = case.method.parse().unwrap();
        let h = Hyperparameters {
            signal_variance: case.signal_variance,
            length_scales: case.length_scales,
            noise_variance: case.noise_variance,
        };
        let lml = log_marginal_likelihood(&xs, &fixture.targets, &us, &h, method).unwrap();
        let reference = case.log_marginal_likelihood;
        assert!(
            (lml - reference).abs() < 1e-7 * reference.abs().max(1.0),
            "{method}: {lml} vs fixture {reference}"
        );
        let gp = SparseGp::fit(&xs, &fixture.targets, &us, h, method).unwrap();
        assert!((gp.log_marginal_likelihood() - reference).abs() < 1e-7 * reference.abs().max(1.0));
        for (i, t) in ts.iter().enumerate() {
            let (m, v) = gp.predict(t);
            assert!(
                (m - case.test_mean[i]).abs() < 1e-8,
                "{method} mean {m} vs {}",
                case.test_mean[i]
            );
            assert!(
                (v - case.test_variance[i]).abs() < 1e-8,
                "{method} var {v} vs {}",
                case.test_variance[i]
            );
        }
    }
}

#[test]
fn likelihood_gradients_match_central_differences() {
    let (xs, ys) = dataset(50, 3);
    let us: Vec<GpInput> = xs
        .iter()
        .step_by(6)
        .map(|x| x + GpInput::repeat(0.01))
        .collect();
    for base in [
        hyper(),
        Hyperparameters {
            signal_variance: 0.3,
            length_scales: [1.3, 0.3, 0.9, 2.0],
            noise_variance: 2e-2,
        },
    ] {
        for method in METHODS {
            let (_, grad) =
                log_marginal_likelihood_with_gradient(&xs, &ys, &us, &base, method).unwrap();
            let theta = base.to_log();
            let h = 1e-5;
            for p in 0..N_HYPER {
                let mut e = LogHyper::zeros();
                e[p] = h;
                let f = |t: LogHyper| {
                    log_marginal_likelihood(&xs, &ys, &us, &Hyperparameters::from_log(&t), method)
                        .unwrap()
                };
                let fd = (f(theta + e) - f(theta - e)) / (2.0 * h);
                assert!(
                    (grad[p] - fd).abs() < 1e-5 * fd.abs().max(1.0),
                    "{method} θ[{p}]: analytic {} vs fd {fd}",
                    grad[p]
                );
            }
        }
    }
}

#[test]
fn mean_jacobian_matches_central_differences() {
    let (xs, ys) = dataset(50, 4);
    let us: Vec<GpInput> = xs.iter().step_by(5).copied().collect();
    for method in METHODS {
        let gp = SparseGp::fit(&xs, &ys, &us, hyper(), method).unwrap();
        for t in dataset(5, 5).0 {
            let (_, grad) = gp.mean_and_gradient(&t);
            for d in 0..4 {
                let mut e = GpInput::zeros();
                e[d] = 1e-6;
                let fd = (gp.mean(&(t + e)) - gp.mean(&(t - e))) / 2e-6;
                assert!(
                    (grad[d] - fd).abs() < 1e-7 * fd.abs().max(1.0),
                    "{method} d{d}: {} vs {fd}",
                    grad[d]
                );
            }
        }
    }
}

#[test]
fn variance_is_nonnegative_and_shrinks_near_data() {
    let (xs, ys) = dataset(40, 6);
    let us: Vec<GpInput> = xs.iter().step_by(4).copied().collect();
    for method in METHODS {
        let gp = SparseGp::fit(&xs, &ys, &us, hyper(), method).unwrap();
        let far = gp.variance(&GpInput::repeat(10.0));
        assert!(
            (far - hyper().signal_variance).abs() < 1e-12,
            "prior variance far away"
        );
        for x in &xs {
            let v = gp.variance(x);
            assert!(v >= 0.0 && v < hyper().signal_variance);
        }
    }
}

#[test]
fn fitted_model_round_trips_through_json() {
    let (xs, ys) = dataset(40, 7);
    let us: Vec<GpInput> = xs.iter().step_by(4).copied().collect();
    let outputs = METHODS
        .iter()
        .cycle()
        .take(4)
        .map(|&m| SparseGp::fit(&xs, &ys, &us, hyper(), m).unwrap())
        .collect::<Vec<_>>();
    let gp = ResidualGp::new(outputs.try_into().unwrap());
    let json = serde_json::to_string(&gp).unwrap();
    let back: ResidualGp = serde_json::from_str(&json).unwrap();
    // serde_json's default float parsing may be off by one ulp, hence 1e-12, not ==.
    let t = GpInput::new(0.1, 0.2, -0.3, 0.05);
    let ((m1, j1), (m2, j2)) = (back.mean_and_jacobian(&t), gp.mean_and_jacobian(&t));
    assert!((m1 - m2).amax() < 1e-12 && (j1 - j2).amax() < 1e-12);
    assert!((back.variance(&t) - gp.variance(&t)).amax() < 1e-12);
    assert!((m1 - gp.mean(&t)).amax() < 1e-12 && m1.amax() > 1e-3);
    assert_eq!(back.outputs()[0].method(), SparseMethod::Fitc);
}
