//! The switched axial-fan gust of the paper's experiment (MODEL.md §5), normalised to its measured statistics.
//!
//! Raw signal r(t) = s(t) + f·g(t): s is the fan state, a first-order lag (τ_up while on, τ_down while
//! off) of a 0/1 square wave; g is a unit-variance Gauss–Markov process (τ_turb) and f the turbulence
//! fraction, i.e. the turbulence deviation as a fraction of the fan's full 0 → 1 swing. (That reading
//! reproduces MODEL.md's checks: ≈93 % of the variance below 0.9 Hz, and 0.1–99.9 % quantiles of
//! ≈2.9–10.0 m/s, extremes ≈2.3–11 m/s over 10 min. Scaling g by s instead would give ≈97 % and a
//! minimum near 4 m/s.)
//!
//! The wind speed is the affine map w = mean + std·(r − μ_r)/σ_r. μ_r and σ_r are not fitted: they are
//! the time averages of the model itself, in closed form, over its steady periodic cycle (see
//! [`FanNormalisation`]), so changing the period, duty or lags keeps the targets. The fan starts on its
//! steady cycle at `start_phase_s` and g starts from its stationary distribution, so the series is
//! stationary from t = 0 and needs no warm-up.

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;

use super::{gauss_markov_step, horizontal_axes};
use crate::error::{finite, non_negative, positive, require, WindError};

/// Parameters of [`FanGust`]; the defaults are MODEL.md §5.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FanGustConfig {
    /// Target mean of the along-axis wind speed.
    pub mean_mps: f64,
    /// Target standard deviation of the along-axis wind speed (the paper's "variance 1.5265 m/s").
    pub std_mps: f64,
    /// Period of the fan's on/off square wave.
    pub period_s: f64,
    /// Fraction of the period the fan is switched on, in (0, 1).
    pub duty: f64,
    /// Fan state time constant while switched on.
    pub spin_up_tau_s: f64,
    /// Fan state time constant while switched off.
    pub spin_down_tau_s: f64,
    /// Turbulence standard deviation as a fraction of the fan's full on/off swing (before normalising).
    pub turbulence_fraction: f64,
    /// Correlation time of the Gauss–Markov turbulence.
    pub turbulence_tau_s: f64,
    /// Direction the wind blows towards, from north towards east (0 = along +x north). Also
    /// read as `azimuth_deg`: at the hover yaw 0 it is the fan's azimuth from the body x-axis,
    /// the arm's plane (MODEL.md §8: 30° gives the arm's drag a yaw moment).
    #[serde(alias = "azimuth_deg")]
    pub axis_deg: f64,
    /// Cross-axis turbulence RMS as a fraction of `mean_mps` (a fan jet's lateral turbulence
    /// intensity, 0.1–0.2 typical); zero-mean, independent of the along-axis gust, same τ. 0 disables it.
    pub cross_fraction: f64,
    /// Where in the on/off cycle t = 0 falls, in [0, period): 0 = the fan is just switched on.
    pub start_phase_s: f64,
    /// Draw the start phase from the seed instead (uniform over the period, its own random
    /// stream): flights of different seeds then meet the gust cycle at different moments, as
    /// trials do when the fan runs on its own clock. `start_phase_s` is then not used.
    pub seeded_start_phase: bool,
}

impl Default for FanGustConfig {
    fn default() -> Self {
        Self {
            mean_mps: 6.54,
            std_mps: 1.5265,
            period_s: 10.0,
            duty: 0.5,
            spin_up_tau_s: 1.2,
            spin_down_tau_s: 2.0,
            turbulence_fraction: 0.15,
            turbulence_tau_s: 0.25,
            axis_deg: 0.0,
            cross_fraction: 0.0,
            start_phase_s: 0.0,
            seeded_start_phase: false,
        }
    }
}

