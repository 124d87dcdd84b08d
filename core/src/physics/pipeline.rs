//! The input pipeline, in the library's one order:
//!
//! ```text
//! u_cmd ─▶ input_delay (u(t − d)) ─▶ axis_coupling (rotate by θ) ─▶ input_saturation (clip ±s per axis) ─▶ u_applied
//! ```
//!
//! - [`InputShaping`]: the memoryless part (rotation, then saturation) with its Jacobian.
//! - The delay needs the command history, which comes in two forms: commands issued at
//!   arbitrary times ([`DelayLine`], the truth plant), and a log of commands held over
//!   uniform steps ([`LoggedDelay`], the effects model along a recorded flight).

use std::collections::VecDeque;

use nalgebra::Matrix2;

use super::effect::Effect;
use super::set::EffectSet;
use crate::model::Input;

/// Times closer than this are the same instant (absorbs rounding in `t + dt` sums).
pub const TIME_EPS_SECS: f64 = 1e-9;

/// Rotation by `axis_coupling`, then clipping by `input_saturation` (identity and no
/// clipping when absent).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InputShaping {
    rotation: Matrix2<f64>,
    limit_mps: f64,
}

impl InputShaping {
    /// The shaping of `effects` (the other effects do not act on the input here).
    pub fn new(effects: &EffectSet) -> Self {
        let mut shaping = Self {
            rotation: Matrix2::identity(),
            limit_mps: f64::INFINITY,
        };
        for effect in effects {
            match *effect {
                Effect::AxisCoupling { angle_rad } => {
                    let (s, c) = angle_rad.sin_cos();
                    shaping.rotation = Matrix2::new(c, -s, s, c);
                }
                Effect::InputSaturation { limit_mps } => shaping.limit_mps = limit_mps,
                Effect::TimeConstant { .. }
                | Effect::LinearDrag { .. }
                | Effect::QuadraticDrag { .. }
                | Effect::ConstantWind { .. }
                | Effect::InputDelay { .. }
                | Effect::LoopGain { .. }
                | Effect::Feedforward { .. }
                | Effect::AccelerationLimit { .. } => {}
            }
        }
        shaping
    }

    /// The applied command for an (already delayed) command.
    pub fn apply(&self, u_delayed: &Input) -> Input {
        self.apply_with_jacobian(u_delayed).0
    }

    /// The applied command and `∂u_applied/∂u_delayed` (zero rows on a clipped axis).
    pub fn apply_with_jacobian(&self, u_delayed: &Input) -> (Input, Matrix2<f64>) {
        let rotated = self.rotation * u_delayed;
        let mut jac = self.rotation;
        let mut out = rotated;
        for axis in 0..2 {
            if rotated[axis].abs() > self.limit_mps {
                out[axis] = self.limit_mps.copysign(rotated[axis]);
                jac[(axis, 0)] = 0.0;
                jac[(axis, 1)] = 0.0;
            }
        }
        (out, jac)
    }
}

/// A delay line for commands issued at arbitrary times: the command issued at `t` is
/// in force from `t + d` until the next one is. Before the first command arrives the
/// output is zero (hover).
#[derive(Debug, Clone, PartialEq)]
pub struct DelayLine {
    delay_secs: f64,
    /// `(issue time, command)` still in force or still to come; the front is in force
    /// once `t ≥ front.0 + d`. Only used with a delay.
    pending: VecDeque<(f64, Input)>,
    /// The newest command (the output without a delay).
    latest: Input,
}

impl DelayLine {
    /// A line delaying by `delay_secs` (≥ 0).
    pub fn new(delay_secs: f64) -> Self {
        Self {
            delay_secs,
            pending: VecDeque::new(),
            latest: Input::zeros(),
        }
    }

    /// Issues `u` at `t_secs` (not before the previous command).
    pub fn issue(&mut self, t_secs: f64, u: &Input) {
        self.latest = *u;
        if self.delay_secs > 0.0 {
            self.pending.push_back((t_secs, *u));
        }
    }

    /// Drops the commands superseded at `now_secs`.
    pub fn prune(&mut self, now_secs: f64) {
        let now = now_secs + TIME_EPS_SECS;
        while self.pending.len() >= 2 && self.pending[1].0 + self.delay_secs <= now {
            self.pending.pop_front();
        }
    }

