//! Strapdown mechanisation and the ESKF algebra: nominal-state integration, error-state
//! covariance propagation and the pose measurement update, all on fixed-size matrices.

use nalgebra::{Matrix3, SMatrix, SVector, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::EskfConfig;

/// Dimension of the error state: δp, δv, δθ, δb_a, δb_g.
pub const ERROR_STATE_DIM: usize = 15;

pub(crate) const IP: usize = 0;
pub(crate) const IV: usize = 3;
pub(crate) const ITH: usize = 6;
pub(crate) const IBA: usize = 9;
pub(crate) const IBG: usize = 12;

/// Error-state covariance, order δp, δv, δθ, δb_a, δb_g.
pub type ErrorCovariance = SMatrix<f64, ERROR_STATE_DIM, ERROR_STATE_DIM>;
pub(crate) type Cov15 = ErrorCovariance;
type Mat15x6 = SMatrix<f64, ERROR_STATE_DIM, 6>;
#[cfg(test)]
type Mat6x15 = SMatrix<f64, 6, ERROR_STATE_DIM>;
type Vec6 = SVector<f64, 6>;
type Vec15 = SVector<f64, ERROR_STATE_DIM>;

/// One raw IMU sample as delivered (biases not removed).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ImuSample {
    /// Specific force in the body frame, m/s² (reads (0, 0, −g) level at rest).
    pub specific_force_mps2: Vector3<f64>,
    /// Body angular rate, rad/s.
    pub gyro_radps: Vector3<f64>,
}

impl ImuSample {
    pub(crate) const ZERO: Self = Self {
        specific_force_mps2: Vector3::new(0.0, 0.0, 0.0),
        gyro_radps: Vector3::new(0.0, 0.0, 0.0),
    };

    pub(crate) fn is_finite(&self) -> bool {
        all_finite(&self.specific_force_mps2) && all_finite(&self.gyro_radps)
    }

    /// Linear interpolation, used to synthesise the IMU value at a pose time between two samples.
    pub(crate) fn lerp(&self, other: &Self, alpha: f64) -> Self {
        Self {
            specific_force_mps2: self
                .specific_force_mps2
                .lerp(&other.specific_force_mps2, alpha),
            gyro_radps: self.gyro_radps.lerp(&other.gyro_radps, alpha),
        }
    }
}

/// Nominal (large-signal) state the error state is defined around.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub(crate) struct Nominal {
    pub position_m: Vector3<f64>,
    pub velocity_mps: Vector3<f64>,
    pub attitude: UnitQuaternion<f64>,
    pub accel_bias: Vector3<f64>,
    pub gyro_bias: Vector3<f64>,
}

impl Nominal {
    pub(crate) const ZERO: Self = Self {
        position_m: Vector3::new(0.0, 0.0, 0.0),
        velocity_mps: Vector3::new(0.0, 0.0, 0.0),
        attitude: UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(1.0, 0.0, 0.0, 0.0)),
        accel_bias: Vector3::new(0.0, 0.0, 0.0),
        gyro_bias: Vector3::new(0.0, 0.0, 0.0),
    };

    pub(crate) fn is_finite(&self) -> bool {
        all_finite(&self.position_m)
            && all_finite(&self.velocity_mps)
            && self.attitude.coords.iter().all(|c| c.is_finite())
            && all_finite(&self.accel_bias)
            && all_finite(&self.gyro_bias)
    }
}

pub(crate) fn all_finite(v: &Vector3<f64>) -> bool {
    v.iter().all(|c| c.is_finite())
}

/// Noise terms of the process model, derived once from the config.
#[derive(Debug, Clone, Copy)]
pub(crate) struct ProcessNoise {
    gravity_w: Vector3<f64>,
    accel_var: f64,
    gyro_var: f64,
    accel_walk_var: f64,
    gyro_walk_var: f64,
}

impl ProcessNoise {
    pub(crate) fn from_config(config: &EskfConfig) -> Self {
        Self {
            gravity_w: Vector3::new(0.0, 0.0, config.gravity_mps2),
            accel_var: config.accel_noise_std.powi(2),
            gyro_var: config.gyro_noise_std.powi(2),
            accel_walk_var: config.accel_bias_walk.powi(2),
            gyro_walk_var: config.gyro_bias_walk.powi(2),
        }
    }
}

