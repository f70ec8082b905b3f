//! Navigation filter for the hex-rotor: an error-state Kalman filter (ESKF) that propagates with the
//! 500 Hz IMU and fuses delayed 100 Hz motion-capture poses at the time they were taken.
//!
//! Conventions (shared with the plant simulator, see MODEL.md):
//! - world frame NED (z down), gravity `g_w = (0, 0, +g)`; body frame FRD;
//! - attitude `q` rotates body → world (`v_w = q * v_b`);
//! - the accelerometer measures specific force `f_b = qᵀ (a_w − g_w) + b_a + n_a`
//!   (level and at rest it reads `(0, 0, −g)`); the gyro measures `ω_b + b_g + n_g`;
//! - times are `u64` nanoseconds.
//!
//! Error state (15): `δp` (world, m), `δv` (world, m/s), `δθ` (body-frame attitude error,
//! `q_true = q̂ ⊗ Exp(δθ)`, rad), `δb_a` (m/s²), `δb_g` (rad/s). The pose measurement is the
//! position residual `p_meas − p̂` together with the body-frame attitude residual
//! `Log(q̂⁻¹ ⊗ q_meas)`, so its Jacobian is a plain selection of `δp` and `δθ`.
//!
//! Latency: every IMU step is kept (sample, nominal state, covariance) in a fixed-capacity ring
//! buffer. A delayed pose is fused at its own sample time (with a partial IMU step when it falls
//! between two IMU samples) and the stored IMU samples after it are re-propagated up to now.

mod config;
mod error;
mod eskf;
mod history;
mod kinematics;

pub use config::EskfConfig;
pub use error::EstimationError;
pub use eskf::{
    Eskf, EskfSnapshot, FilterCounters, FuseOutcome, NavState, GATE_LOCKOUT_REJECTIONS,
    MAX_DEFER_NS, MAX_IMU_STEP_NS, PENDING_CAPACITY, PRE_INIT_CAPACITY,
};
pub use kinematics::{ErrorCovariance, ImuSample, ERROR_STATE_DIM};
