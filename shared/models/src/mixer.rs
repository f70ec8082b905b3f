//! Hexa-X mixer (8): rotor layout, wrench from squared rotor speeds, and prioritised allocation M⁺ with saturation.
//!
//! Sign derivation (body FRD, z down). Rotor i sits at r_i = (x_i, y_i, 0) = (d cos a_i, d sin a_i, 0) and
//! pushes the body with f_i = (0, 0, −T_i), T_i = c_T ω_i². Its moment about O is
//! r_i × f_i = (y_i·(−T_i) − 0, 0 − x_i·(−T_i), 0) = (−y_i T_i, x_i T_i, 0), so
//! τx = −Σ y_i T_i (more thrust on the right, y > 0, rolls left: negative roll) and
//! τy = +Σ x_i T_i (more thrust in front, x > 0, pitches nose up: positive pitch).
//! Seen from above (looking along +z_body) with x up the page and y to the right, turning x→y is clockwise,
//! so a CW prop spins about +z_body; the motor's reaction on the body is opposite to the prop's spin:
//! τz = −c_τ ω² for CW and +c_τ ω² for CCW props. This reproduces the paper's (8) column for column.

use crate::params::{ParamsError, VehicleParams, ROTOR_COUNT};
use nalgebra::{Matrix4, SMatrix, SVector, Vector3, Vector4};

/// Propeller spin direction seen from above.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Spin {
    Cw,
    Ccw,
}

/// Rotor arm angles (Pixhawk Hexa-X numbering 1..6), from body +x towards +y.
pub const ROTOR_ANGLES_DEG: [f64; ROTOR_COUNT] = [90.0, 270.0, 330.0, 150.0, 30.0, 210.0];
/// Spin of rotors 1..6.
pub const ROTOR_SPINS: [Spin; ROTOR_COUNT] = [
    Spin::Cw,
    Spin::Ccw,
    Spin::Cw,
    Spin::Ccw,
    Spin::Ccw,
    Spin::Cw,
];

/// Rotor centres in the body frame for arm length `d`.
pub fn rotor_positions(d: f64) -> [Vector3<f64>; ROTOR_COUNT] {
    ROTOR_ANGLES_DEG.map(|a| {
        let a = a.to_radians();
        Vector3::new(d * a.cos(), d * a.sin(), 0.0)
    })
}

/// Rotor speeds from squared speeds (negative inputs read as zero).
pub fn omega_from_omega_sq(omega_sq: &[f64; ROTOR_COUNT]) -> [f64; ROTOR_COUNT] {
    omega_sq.map(|w2| w2.max(0.0).sqrt())
}

/// Outcome of [`Mixer::allocate`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AllocationResult {
    /// Squared rotor speeds, always within [ω_min², ω_max²].
    pub omega_sq: [f64; ROTOR_COUNT],
    /// The requested wrench could not be produced exactly.
    pub saturated: bool,
    /// Fraction of the requested yaw torque given up (0 = all kept, 1 = all dropped).
    pub yaw_dropped_fraction: f64,
}

/// Mixer matrix M (w = [F_t, τx, τy, τz] = M ω²) and its pseudo-inverse.
#[derive(Debug, Clone, PartialEq)]
pub struct Mixer {
    m: SMatrix<f64, 4, ROTOR_COUNT>,
    m_pinv: SMatrix<f64, ROTOR_COUNT, 4>,
    /// An orthonormal basis of M's null space (six rotors, four wrench components: two
    /// directions that change no force or torque), used to keep a wrench inside the limits.
    null: SMatrix<f64, ROTOR_COUNT, 2>,
    omega_sq_min: f64,
    omega_sq_max: f64,
    positions: [Vector3<f64>; ROTOR_COUNT],
}

type RotorVec = SVector<f64, ROTOR_COUNT>;

/// Two orthonormal rotor-space directions with M·n = 0: the right singular vectors of the two
/// zero singular values (M has rank 4).
fn null_space(m: &SMatrix<f64, 4, ROTOR_COUNT>) -> SMatrix<f64, ROTOR_COUNT, 2> {
    // The eigenvectors of MᵀM (6×6, symmetric) with the two smallest eigenvalues.
    let eig = (m.transpose() * m).symmetric_eigen();
    let mut order: [usize; ROTOR_COUNT] = core::array::from_fn(|i| i);
    order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
    let mut n = SMatrix::<f64, ROTOR_COUNT, 2>::zeros();
    for (k, &i) in order[..2].iter().enumerate() {
        n.set_column(k, &eig.eigenvectors.column(i));
    }
    n
}

