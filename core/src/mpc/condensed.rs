//! The MPC problem on an affine model written as one dense QP in the stacked inputs
//! `U = [u_0ˣ, u_0ʸ, u_1ˣ, ...]` ("condensing": `X = Φ x(k) + Γ U + d`):
//!
//! ```text
//! J(U) = ½ Uᵀ H U + gᵀ U + c,    −u_max ≤ U ≤ u_max
//! ```
//!
//! This is the form a general QP solver takes, so it is the reference the box-DDP solver
//! is checked against, and its gradient `H U + g` gives the KKT conditions of the
//! box-constrained problem. Dense `2H × 2H`: for checking and benchmarking, not for
//! flight. Exact only for affine models (the nominal model); for a nonlinear model it is
//! the QP of the linearisation at `(x(k), 0)`.

use nalgebra::{DMatrix, DVector, Matrix4};

use super::problem::validate_problem;
use super::{MpcError, MpcProblem, MpcSettings};
use crate::model::{Dynamics, Input, State};

/// `J(U) = ½ Uᵀ H U + gᵀ U + c` with the box `|U_j| ≤ u_max` per axis.
#[derive(Debug, Clone, PartialEq)]
pub struct CondensedQp {
    /// `H`, symmetric positive definite, `2H × 2H`.
    pub hessian: DMatrix<f64>,
    /// `g`, length `2H`.
    pub gradient: DVector<f64>,
    /// `c`, the cost at `U = 0`.
    pub constant: f64,
    /// Upper bound of each entry of `U` (the lower bound is its negative), m/s.
    pub upper: DVector<f64>,
}

/// A matrix in compressed sparse column form.
#[derive(Debug, Clone, PartialEq)]
pub struct Csc {
    /// Start of each column in `rowval`/`nzval` (length columns + 1).
    pub colptr: Vec<usize>,
    /// Row of each stored entry.
    pub rowval: Vec<usize>,
    /// Value of each stored entry.
    pub nzval: Vec<f64>,
}

/// [`CondensedQp::conic_form`]: `P` is `n × n` (upper triangle), `A` is `2n × n`.
#[derive(Debug, Clone, PartialEq)]
pub struct ConicQp {
    /// Number of variables.
    pub n: usize,
    /// Upper triangle of the Hessian.
    pub p: Csc,
    /// `[I; −I]`.
    pub a: Csc,
    /// `[u_max; u_max]`.
    pub b: Vec<f64>,
}

impl CondensedQp {
    /// Condenses `problem` on `model` linearised at `(x(k), 0)` (exact if `model` is
    /// affine) with the weights of `settings`.
    pub fn build(
        model: &dyn Dynamics,
        settings: &MpcSettings,
        problem: &MpcProblem<'_>,
    ) -> Result<Self, MpcError> {
        settings.validate()?;
        let horizon = settings.horizon_steps;
        validate_problem(problem, horizon)?;
        let n = 2 * horizon;
        let lin = model.linearize(&problem.x0, &Input::zeros());
        let a = lin.a;
        let b = lin.b;
        // Affine offset: f(x, u) = A x + B u + d.
        let d = lin.next - a * problem.x0;

        let mut hessian = DMatrix::<f64>::zeros(n, n);
        let mut gradient = DVector::<f64>::zeros(n);
        let mut constant = 0.0;

        // x_i = s_i + G_i U, starting from s_0 = x(k), G_0 = 0.
        let mut s: State = problem.x0;
        let mut g_mat = DMatrix::<f64>::zeros(4, n);
        let a_dyn = DMatrix::from_column_slice(4, 4, a.as_slice());
        for i in 1..=horizon {
            s = a * s + d;
            g_mat = &a_dyn * &g_mat;
            for r in 0..4 {
                for c in 0..2 {
                    g_mat[(r, 2 * (i - 1) + c)] += b[(r, c)];
                }
            }
            let w = if i == horizon {
                settings.p_diag
            } else {
                settings.q_diag
            };
            let w = Matrix4::from_diagonal(&w.into());
            let e = s - problem.reference[i - 1];
            let w_dyn = DMatrix::from_column_slice(4, 4, w.as_slice());
            let wg = &w_dyn * &g_mat;
            hessian += g_mat.transpose() * &wg * 2.0;
            let we = w * e;
            gradient += g_mat.transpose() * DVector::from_column_slice(we.as_slice()) * 2.0;
            constant += e.dot(&we);
        }
        for i in 0..horizon {
            for c in 0..2 {
                hessian[(2 * i + c, 2 * i + c)] += 2.0 * settings.r_diag[c];
            }
        }
        if let (Some(prev), true) = (problem.previous, horizon >= 2) {
            // ‖u_i − prev[i+1]‖²_S for i = 0..H−2.
            for i in 0..horizon - 1 {
                for c in 0..2 {
                    let w = settings.s_diag[c];
                    let target = prev[i + 1][c];
                    hessian[(2 * i + c, 2 * i + c)] += 2.0 * w;
                    gradient[2 * i + c] -= 2.0 * w * target;
                    constant += w * target * target;
                }
            }
        }
        let upper = DVector::from_fn(n, |j, _| settings.u_max_mps[j % 2]);
        Ok(Self {
            hessian,
            gradient,
            constant,
            upper,
        })
    }

