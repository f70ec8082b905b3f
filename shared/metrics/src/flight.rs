//! The flight's own verdict (`flight` in the summary): did the vehicle stay under control?
//!
//! plant-sim keeps a [`FlightEnvelope`] of ground truth from take-off on: the largest position
//! error against the mission's setpoint and the largest tilt, and when either first left its
//! bound (`[flight] max_error_m`, `control.tilt_max_rad`). Only while the controllers fly:
//! once the actuator fail-safe holds or descends, where the vehicle goes is the fail-safe's doing
//! and is judged as `failsafe_landed`. [`judge`] turns that and the run's events into one of
//! four outcomes, the worst that applies:
//!
//! - `lost_control`: the envelope was left (or there is no envelope to judge: plant-sim wrote no
//!   evaluation — an unjudged flight is not a good one);
//! - `failsafe_landed`: the fail-safe started its descent (the controllers were lost long enough);
//! - `degraded`: the flight stayed inside the envelope, but something went wrong on the way — a
//!   fail-over, a restart, an aborted swap, a process that failed with nothing to stand in for it,
//!   a fail-safe hold that let go again, or samples rejected by any process;
//! - `nominal`: none of these.

use serde::{Deserialize, Serialize};

/// What the envelope saw, as plant-sim writes it to evaluation.json (`envelope`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EnvelopeReport {
    /// Mission time from which the flight is judged (take-off start), s.
    pub judged_from_s: f64,
    pub max_error_limit_m: f64,
    pub tilt_limit_rad: f64,
    /// Largest |ground truth − setpoint| and tilt from vertical seen while judged.
    pub max_position_error_m: f64,
    pub max_tilt_rad: f64,
    /// When the position error / the tilt first exceeded its limit.
    pub position_exceeded_s: Option<f64>,
    pub tilt_exceeded_s: Option<f64>,
    /// Evaluation points judged (the fail-safe's are not).
    pub judged_points: u64,
}

/// The running envelope of one flight.
#[derive(Debug, Clone)]
pub struct FlightEnvelope {
    report: EnvelopeReport,
}

impl FlightEnvelope {
    pub fn new(judged_from_s: f64, max_error_m: f64, tilt_limit_rad: f64) -> Self {
        Self {
            report: EnvelopeReport {
                judged_from_s,
                max_error_limit_m: max_error_m,
                tilt_limit_rad,
                max_position_error_m: 0.0,
                max_tilt_rad: 0.0,
                position_exceeded_s: None,
                tilt_exceeded_s: None,
                judged_points: 0,
            },
        }
    }

    /// One evaluation point: ground truth minus setpoint, the tilt from vertical, and whether
    /// the controllers (not the fail-safe) are flying. A non-finite error or tilt exceeds.
    pub fn observe(&mut self, t_s: f64, position_error_m: [f64; 3], tilt_rad: f64, flying: bool) {
        let r = &mut self.report;
        if !flying || t_s < r.judged_from_s {
            return;
        }
        r.judged_points += 1;
        let e = position_error_m.iter().map(|x| x * x).sum::<f64>().sqrt();
        let e = if e.is_finite() { e } else { f64::INFINITY };
        let tilt = if tilt_rad.is_finite() {
            tilt_rad.abs()
        } else {
            f64::INFINITY
        };
        r.max_position_error_m = r.max_position_error_m.max(e);
        r.max_tilt_rad = r.max_tilt_rad.max(tilt);
        if e > r.max_error_limit_m && r.position_exceeded_s.is_none() {
            r.position_exceeded_s = Some(t_s);
        }
        if tilt > r.tilt_limit_rad && r.tilt_exceeded_s.is_none() {
            r.tilt_exceeded_s = Some(t_s);
        }
    }

    pub fn report(&self) -> EnvelopeReport {
        self.report
    }
}

/// The summary's `flight.outcome`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FlightOutcome {
    Nominal,
    Degraded,
    FailsafeLanded,
    LostControl,
}

impl FlightOutcome {
    /// Whether `up` may exit 0 (or 1 for a process failure) on it: nominal and degraded flights
    /// kept the vehicle under control.
    pub fn kept_control(self) -> bool {
        matches!(self, Self::Nominal | Self::Degraded)
    }
}

/// What the run knows at its end, for [`judge`].
#[derive(Debug, Clone, Default)]
pub struct FlightEvidence {
    /// plant-sim's envelope; `None`: it wrote none.
    pub envelope: Option<EnvelopeReport>,
    /// Mission time the fail-safe began its descent, if it did.
    pub failsafe_descent_s: Option<f64>,
    /// Fail-safe holds that ended with commands coming back.
    pub failsafe_recovered: u64,
    pub failovers: usize,
    pub swaps_aborted: usize,
    pub restarts: usize,
    /// A process failed with nothing to stand in for it (the run's exit 1).
    pub process_failed: bool,
    /// (process, samples it rejected), only the non-zero ones.
    pub rejected: Vec<(String, u64)>,
}

