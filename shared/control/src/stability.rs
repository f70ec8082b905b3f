//! Is a PD gain set stable where it runs? The discrete closed loop of one axis of the position
//! law (12) or the attitude law (13), as the loop really closes it.
//!
//! Under the feedback linearisation each axis of either law is a double integrator driven by its
//! PD law, ë = u with u = −k_p e − k_d ė (MODEL.md §3; the attitude law's Φ̈ = ν2, the position
//! law's a_O = ν1). What the plant adds: the rotors' first-order lag (MODEL.md §1, motor time
//! constant τ), so the realised acceleration a follows ȧ = (u − a)/τ. What the loop adds: it
//! samples at its period T and holds u over the period (zero-order hold), and a command computed
//! from the sample at k acts from k + 1 (one period of computation and transport delay; in
//! lockstep the plant applies commands on its next tick, in real time a little later than the
//! sample — counting a whole period is the safe side).
//!
//! Per axis the state [e, ė, a] is discretised exactly (matrix exponential of the ZOH-augmented
//! system), the delayed command appended, and the closed loop's spectral radius ρ compared with
//! exp(−σ_min·T): every mode must decay at least as fast as e^(−σ_min·t), a margin that does not
//! depend on the rate. Gains ×1000 at 500 Hz give ρ ≫ 1; the shipped gains give ρ well inside.

use nalgebra::{Matrix4, Vector3};

/// Every closed-loop mode must decay at least this fast, 1/s (time constant ≤ 2 s). The shipped
/// gains decay at 1.8/s (position loop, 100 Hz) and 5.4–7.9/s (attitude loop, σ = 99…25, 500 Hz)
/// with the 40 ms rotor lag; a mode slower than 2 s would leave the hover point to the wind.
pub const MIN_DECAY_RATE_PER_S: f64 = 0.5;

/// The axis names of a gain triple, by law.
pub const POSITION_AXES: [&str; 3] = ["x", "y", "z"];
pub const ATTITUDE_AXES: [&str; 3] = ["roll", "pitch", "yaw"];

/// One axis whose discrete closed loop is not stable with the margin.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "axis {axis} ({index}): k_p = {k_p}, k_d = {k_d} at {rate_hz} Hz with a {lag_ms} ms rotor lag \
     give a discrete closed loop with spectral radius {rho:.6} (must be <= {limit:.6}: every mode \
     decaying at >= {min_decay_rate_per_s}/s)"
)]
pub struct UnstableAxis {
    pub axis: &'static str,
    /// Index into the gains file's k_p / k_d arrays.
    pub index: usize,
    pub k_p: f64,
    pub k_d: f64,
    pub rate_hz: f64,
    pub lag_ms: f64,
    pub rho: f64,
    pub limit: f64,
    pub min_decay_rate_per_s: f64,
}

/// Spectral radius of one axis's discrete closed loop (NaN-free inputs give a finite radius;
/// anything non-finite gives +∞). `period_s` > 0, `lag_s` > 0.
pub fn pd_axis_spectral_radius(k_p: f64, k_d: f64, period_s: f64, lag_s: f64) -> f64 {
    if ![k_p, k_d, period_s, lag_s].iter().all(|v| v.is_finite()) || period_s <= 0.0 || lag_s <= 0.0
    {
        return f64::INFINITY;
    }
    // ZOH: exp([[A, B], [0, 0]]·T) = [[A_d, B_d], [0, 1]], A = [[0,1,0],[0,0,1],[0,0,−1/τ]],
    // B = [0, 0, 1/τ].
    let mut m = Matrix4::zeros();
    m[(0, 1)] = 1.0;
    m[(1, 2)] = 1.0;
    m[(2, 2)] = -1.0 / lag_s;
    m[(2, 3)] = 1.0 / lag_s;
    let zoh = (m * period_s).exp();
    // Closed loop on [e, ė, a, u]: x⁺ = A_d x + B_d u, u⁺ = −k_p e − k_d ė.
    let mut cl = Matrix4::zeros();
    cl.fixed_view_mut::<3, 4>(0, 0)
        .copy_from(&zoh.fixed_view::<3, 4>(0, 0));
    cl[(3, 0)] = -k_p;
    cl[(3, 1)] = -k_d;
    let rho = cl
        .complex_eigenvalues()
        .iter()
        .map(|z| z.norm())
        .fold(0.0, f64::max);
    if rho.is_finite() {
        rho
    } else {
        f64::INFINITY
    }
}

/// The largest spectral radius a loop at `rate_hz` may have: exp(−σ_min / rate).
pub fn spectral_radius_limit(rate_hz: f64) -> f64 {
    (-MIN_DECAY_RATE_PER_S / rate_hz).exp()
}

