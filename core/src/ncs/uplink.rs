//! The uplink delay compensator (UAV side), (2.3): `u* = u(k|k−τu) ∈ U(k−τu)`.
//!
//! The UAV keeps the newest horizon **by its stamp** (packets reorder: a horizon that
//! arrives after a newer one is discarded, as is a duplicate), and at every inner-loop
//! step recomputes which of its inputs belongs to the current time:
//!
//! ```text
//! elapsed = now_server − stamp          (now_server: the UAV clock mapped by clock sync)
//! index   = floor(elapsed / dt)
//! ```
//!
//! Fractional delays: the UAV **holds** `u(k+index|k)` for the whole step, it does not
//! interpolate between `u(k+index|k)` and `u(k+index+1|k)`. The MPC plans with a
//! zero-order hold on its inputs, so holding is what its prediction `X(k)` assumes;
//! interpolating would fly a different input signal than the one that was optimised.
//! A negative `elapsed` (the clock estimate places the stamp in the future) uses index 0.
//!
//! **Failsafe.** If there is no horizon, the clock is not synced, the newest horizon is
//! older than [`UplinkSettings::max_horizon_age_secs`] or it has no step for now, the
//! UAV holds the position where the failsafe began (a P-controller on position, bounded
//! speed), and after [`UplinkSettings::land_after_secs`] it reports
//! [`FailsafeStatus::Landing`]. A fresh horizon ends the failsafe (also from landing:
//! in this horizontal model landing changes only the reported status; a vehicle that has
//! touched down would need its own take-off logic). An operator `hold`/`land` command
//! keeps the failsafe on until `resume`.

use serde::{Deserialize, Serialize};

use crate::model::{Input, State};
use crate::{NANOS_PER_SEC, Nanos, secs_to_nanos};

use super::messages::{AppliedInput, FailsafeReason, FailsafeStatus, Horizon, UavCommand};

/// Uplink compensator and failsafe settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct UplinkSettings {
    /// A horizon whose stamp is older than this (server time) is not flown, s.
    /// Default 1.5: the thesis's delays N(0.5, 0.1) s stay below 0.9 s with
    /// probability 1 − 3e-5, and a 20-step horizon lasts 2 s.
    pub max_horizon_age_secs: f64,
    /// Gain of the position-hold P-controller, 1/s. Default 1.0 (with the 0.3 s
    /// velocity loop: damping ratio ≈ 0.9).
    pub hold_gain_per_sec: f64,
    /// Speed bound of the hold controller, m/s. Default 0.6 (the MPC's input bound).
    pub hold_max_speed_mps: f64,
    /// Time in hold after which the UAV lands, s. Default 10.
    pub land_after_secs: f64,
    /// Every command is clamped to ±this per axis, m/s. Default 1.0: a last line of
    /// defence above the MPC's 0.6 bound.
    pub max_command_mps: f64,
}

impl Default for UplinkSettings {
    fn default() -> Self {
        Self {
            max_horizon_age_secs: 1.5,
            hold_gain_per_sec: 1.0,
            hold_max_speed_mps: 0.6,
            land_after_secs: 10.0,
            max_command_mps: 1.0,
        }
    }
}

/// Invalid uplink settings.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("invalid uplink setting `{field}` = {value}: must be finite and > 0")]
pub struct UplinkSettingsError {
    /// The field.
    pub field: &'static str,
    /// Its value.
    pub value: f64,
}

impl UplinkSettings {
    /// Checks the settings once.
    pub fn validate(&self) -> Result<(), UplinkSettingsError> {
        for (field, value) in [
            ("max_horizon_age_secs", self.max_horizon_age_secs),
            ("hold_gain_per_sec", self.hold_gain_per_sec),
            ("hold_max_speed_mps", self.hold_max_speed_mps),
            ("land_after_secs", self.land_after_secs),
            ("max_command_mps", self.max_command_mps),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(UplinkSettingsError { field, value });
            }
        }
        Ok(())
    }
}

