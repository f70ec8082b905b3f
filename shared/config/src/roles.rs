//! Roles, variants, scheduled swaps, fail-over and the actuator fail-safe: what the supervisor
//! needs to replace a controller process while the vehicle flies.

use serde::Deserialize;

use crate::ServiceKind;

/// One interchangeable implementation of a role: a binary (built-in service or another
/// executable), its arguments, a gains file and AF on/off.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VariantConfig {
    /// Unique within its role; what `aerograsp swap ROLE --to NAME` names.
    pub name: String,
    /// The role (a `[[process]]`'s `role`) this variant can fill.
    pub role: String,
    /// One line for `aerograsp status`.
    #[serde(default)]
    pub description: String,
    /// Another executable run instead of the role's built-in service (it is given the same
    /// arguments as a built-in one: `--config … --process … --generation … --variant …`).
    #[serde(default)]
    pub command: Vec<String>,
    /// Gains file (relative to the ensemble file); default: the ensemble's.
    #[serde(default)]
    pub gains_file: Option<String>,
    /// Acceleration feedback on or off; default: the ensemble's `control.af`.
    #[serde(default)]
    pub af: Option<bool>,
    /// Fault injection, for testing the swap's abort and fail-over paths: never set on a
    /// vehicle.
    #[serde(default)]
    pub fault: Option<Fault>,
    /// Mission time from which the fault acts, s (default: from the start).
    #[serde(default)]
    pub fault_at_s: f64,
    /// Resolved gains file, loaded and checked with the ensemble.
    #[serde(skip)]
    pub gains: Option<aerograsp_hinf::GainsFile>,
}

/// Deliberate faults a variant can carry (the swap must refuse such a controller).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Fault {
    /// Every output sample carries NaN.
    NanOutput,
    /// Every cycle takes 1.5 periods (a controller that misses its deadlines).
    Overrun,
}

impl VariantConfig {
    /// The fault acting at mission time `t_s`, if any.
    pub fn fault_at(&self, t_s: f64) -> Option<Fault> {
        self.fault.filter(|_| t_s >= self.fault_at_s)
    }
}

/// A swap at a fixed mission time (reproducible in lockstep).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScheduledSwap {
    /// Mission time of the flip, s.
    pub at_s: f64,
    pub role: String,
    /// Variant name.
    pub to: String,
}

/// How swaps are run.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SwapConfig {
    /// The new process must be ready (and have produced `trial_cycles` valid outputs) within
    /// this, or the swap is aborted and the old one keeps control.
    pub ready_timeout_s: f64,
    /// Valid outputs the new process must publish (while the old one is still in control)
    /// before the flip is committed.
    pub trial_cycles: u32,
    /// Real time: the flip takes effect this long after the commit is published, on the
    /// role's cycle grid, so that every consumer has read it before the boundary.
    pub commit_margin_ms: f64,
    /// The old process keeps running (ignored) this long after the flip, then is stopped.
    pub retire_after_ms: f64,
    /// Lockstep: the new process joins (tracks the old one's state) this long before `at_s`.
    pub lead_s: f64,
}

impl Default for SwapConfig {
    fn default() -> Self {
        Self {
            ready_timeout_s: 5.0,
            trial_cycles: 10,
            commit_margin_ms: 6.0,
            retire_after_ms: 200.0,
            lead_s: 0.1,
        }
    }
}

/// The plant's actuator fail-safe: with no valid rotor command it holds the last one for
/// `hold_s`, then flies a level, controlled descent at `descent_rate_mps` and idles on the
/// ground (the vehicle's own last line of defence, not a controller).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FailsafeSection {
    pub hold_s: f64,
    pub descent_rate_mps: f64,
    /// Vertical-speed loop gain of the descent, 1/s.
    pub descent_accel_gain: f64,
    pub max_tilt_rad: f64,
    /// Height above ground under which the vehicle counts as landed, m.
    pub ground_altitude_m: f64,
}

impl Default for FailsafeSection {
    fn default() -> Self {
        Self {
            hold_s: 0.2,
            descent_rate_mps: 0.5,
            descent_accel_gain: 2.0,
            max_tilt_rad: 0.35,
            ground_altitude_m: 0.05,
        }
    }
}

/// Services that can fill a role with a standby and be swapped: they publish a handover
/// sample and track the active one's.
pub const SWAPPABLE: &[ServiceKind] = &[ServiceKind::AttitudeCtl, ServiceKind::PositionCtl];

/// At most this many `[[process]]` entries (the active-generation table's size).
pub const MAX_PROCESSES: usize = 16;
