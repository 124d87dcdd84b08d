//! Building the reference `x_d(k+1..k+H)` and shifting horizons.

use crate::model::{Input, State};
use crate::trajectory::Trajectory;

/// Fills `out[i] = trajectory.sample(t_secs + (i + 1)·dt_secs)`, i.e. `x_d(k+1..k+H)`
/// for a solve at trajectory time `t_secs` (seconds since the trajectory was assigned).
/// Allocates nothing; `out.len()` is the horizon.
pub fn fill_reference(trajectory: &Trajectory, t_secs: f64, dt_secs: f64, out: &mut [State]) {
    for (i, x_d) in out.iter_mut().enumerate() {
        *x_d = trajectory.sample(t_secs + (i + 1) as f64 * dt_secs);
    }
}

/// Shifts a horizon `steps` steps forward into `out` (`out[i] = horizon[i + steps]`),
/// repeating the last element where the horizon runs out. This is the warm start for
/// the next solve (`steps = 1`) and the uplink compensator's pick `u(k|k−τ)` when
/// `steps = τ`. An empty `horizon` leaves `out` untouched.
pub fn shift_horizon(horizon: &[Input], steps: usize, out: &mut [Input]) {
    let Some(last) = horizon.last() else {
        return;
    };
    for (i, u) in out.iter_mut().enumerate() {
        *u = *horizon.get(i + steps).unwrap_or(last);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shift_by_one_repeats_the_last_element() {
        let h: Vec<Input> = (0..4).map(|i| Input::new(i as f64, -(i as f64))).collect();
        let mut out = vec![Input::zeros(); 4];
        shift_horizon(&h, 1, &mut out);
        assert_eq!(out, vec![h[1], h[2], h[3], h[3]]);
        shift_horizon(&h, 10, &mut out);
        assert_eq!(out, vec![h[3]; 4]);
    }

    #[test]
    fn reference_starts_one_step_ahead() {
        let traj = Trajectory::thesis_circle();
        let mut out = vec![State::zeros(); 3];
        fill_reference(&traj, 1.0, 0.1, &mut out);
        for (i, x_d) in out.iter().enumerate() {
            assert_eq!(*x_d, traj.sample(1.0 + 0.1 * (i + 1) as f64));
        }
    }
}
