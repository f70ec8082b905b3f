//! Why a disturbance model, filter or observer refused its parameters.

use aerograsp_models::bounds;

/// One parameter outside its valid range; says which, its value and what it must be.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("parameter {name} = {value} is invalid: it must be {requirement}")]
pub struct InvalidParameter {
    pub name: &'static str,
    pub value: f64,
    pub requirement: &'static str,
}

/// A refused wind model configuration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WindError {
    #[error("wind model: {0}")]
    Invalid(#[from] InvalidParameter),
}

/// A refused drag model configuration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DragError {
    #[error("drag model: {0}")]
    Invalid(#[from] InvalidParameter),
}

/// A refused filter design.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FilterError {
    #[error("filter: {0}")]
    Invalid(#[from] InvalidParameter),

    /// The Riccati recursion of the Kalman filter did not settle (only for absurd parameters).
    #[error(
        "Kalman Riccati recursion did not converge in {iterations} iterations \
         (last relative gain change {change:e})"
    )]
    RiccatiNotConverged { iterations: usize, change: f64 },
}

/// A refused disturbance-observer configuration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ObserverError {
    #[error("disturbance observer: {0}")]
    Invalid(#[from] InvalidParameter),

    #[error("disturbance observer: {0}")]
    Filter(#[from] FilterError),

    /// The latency needs more delay-line slots than the fixed capacity holds.
    #[error(
        "disturbance observer: latency {latency_s} s is {steps} steps at this rate, more than the \
         delay line's {max_steps}"
    )]
    LatencyTooLong {
        latency_s: f64,
        steps: usize,
        max_steps: usize,
    },
}

/// `value` if it is finite and > 0.
pub(crate) fn positive(name: &'static str, value: f64) -> Result<f64, InvalidParameter> {
    require(bounds::is_positive(value), name, value, "finite and > 0")
}

/// `value` if it is finite and ≥ 0.
pub(crate) fn non_negative(name: &'static str, value: f64) -> Result<f64, InvalidParameter> {
    require(
        bounds::is_non_negative(value),
        name,
        value,
        "finite and >= 0",
    )
}

/// `value` if it is finite.
pub(crate) fn finite(name: &'static str, value: f64) -> Result<f64, InvalidParameter> {
    require(value.is_finite(), name, value, "finite")
}

/// `value` if `ok`, else the error with `requirement` as the explanation.
pub(crate) fn require(
    ok: bool,
    name: &'static str,
    value: f64,
    requirement: &'static str,
) -> Result<f64, InvalidParameter> {
    if ok {
        Ok(value)
    } else {
        Err(InvalidParameter {
            name,
            value,
            requirement,
        })
    }
}
