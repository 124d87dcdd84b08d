//! The one RK4 integrator: classical fourth-order Runge–Kutta in equal sub-steps, with
//! and without the sensitivities of the result (the exact derivative of the discrete
//! map as computed, by the chain rule through the four stages).
//!
//! The truth plant integrates with it between command switches and mocap samples, the
//! effects model over its steps; both hand it the library's right-hand side
//! ([`super::dynamics`]).

use crate::model::{InputJacobian, State, StateJacobian};

/// `∂ẋ/∂x` of a field as the sensitivity recursion uses it: only its products with
/// matrices. A dense [`StateJacobian`] is one; a field with structure (the velocity
/// loop's, [`super::dynamics::LoopJacobian`]) multiplies faster.
pub trait FieldJacobian {
    /// `J·m`.
    fn times(&self, m: &StateJacobian) -> StateJacobian;
    /// `J·m` for a state-by-input matrix.
    fn times_input(&self, m: &InputJacobian) -> InputJacobian;
}

impl FieldJacobian for StateJacobian {
    fn times(&self, m: &StateJacobian) -> StateJacobian {
        self * m
    }

    fn times_input(&self, m: &InputJacobian) -> InputJacobian {
        self * m
    }
}

/// The number of equal sub-steps of at most `max_substep_secs` that cover `span_secs`
/// (at least one).
pub fn substeps(span_secs: f64, max_substep_secs: f64) -> usize {
    ((span_secs / max_substep_secs).ceil() as usize).max(1)
}

/// One RK4 step of `ẋ = f(t, x)` from `x` at `t_secs` over `h_secs`.
#[inline]
pub fn step(f: &impl Fn(f64, &State) -> State, t_secs: f64, x: &State, h_secs: f64) -> State {
    let half = h_secs / 2.0;
    let k1 = f(t_secs, x);
    let k2 = f(t_secs + half, &(x + k1 * half));
    let k3 = f(t_secs + half, &(x + k2 * half));
    let k4 = f(t_secs + h_secs, &(x + k3 * h_secs));
    x + (k1 + (k2 + k3) * 2.0 + k4) * (h_secs / 6.0)
}

/// One RK4 step of an autonomous `ẋ = f(x, p)` with a held parameter `p` (the applied
/// command), and its sensitivities `∂x⁺/∂x`, `∂x⁺/∂p`. `f` returns `ẋ`, `∂ẋ/∂x` and
/// `∂ẋ/∂p`. The returned state equals [`step`]'s for the same field.
#[inline]
pub fn step_with_sensitivity<J: FieldJacobian>(
    f: &impl Fn(&State) -> (State, J, InputJacobian),
    x: &State,
    h_secs: f64,
) -> (State, StateJacobian, InputJacobian) {
    let eye = StateJacobian::identity();
    let half = h_secs / 2.0;
    let (k1, fx1, k1p) = f(x);
    let k1x = fx1.times(&eye);
    let (k2, fx2, fp2) = f(&(x + k1 * half));
    let k2x = fx2.times(&(eye + k1x * half));
    let k2p = fx2.times_input(&k1p) * half + fp2;
    let (k3, fx3, fp3) = f(&(x + k2 * half));
    let k3x = fx3.times(&(eye + k2x * half));
    let k3p = fx3.times_input(&k2p) * half + fp3;
    let (k4, fx4, fp4) = f(&(x + k3 * h_secs));
    let k4x = fx4.times(&(eye + k3x * h_secs));
    let k4p = fx4.times_input(&k3p) * h_secs + fp4;
    let sixth = h_secs / 6.0;
    (
        x + (k1 + (k2 + k3) * 2.0 + k4) * sixth,
        eye + (k1x + (k2x + k3x) * 2.0 + k4x) * sixth,
        (k1p + (k2p + k3p) * 2.0 + k4p) * sixth,
    )
}

/// Integrates `ẋ = f(t, x)` from `x` at `t0_secs` over `span_secs` in equal sub-steps
/// of at most `max_substep_secs`. A span ≤ 0 returns `x`.
pub fn integrate(
    f: &impl Fn(f64, &State) -> State,
    t0_secs: f64,
    x: &State,
    span_secs: f64,
    max_substep_secs: f64,
) -> State {
    if span_secs <= 0.0 {
        return *x;
    }
    let n = substeps(span_secs, max_substep_secs);
    let h = span_secs / n as f64;
    let mut s = *x;
    for i in 0..n {
        s = step(f, t0_secs + i as f64 * h, &s, h);
    }
    s
}

