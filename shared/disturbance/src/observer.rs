//! The acceleration-feedback observer (28)–(29): Δ̂ in the latency-matched form of MODEL.md §3, then Q(s)·Δ̂.
//!
//! Taken literally, (28) is Δ̂ = ν − â: with a measurement latency L, â describes the vehicle L (plus
//! the filter's lag) ago while ν is today's, so Δ̂ carries ν(t) − ν(t − L − lag), a feedback of ν's
//! own rate that destabilises the loop once L reaches a few tens of ms. The matched form delays ν by
//! the same L and passes it through the *same* Kalman filter as the velocity: both sides then see
//! identical delay and filtering, and Δ̂ = H_kf(ν(· − L)) − â = −H_kf(d(· − L)) with d the disturbance
//! acceleration, free of ν.
//!
//! Feeding ν through "the same filter" means feeding it the velocity ν would have produced: the
//! pseudo-velocity w_k = w_{k−1} + Δt·ν_{k−1−n} (n = L/Δt steps). w grows without bound under a
//! steady wind, so after every step w and that filter's v̂ are shifted back by w, which by the
//! filter's translation invariance changes no â.
//!
//! Sign: Δ̂ is minus the disturbance, so the AF term Q(s)·Δ̂ is *added* to ν (MODEL.md §3).
//! The same type serves the position loop (ν1, â from velocity) and the attitude loop (ν2, α̂ from
//! Euler rates), each with its own [`ObserverConfig`].

use nalgebra::Vector3;
use serde::Deserialize;

use crate::error::{non_negative, positive, ObserverError};
use crate::filters::{AccelKalman, AccelKalmanConfig, LowPassQ};

/// Delay-line capacity in steps: 1.28 s at 100 Hz, 256 ms at 500 Hz.
pub const MAX_DELAY_STEPS: usize = 128;

/// Which Δ̂ the observer forms.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DeltaForm {
    /// Δ̂ = H_kf(ν delayed by the latency) − â (MODEL.md §3; stays stable with latency).
    #[default]
    LatencyMatched,
    /// Δ̂ = ν − â, the paper's (28) as printed; kept for comparison.
    Naive,
}

/// Parameters of [`DisturbanceObserver`]; defaults are the 100 Hz position loop of MODEL.md §4.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObserverConfig {
    /// The Kalman filter (its `dt_s` is the observer's step).
    pub kalman: AccelKalmanConfig,
    /// Latency of the velocity measurement relative to ν; rounded to whole steps.
    pub latency_s: f64,
    /// Q(s) cut-off.
    pub cutoff_hz: f64,
    /// Q(s) damping.
    pub zeta: f64,
    pub form: DeltaForm,
    /// Feed Δ̂ back through Q(s) (true, the paper's (29)); false feeds Δ̂ itself, to show what
    /// Q(s) is for (vibration and noise go straight into ν).
    pub low_pass: bool,
}

impl Default for ObserverConfig {
    fn default() -> Self {
        Self {
            kalman: AccelKalmanConfig::default(),
            latency_s: 0.0,
            cutoff_hz: 0.9,
            zeta: std::f64::consts::FRAC_1_SQRT_2,
            form: DeltaForm::LatencyMatched,
            low_pass: true,
        }
    }
}

/// A fixed-capacity delay of `steps` samples.
#[derive(Debug, Clone, Copy, PartialEq)]
struct DelayLine {
    buf: [Vector3<f64>; MAX_DELAY_STEPS + 1],
    steps: usize,
    head: usize,
    primed: bool,
}

impl DelayLine {
    fn new(steps: usize) -> Self {
        Self {
            buf: [Vector3::zeros(); MAX_DELAY_STEPS + 1],
            steps,
            head: 0,
            primed: false,
        }
    }

    /// Pushes `x`, returns the sample pushed `steps` calls ago. Before that much history exists the
    /// first sample stands in for the unknown past (ν held constant before start).
    fn push(&mut self, x: Vector3<f64>) -> Vector3<f64> {
        if !self.primed {
            self.buf = [x; MAX_DELAY_STEPS + 1];
            self.primed = true;
        }
        let len = self.steps + 1;
        self.buf[self.head] = x;
        let out = self.buf[(self.head + len - self.steps) % len];
        self.head = (self.head + 1) % len;
        out
    }
}

/// Δ̂ and the AF term, three axes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DisturbanceObserver {
    form: DeltaForm,
    dt_s: f64,
    meas: AccelKalman,
    model: AccelKalman,
    pseudo_velocity: Vector3<f64>,
    delay: DelayLine,
    q: LowPassQ,
    low_pass: bool,
    delta: Vector3<f64>,
    af: Vector3<f64>,
}

impl DisturbanceObserver {
    /// Checks `cfg`, designs both filters and sizes the delay line.
    pub fn new(cfg: &ObserverConfig) -> Result<Self, ObserverError> {
        non_negative("latency_s", cfg.latency_s)?;
        positive("cutoff_hz", cfg.cutoff_hz)?;
        let meas = AccelKalman::new(&cfg.kalman)?;
        let dt_s = cfg.kalman.dt_s;
        let steps_f = (cfg.latency_s / dt_s).round();
        if steps_f > MAX_DELAY_STEPS as f64 {
            return Err(ObserverError::LatencyTooLong {
                latency_s: cfg.latency_s,
                steps: steps_f.min(usize::MAX as f64) as usize,
                max_steps: MAX_DELAY_STEPS,
            });
        }
        Ok(Self {
            form: cfg.form,
            dt_s,
            meas,
            model: meas,
            pseudo_velocity: Vector3::zeros(),
            delay: DelayLine::new(steps_f as usize),
            q: LowPassQ::with_design(cfg.cutoff_hz, cfg.zeta, dt_s)?,
            low_pass: cfg.low_pass,
            delta: Vector3::zeros(),
            af: Vector3::zeros(),
        })
    }