/// Propagates nominal state and covariance over `dt_s` from IMU sample `u0` to `u1`.
///
/// The nominal state uses trapezoidal rates with a coning term for attitude and exact integration
/// of a linearly varying acceleration for velocity and position, so it is second-order accurate.
/// `sample_dt_s` is the length of the whole IMU interval this (possibly partial) step belongs to:
/// white noise is specified per sample, so a step of length `dt` receives the fraction
/// `dt / sample_dt` of one sample's variance and two partial steps add up to exactly one full step.
pub(crate) fn propagate(
    nominal: &Nominal,
    cov: &Cov15,
    u0: &ImuSample,
    u1: &ImuSample,
    dt_s: f64,
    sample_dt_s: f64,
    noise: &ProcessNoise,
) -> (Nominal, Cov15) {
    let w0 = u0.gyro_radps - nominal.gyro_bias;
    let w1 = u1.gyro_radps - nominal.gyro_bias;
    let f0 = u0.specific_force_mps2 - nominal.accel_bias;
    let f1 = u1.specific_force_mps2 - nominal.accel_bias;

    let dtheta = (w0 + w1) * (0.5 * dt_s) + w0.cross(&w1) * (dt_s * dt_s / 12.0);
    let q0 = nominal.attitude;
    let q1 = q0 * UnitQuaternion::from_scaled_axis(dtheta);

    let a0 = q0 * f0 + noise.gravity_w;
    let a1 = q1 * f1 + noise.gravity_w;
    let velocity = nominal.velocity_mps + (a0 + a1) * (0.5 * dt_s);
    let position =
        nominal.position_m + nominal.velocity_mps * dt_s + (a0 * 2.0 + a1) * (dt_s * dt_s / 6.0);

    let next = Nominal {
        position_m: position,
        velocity_mps: velocity,
        attitude: q1,
        accel_bias: nominal.accel_bias,
        gyro_bias: nominal.gyro_bias,
    };

    // Error dynamics linearised at mid-interval (local attitude error):
    //   δṗ = δv,  δv̇ = −R [f]× δθ − R δb_a,  δθ̇ = −[ω]× δθ − δb_g.
    let r_mid = (q0 * UnitQuaternion::from_scaled_axis(dtheta * 0.5)).to_rotation_matrix();
    let r_mid = r_mid.matrix();
    let f_mid = (f0 + f1) * 0.5;
    let w_mid = (w0 + w1) * 0.5;
    let transition = Transition::second_order(
        &(-(r_mid * f_mid.cross_matrix()) * dt_s),
        &(-r_mid * dt_s),
        &(-w_mid.cross_matrix() * dt_s),
        dt_s,
    );
    let mut next_cov = transition.sandwich(cov);
    let share = dt_s * sample_dt_s;
    for i in 0..3 {
        next_cov[(IV + i, IV + i)] += noise.accel_var * share;
        next_cov[(ITH + i, ITH + i)] += noise.gyro_var * share;
        next_cov[(IBA + i, IBA + i)] += noise.accel_walk_var * dt_s;
        next_cov[(IBG + i, IBG + i)] += noise.gyro_walk_var * dt_s;
    }
    (next, symmetrise(&next_cov))
}

/// Blocks of the error state, in order: δp, δv, δθ, δb_a, δb_g.
const BLOCKS: usize = 5;
const BP: usize = IP / 3;
const BV: usize = IV / 3;
const BTH: usize = ITH / 3;
const BBA: usize = IBA / 3;
const BBG: usize = IBG / 3;