/// The closed-form statistics of the raw signal r = s + f·g over the fan's steady periodic cycle.
///
/// With T_on = duty·P, T_off = P − T_on, e_on = e^{−T_on/τ_up}, e_off = e^{−T_off/τ_down}, the cycle's
/// extremes are s_high = (1 − e_on)/(1 − e_on·e_off) and s_low = s_high·e_off. Integrating
/// s(t) = 1 − (1 − s_low)e^{−t/τ_up} (on) and s_high·e^{−t/τ_down} (off) and their squares over one
/// period gives μ_s and E[s²]; the turbulence is independent and zero-mean, so μ_r = μ_s and
/// σ_r² = E[s²] − μ_s² + f².
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FanNormalisation {
    /// Fan state at the end of the off phase (the cycle's minimum).
    pub fan_low: f64,
    /// Fan state at the end of the on phase (the cycle's maximum).
    pub fan_high: f64,
    /// Time average of the fan state.
    pub fan_mean: f64,
    /// Time variance of the fan state.
    pub fan_variance: f64,
    /// μ_r, subtracted before scaling.
    pub raw_mean: f64,
    /// σ_r, divided out before scaling.
    pub raw_std: f64,
}

impl FanNormalisation {
    fn derive(
        period_s: f64,
        t_on_s: f64,
        tau_up_s: f64,
        tau_down_s: f64,
        turbulence_fraction: f64,
    ) -> Self {
        let t_off_s = period_s - t_on_s;
        let e_on = (-t_on_s / tau_up_s).exp();
        let e_off = (-t_off_s / tau_down_s).exp();
        let fan_high = (1.0 - e_on) / (1.0 - e_on * e_off);
        let fan_low = fan_high * e_off;
        let gap = 1.0 - fan_low;
        // ∫(1 − gap·e^{−t/τ}) dt and ∫(1 − gap·e^{−t/τ})² dt over the on phase; -expm1 avoids
        // cancellation when a phase is short compared with its lag.
        let one_on = -(-t_on_s / tau_up_s).exp_m1();
        let two_on = -(-2.0 * t_on_s / tau_up_s).exp_m1();
        let one_off = -(-t_off_s / tau_down_s).exp_m1();
        let two_off = -(-2.0 * t_off_s / tau_down_s).exp_m1();
        let int1 = t_on_s - gap * tau_up_s * one_on + fan_high * tau_down_s * one_off;
        let int2 = t_on_s - 2.0 * gap * tau_up_s * one_on
            + gap * gap * 0.5 * tau_up_s * two_on
            + fan_high * fan_high * 0.5 * tau_down_s * two_off;
        let fan_mean = int1 / period_s;
        let fan_variance = (int2 / period_s - fan_mean * fan_mean).max(0.0);
        let raw_variance = fan_variance + turbulence_fraction * turbulence_fraction;
        Self {
            fan_low,
            fan_high,
            fan_mean,
            fan_variance,
            raw_mean: fan_mean,
            raw_std: raw_variance.sqrt(),
        }
    }

    /// The fan state on the steady cycle at `phase_s` into the period.
    fn fan_at(&self, phase_s: f64, t_on_s: f64, tau_up_s: f64, tau_down_s: f64) -> f64 {
        if phase_s < t_on_s {
            1.0 - (1.0 - self.fan_low) * (-phase_s / tau_up_s).exp()
        } else {
            self.fan_high * (-(phase_s - t_on_s) / tau_down_s).exp()
        }
    }
}

/// The fan-gust generator: call [`FanGust::step`] once per simulation step.
#[derive(Debug, Clone)]
pub struct FanGust {
    period_s: f64,
    t_on_s: f64,
    tau_up_s: f64,
    tau_down_s: f64,
    turbulence_fraction: f64,
    turbulence_tau_s: f64,
    mean_mps: f64,
    scale: f64,
    cross_std_mps: f64,
    along: Vector3<f64>,
    across: Vector3<f64>,
    norm: FanNormalisation,
    phase_s: f64,
    fan: f64,
    turbulence: f64,
    cross: f64,
    cycles: u64,
    speed_mps: f64,
    wind: Vector3<f64>,
    // Separate streams so that enabling the cross component leaves the along-axis series unchanged.
    rng_along: ChaCha8Rng,
    rng_cross: ChaCha8Rng,
}