    /// One observer step; returns the AF term Q(s)·Δ̂ to add to the next ν.
    ///
    /// `velocity_meas` is the newest (latent) velocity measurement; `nu_applied` the virtual input
    /// actually applied over the interval that just ended (H∞ part + AF term, i.e. the previous
    /// step's total ν).
    pub fn step(&mut self, velocity_meas: Vector3<f64>, nu_applied: Vector3<f64>) -> Vector3<f64> {
        let a_hat = self.meas.step(velocity_meas);
        // The delay line runs in both forms so that switching form mid-flight finds it filled.
        let nu_delayed = self.delay.push(nu_applied);
        self.pseudo_velocity += nu_delayed * self.dt_s;
        let nu_filtered = self.model.step(self.pseudo_velocity);
        self.model.shift_velocity(-self.pseudo_velocity);
        self.pseudo_velocity = Vector3::zeros();
        self.delta = match self.form {
            DeltaForm::LatencyMatched => nu_filtered - a_hat,
            DeltaForm::Naive => nu_applied - a_hat,
        };
        // Q(s) runs either way, so that switching it on mid-flight finds it settled.
        let filtered = self.q.step(self.delta);
        self.af = if self.low_pass { filtered } else { self.delta };
        self.af
    }

    /// The last Δ̂ (minus the disturbance acceleration, before Q(s)).
    pub fn delta(&self) -> Vector3<f64> {
        self.delta
    }

    /// The last AF term.
    pub fn af_term(&self) -> Vector3<f64> {
        self.af
    }

    /// The Kalman estimate â of the measured acceleration.
    pub fn acceleration(&self) -> Vector3<f64> {
        self.meas.acceleration()
    }

    /// The delay applied to ν, in steps.
    pub fn latency_steps(&self) -> usize {
        self.delay.steps
    }

    pub fn form(&self) -> DeltaForm {
        self.form
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn delay_line_delays_by_whole_steps() {
        let mut d = DelayLine::new(3);
        let out: Vec<f64> = (1..=6)
            .map(|k| d.push(Vector3::new(k as f64, 0.0, 0.0)).x)
            .collect();
        assert_eq!(out, [1.0, 1.0, 1.0, 1.0, 2.0, 3.0]);
        let mut z = DelayLine::new(0);
        assert_eq!(z.push(Vector3::new(4.0, 0.0, 0.0)).x, 4.0);
        assert_eq!(z.push(Vector3::new(5.0, 0.0, 0.0)).x, 5.0);
    }

    #[test]
    fn recovers_a_constant_disturbance_with_latency() {
        // Open loop: v̇ = ν + d, measured 3 steps late; the AF term must settle at −d.
        let cfg = ObserverConfig {
            latency_s: 0.03,
            ..ObserverConfig::default()
        };
        let mut obs = DisturbanceObserver::new(&cfg).expect("valid");
        assert_eq!(obs.latency_steps(), 3);
        let d = Vector3::new(0.93, -0.4, 0.1);
        let dt = 0.01;
        let mut history = [Vector3::zeros(); 4];
        let mut v = Vector3::zeros();
        let mut af = Vector3::zeros();
        for k in 0..3000 {
            let nu = Vector3::new((k as f64 * 0.05).sin(), 0.3, -0.2);
            v += (nu + d) * dt;
            history.rotate_right(1);
            history[0] = v;
            af = obs.step(history[3], nu);
        }
        println!(
            "constant disturbance, open loop, 30 ms latency: AF {:?}",
            af.as_slice()
        );
        assert!((af + d).norm() < 0.02, "af {af:?}");
    }

    #[test]
    fn pseudo_velocity_stays_bounded() {
        // A steady ν for a long time must not grow any internal state.
        let mut obs = DisturbanceObserver::new(&ObserverConfig::default()).expect("valid");
        let nu = Vector3::new(1.0, 0.0, 0.0);
        let mut v = Vector3::zeros();
        for _ in 0..100_000 {
            v += nu * 0.01;
            obs.step(v, nu);
        }
        assert!(obs.model.velocity().norm() < 1.0 && obs.delta().norm() < 1e-6);
    }

    #[test]
    fn without_q_the_af_term_is_delta_itself() {
        let raw = ObserverConfig {
            low_pass: false,
            ..ObserverConfig::default()
        };
        let mut a = DisturbanceObserver::new(&ObserverConfig::default()).unwrap();
        let mut b = DisturbanceObserver::new(&raw).unwrap();
        let mut v = Vector3::zeros();
        for k in 0..200 {
            // A 20 Hz wobble: Q(s) at 0.9 Hz takes it out, the raw Δ̂ passes it.
            let nu = Vector3::new(
                (k as f64 * 0.01 * 40.0 * std::f64::consts::PI).sin(),
                0.0,
                0.0,
            );
            v += nu * 0.01;
            let (fa, fb) = (a.step(v, Vector3::zeros()), b.step(v, Vector3::zeros()));
            assert_eq!(fb, b.delta());
            assert_eq!(a.delta(), b.delta(), "the same estimate either way");
            if k > 100 {
                assert!(fa.norm() < fb.norm().max(1e-9) || fb.norm() < 1e-6);
            }
        }
    }

    #[test]
    fn rejects_too_much_latency() {
        let cfg = ObserverConfig {
            latency_s: 2.0,
            ..ObserverConfig::default()
        };
        assert!(matches!(
            DisturbanceObserver::new(&cfg),
            Err(ObserverError::LatencyTooLong { steps: 200, .. })
        ));
    }
}