/// The error state's transition over a step, F = I + A dt + (A dt)²/2, kept as its 3×3 blocks.
///
/// A dt has five non-zero blocks (δp←δv, δv←δθ, δv←δb_a, δθ←δθ, δθ←δb_g), so F has twelve
/// of twenty-five, four of them identities. `sandwich` forms F P Fᵀ from those blocks alone:
/// 2 × 12 block products instead of three dense 15 × 15 products (A², F P and (F P) Fᵀ). The
/// covariance step was most of the estimator's cycle, twice over in a cycle that fuses a late
/// pose and re-propagates the history.
pub(crate) struct Transition {
    /// `blocks[i][j]`: F's block (row block i, column block j); `None` where it is zero.
    blocks: [[Option<Matrix3<f64>>; BLOCKS]; BLOCKS],
}

impl Transition {
    /// F = I + A dt + (A dt)²/2 from A dt's non-identity blocks: `v_th` = −R[f]× dt,
    /// `v_ba` = −R dt, `th_th` = −[ω]× dt (δp←δv is I dt, δθ←δb_g is −I dt).
    pub(crate) fn second_order(
        v_th: &Matrix3<f64>,
        v_ba: &Matrix3<f64>,
        th_th: &Matrix3<f64>,
        dt_s: f64,
    ) -> Self {
        let eye = Matrix3::identity();
        let mut blocks = [[None; BLOCKS]; BLOCKS];
        for (i, row) in blocks.iter_mut().enumerate() {
            row[i] = Some(eye);
        }
        // (A dt)²'s blocks: Σ_k (A dt)[i][k] (A dt)[k][j], over the non-zero ones.
        blocks[BP][BV] = Some(eye * dt_s);
        blocks[BP][BTH] = Some(v_th * (dt_s * 0.5));
        blocks[BP][BBA] = Some(v_ba * (dt_s * 0.5));
        blocks[BV][BTH] = Some(v_th + v_th * th_th * 0.5);
        blocks[BV][BBA] = Some(*v_ba);
        blocks[BV][BBG] = Some(v_th * (-dt_s * 0.5));
        blocks[BTH][BTH] = Some(eye + th_th + th_th * th_th * 0.5);
        blocks[BTH][BBG] = Some(-eye * dt_s - th_th * (dt_s * 0.5));
        Self { blocks }
    }

    /// F as a dense 15 × 15 matrix.
    #[cfg(test)]
    pub(crate) fn dense(&self) -> Cov15 {
        let mut f = Cov15::zeros();
        for (i, row) in self.blocks.iter().enumerate() {
            for (j, block) in row.iter().enumerate() {
                if let Some(b) = block {
                    f.fixed_view_mut::<3, 3>(3 * i, 3 * j).copy_from(b);
                }
            }
        }
        f
    }

    /// F P Fᵀ.
    pub(crate) fn sandwich(&self, p: &Cov15) -> Cov15 {
        // M = F P, block row by block row.
        let mut m = Cov15::zeros();
        for (i, row) in self.blocks.iter().enumerate() {
            let mut m_row = m.fixed_rows_mut::<3>(3 * i);
            for (k, block) in row.iter().enumerate() {
                if let Some(f_ik) = block {
                    m_row += f_ik * p.fixed_rows::<3>(3 * k);
                }
            }
        }
        // F P Fᵀ = M Fᵀ, block column by block column: column block j is Σ_k M[:, k] F[j][k]ᵀ.
        let mut out = Cov15::zeros();
        for (j, row) in self.blocks.iter().enumerate() {
            let mut out_col = out.fixed_columns_mut::<3>(3 * j);
            for (k, block) in row.iter().enumerate() {
                if let Some(f_jk) = block {
                    out_col += m.fixed_columns::<3>(3 * k) * f_jk.transpose();
                }
            }
        }
        out
    }
}

fn symmetrise(p: &Cov15) -> Cov15 {
    (p + p.transpose()) * 0.5
}

/// Result of evaluating a pose against the state at its sample time.
pub(crate) struct PoseInnovation {
    residual: Vec6,
    /// Normalised innovation squared, rᵀ S⁻¹ r.
    pub nis: f64,
    /// Kalman gain P Hᵀ S⁻¹.
    gain: Mat15x6,
}

/// Measurement noise of a pose: position then attitude, per axis variance.
#[derive(Debug, Clone, Copy)]
pub(crate) struct PoseNoise {
    pub position_var: f64,
    pub attitude_var: f64,
}