/// What happened to a received horizon.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HorizonOutcome {
    /// It is the newest by stamp and is now in use.
    Accepted,
    /// Its stamp is older than the one in use (it was overtaken); discarded.
    Older,
    /// Same sequence number or stamp as the one in use; discarded.
    Duplicate,
    /// Its stamp is outside the window around the UAV's synced clock
    /// ([`super::messages::MessageLimits::check_stamp`]); discarded.
    OutOfRange,
}

/// The compensator's output for one inner-loop step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UplinkCommand {
    /// Velocity command to hand to the velocity loop, m/s.
    pub command: Input,
    /// Which horizon step it is; `None` in failsafe.
    pub applied: Option<AppliedInput>,
    /// Failsafe state.
    pub failsafe: FailsafeStatus,
    /// Why the failsafe is on.
    pub failsafe_reason: Option<FailsafeReason>,
    /// `now_server − stamp` of the horizon in use, s (the current `τu` plus the time
    /// into the horizon); `None` without a horizon or clock.
    pub horizon_age_secs: Option<f64>,
}

#[derive(Debug, Clone, PartialEq)]
struct Active {
    horizon: Horizon,
    active_since_uav_nanos: Nanos,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Engaged {
    reason: FailsafeReason,
    since_uav_nanos: Nanos,
    hold_x_m: f64,
    hold_y_m: f64,
}

/// Picks `u(k|k−τu)` from the newest horizon, or flies the failsafe.
#[derive(Debug, Clone)]
pub struct UplinkCompensator {
    settings: UplinkSettings,
    active: Option<Active>,
    engaged: Option<Engaged>,
    commanded: Option<UavCommand>,
    horizons_received: u64,
    horizons_discarded: u64,
}

impl UplinkCompensator {
    /// A compensator with no horizon (it starts in failsafe hold).
    pub fn new(settings: UplinkSettings) -> Result<Self, UplinkSettingsError> {
        settings.validate()?;
        Ok(Self {
            settings,
            active: None,
            engaged: None,
            commanded: None,
            horizons_received: 0,
            horizons_discarded: 0,
        })
    }

    /// The settings.
    pub fn settings(&self) -> &UplinkSettings {
        &self.settings
    }

    /// Offers a received (already validated) horizon at `now_uav_nanos`.
    pub fn on_horizon(&mut self, horizon: Horizon, now_uav_nanos: Nanos) -> HorizonOutcome {
        self.horizons_received += 1;
        if let Some(a) = &self.active {
            if horizon.seq == a.horizon.seq
                || horizon.stamp_server_nanos == a.horizon.stamp_server_nanos
            {
                self.horizons_discarded += 1;
                return HorizonOutcome::Duplicate;
            }
            if horizon.stamp_server_nanos < a.horizon.stamp_server_nanos {
                self.horizons_discarded += 1;
                return HorizonOutcome::Older;
            }
        }
        self.active = Some(Active {
            horizon,
            active_since_uav_nanos: now_uav_nanos,
        });
        HorizonOutcome::Accepted
    }

    /// An operator command: `hold`/`land` engage the failsafe until `resume`.
    pub fn on_command(&mut self, command: UavCommand) {
        self.commanded = match command {
            UavCommand::Hold | UavCommand::Land => Some(command),
            UavCommand::Resume => None,
        };
    }

    /// Drops the horizon in use (its stamp turned out to be implausible); the failsafe
    /// takes over until the next horizon.
    pub fn discard_active(&mut self) {
        if self.active.take().is_some() {
            self.horizons_discarded += 1;
        }
    }

    /// The horizon in use, if any.
    pub fn active_horizon(&self) -> Option<&Horizon> {
        self.active.as_ref().map(|a| &a.horizon)
    }

    /// `(received, discarded as older or duplicate)`.
    pub fn horizon_counts(&self) -> (u64, u64) {
        (self.horizons_received, self.horizons_discarded)
    }

