//! `[control]`: controller settings beyond the gains file.

use serde::Deserialize;

use crate::check::{self, Upper};
use crate::FieldError;

/// Longest AF ramp and bumpless time constant, s: a blend slower than this is a controller
/// running on a mixture for most of a flight.
pub const MAX_BLEND_S: f64 = 60.0;

/// Controller settings beyond the gains file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControlConfig {
    /// Largest commanded tilt, rad.
    pub tilt_max_rad: f64,
    /// Inputs older than this are stale and rejected, ms.
    pub max_input_age_ms: f64,
    /// Add the acceleration-feedback terms ν1af, ν2af of wind-observer (the paper's AF).
    pub af: bool,
    /// When AF is switched on or off by a swap, its weight ramps over this long (bumpless).
    pub af_ramp_s: f64,
    /// Bumpless transfer: the difference between the old controller's last ν and the new one's
    /// first decays with this time constant, s.
    pub bumpless_tau_s: f64,
}

impl Default for ControlConfig {
    fn default() -> Self {
        Self {
            tilt_max_rad: 0.6,
            max_input_age_ms: 50.0,
            af: false,
            af_ramp_s: 1.0,
            bumpless_tau_s: 0.3,
        }
    }
}

impl ControlConfig {
    pub(crate) fn validate(&self) -> Result<(), FieldError> {
        let tilt = self.tilt_max_rad;
        check::in_range("control.tilt_max_rad", tilt, Upper::Open(1.2), "")?;
        check::positive_at_most(
            "control.max_input_age_ms",
            self.max_input_age_ms,
            check::MAX_INPUT_AGE_MS,
            " ms",
        )?;
        let (ramp, tau) = (self.af_ramp_s, self.bumpless_tau_s);
        check::positive_at_most("control.af_ramp_s", ramp, MAX_BLEND_S, " s")?;
        check::positive_at_most("control.bumpless_tau_s", tau, MAX_BLEND_S, " s")
    }
}