impl PoseNoise {
    pub(crate) fn from_config(config: &EskfConfig) -> Self {
        Self {
            position_var: config.mocap_position_std_m.powi(2),
            attitude_var: config.mocap_attitude_std_rad.powi(2),
        }
    }

    fn matrix(&self) -> SMatrix<f64, 6, 6> {
        SMatrix::<f64, 6, 6>::from_diagonal(&Vec6::new(
            self.position_var,
            self.position_var,
            self.position_var,
            self.attitude_var,
            self.attitude_var,
            self.attitude_var,
        ))
    }
}

/// H selects δp and δθ: the residual is (p_meas − p̂, Log(q̂⁻¹ ⊗ q_meas)).
#[cfg(test)]
fn pose_jacobian() -> Mat6x15 {
    let mut h = Mat6x15::zeros();
    for i in 0..3 {
        h[(i, IP + i)] = 1.0;
        h[(3 + i, ITH + i)] = 1.0;
    }
    h
}

/// Computes residual, NIS and gain; `None` when the innovation covariance is not positive
/// definite (only possible if the covariance has been corrupted).
pub(crate) fn pose_innovation(
    nominal: &Nominal,
    cov: &Cov15,
    position_m: &Vector3<f64>,
    attitude: &UnitQuaternion<f64>,
    noise: &PoseNoise,
) -> Option<PoseInnovation> {
    let dp = position_m - nominal.position_m;
    let dtheta = (nominal.attitude.inverse() * attitude).scaled_axis();
    let residual = Vec6::new(dp.x, dp.y, dp.z, dtheta.x, dtheta.y, dtheta.z);

    // P Hᵀ and H P Hᵀ by selection (H picks δp and δθ), not by multiplying with H.
    let pht: Mat15x6 = pose_columns(cov);
    let s = pose_rows(&pht) + noise.matrix();
    let chol = s.cholesky()?;
    let s_inv_r = chol.solve(&residual);
    let nis = residual.dot(&s_inv_r);
    // K = P Hᵀ S⁻¹ = (S⁻¹ H P)ᵀ, S symmetric.
    let gain = chol.solve(&pht.transpose()).transpose();
    Some(PoseInnovation {
        residual,
        nis,
        gain,
    })
}

/// Applies the update: Joseph-form covariance, error injection into the nominal state, and the
/// covariance reset for the re-centred attitude error.
pub(crate) fn apply_pose_update(
    nominal: &Nominal,
    cov: &Cov15,
    innovation: &PoseInnovation,
    noise: &PoseNoise,
) -> (Nominal, Cov15) {
    let k = innovation.gain;
    let joseph = joseph_update(cov, &k, &noise.matrix());

    let dx: Vec15 = k * innovation.residual;
    let dtheta = dx.fixed_rows::<3>(ITH).into_owned();
    let next = Nominal {
        position_m: nominal.position_m + dx.fixed_rows::<3>(IP),
        velocity_mps: nominal.velocity_mps + dx.fixed_rows::<3>(IV),
        attitude: nominal.attitude * UnitQuaternion::from_scaled_axis(dtheta),
        accel_bias: nominal.accel_bias + dx.fixed_rows::<3>(IBA),
        gyro_bias: nominal.gyro_bias + dx.fixed_rows::<3>(IBG),
    };

    // After injection the attitude error is re-centred on the new nominal: G = I − ½[δθ]× on the
    // attitude block (Solà, "Quaternion kinematics for the error-state KF", §7.2).
    let g_th = Matrix3::identity() - dtheta.cross_matrix() * 0.5;
    let reset = attitude_reset(&joseph, &g_th);
    (next, symmetrise(&reset))
}

/// The pose measurement's rows of a 15-tall matrix, (δp, δθ): H M, since H = [I 0 0 0 0; 0 0 I 0 0].
fn pose_rows<const C: usize>(m: &SMatrix<f64, ERROR_STATE_DIM, C>) -> SMatrix<f64, 6, C> {
    let mut out = SMatrix::<f64, 6, C>::zeros();
    out.fixed_rows_mut::<3>(0).copy_from(&m.fixed_rows::<3>(IP));
    out.fixed_rows_mut::<3>(3)
        .copy_from(&m.fixed_rows::<3>(ITH));
    out
}

