//! `[flight]`: how the run judges its own flight (the summary's `flight` outcome).

use serde::Deserialize;

use crate::check::{self, Upper};
use crate::FieldError;

/// Bounds of a flight under control (`aerograsp_metrics::flight`).
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FlightConfig {
    /// Ground truth farther than this from the mission's setpoint, at any time from take-off
    /// on while the controllers fly, is `lost_control`, m. The attitude bound is
    /// `control.tilt_max_rad`.
    pub max_error_m: f64,
}

impl Default for FlightConfig {
    fn default() -> Self {
        Self { max_error_m: 0.5 }
    }
}

impl FlightConfig {
    pub(crate) fn validate(&self) -> Result<(), FieldError> {
        let e = self.max_error_m;
        check::in_range("flight.max_error_m", e, Upper::Closed(100.0), " m")
    }
}
