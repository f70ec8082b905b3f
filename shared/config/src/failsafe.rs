//! `[failsafe]`: the plant's actuator fail-safe. The section is aerograsp_control's own
//! [`FailsafeConfig`] (one type from file to plant); here it is checked with the file's field
//! paths.

use aerograsp_control::failsafe::{
    MAX_DESCENT_RATE_MPS as MAX_RATE, MAX_TILT_LIMIT_RAD as MAX_TILT,
};
pub use aerograsp_control::FailsafeConfig;

use crate::check::{self, Upper};
use crate::FieldError;

pub(crate) fn validate(fs: &FailsafeConfig) -> Result<(), FieldError> {
    check::non_negative("failsafe.hold_s", fs.hold_s)?;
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