    /// The QP in the sparse conic form interior-point solvers take (Clarabel, OSQP):
    /// `min ½ Uᵀ P U + gᵀ U` subject to `A U + s = b`, `s ≥ 0`, with `P` the upper
    /// triangle of `H` and `A = [I; −I]`, `b = [u_max; u_max]` for the box.
    pub fn conic_form(&self) -> ConicQp {
        let n = self.gradient.len();
        let (mut colptr, mut rowval, mut nzval) = (vec![0], vec![], vec![]);
        for c in 0..n {
            for r in 0..=c {
                let v = self.hessian[(r, c)];
                if v != 0.0 {
                    rowval.push(r);
                    nzval.push(v);
                }
            }
            colptr.push(rowval.len());
        }
        ConicQp {
            n,
            p: Csc {
                colptr,
                rowval,
                nzval,
            },
            a: Csc {
                colptr: (0..=n).map(|j| 2 * j).collect(),
                rowval: (0..n).flat_map(|j| [j, n + j]).collect(),
                nzval: (0..n).flat_map(|_| [1.0, -1.0]).collect(),
            },
            b: self
                .upper
                .iter()
                .chain(self.upper.iter())
                .copied()
                .collect(),
        }
    }

    /// Stacks a horizon into `U`.
    pub fn stack(inputs: &[Input]) -> DVector<f64> {
        DVector::from_iterator(inputs.len() * 2, inputs.iter().flat_map(|u| [u[0], u[1]]))
    }

    /// `J(U)`.
    pub fn objective(&self, u: &DVector<f64>) -> f64 {
        0.5 * u.dot(&(&self.hessian * u)) + self.gradient.dot(u) + self.constant
    }

    /// `∇J(U) = H U + g`.
    pub fn objective_gradient(&self, u: &DVector<f64>) -> DVector<f64> {
        &self.hessian * u + &self.gradient
    }

    /// Largest violation of the KKT conditions of the box-constrained problem at `U`,
    /// in units of the gradient: for a coordinate strictly inside the box `|∂J/∂U_j|`;
    /// at the upper bound `max(0, ∂J/∂U_j)` (the gradient must point out of the box,
    /// `≤ 0`); at the lower bound `max(0, −∂J/∂U_j)`. Points outside the box count their
    /// distance to it as well. A coordinate within `bound_tol` of a bound counts as on it.
    pub fn kkt_violation(&self, u: &DVector<f64>, bound_tol: f64) -> f64 {
        let grad = self.objective_gradient(u);
        let mut worst = 0.0f64;
        for j in 0..u.len() {
            let (v, hi) = (u[j], self.upper[j]);
            worst = worst.max((v.abs() - hi).max(0.0));
            let violation = if v >= hi - bound_tol {
                grad[j].max(0.0)
            } else if v <= -hi + bound_tol {
                (-grad[j]).max(0.0)
            } else {
                grad[j].abs()
            };
            worst = worst.max(violation);
        }
        worst
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_conic_form_holds_the_upper_triangle_and_the_box() {
        let h = DMatrix::from_row_slice(3, 3, &[4.0, 1.0, 0.0, 1.0, 3.0, -2.0, 0.0, -2.0, 5.0]);
        let qp = CondensedQp {
            hessian: h.clone(),
            gradient: DVector::from_vec(vec![1.0, 2.0, 3.0]),
            constant: 0.0,
            upper: DVector::from_vec(vec![0.6, 0.5, 0.4]),
        };
        let c = qp.conic_form();
        assert_eq!(c.n, 3);
        // Rebuild P from CSC: the upper triangle of H, zeros left out.
        let mut p = DMatrix::zeros(3, 3);
        for col in 0..3 {
            for k in c.p.colptr[col]..c.p.colptr[col + 1] {
                assert!(c.p.rowval[k] <= col, "only the upper triangle");
                p[(c.p.rowval[k], col)] = c.p.nzval[k];
            }
        }
        assert_eq!(p, h.upper_triangle());
        assert_eq!(c.p.nzval.len(), 5);
        // A U = [U; −U] and b = [u_max; u_max].
        let u = [0.1, -0.2, 0.3];
        let mut au = [0.0; 6];
        for (col, &uj) in u.iter().enumerate() {
            for k in c.a.colptr[col]..c.a.colptr[col + 1] {
                au[c.a.rowval[k]] += c.a.nzval[k] * uj;
            }
        }
        assert_eq!(au, [0.1, -0.2, 0.3, -0.1, 0.2, -0.3]);
        assert_eq!(c.b, vec![0.6, 0.5, 0.4, 0.6, 0.5, 0.4]);
    }
}