impl FanGust {
    /// Checks `cfg`, derives the normalisation and places the fan on its steady cycle at `start_phase_s`.
    pub fn new(cfg: &FanGustConfig, seed: u64) -> Result<Self, WindError> {
        finite("mean_mps", cfg.mean_mps)?;
        positive("std_mps", cfg.std_mps)?;
        positive("period_s", cfg.period_s)?;
        require(
            cfg.duty.is_finite() && cfg.duty > 0.0 && cfg.duty < 1.0,
            "duty",
            cfg.duty,
            "in (0, 1)",
        )?;
        positive("spin_up_tau_s", cfg.spin_up_tau_s)?;
        positive("spin_down_tau_s", cfg.spin_down_tau_s)?;
        non_negative("turbulence_fraction", cfg.turbulence_fraction)?;
        positive("turbulence_tau_s", cfg.turbulence_tau_s)?;
        finite("axis_deg", cfg.axis_deg)?;
        require(
            cfg.cross_fraction.is_finite() && (0.0..=1.0).contains(&cfg.cross_fraction),
            "cross_fraction",
            cfg.cross_fraction,
            "in [0, 1]",
        )?;
        require(
            cfg.start_phase_s.is_finite()
                && cfg.start_phase_s >= 0.0
                && cfg.start_phase_s < cfg.period_s,
            "start_phase_s",
            cfg.start_phase_s,
            "in [0, period_s)",
        )?;

        let t_on_s = cfg.duty * cfg.period_s;
        let norm = FanNormalisation::derive(
            cfg.period_s,
            t_on_s,
            cfg.spin_up_tau_s,
            cfg.spin_down_tau_s,
            cfg.turbulence_fraction,
        );
        let (along, across) = horizontal_axes(cfg.axis_deg);
        let mut rng_along = ChaCha8Rng::seed_from_u64(seed);
        let mut rng_cross = ChaCha8Rng::seed_from_u64(seed);
        rng_cross.set_stream(1);
        // A Gauss–Markov step from 0 over an infinite interval is a draw from the stationary law.
        let turbulence = gauss_markov_step(0.0, f64::INFINITY, 1.0, &mut rng_along);
        let cross = gauss_markov_step(0.0, f64::INFINITY, 1.0, &mut rng_cross);
        let start_phase_s = if cfg.seeded_start_phase {
            let mut rng_phase = ChaCha8Rng::seed_from_u64(seed);
            rng_phase.set_stream(2);
            rng_phase.random_range(0.0..cfg.period_s)
        } else {
            cfg.start_phase_s
        };
        let fan = norm.fan_at(
            start_phase_s,
            t_on_s,
            cfg.spin_up_tau_s,
            cfg.spin_down_tau_s,
        );
        let mut gust = Self {
            period_s: cfg.period_s,
            t_on_s,
            tau_up_s: cfg.spin_up_tau_s,
            tau_down_s: cfg.spin_down_tau_s,
            turbulence_fraction: cfg.turbulence_fraction,
            turbulence_tau_s: cfg.turbulence_tau_s,
            mean_mps: cfg.mean_mps,
            scale: cfg.std_mps / norm.raw_std,
            cross_std_mps: cfg.cross_fraction * cfg.mean_mps.abs(),
            along,
            across,
            norm,
            phase_s: start_phase_s,
            fan,
            turbulence,
            cross,
            cycles: 0,
            speed_mps: 0.0,
            wind: Vector3::zeros(),
            rng_along,
            rng_cross,
        };
        gust.update_output();
        Ok(gust)
    }

