//! `[wind]` (the plant's wind model) and `[observer]` (wind-observer's two loops); their
//! parameters are checked by aerograsp_disturbance when the models are built.

use serde::Deserialize;

use crate::{AccelKalmanConfig, DrydenConfig, FanGustConfig, ObserverConfig};

/// Which wind the plant blows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum WindModel {
    /// Calm air.
    #[default]
    None,
    /// The paper's switched axial fan (MODEL.md §5).
    Fan,
    /// MIL-F-8785C Dryden turbulence on a mean wind, for open air.
    Dryden,
}

/// Wind in plant-sim (`[wind]`, with `[wind.fan]` / `[wind.dryden]`).
#[derive(Debug, Clone, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct WindConfig {
    pub model: WindModel,
    pub fan: FanGustConfig,
    pub dryden: DrydenConfig,
}

/// wind-observer: the Kalman acceleration estimate (27) and Δ̂ (28) with Q(s) (29) for each loop.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WindObserverConfig {
    /// Translational loop, on the 100 Hz data (MODEL.md §4 first row).
    pub translational: ObserverConfig,
    /// Rotational loop, at 500 Hz on Euler rates (MODEL.md §4 second row).
    pub rotational: ObserverConfig,
}

impl Default for WindObserverConfig {
    fn default() -> Self {
        Self {
            translational: ObserverConfig::default(),
            rotational: ObserverConfig {
                kalman: AccelKalmanConfig {
                    dt_s: 0.002,
                    meas_std: 0.02,
                    q_jerk: 12.0,
                },
                ..ObserverConfig::default()
            },
        }
    }
}