impl Mixer {
    /// Builds M from validated parameters and M⁺ = Mᵀ(M Mᵀ)⁻¹.
    pub fn new(params: &VehicleParams) -> Result<Self, ParamsError> {
        params.validate()?;
        let positions = rotor_positions(params.rotor_distance_m);
        let mut m = SMatrix::<f64, 4, ROTOR_COUNT>::zeros();
        for i in 0..ROTOR_COUNT {
            let p = positions[i];
            m[(0, i)] = params.c_t;
            m[(1, i)] = -p.y * params.c_t;
            m[(2, i)] = p.x * params.c_t;
            m[(3, i)] = match ROTOR_SPINS[i] {
                Spin::Ccw => params.c_tau,
                Spin::Cw => -params.c_tau,
            };
        }
        Self::with_matrix(
            m,
            params.rotor_speed_min_radps.powi(2),
            params.rotor_speed_max_radps.powi(2),
            positions,
            "rotor_distance_m",
        )
    }

    /// M, its pseudo-inverse Mᵀ(M Mᵀ)⁻¹ and its null space; `field` is named if M is rank
    /// deficient.
    fn with_matrix(
        m: SMatrix<f64, 4, ROTOR_COUNT>,
        omega_sq_min: f64,
        omega_sq_max: f64,
        positions: [Vector3<f64>; ROTOR_COUNT],
        field: &str,
    ) -> Result<Self, ParamsError> {
        let mmt: Matrix4<f64> = m * m.transpose();
        let inv = mmt.try_inverse().ok_or_else(|| ParamsError::Inconsistent {
            field: field.into(),
            reason: "mixer matrix is rank deficient".into(),
        })?;
        Ok(Self {
            m,
            m_pinv: m.transpose() * inv,
            null: null_space(&m),
            omega_sq_min,
            omega_sq_max,
            positions,
        })
    }

    /// The same layout with rotor i's thrust constant × `thrust[i]` (its column's thrust and
    /// roll/pitch rows) and its torque constant × `torque[i]` (its yaw row): a plant whose
    /// rotors differ from the nominal model. M⁺ is rebuilt from the new M.
    pub fn with_rotor_scales(
        &self,
        thrust: &[f64; ROTOR_COUNT],
        torque: &[f64; ROTOR_COUNT],
    ) -> Result<Self, ParamsError> {
        let mut m = self.m;
        for i in 0..ROTOR_COUNT {
            for (field, s) in [("thrust_scale", thrust[i]), ("torque_scale", torque[i])] {
                if !(s.is_finite() && s > 0.0) {
                    return Err(ParamsError::NotPositive {
                        field: format!("{field}[{i}]"),
                        value: s,
                    });
                }
            }
            for row in 0..3 {
                m[(row, i)] *= thrust[i];
            }
            m[(3, i)] *= torque[i];
        }
        Self::with_matrix(
            m,
            self.omega_sq_min,
            self.omega_sq_max,
            self.positions,
            "thrust_scale",
        )
    }

    /// M (4×6).
    pub fn matrix(&self) -> &SMatrix<f64, 4, ROTOR_COUNT> {
        &self.m
    }

    /// M⁺ (6×4).
    pub fn pseudo_inverse(&self) -> &SMatrix<f64, ROTOR_COUNT, 4> {
        &self.m_pinv
    }

    /// (ω_min², ω_max²).
    pub fn omega_sq_limits(&self) -> (f64, f64) {
        (self.omega_sq_min, self.omega_sq_max)
    }

    /// Rotor centres in the body frame.
    pub fn rotor_positions(&self) -> &[Vector3<f64>; ROTOR_COUNT] {
        &self.positions
    }

    /// Wrench [F_t, τx, τy, τz] about O produced by squared rotor speeds.
    pub fn wrench(&self, omega_sq: &[f64; ROTOR_COUNT]) -> Vector4<f64> {
        self.m * RotorVec::from(*omega_sq)
    }