    /// The selection for this instant, without the failsafe: the horizon step for
    /// `now_server_nanos`, or why there is none.
    fn select(
        &self,
        now_server_nanos: Option<Nanos>,
    ) -> Result<(Input, AppliedInput, f64), FailsafeReason> {
        let a = self.active.as_ref().ok_or(FailsafeReason::NoHorizon)?;
        let now = now_server_nanos.ok_or(FailsafeReason::ClockNotSynced)?;
        let h = &a.horizon;
        let elapsed_nanos = now.saturating_sub(h.stamp_server_nanos);
        let elapsed_secs = elapsed_nanos as f64 / NANOS_PER_SEC;
        if elapsed_secs > self.settings.max_horizon_age_secs {
            return Err(FailsafeReason::HorizonTooOld);
        }
        // Integer arithmetic, so that exactly `i·dt` after the stamp is step `i` (a
        // float division can land on 2.999… and pick the step before).
        let dt_nanos = secs_to_nanos(h.dt_secs).max(1);
        let (index, fraction) = if elapsed_nanos <= 0 {
            (0, 0.0)
        } else if !h.compensate_uplink {
            // `inputs[0]` is held past its step: the step is over (fraction 1), which
            // places the command's start at the horizon's arrival in the log.
            (0, (elapsed_nanos as f64 / dt_nanos as f64).min(1.0))
        } else {
            let index = elapsed_nanos.div_euclid(dt_nanos);
            let rem = elapsed_nanos.rem_euclid(dt_nanos);
            (index as usize, rem as f64 / dt_nanos as f64)
        };
        let u = h.input(index).ok_or(FailsafeReason::HorizonExhausted)?;
        let applied = AppliedInput {
            horizon_seq: h.seq,
            index: index as u32,
            fraction,
            active_since_uav_nanos: a.active_since_uav_nanos,
        };
        Ok((u, applied, elapsed_secs))
    }

    /// One inner-loop step at `now_uav_nanos`; `now_server_nanos` is the same instant on
    /// the server clock (from clock sync; `None` if not synced); `measured` is the
    /// current state estimate (used by the hold controller).
    pub fn step(
        &mut self,
        now_uav_nanos: Nanos,
        now_server_nanos: Option<Nanos>,
        measured: &State,
    ) -> UplinkCommand {
        let age = self.active.as_ref().zip(now_server_nanos).map(|(a, now)| {
            now.saturating_sub(a.horizon.stamp_server_nanos) as f64 / NANOS_PER_SEC
        });
        let selection = match self.commanded {
            Some(_) => Err(FailsafeReason::Commanded),
            None => self.select(now_server_nanos),
        };
        let max = self.settings.max_command_mps;
        match selection {
            Ok((u, applied, _)) => {
                self.engaged = None;
                UplinkCommand {
                    command: u.map(|c| c.clamp(-max, max)),
                    applied: Some(applied),
                    failsafe: FailsafeStatus::Off,
                    failsafe_reason: None,
                    horizon_age_secs: age,
                }
            }
            Err(reason) => {
                let engaged = *self.engaged.get_or_insert(Engaged {
                    reason,
                    since_uav_nanos: now_uav_nanos,
                    hold_x_m: measured[0],
                    hold_y_m: measured[1],
                });
                // Keep the hold point and the start time, but report the current reason.
                self.engaged = Some(Engaged { reason, ..engaged });
                let held_too_long = now_uav_nanos.saturating_sub(engaged.since_uav_nanos)
                    >= secs_to_nanos(self.settings.land_after_secs);
                let status = if self.commanded == Some(UavCommand::Land) || held_too_long {
                    FailsafeStatus::Landing
                } else {
                    FailsafeStatus::Hold
                };
                let k = self.settings.hold_gain_per_sec;
                let vmax = self.settings.hold_max_speed_mps.min(max);
                let command = Input::new(
                    (k * (engaged.hold_x_m - measured[0])).clamp(-vmax, vmax),
                    (k * (engaged.hold_y_m - measured[1])).clamp(-vmax, vmax),
                );
                UplinkCommand {
                    command,
                    applied: None,
                    failsafe: status,
                    failsafe_reason: Some(reason),
                    horizon_age_secs: age,
                }
            }
        }
    }
}