/// The pose measurement's columns of a 15-wide matrix, (δp, δθ): M Hᵀ, since H = [I 0 0 0 0; 0 0 I 0 0].
fn pose_columns(m: &Cov15) -> Mat15x6 {
    let mut out = Mat15x6::zeros();
    out.fixed_columns_mut::<3>(0)
        .copy_from(&m.fixed_columns::<3>(IP));
    out.fixed_columns_mut::<3>(3)
        .copy_from(&m.fixed_columns::<3>(ITH));
    out
}

/// Joseph form (I − K H) P (I − K H)ᵀ + K R Kᵀ, from H's structure (it selects δp and δθ):
/// (I − K H) P = P − K (H P) and M (I − K H)ᵀ = M − (M Hᵀ) Kᵀ, two 15 × 6 × 15 products
/// instead of two dense 15 × 15 × 15 ones and K H. Still the Joseph form, term for term.
fn joseph_update(p: &Cov15, k: &Mat15x6, r: &SMatrix<f64, 6, 6>) -> Cov15 {
    // H P is the transpose of P Hᵀ only up to rounding (P is symmetric up to rounding); the
    // dense form used P as it is, so take H P's rows from P itself.
    let m = p - k * pose_rows(p);
    m - pose_columns(&m) * k.transpose() + k * r * k.transpose()
}

/// G P Gᵀ with G the identity but for its attitude block `g_th`: only the δθ rows and columns
/// change.
fn attitude_reset(p: &Cov15, g_th: &Matrix3<f64>) -> Cov15 {
    let mut out = *p;
    let rows = g_th * p.fixed_rows::<3>(ITH);
    out.fixed_rows_mut::<3>(ITH).copy_from(&rows);
    let cols = out.fixed_columns::<3>(ITH) * g_th.transpose();
    out.fixed_columns_mut::<3>(ITH).copy_from(&cols);
    out
}

/// Initial covariance from the configured standard deviations.
pub(crate) fn initial_covariance(config: &EskfConfig) -> Cov15 {
    let mut p = Cov15::zeros();
    let blocks = [
        (IP, config.initial_position_std_m),
        (IV, config.initial_velocity_std_mps),
        (ITH, config.initial_attitude_std_rad),
        (IBA, config.initial_accel_bias_std),
        (IBG, config.initial_gyro_bias_std),
    ];
    for (start, std) in blocks {
        for i in 0..3 {
            p[(start + i, start + i)] = std * std;
        }
    }
    p
}

