//! Bad settings and bad problem data are errors (not panics); a model that produces
//! NaN is a status.

use cloudpilot_core::model::nominal::{NominalModel, NominalParams};
use cloudpilot_core::model::{Dynamics, Input, Linearization, State};
use cloudpilot_core::mpc::{MpcError, MpcProblem, MpcSettings, MpcSolver, MpcStatus};
use nalgebra::{Matrix4, Matrix4x2};

fn model() -> NominalModel {
    NominalModel::new(NominalParams::default(), 0.1).expect("default parameters are valid")
}

#[test]
fn nan_or_infinite_problem_data_is_an_error() {
    let mut solver = MpcSolver::new(MpcSettings::default()).unwrap();
    let reference = vec![State::zeros(); 20];
    let bad_x0 = State::new(0.0, f64::NAN, 0.0, 0.0);
    assert_eq!(
        solver.solve(&model(), &MpcProblem::new(bad_x0, &reference)),
        Err(MpcError::NotFinite {
            what: "x0",
            index: 0
        })
    );
    let mut bad_ref = reference.clone();
    bad_ref[7][2] = f64::INFINITY;
    assert_eq!(
        solver.solve(&model(), &MpcProblem::new(State::zeros(), &bad_ref)),
        Err(MpcError::NotFinite {
            what: "reference",
            index: 7
        })
    );
    let mut bad_prev = vec![Input::zeros(); 20];
    bad_prev[19][0] = f64::NAN;
    assert_eq!(
        solver.solve(
            &model(),
            &MpcProblem::new(State::zeros(), &reference).with_previous(&bad_prev)
        ),
        Err(MpcError::NotFinite {
            what: "previous",
            index: 19
        })
    );
    let mut bad_guess = vec![Input::zeros(); 20];
    bad_guess[3][1] = f64::NEG_INFINITY;
    assert_eq!(
        solver.solve(
            &model(),
            &MpcProblem::new(State::zeros(), &reference).with_initial_guess(&bad_guess)
        ),
        Err(MpcError::NotFinite {
            what: "initial_guess",
            index: 3
        })
    );
}

#[test]
fn wrong_lengths_and_step_mismatch_are_errors() {
    let mut solver = MpcSolver::new(MpcSettings::default()).unwrap();
    let short = vec![State::zeros(); 19];
    assert_eq!(
        solver.solve(&model(), &MpcProblem::new(State::zeros(), &short)),
        Err(MpcError::WrongLength {
            what: "reference",
            expected: 20,
            got: 19
        })
    );
    let reference = vec![State::zeros(); 20];
    let prev = vec![Input::zeros(); 21];
    assert!(matches!(
        solver.solve(
            &model(),
            &MpcProblem::new(State::zeros(), &reference).with_previous(&prev)
        ),
        Err(MpcError::WrongLength {
            what: "previous",
            ..
        })
    ));
    let fast = NominalModel::new(NominalParams::default(), 0.05).unwrap();
    assert!(matches!(
        solver.solve(&fast, &MpcProblem::new(State::zeros(), &reference)),
        Err(MpcError::StepMismatch { .. })
    ));
}

#[test]
fn invalid_settings_are_rejected_by_name() {
    let base = MpcSettings::default();
    assert!(base.validate().is_ok());
    let cases: Vec<(&str, MpcSettings)> = vec![
        (
            "horizon_steps",
            MpcSettings {
                horizon_steps: 0,
                ..base.clone()
            },
        ),
        (
            "dt_secs",
            MpcSettings {
                dt_secs: f64::NAN,
                ..base.clone()
            },
        ),
        (
            "u_max_mps",
            MpcSettings {
                u_max_mps: [0.6, 0.0],
                ..base.clone()
            },
        ),
        (
            "q_diag",
            MpcSettings {
                q_diag: [1.0, -1.0, 0.0, 0.0],
                ..base.clone()
            },
        ),
        (
            "r_diag",
            MpcSettings {
                r_diag: [0.0, 0.1],
                ..base.clone()
            },
        ),
        (
            "s_diag",
            MpcSettings {
                s_diag: [f64::INFINITY, 0.1],
                ..base.clone()
            },
        ),
        (
            "line_search_shrink",
            MpcSettings {
                line_search_shrink: 1.0,
                ..base.clone()
            },
        ),
        (
            "regularization_max",
            MpcSettings {
                regularization_max: 1e-9,
                ..base.clone()
            },
        ),
    ];
    for (field, settings) in cases {
        match MpcSolver::new(settings) {
            Err(MpcError::InvalidSettings { field: f, .. }) => assert_eq!(f, field),
            other => panic!("{field}: expected InvalidSettings, got {other:?}"),
        }
    }
}

/// A model that blows up (returns NaN) beyond 1 m from the origin.
struct Explodes;

impl Dynamics for Explodes {
    fn dt_secs(&self) -> f64 {
        0.1
    }
    fn step(&self, x: &State, u: &Input) -> State {
        self.linearize(x, u).next
    }
    fn linearize(&self, x: &State, _u: &Input) -> Linearization {
        let next = if x.fixed_rows::<2>(0).norm() > 1.0 {
            State::repeat(f64::NAN)
        } else {
            *x
        };
        Linearization {
            next,
            a: Matrix4::identity(),
            b: Matrix4x2::zeros(),
        }
    }
    fn name(&self) -> String {
        "explodes".into()
    }
}

#[test]
fn a_model_returning_nan_gives_a_status_not_a_panic() {
    let mut solver = MpcSolver::new(MpcSettings::default()).unwrap();
    let reference = vec![State::zeros(); 20];
    let sol = solver
        .solve(
            &Explodes,
            &MpcProblem::new(State::new(2.0, 0.0, 0.0, 0.0), &reference),
        )
        .unwrap();
    assert_eq!(sol.status, MpcStatus::NumericalError);
    assert!(sol.inputs.iter().all(|u| u.iter().all(|v| v.is_finite())));
}