    /// Squared rotor speeds for a wrench about O. If M⁺w leaves [ω_min², ω_max²], priorities are: thrust,
    /// then roll/pitch, then yaw — the yaw torque is scaled down first (as little as possible); if zero yaw
    /// is still infeasible, roll and pitch are scaled together (direction kept); if even pure thrust is
    /// infeasible, thrust is clamped. Non-finite wrench components are treated as zero (and flagged) so a
    /// NaN can never reach the motors.
    pub fn allocate(&self, wrench: &Vector4<f64>) -> AllocationResult {
        let mut w = *wrench;
        let mut sanitised = false;
        for v in w.iter_mut() {
            if !v.is_finite() {
                *v = 0.0;
                sanitised = true;
            }
        }

        let full = self.m_pinv * w;
        if self.feasible(&full) {
            return self.result(full, sanitised, 0.0);
        }
        // The same wrench exactly, moved along the null space into the limits: a rotor at its
        // bound costs nothing while the other five can still make the wrench (a loaded
        // hex-rotor holding its arm's moment keeps ~3x the yaw authority M⁺ alone leaves it).
        if let Some(u) = self.within_limits(&w) {
            return self.result(u, sanitised, 0.0);
        }

        // Stage 1: give up yaw, as little as the limits need.
        let yaw_part = self.m_pinv * Vector4::new(0.0, 0.0, 0.0, w[3]);
        let no_yaw = full - yaw_part;
        let with_yaw = |s: f64| Vector4::new(w[0], w[1], w[2], s * w[3]);
        if let Some(s0) = self.max_scale(&no_yaw, &yaw_part) {
            let (s, u) = self.largest_scale(s0, self.m_pinv * with_yaw(s0), &with_yaw);
            let dropped = if w[3] != 0.0 { 1.0 - s } else { 0.0 };
            return self.result(u, true, dropped);
        }
        if let Some(u) = self.within_limits(&with_yaw(0.0)) {
            let (s, u) = self.largest_scale(0.0, u, &with_yaw);
            let dropped = if w[3] != 0.0 { 1.0 - s } else { 0.0 };
            return self.result(u, true, dropped);
        }
        let yaw_dropped = if w[3] != 0.0 { 1.0 } else { 0.0 };

        // Stage 2: scale roll and pitch together.
        let thrust_only = self.m_pinv * Vector4::new(w[0], 0.0, 0.0, 0.0);
        let roll_pitch = no_yaw - thrust_only;
        let with_roll_pitch = |r: f64| Vector4::new(w[0], r * w[1], r * w[2], 0.0);
        if let Some(r0) = self.max_scale(&thrust_only, &roll_pitch) {
            let (_, u) = self.largest_scale(r0, thrust_only + roll_pitch * r0, &with_roll_pitch);
            return self.result(u, true, yaw_dropped);
        }

        // Stage 3: clamp collective thrust; every rotor gets the same speed.
        let n = ROTOR_COUNT as f64;
        let per_rotor = (w[0] / (n * self.m[(0, 0)])).clamp(self.omega_sq_min, self.omega_sq_max);
        self.result(RotorVec::repeat(per_rotor), true, yaw_dropped)
    }

    /// Rotor speeds² giving exactly `w` inside the limits, if any: M⁺w + N·z with the
    /// smallest |z| (so the command moves continuously off M⁺w as a limit is reached). The
    /// limits are 12 half-planes in the 2-D z; the nearest feasible point to z = 0 lies on one
    /// of their lines or at a corner of two, so those candidates are enough. Allocates nothing.
    fn within_limits(&self, w: &Vector4<f64>) -> Option<RotorVec> {
        let u0 = self.m_pinv * w;
        let (lo, hi) = (self.omega_sq_min, self.omega_sq_max);
        let tol = self.tolerance();
        // Constraint k: a_k·z ≤ b_k (rotor i ≤ hi, then rotor i ≥ lo).
        let constraint = |k: usize| {
            let i = k % ROTOR_COUNT;
            let a = nalgebra::Vector2::new(self.null[(i, 0)], self.null[(i, 1)]);
            if k < ROTOR_COUNT {
                (a, hi - u0[i])
            } else {
                (-a, u0[i] - lo)
            }
        };
        let inside = |z: &nalgebra::Vector2<f64>| {
            (0..2 * ROTOR_COUNT).all(|k| {
                let (a, b) = constraint(k);
                a.dot(z) <= b + tol
            })
        };
        let mut best: Option<nalgebra::Vector2<f64>> = None;
        let mut consider = |z: nalgebra::Vector2<f64>| {
            if z.iter().all(|v| v.is_finite())
                && inside(&z)
                && best.is_none_or(|b| z.norm_squared() < b.norm_squared())
            {
                best = Some(z);
            }
        };
        for k in 0..2 * ROTOR_COUNT {
            let (a, b) = constraint(k);
            let a2 = a.norm_squared();
            if a2 > 1e-24 {
                consider(a * (b / a2));
            }
            for j in k + 1..2 * ROTOR_COUNT {
                let (c, d) = constraint(j);
                let det = a.x * c.y - a.y * c.x;
                if det.abs() > 1e-12 {
                    consider(nalgebra::Vector2::new(
                        (b * c.y - d * a.y) / det,
                        (a.x * d - c.x * b) / det,
                    ));
                }
            }
        }
        best.map(|z| u0 + self.null * z)
    }