    /// The next instant after `now_secs` at which the output changes.
    pub fn next_switch_secs(&self, now_secs: f64) -> Option<f64> {
        let now = now_secs + TIME_EPS_SECS;
        self.pending
            .iter()
            .map(|(t, _)| t + self.delay_secs)
            .find(|s| *s > now)
    }

    /// The delayed command at `t_secs`.
    pub fn output_at(&self, t_secs: f64) -> Input {
        if self.delay_secs > 0.0 {
            self.pending
                .iter()
                .rev()
                .find(|(t, _)| t + self.delay_secs <= t_secs + TIME_EPS_SECS)
                .map_or(Input::zeros(), |(_, u)| *u)
        } else {
            self.latest
        }
    }
}

/// The delay along a log of commands held over uniform steps (`inputs[k]` over
/// `[k·dt, (k+1)·dt)`): with `d = m·dt + f`, over step `k` the delayed command is
/// `inputs[k − m − 1]` for the first `f` seconds and `inputs[k − m]` for the rest. Before
/// the start of the log the command is zero (hover), as the plant's before its first.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoggedDelay {
    whole_steps: usize,
    frac_secs: f64,
}

impl LoggedDelay {
    /// `delay_secs` (≥ 0) on a log of step `dt_secs` (> 0).
    pub fn new(delay_secs: f64, dt_secs: f64) -> Self {
        let ratio = delay_secs / dt_secs;
        let m = ratio.floor();
        Self {
            whole_steps: m as usize,
            frac_secs: (ratio - m) * dt_secs,
        }
    }

    /// `f`: how long into a step the command from one step earlier still acts, s.
    pub fn split_secs(&self) -> f64 {
        self.frac_secs
    }

    /// The delayed commands over step `k`: `(first f seconds, rest)`. `inputs` is not
    /// empty; a `k` past its end reads the last command.
    pub fn commands(&self, inputs: &[Input], k: usize) -> (Input, Input) {
        let at = |back: usize| {
            if back > k {
                Input::zeros()
            } else {
                inputs[(k - back).min(inputs.len() - 1)]
            }
        };
        (at(self.whole_steps + 1), at(self.whole_steps))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shaping_rotates_before_it_clips() {
        let set = EffectSet::none()
            .with(Effect::AxisCoupling { angle_rad: 0.5 })
            .with(Effect::InputSaturation { limit_mps: 0.3 });
        let (u, jac) = InputShaping::new(&set).apply_with_jacobian(&Input::new(0.5, 0.0));
        assert!((u - Input::new(0.3, 0.5 * 0.5f64.sin())).amax() < 1e-15);
        assert_eq!(jac.row(0).amax(), 0.0);
        assert!((jac[(1, 0)] - 0.5f64.sin()).abs() < 1e-15);
    }

    #[test]
    fn a_delay_line_switches_exactly_d_after_each_command() {
        let mut line = DelayLine::new(0.08);
        line.issue(0.0, &Input::new(1.0, 0.0));
        line.issue(0.1, &Input::new(2.0, 0.0));
        assert_eq!(line.output_at(0.05), Input::zeros());
        assert_eq!(line.next_switch_secs(0.05), Some(0.08));
        assert_eq!(line.output_at(0.08), Input::new(1.0, 0.0));
        assert_eq!(line.output_at(0.17), Input::new(1.0, 0.0));
        assert_eq!(line.output_at(0.18), Input::new(2.0, 0.0));
        line.prune(0.18);
        assert_eq!(line.next_switch_secs(0.18), None);
        let mut none = DelayLine::new(0.0);
        none.issue(0.0, &Input::new(3.0, 1.0));
        assert_eq!(none.output_at(0.0), Input::new(3.0, 1.0));
    }

    #[test]
    fn a_logged_delay_reads_whole_and_fractional_steps_back() {
        let inputs: Vec<Input> = (0..5).map(|k| Input::new(k as f64, 0.0)).collect();
        let d = LoggedDelay::new(0.125, 0.1);
        assert!((d.split_secs() - 0.025).abs() < 1e-12);
        assert_eq!(d.commands(&inputs, 3), (inputs[1], inputs[2]));
        assert_eq!(d.commands(&inputs, 1), (Input::zeros(), inputs[0]));
    }
}