/// Check a law's three axes (`axes`: [`POSITION_AXES`] or [`ATTITUDE_AXES`]) at `rate_hz` with
/// the rotor lag `lag_s`; the first axis that fails.
pub fn check_pd_gains(
    k_p: &Vector3<f64>,
    k_d: &Vector3<f64>,
    rate_hz: f64,
    lag_s: f64,
    axes: [&'static str; 3],
) -> Result<(), UnstableAxis> {
    let limit = spectral_radius_limit(rate_hz);
    for i in 0..3 {
        let rho = pd_axis_spectral_radius(k_p[i], k_d[i], 1.0 / rate_hz, lag_s);
        if rho > limit {
            return Err(UnstableAxis {
                axis: axes[i],
                index: i,
                k_p: k_p[i],
                k_d: k_d[i],
                rate_hz,
                lag_ms: lag_s * 1e3,
                rho,
                limit,
                min_decay_rate_per_s: MIN_DECAY_RATE_PER_S,
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// deploy/gains/hinf-s99-wp4.toml, and the motor time constant of MODEL.md §1.
    const POS_KP: f64 = 5.656854249492381;
    const POS_KD: f64 = 4.756828460010884;
    const ATT_KP: f64 = 228.6307065990918;
    const ATT_KD: f64 = 24.69173716578574;
    const TAU: f64 = 0.04;

    #[test]
    fn the_reference_gains_are_stable_with_margin_at_their_rates() {
        let att = pd_axis_spectral_radius(ATT_KP, ATT_KD, 1.0 / 500.0, TAU);
        let pos = pd_axis_spectral_radius(POS_KP, POS_KD, 1.0 / 100.0, TAU);
        assert!(att < spectral_radius_limit(500.0), "attitude ρ = {att}");
        assert!(pos < spectral_radius_limit(100.0), "position ρ = {pos}");
        // The dominant attitude modes decay at several per second, not just barely.
        assert!(att < (-4.0f64 / 500.0).exp(), "attitude ρ = {att}");
        let v = |x| Vector3::repeat(x);
        assert_eq!(
            check_pd_gains(&v(ATT_KP), &v(ATT_KD), 500.0, TAU, ATTITUDE_AXES),
            Ok(())
        );
        assert_eq!(
            check_pd_gains(&v(POS_KP), &v(POS_KD), 100.0, TAU, POSITION_AXES),
            Ok(())
        );
    }

    #[test]
    fn gains_times_1000_are_unstable_and_the_axis_is_named() {
        let rho = pd_axis_spectral_radius(1000.0 * ATT_KP, 1000.0 * ATT_KD, 1.0 / 500.0, TAU);
        assert!(rho > 1.5, "ρ = {rho}");
        let kp = Vector3::new(ATT_KP, ATT_KP, 1000.0 * ATT_KP);
        let kd = Vector3::new(ATT_KD, ATT_KD, 1000.0 * ATT_KD);
        let e = check_pd_gains(&kp, &kd, 500.0, TAU, ATTITUDE_AXES).unwrap_err();
        assert_eq!((e.axis, e.index), ("yaw", 2), "{e}");
        let v = |x| Vector3::repeat(x);
        let e = check_pd_gains(
            &v(1e3 * POS_KP),
            &v(1e3 * POS_KD),
            100.0,
            TAU,
            POSITION_AXES,
        );
        assert_eq!(e.map_err(|e| e.axis), Err("x"));
    }

    #[test]
    fn the_loop_rate_and_the_rotor_lag_matter() {
        // The reference attitude gains run at 0.1 Hz: the loop cannot close.
        assert!(pd_axis_spectral_radius(ATT_KP, ATT_KD, 10.0, TAU) > 1.0);
        // Continuous-time stable (k_d > τ k_p) but far too stiff for a 40 ms rotor lag at 500 Hz.
        assert!(pd_axis_spectral_radius(2000.0, 200.0, 1.0 / 500.0, TAU) > 1.0);
        // k_d < τ k_p: the rotor lag alone destabilises (Routh), at any rate.
        assert!(pd_axis_spectral_radius(1000.0, 20.0, 1.0 / 10_000.0, TAU) > 1.0);
    }

    #[test]
    fn marginal_negative_and_non_finite_gains_are_refused() {
        let limit = spectral_radius_limit(100.0);
        // No proportional gain: a mode on the unit circle (position never returns).
        assert!(pd_axis_spectral_radius(0.0, POS_KD, 0.01, TAU) > limit);
        assert!(pd_axis_spectral_radius(-POS_KP, POS_KD, 0.01, TAU) > 1.0);
        assert_eq!(
            pd_axis_spectral_radius(f64::NAN, POS_KD, 0.01, TAU),
            f64::INFINITY
        );
        let e = check_pd_gains(
            &Vector3::new(POS_KP, f64::INFINITY, POS_KP),
            &Vector3::repeat(POS_KD),
            100.0,
            TAU,
            POSITION_AXES,
        );
        assert_eq!(e.map_err(|e| e.index), Err(1));
    }
}