/// Re-initialises the position, velocity and attitude uncertainty (dropping their correlations)
/// while keeping what is known about the biases: used when the pose is re-seeded from a
/// measurement after the gate has locked the filter out.
pub(crate) fn reinflate_pose(cov: &Cov15, config: &EskfConfig) -> Cov15 {
    let mut p = *cov;
    let blocks = [
        (IP, config.initial_position_std_m),
        (IV, config.initial_velocity_std_mps),
        (ITH, config.initial_attitude_std_rad),
    ];
    for (start, _) in blocks {
        for i in start..start + 3 {
            p.row_mut(i).fill(0.0);
            p.column_mut(i).fill(0.0);
        }
    }
    for (start, std) in blocks {
        for i in start..start + 3 {
            p[(i, i)] = std * std;
        }
    }
    p
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The transition as the dense formula F = I + A dt + (A dt)²/2 builds it.
    fn dense_second_order(
        v_th: &Matrix3<f64>,
        v_ba: &Matrix3<f64>,
        th_th: &Matrix3<f64>,
        dt_s: f64,
    ) -> Cov15 {
        let eye3 = Matrix3::identity();
        let mut a_dt = Cov15::zeros();
        a_dt.fixed_view_mut::<3, 3>(IP, IV)
            .copy_from(&(eye3 * dt_s));
        a_dt.fixed_view_mut::<3, 3>(IV, ITH).copy_from(v_th);
        a_dt.fixed_view_mut::<3, 3>(IV, IBA).copy_from(v_ba);
        a_dt.fixed_view_mut::<3, 3>(ITH, ITH).copy_from(th_th);
        a_dt.fixed_view_mut::<3, 3>(ITH, IBG)
            .copy_from(&(-eye3 * dt_s));
        Cov15::identity() + a_dt + a_dt * a_dt * 0.5
    }

    /// A tilted, spinning, accelerating step's blocks, larger than any flight's so that every
    /// block of (A dt)² matters.
    fn blocks(dt_s: f64) -> (Matrix3<f64>, Matrix3<f64>, Matrix3<f64>) {
        let r = UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1);
        let r = r.to_rotation_matrix();
        let f = Vector3::new(1.5, -2.0, -9.0);
        let w = Vector3::new(0.8, -1.3, 2.1);
        (
            -(r.matrix() * f.cross_matrix()) * dt_s,
            -r.matrix() * dt_s,
            -w.cross_matrix() * dt_s,
        )
    }

    #[test]
    fn the_block_transition_is_the_dense_second_order_one() {
        for dt_s in [0.002, 0.05] {
            let (v_th, v_ba, th_th) = blocks(dt_s);
            let dense = dense_second_order(&v_th, &v_ba, &th_th, dt_s);
            let blockwise = Transition::second_order(&v_th, &v_ba, &th_th, dt_s).dense();
            let err = (dense - blockwise).abs().max();
            assert!(
                err < 1e-15,
                "dt {dt_s}: blocks differ from I + A dt + (A dt)²/2 by {err}"
            );
        }
    }

    fn full_covariance() -> Cov15 {
        let l = Cov15::from_fn(|i, j| {
            if j <= i {
                0.1 + ((i * 7 + j * 3) % 11) as f64 * 0.05
            } else {
                0.0
            }
        });
        l * l.transpose() + Cov15::identity()
    }

    #[test]
    fn the_structured_joseph_update_and_reset_are_the_dense_ones() {
        let p = full_covariance();
        let k = Mat15x6::from_fn(|i, j| 0.01 * (1 + (i * 5 + j * 7) % 13) as f64);
        let r = SMatrix::<f64, 6, 6>::from_diagonal(&Vec6::new(1e-4, 1e-4, 1e-4, 1e-3, 1e-3, 1e-3));
        let h = pose_jacobian();
        let i_kh = Cov15::identity() - k * h;
        let dense = i_kh * p * i_kh.transpose() + k * r * k.transpose();
        let structured = joseph_update(&p, &k, &r);
        let rel = (dense - structured).abs().max() / dense.abs().max();
        assert!(rel < 1e-14, "Joseph form differs by {rel} (relative)");
        assert_eq!(
            pose_columns(&p),
            p * h.transpose(),
            "selection is P Hᵀ exactly"
        );
        assert_eq!(pose_rows(&p), h * p, "selection is H P exactly");

        let g_th = Matrix3::identity() - Vector3::new(0.02, -0.05, 0.03).cross_matrix() * 0.5;
        let mut g = Cov15::identity();
        g.fixed_view_mut::<3, 3>(ITH, ITH).copy_from(&g_th);
        let dense = g * p * g.transpose();
        let structured = attitude_reset(&p, &g_th);
        let rel = (dense - structured).abs().max() / dense.abs().max();
        assert!(rel < 1e-14, "reset differs by {rel} (relative)");
    }

    #[test]
    fn the_block_sandwich_is_f_p_f_transposed() {
        // A full covariance (every block coupled), symmetric positive definite.
        let p = full_covariance();
        for dt_s in [0.002, 0.05] {
            let (v_th, v_ba, th_th) = blocks(dt_s);
            let f = dense_second_order(&v_th, &v_ba, &th_th, dt_s);
            let dense = f * p * f.transpose();
            let blockwise = Transition::second_order(&v_th, &v_ba, &th_th, dt_s).sandwich(&p);
            let rel = (dense - blockwise).abs().max() / dense.abs().max();
            assert!(rel < 1e-14, "dt {dt_s}: F P Fᵀ differs by {rel} (relative)");
        }
    }
}