/// The outcome and every reason for it (worst first); `reasons` is empty for `nominal`.
pub fn judge(ev: &FlightEvidence) -> (FlightOutcome, Vec<String>) {
    let mut reasons = Vec::new();
    let mut outcome = FlightOutcome::Nominal;
    let mut worse = |o: FlightOutcome, why: String, reasons: &mut Vec<String>| {
        outcome = outcome.max(o);
        reasons.push(why);
    };
    match &ev.envelope {
        None => worse(
            FlightOutcome::LostControl,
            "no flight envelope from plant-sim: the flight cannot be judged".into(),
            &mut reasons,
        ),
        Some(env) => {
            if let Some(t) = env.position_exceeded_s {
                worse(
                    FlightOutcome::LostControl,
                    format!(
                        "position error beyond max_error_m = {} m at {t:.2} s (max {:.3} m)",
                        env.max_error_limit_m, env.max_position_error_m
                    ),
                    &mut reasons,
                );
            }
            if let Some(t) = env.tilt_exceeded_s {
                worse(
                    FlightOutcome::LostControl,
                    format!(
                        "tilt beyond control.tilt_max_rad = {} rad at {t:.2} s (max {:.3} rad)",
                        env.tilt_limit_rad, env.max_tilt_rad
                    ),
                    &mut reasons,
                );
            }
        }
    }
    if let Some(t) = ev.failsafe_descent_s {
        worse(
            FlightOutcome::FailsafeLanded,
            format!("the actuator fail-safe began its descent at {t:.2} s"),
            &mut reasons,
        );
    }
    let degraded = [
        (ev.failovers, "fail-over(s)"),
        (ev.restarts, "restart(s)"),
        (ev.swaps_aborted, "aborted swap(s)"),
        (
            ev.failsafe_recovered as usize,
            "fail-safe hold(s) recovered",
        ),
    ];
    for (n, what) in degraded {
        if n > 0 {
            worse(FlightOutcome::Degraded, format!("{n} {what}"), &mut reasons);
        }
    }
    if ev.process_failed {
        worse(
            FlightOutcome::Degraded,
            "a process failed with nothing to stand in for it".into(),
            &mut reasons,
        );
    }
    for (name, n) in &ev.rejected {
        worse(
            FlightOutcome::Degraded,
            format!("{name} rejected {n} sample(s)"),
            &mut reasons,
        );
    }
    (outcome, reasons)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn envelope() -> FlightEnvelope {
        FlightEnvelope::new(1.0, 0.5, 0.6)
    }

    #[test]
    fn the_envelope_judges_from_take_off_and_only_while_the_controllers_fly() {
        let mut env = envelope();
        env.observe(0.5, [9.0, 0.0, 0.0], 1.0, true); // before take-off
        env.observe(2.0, [0.3, 0.0, 0.4], 0.1, true); // |e| = 0.5: at the bound
        env.observe(3.0, [0.0, 0.0, 1.5], 0.0, false); // the fail-safe's descent
        let r = env.report();
        assert_eq!(r.judged_points, 1);
        assert!((r.max_position_error_m - 0.5).abs() < 1e-12);
        assert_eq!((r.position_exceeded_s, r.tilt_exceeded_s), (None, None));
        env.observe(4.0, [0.0, 0.6, 0.0], -0.7, true);
        env.observe(5.0, [0.0, 0.9, 0.0], f64::NAN, true);
        let r = env.report();
        assert_eq!(
            (r.position_exceeded_s, r.tilt_exceeded_s),
            (Some(4.0), Some(4.0))
        );
        assert_eq!(r.max_tilt_rad, f64::INFINITY);
    }

    #[test]
    fn the_worst_outcome_wins_and_every_reason_is_given() {
        let ok = envelope().report();
        let quiet = FlightEvidence {
            envelope: Some(ok),
            ..Default::default()
        };
        assert_eq!(judge(&quiet), (FlightOutcome::Nominal, vec![]));
        let (o, why) = judge(&FlightEvidence {
            failovers: 1,
            rejected: vec![("state-estimator".into(), 49)],
            ..quiet.clone()
        });
        assert_eq!(o, FlightOutcome::Degraded);
        assert_eq!(
            why,
            ["1 fail-over(s)", "state-estimator rejected 49 sample(s)"]
        );
        let landed = FlightEvidence {
            failsafe_descent_s: Some(9.2),
            process_failed: true,
            ..quiet.clone()
        };
        assert_eq!(judge(&landed).0, FlightOutcome::FailsafeLanded);
        let mut env = envelope();
        env.observe(7.0, [2.7, 0.0, 0.0], 0.1, true);
        let (o, why) = judge(&FlightEvidence {
            envelope: Some(env.report()),
            ..landed
        });
        assert_eq!(o, FlightOutcome::LostControl);
        assert!(why[0].contains("max_error_m = 0.5 m at 7.00 s"), "{why:?}");
        assert_eq!(why.len(), 3, "{why:?}");
        let (o, _) = judge(&FlightEvidence::default());
        assert_eq!(o, FlightOutcome::LostControl);
        assert!(!o.kept_control() && FlightOutcome::Degraded.kept_control());
    }
}
