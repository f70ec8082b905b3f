//! The rules every section's validation shares, worded as the file's errors: positive and
//! non-negative numbers (`aerograsp_models::bounds`) and names (`aerograsp_bus::name_ok`).

use aerograsp_models::bounds;

use crate::FieldError;

/// The hint of a process, role or variant name.
pub(crate) const NAME_HINT: &str = "use [A-Za-z0-9._-], not dots alone";

/// `Ok` if `ok`, else `field` with the `message`.
pub(crate) fn require(
    ok: bool,
    field: &str,
    message: impl FnOnce() -> String,
) -> Result<(), FieldError> {
    if ok {
        Ok(())
    } else {
        Err(FieldError::new(field, message()))
    }
}

/// `v` is finite and > 0.
pub(crate) fn positive(field: &str, v: f64) -> Result<(), FieldError> {
    require(bounds::is_positive(v), field, || {
        format!("must be positive, got {v}")
    })
}

/// `v` is finite and ≥ 0.
pub(crate) fn non_negative(field: &str, v: f64) -> Result<(), FieldError> {
    require(bounds::is_non_negative(v), field, || {
        format!("must be >= 0, got {v}")
    })
}

/// Upper bounds of the file's timeouts, delays and windows, s: far beyond any sensible setting,
/// and small enough that every conversion to a `Duration` or to ns is exact and never overflows
/// (`Duration::from_secs_f64` panics from 1.8e19 s; an absurd timeout is a typo, not a wish).
pub const MAX_TIMEOUT_S: f64 = 3600.0;
/// `restart_window_s`: a day.
pub const MAX_RESTART_WINDOW_S: f64 = 86_400.0;
/// Inputs older than this cannot be accepted as fresh, ms: a quarter of a second is longer than
/// the attitude loop's slowest mode takes to grow (its modes decay within 0.2 s; a command from
/// older state is flying blind).
pub const MAX_INPUT_AGE_MS: f64 = 250.0;

/// `v` is finite, > 0 and ≤ `max` (`unit` follows the range in the message).
pub(crate) fn positive_at_most(
    field: &str,
    v: f64,
    max: f64,
    unit: &str,
) -> Result<(), FieldError> {
    in_range(field, v, Upper::Closed(max), unit)
}

/// `v` is finite, ≥ 0 and ≤ `max`.
pub(crate) fn non_negative_at_most(
    field: &str,
    v: f64,
    max: f64,
    unit: &str,
) -> Result<(), FieldError> {
    require((0.0..=max).contains(&v), field, || {
        format!("must be in [0, {max}]{unit}, got {v}")
    })
}

/// The upper end of a range (0, max) or (0, max].
pub(crate) enum Upper {
    Open(f64),
    Closed(f64),
}

/// `v` is above 0 and below (or at) the upper end; `unit` follows the range in the message.
pub(crate) fn in_range(field: &str, v: f64, upper: Upper, unit: &str) -> Result<(), FieldError> {
    let (ok, max, bracket) = match upper {
        Upper::Open(max) => (v > 0.0 && v < max, max, ')'),
        Upper::Closed(max) => (v > 0.0 && v <= max, max, ']'),
    };
    require(ok, field, || {
        format!("must be in (0, {max}{bracket}{unit}, got {v}")
    })
}

/// `name` can be part of the ensemble's iceoryx2 names; `hint` says what to use.
pub(crate) fn name(field: &str, name: &str, hint: &str) -> Result<(), FieldError> {
    require(aerograsp_bus::name_ok(name), field, || {
        format!("{name:?}: {hint}")
    })
}