    /// The largest scale in [s0, 1) at which `wrench_at(scale)` still fits the limits through
    /// the null space, by bisection from `s0` (known to fit, with `u0`; every caller has found
    /// that scale 1 does not), and its rotor speeds².
    fn largest_scale(
        &self,
        s0: f64,
        u0: RotorVec,
        wrench_at: &dyn Fn(f64) -> Vector4<f64>,
    ) -> (f64, RotorVec) {
        let (mut fits, mut u, mut misses) = (s0, u0, 1.0);
        // 24 halvings: the scale to 6e-8 of the step, in bounded time: ≈ 14 µs
        // (`cargo bench -p aerograsp-models --bench allocation`), only in a cycle asking for
        // more than any allocation gives.
        for _ in 0..24 {
            let mid = 0.5 * (fits + misses);
            match self.within_limits(&wrench_at(mid)) {
                Some(v) => (fits, u) = (mid, v),
                None => misses = mid,
            }
        }
        (fits, u)
    }

    fn tolerance(&self) -> f64 {
        1e-9 * self.omega_sq_max
    }

    fn feasible(&self, u: &RotorVec) -> bool {
        let tol = self.tolerance();
        u.iter()
            .all(|&x| x >= self.omega_sq_min - tol && x <= self.omega_sq_max + tol)
    }

    /// Largest s ∈ [0, 1] with base + s·dir inside the limits, if any. Each rotor bounds s to an interval,
    /// so the feasible set is their intersection.
    fn max_scale(&self, base: &RotorVec, dir: &RotorVec) -> Option<f64> {
        // Exact limits for the bounds on s (so the chosen s never needs clipping afterwards); the tolerance
        // only decides feasibility, so rounding noise does not flip a feasible case to infeasible.
        let tol = self.tolerance();
        let (lo, hi) = (self.omega_sq_min, self.omega_sq_max);
        let mut s_lo: f64 = 0.0;
        let mut s_hi: f64 = 1.0;
        let mut slack: f64 = 0.0;
        for i in 0..ROTOR_COUNT {
            let (b, d) = (base[i], dir[i]);
            if d.abs() <= f64::EPSILON * hi {
                if b < lo - tol || b > hi + tol {
                    return None;
                }
            } else {
                let (a, c) = ((lo - b) / d, (hi - b) / d);
                s_lo = s_lo.max(a.min(c));
                s_hi = s_hi.min(a.max(c));
                slack = slack.max(tol / d.abs());
            }
        }
        (s_lo <= s_hi + slack).then_some(s_hi.max(0.0))
    }

