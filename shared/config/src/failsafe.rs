//! `[failsafe]`: the plant's actuator fail-safe. The section is aerograsp_control's own
//! [`FailsafeConfig`] (one type from file to plant); here it is checked with the file's field
//! paths.

use aerograsp_control::failsafe::{
    MAX_DESCENT_RATE_MPS as MAX_RATE, MAX_TILT_LIMIT_RAD as MAX_TILT,
};
pub use aerograsp_control::FailsafeConfig;

use crate::check::{self, Upper};
use crate::FieldError;

/// Longest `hold_s`: the last command held open loop for longer than this is no fail-safe.
pub const MAX_HOLD_S: f64 = 2.0;

pub(crate) fn validate(fs: &FailsafeConfig) -> Result<(), FieldError> {
    // Holding the last command is flying open loop: seconds, not minutes.
    check::non_negative_at_most("failsafe.hold_s", fs.hold_s, MAX_HOLD_S, " s")?;
    let (rate, tilt) = (fs.descent_rate_mps, fs.max_tilt_rad);
    check::in_range(
        "failsafe.descent_rate_mps",
        rate,
        Upper::Closed(MAX_RATE),
        " m/s",
    )?;
    check::positive("failsafe.descent_accel_gain", fs.descent_accel_gain)?;
    check::in_range(
        "failsafe.max_tilt_rad",
        tilt,
        Upper::Closed(MAX_TILT),
        " rad",
    )?;
    check::positive("failsafe.ground_altitude_m", fs.ground_altitude_m)
}