    /// Advances by `dt_s` and returns the world NED wind velocity (m/s) at the end of the step.
    ///
    /// The fan lag is integrated exactly across on/off switches that fall inside the step, and the
    /// turbulence is stepped exactly, so any (also variable) rate gives the same statistics. A
    /// non-finite or non-positive `dt_s` leaves the state unchanged.
    pub fn step(&mut self, dt_s: f64) -> Vector3<f64> {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return self.wind;
        }
        let mut remaining_s = dt_s;
        while remaining_s > 0.0 {
            let on = self.phase_s < self.t_on_s;
            let (edge_s, target, tau_s) = if on {
                (self.t_on_s, 1.0, self.tau_up_s)
            } else {
                (self.period_s, 0.0, self.tau_down_s)
            };
            let to_edge_s = edge_s - self.phase_s;
            let h_s = remaining_s.min(to_edge_s);
            self.fan = target + (self.fan - target) * (-h_s / tau_s).exp();
            remaining_s -= h_s;
            if h_s >= to_edge_s {
                // Land exactly on the switch so that rounding never accumulates in the phase.
                if on {
                    self.phase_s = self.t_on_s;
                } else {
                    self.phase_s = 0.0;
                    self.cycles += 1;
                }
            } else {
                self.phase_s += h_s;
            }
        }
        self.turbulence = gauss_markov_step(
            self.turbulence,
            dt_s,
            self.turbulence_tau_s,
            &mut self.rng_along,
        );
        self.cross =
            gauss_markov_step(self.cross, dt_s, self.turbulence_tau_s, &mut self.rng_cross);
        self.update_output();
        self.wind
    }

    fn update_output(&mut self) {
        let raw = self.fan + self.turbulence_fraction * self.turbulence;
        self.speed_mps = self.mean_mps + self.scale * (raw - self.norm.raw_mean);
        self.wind = self.along * self.speed_mps + self.across * (self.cross_std_mps * self.cross);
    }

    /// The current world NED wind velocity, without advancing.
    pub fn wind(&self) -> Vector3<f64> {
        self.wind
    }

    /// The current along-axis wind speed (m/s).
    pub fn speed_mps(&self) -> f64 {
        self.speed_mps
    }

    /// Whether the fan is switched on (the square wave is high) now.
    pub fn fan_on(&self) -> bool {
        self.phase_s < self.t_on_s
    }

    /// Completed on/off cycles since construction, counted at each off → on switch.
    pub fn fan_cycles(&self) -> u64 {
        self.cycles
    }

    /// The derived normalisation (the model's own closed-form statistics).
    pub fn normalisation(&self) -> FanNormalisation {
        self.norm
    }

    /// Where in the on/off cycle the fan is now, s in [0, period).
    pub fn phase_s(&self) -> f64 {
        self.phase_s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT_S: f64 = 0.01;

    #[test]
    fn a_seeded_start_phase_spreads_over_the_period_and_repeats_for_a_seed() {
        let cfg = FanGustConfig {
            seeded_start_phase: true,
            ..FanGustConfig::default()
        };
        let phases: Vec<f64> = (1..=200)
            .map(|seed| FanGust::new(&cfg, seed).unwrap().phase_s())
            .collect();
        assert!(phases.iter().all(|p| (0.0..cfg.period_s).contains(p)));
        // Uniform over 10 s: every 2.5 s quarter is hit by roughly a quarter of 200 seeds.
        for q in 0..4 {
            let n = phases
                .iter()
                .filter(|p| (**p / 2.5).floor() as usize == q)
                .count();
            assert!((30..=70).contains(&n), "quarter {q}: {n} of 200");
        }
        assert_eq!(FanGust::new(&cfg, 7).unwrap().phase_s(), phases[6]);
        // Off (the default), the file's phase is the phase.
        let fixed = FanGustConfig {
            start_phase_s: 3.0,
            ..FanGustConfig::default()
        };
        assert_eq!(FanGust::new(&fixed, 7).unwrap().phase_s(), 3.0);
        // The turbulence streams do not move: the same seed's series differ only by the phase.
        let seeded_at = FanGustConfig {
            start_phase_s: phases[6],
            ..FanGustConfig::default()
        };
        assert_eq!(series(&cfg, 7, 5.0), series(&seeded_at, 7, 5.0));
    }

    fn series(cfg: &FanGustConfig, seed: u64, duration_s: f64) -> Vec<f64> {
        let mut gust = FanGust::new(cfg, seed).expect("valid config");
        let n = (duration_s / DT_S).round() as usize;
        (0..n).map(|_| gust.step(DT_S).x).collect()
    }

    fn mean_std(x: &[f64]) -> (f64, f64) {
        let n = x.len() as f64;
        let mean = x.iter().sum::<f64>() / n;
        let var = x.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n;
        (mean, var.sqrt())
    }

    /// Fraction of the variance at frequencies ≤ `f_max_hz`, from the periodogram (a direct DFT of
    /// the low bins only; Parseval gives the total). For a record of whole fan periods the fan's
    /// harmonics fall exactly on bins, so there is no leakage to argue about.
    fn variance_fraction_below(x: &[f64], dt_s: f64, f_max_hz: f64) -> f64 {
        let n = x.len();
        let (mean, _) = mean_std(x);
        let total: f64 = x.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() * n as f64;
        let k_max = (f_max_hz * n as f64 * dt_s).floor() as usize;
        let mut low = 0.0;
        for k in 1..=k_max {
            let (s, c) = (-2.0 * std::f64::consts::PI * k as f64 / n as f64).sin_cos();
            let (mut zr, mut zi) = (1.0, 0.0);
            let (mut re, mut im) = (0.0, 0.0);
            for v in x {
                re += (v - mean) * zr;
                im += (v - mean) * zi;
                (zr, zi) = (zr * c - zi * s, zr * s + zi * c);
            }
            low += 2.0 * (re * re + im * im);
        }
        low / total
    }

    #[test]
    fn long_run_matches_model_statistics() {
        let cfg = FanGustConfig::default();
        let x = series(&cfg, 7, 600.0);
        let (mean, std) = mean_std(&x);
        let below = variance_fraction_below(&x, DT_S, 0.9);
        let min = x.iter().cloned().fold(f64::INFINITY, f64::min);
        let max = x.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        // The extremes of 60 000 samples hinge on single turbulence excursions; the 0.1 % and
        // 99.9 % quantiles say what "range" means robustly.
        let mut sorted = x.clone();
        sorted.sort_by(f64::total_cmp);
        let q_lo = sorted[sorted.len() / 1000];
        let q_hi = sorted[sorted.len() - 1 - sorted.len() / 1000];
        let norm = FanGust::new(&cfg, 7).expect("valid").normalisation();
        println!(
            "fan gust 600 s @ 100 Hz, seed 7: mean {mean:.4} m/s, std {std:.4} m/s, \
             {:.2} % of variance <= 0.9 Hz, range {min:.2}..{max:.2} m/s \
             (0.1-99.9 % quantiles {q_lo:.2}..{q_hi:.2}); \
             derived fan low {:.4} high {:.4} mean {:.5} var {:.5}, raw std {:.5}",
            100.0 * below,
            norm.fan_low,
            norm.fan_high,
            norm.fan_mean,
            norm.fan_variance,
            norm.raw_std
        );
        assert!(
            (mean - cfg.mean_mps).abs() <= 0.05 * cfg.mean_mps,
            "mean {mean}"
        );
        assert!((std - cfg.std_mps).abs() <= 0.05 * cfg.std_mps, "std {std}");
        assert!(below >= 0.90, "only {below} of the variance below 0.9 Hz");
        assert!((2.0..=3.5).contains(&q_lo), "0.1 % quantile {q_lo}");
        assert!((9.3..=10.8).contains(&q_hi), "99.9 % quantile {q_hi}");
        assert!(min > 1.0 && max < 12.5, "range {min}..{max}");
    }

    #[test]
    fn normalisation_follows_the_shape_parameters() {
        // The affine constants are derived, so another cycle shape still lands on the targets.
        let cfg = FanGustConfig {
            period_s: 6.0,
            duty: 0.3,
            spin_up_tau_s: 0.8,
            turbulence_fraction: 0.25,
            ..FanGustConfig::default()
        };
        let x = series(&cfg, 3, 600.0);
        let (mean, std) = mean_std(&x);
        println!("fan gust, period 6 s duty 0.3: mean {mean:.4} m/s, std {std:.4} m/s");
        assert!(
            (mean - cfg.mean_mps).abs() <= 0.05 * cfg.mean_mps,
            "mean {mean}"
        );
        assert!((std - cfg.std_mps).abs() <= 0.05 * cfg.std_mps, "std {std}");
    }

    #[test]
    fn closed_form_cycle_matches_a_fine_integration() {
        let cfg = FanGustConfig {
            turbulence_fraction: 0.0,
            ..FanGustConfig::default()
        };
        let mut gust = FanGust::new(&cfg, 1).expect("valid");
        let (n, dt) = (100_000usize, 1e-4);
        let (mut s1, mut s2) = (0.0, 0.0);
        for _ in 0..n {
            let v = gust.step(dt).x;
            s1 += v;
            s2 += v * v;
        }
        let mean = s1 / n as f64;
        let std = (s2 / n as f64 - mean * mean).sqrt();
        println!("noise-free fan, one period at 10 kHz: mean {mean:.5}, std {std:.5}");
        assert!((mean - 6.54).abs() < 2e-3 && (std - 1.5265).abs() < 2e-3);
    }

    #[test]
    fn seeded_and_deterministic() {
        let cfg = FanGustConfig::default();
        let a = series(&cfg, 42, 20.0);
        let b = series(&cfg, 42, 20.0);
        let c = series(&cfg, 43, 20.0);
        assert_eq!(a, b);
        assert!(a.iter().zip(&c).filter(|(p, q)| p != q).count() > a.len() / 2);
    }

    #[test]
    fn fan_switching_and_cycle_count() {
        let mut gust = FanGust::new(&FanGustConfig::default(), 5).expect("valid");
        assert!(gust.fan_on());
        for _ in 0..499 {
            gust.step(DT_S);
        }
        assert!(gust.fan_on());
        gust.step(DT_S);
        gust.step(DT_S);
        assert!(!gust.fan_on());
        // 600.01 s in all, so that rounding in the phase cannot leave the 60th switch pending.
        for _ in 0..(60_000 - 500) {
            gust.step(DT_S);
        }
        assert_eq!(gust.fan_cycles(), 60);
        // A step longer than a period crosses several switches exactly.
        gust.step(25.0);
        assert_eq!(gust.fan_cycles(), 62);
        assert!(!gust.fan_on());
    }

    #[test]
    fn axis_and_cross_component() {
        let cfg = FanGustConfig {
            axis_deg: 90.0,
            cross_fraction: 0.15,
            ..FanGustConfig::default()
        };
        let along_only = FanGustConfig {
            axis_deg: 90.0,
            ..FanGustConfig::default()
        };
        let mut a = FanGust::new(&cfg, 9).expect("valid");
        let mut b = FanGust::new(&along_only, 9).expect("valid");
        let n = 60_000;
        let (mut sx, mut sxx) = (0.0, 0.0);
        for _ in 0..n {
            let w = a.step(DT_S);
            let w0 = b.step(DT_S);
            // Along east (+y); the cross stream does not perturb the along series.
            assert!((w.y - w0.y).abs() < 1e-12);
            assert_eq!(w.z, 0.0);
            sx += w.x;
            sxx += w.x * w.x;
        }
        let mean = sx / n as f64;
        let rms = (sxx / n as f64).sqrt();
        println!("cross component (15 %): mean {mean:.4} m/s, rms {rms:.4} m/s");
        assert!(mean.abs() < 0.1);
        assert!((rms - 0.15 * 6.54).abs() < 0.1 * 0.15 * 6.54);
    }

    #[test]
    fn rejects_bad_configs() {
        let bad = [
            FanGustConfig {
                duty: 1.0,
                ..FanGustConfig::default()
            },
            FanGustConfig {
                std_mps: 0.0,
                ..FanGustConfig::default()
            },
            FanGustConfig {
                start_phase_s: 10.0,
                ..FanGustConfig::default()
            },
            FanGustConfig {
                spin_up_tau_s: f64::NAN,
                ..FanGustConfig::default()
            },
        ];
        for cfg in &bad {
            assert!(FanGust::new(cfg, 0).is_err(), "{cfg:?}");
        }
    }
}