    fn result(&self, u: RotorVec, saturated: bool, yaw_dropped_fraction: f64) -> AllocationResult {
        let mut omega_sq = [0.0; ROTOR_COUNT];
        for (o, x) in omega_sq.iter_mut().zip(u.iter()) {
            // A non-finite speed (an overflowing wrench) idles the rotor: NaN never leaves here.
            *o = if x.is_finite() {
                x.clamp(self.omega_sq_min, self.omega_sq_max)
            } else {
                self.omega_sq_min
            };
        }
        AllocationResult {
            omega_sq,
            saturated,
            yaw_dropped_fraction,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mixer() -> (Mixer, VehicleParams) {
        let p = VehicleParams::default();
        (Mixer::new(&p).expect("valid defaults"), p)
    }

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn matches_paper_matrix_8() {
        let (mx, p) = mixer();
        let (ct, cq, d) = (p.c_t, p.c_tau, p.rotor_distance_m);
        let h = 3f64.sqrt() / 2.0;
        #[rustfmt::skip]
        let expected = SMatrix::<f64, 4, 6>::from_row_slice(&[
            ct, ct, ct, ct, ct, ct,
            -d * ct, d * ct, 0.5 * d * ct, -0.5 * d * ct, -0.5 * d * ct, 0.5 * d * ct,
            0.0, 0.0, h * d * ct, -h * d * ct, h * d * ct, -h * d * ct,
            -cq, cq, -cq, cq, cq, -cq,
        ]);
        assert!((mx.matrix() - expected).abs().max() < 1e-18);
    }

    #[test]
    fn rows_are_orthogonal_and_pinv_is_right_inverse() {
        let (mx, p) = mixer();
        let (ct, cq, d) = (p.c_t, p.c_tau, p.rotor_distance_m);
        let mmt = mx.matrix() * mx.matrix().transpose();
        let diag = Matrix4::from_diagonal(&Vector4::new(
            6.0 * ct * ct,
            3.0 * d * d * ct * ct,
            3.0 * d * d * ct * ct,
            6.0 * cq * cq,
        ));
        assert!(((mmt - diag).abs().max()) / (ct * ct) < 1e-12);
        let eye = mx.matrix() * mx.pseudo_inverse();
        assert!((eye - Matrix4::identity()).abs().max() < 1e-9);
    }

    #[test]
    fn torque_signs() {
        let (mx, p) = mixer();
        let hover = p.hover_rotor_speed_radps().powi(2);
        let base = mx.wrench(&[hover; 6]);
        assert!(
            base.fixed_rows::<3>(1).norm() < 1e-9,
            "balanced at equal speeds"
        );

        let bump = |idx: &[usize]| {
            let mut w2 = [hover; 6];
            for &i in idx {
                w2[i] *= 1.2;
            }
            mx.wrench(&w2) - base
        };
        // Right rotors (y > 0): 1, 4, 5 → negative roll.
        let right = bump(&[0, 3, 4]);
        assert!(right[1] < 0.0 && close(right[2], 0.0, 1e-9));
        // Front rotors (x > 0): 3, 5 → positive pitch (nose up).
        let front = bump(&[2, 4]);
        assert!(front[2] > 0.0);
        // CW rotors 1, 3, 6 → negative yaw.
        let cw = bump(&[0, 2, 5]);
        assert!(cw[3] < 0.0 && close(cw[1], 0.0, 1e-9) && close(cw[2], 0.0, 1e-9));
    }

    #[test]
    fn unsaturated_allocation_round_trips() {
        let (mx, p) = mixer();
        let w = Vector4::new(p.total_mass_kg() * p.gravity_mps2, 0.4, -0.7, 0.05);
        let a = mx.allocate(&w);
        assert!(!a.saturated);
        assert_eq!(a.yaw_dropped_fraction, 0.0);
        assert!((mx.wrench(&a.omega_sq) - w).abs().max() < 1e-9);
    }

    #[test]
    fn yaw_is_given_up_first() {
        let (mx, p) = mixer();
        let f = p.total_mass_kg() * p.gravity_mps2;
        let w = Vector4::new(f, 0.5, 1.0, 3.0);
        let a = mx.allocate(&w);
        let got = mx.wrench(&a.omega_sq);
        let (lo, hi) = mx.omega_sq_limits();
        assert!(a.saturated);
        assert!(a.yaw_dropped_fraction > 0.0 && a.yaw_dropped_fraction < 1.0);
        assert!(a.omega_sq.iter().all(|&x| x >= lo && x <= hi));
        assert!((got.fixed_rows::<3>(0) - w.fixed_rows::<3>(0)).abs().max() < 1e-9);
        assert!(close(got[3], w[3] * (1.0 - a.yaw_dropped_fraction), 1e-9));
        assert!(got[3] > 0.0 && got[3] < w[3]);
        // Kept as much yaw as possible: one rotor sits on a limit.
        assert!(a
            .omega_sq
            .iter()
            .any(|&x| close(x, lo, 1e-3) || close(x, hi, 1e-3)));
    }

    #[test]
    fn the_null_space_keeps_a_loaded_hex_rotor_s_yaw() {
        // Holding an arm's pitch moment (8.35 N m, a 4.8 kg vehicle): M⁺ alone pins a rear
        // rotor at ω_min and has to drop yaw beyond ±0.2 N m; the same wrench moved along
        // M's null space is exact up to ±0.55 N m.
        let (mx, _) = mixer();
        let f = 4.8 * 9.80665;
        let (lo, hi) = mx.omega_sq_limits();
        let pinv_fits = |w: &Vector4<f64>| {
            (mx.pseudo_inverse() * w)
                .iter()
                .all(|&x| x >= lo && x <= hi)
        };
        for yaw in [0.4, -0.5, 0.55] {
            let w = Vector4::new(f, -0.5, 8.35, yaw);
            assert!(!pinv_fits(&w), "M⁺ alone leaves the limits at yaw {yaw}");
            let a = mx.allocate(&w);
            assert!(!a.saturated, "exact at yaw {yaw}");
            assert_eq!(a.yaw_dropped_fraction, 0.0);
            assert!((mx.wrench(&a.omega_sq) - w).abs().max() < 1e-9 * f);
            assert!(a.omega_sq.iter().all(|&x| x >= lo && x <= hi));
        }
        // Beyond what any allocation can give, yaw is still the first to go, and the rest is exact.
        let w = Vector4::new(f, -0.5, 8.35, 2.0);
        let a = mx.allocate(&w);
        let got = mx.wrench(&a.omega_sq);
        assert!(a.saturated && a.yaw_dropped_fraction > 0.0 && a.yaw_dropped_fraction < 1.0);
        assert!((got.fixed_rows::<3>(0) - w.fixed_rows::<3>(0)).abs().max() < 1e-9 * f);
        assert!(got[3] > 0.55 && got[3] < 0.7, "kept {}", got[3]);
        // Continuous: a small change of the wrench near the limit moves the rotors a little.
        let a1 = mx.allocate(&Vector4::new(f, -0.5, 8.35, 0.3));
        let a2 = mx.allocate(&Vector4::new(f, -0.5, 8.35, 0.3001));
        let step = a1
            .omega_sq
            .iter()
            .zip(a2.omega_sq.iter())
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max);
        assert!(step < 1e-3 * hi, "{step}");
    }

    #[test]
    fn roll_pitch_scaled_after_yaw_then_thrust_clamped() {
        let (mx, p) = mixer();
        let f = p.total_mass_kg() * p.gravity_mps2;
        let w = Vector4::new(f, -30.0, 20.0, 0.5);
        let a = mx.allocate(&w);
        let got = mx.wrench(&a.omega_sq);
        assert!(a.saturated);
        assert_eq!(a.yaw_dropped_fraction, 1.0);
        assert!(close(got[0], f, 1e-9));
        assert!(close(got[3], 0.0, 1e-9));
        // Direction of the roll/pitch request kept, magnitude reduced.
        let k = got[1] / w[1];
        assert!(k > 0.0 && k < 1.0);
        assert!(close(got[2], k * w[2], 1e-9));

        let huge = mx.allocate(&Vector4::new(1e4, 1.0, 0.0, 0.0));
        let (_, hi) = mx.omega_sq_limits();
        assert!(huge.saturated);
        assert!(huge.omega_sq.iter().all(|&x| close(x, hi, 1e-6)));
        let none = mx.allocate(&Vector4::new(-5.0, 0.0, 0.0, 0.0));
        assert!(none.saturated);
        assert!(none
            .omega_sq
            .iter()
            .all(|&x| close(x, mx.omega_sq_limits().0, 1e-6)));
    }

    #[test]
    fn non_finite_wrench_is_safe() {
        let (mx, p) = mixer();
        let f = p.total_mass_kg() * p.gravity_mps2;
        let a = mx.allocate(&Vector4::new(f, f64::NAN, 0.0, f64::INFINITY));
        assert!(a.saturated);
        assert!(a.omega_sq.iter().all(|x| x.is_finite()));
        assert!(close(mx.wrench(&a.omega_sq)[0], f, 1e-9));
    }
}