/// [`integrate`] for an autonomous field with a held parameter, with the sensitivities
/// of the end state to the start state and to the parameter, chained over the
/// sub-steps. The end state equals [`integrate`]'s for the same field.
pub fn integrate_with_sensitivity<J: FieldJacobian>(
    f: &impl Fn(&State) -> (State, J, InputJacobian),
    x: &State,
    span_secs: f64,
    max_substep_secs: f64,
) -> (State, StateJacobian, InputJacobian) {
    let mut s = *x;
    let mut jx = StateJacobian::identity();
    let mut jp = InputJacobian::zeros();
    if span_secs <= 0.0 {
        return (s, jx, jp);
    }
    let n = substeps(span_secs, max_substep_secs);
    let h = span_secs / n as f64;
    for _ in 0..n {
        let (next, sx, sp) = step_with_sensitivity(f, &s, h);
        jx = sx * jx;
        jp = sx * jp + sp;
        s = next;
    }
    (s, jx, jp)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Input;

    /// `ẋ = A x + B p` with a damped oscillator in each axis pair, and its exact
    /// solution by a fine matrix exponential series.
    fn linear() -> (StateJacobian, InputJacobian) {
        let a = StateJacobian::new(
            0.0, 0.0, 1.0, 0.0, //
            0.0, 0.0, 0.0, 1.0, //
            -2.0, 0.0, -0.5, 0.0, //
            0.0, -1.0, 0.0, -0.3,
        );
        let b = InputJacobian::new(0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 2.0);
        (a, b)
    }

    fn expm(m: &StateJacobian) -> StateJacobian {
        let (mut term, mut sum) = (StateJacobian::identity(), StateJacobian::identity());
        for k in 1..40 {
            term = term * m / k as f64;
            sum += term;
        }
        sum
    }

    #[test]
    fn fourth_order_on_a_linear_system_and_exact_sensitivities() {
        let (a, b) = linear();
        let p = Input::new(0.3, -0.2);
        let x0 = State::new(0.1, 0.2, -0.3, 0.4);
        let f = |x: &State| (a * x + b * p, a, b);
        let g = |_: f64, x: &State| a * x + b * p;
        // Exact: x(T) = e^{AT} x0 + ∫ e^{As} ds B p; the integral by the augmented system.
        let t = 0.5;
        let exact = |x0: &State| {
            let mut aug = nalgebra::Matrix6::<f64>::zeros();
            aug.fixed_view_mut::<4, 4>(0, 0).copy_from(&a);
            aug.fixed_view_mut::<4, 2>(0, 4).copy_from(&b);
            let mut term = nalgebra::Matrix6::<f64>::identity();
            let mut e = term;
            for k in 1..40 {
                term = term * aug * t / k as f64;
                e += term;
            }
            e.fixed_view::<4, 4>(0, 0) * x0 + e.fixed_view::<4, 2>(0, 4) * p
        };
        let coarse = (integrate(&g, 0.0, &x0, t, 0.05) - exact(&x0)).amax();
        let fine = (integrate(&g, 0.0, &x0, t, 0.025) - exact(&x0)).amax();
        // Halving the step divides a fourth-order method's error by ~16.
        assert!(
            coarse / fine > 14.0 && coarse / fine < 18.0,
            "{coarse} {fine}"
        );
        let (next, jx, jp) = integrate_with_sensitivity(&f, &x0, t, 0.01);
        assert_eq!(next, integrate(&g, 0.0, &x0, t, 0.01));
        assert!((jx - expm(&(a * t))).amax() < 1e-9);
        let h = 1e-6;
        for j in 0..2 {
            let mut e = Input::zeros();
            e[j] = h;
            let plus = |x: &State| a * x + b * (p + e);
            let minus = |x: &State| a * x + b * (p - e);
            let col = (integrate(&|_, x| plus(x), 0.0, &x0, t, 0.01)
                - integrate(&|_, x| minus(x), 0.0, &x0, t, 0.01))
                / (2.0 * h);
            assert!((col - jp.column(j)).amax() < 1e-8, "p col {j}");
        }
        assert_eq!(integrate(&g, 0.0, &x0, 0.0, 0.01), x0);
        assert_eq!(substeps(0.1, 0.01), 10);
        assert_eq!(substeps(0.0, 0.01), 1);
    }
}
