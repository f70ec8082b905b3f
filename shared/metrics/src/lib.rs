//! Flight evaluation: a fixed-capacity record of the last `window` seconds of errors (ground truth
//! against setpoint, estimate against ground truth) and the summary statistics over it.

use serde::{Deserialize, Serialize};

pub mod flight;
pub mod host;
pub use flight::{judge, EnvelopeReport, FlightEnvelope, FlightEvidence, FlightOutcome};

/// One evaluation point.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ErrorPoint {
    pub t_s: f64,
    /// Ground-truth position minus setpoint, m (NED).
    pub position_error_m: [f64; 3],
    /// Ground-truth yaw minus setpoint, wrapped, rad.
    pub yaw_error_rad: f64,
    /// Estimate minus ground truth at the estimate's sample time.
    pub est_position_error_m: [f64; 3],
    pub est_velocity_error_mps: [f64; 3],
    /// Angle of the attitude estimate's error rotation, rad.
    pub est_attitude_error_rad: f64,
    /// Whether an estimate was available for this point.
    pub has_estimate: bool,
}

/// Ring buffer of the last `capacity` points (allocated once).
#[derive(Debug, Clone)]
pub struct ErrorRecorder {
    points: Vec<ErrorPoint>,
    next: usize,
    filled: bool,
}

impl ErrorRecorder {
    pub fn new(capacity: usize) -> Self {
        Self {
            points: vec![ErrorPoint::default(); capacity.max(1)],
            next: 0,
            filled: false,
        }
    }

    pub fn push(&mut self, p: ErrorPoint) {
        self.points[self.next] = p;
        self.next += 1;
        if self.next == self.points.len() {
            self.next = 0;
            self.filled = true;
        }
    }

    /// Points in time order.
    pub fn iter(&self) -> impl Iterator<Item = &ErrorPoint> {
        let (a, b) = if self.filled {
            (&self.points[self.next..], &self.points[..self.next])
        } else {
            (&self.points[..self.next], &self.points[..0])
        };
        a.iter().chain(b.iter())
    }

    /// Statistics over the points with `t_s >= t0`.
    pub fn summary(&self, t0: f64) -> HoverSummary {
        let pts: Vec<&ErrorPoint> = self.iter().filter(|p| p.t_s >= t0).collect();
        let n = pts.len().max(1) as f64;
        let mut mean_abs = [0.0; 3];
        let mut sq = 0.0;
        let mut max: f64 = 0.0;
        for p in &pts {
            let e = p.position_error_m;
            for k in 0..3 {
                mean_abs[k] += e[k].abs() / n;
            }
            let d2 = e[0] * e[0] + e[1] * e[1] + e[2] * e[2];
            sq += d2 / n;
            max = max.max(d2.sqrt());
        }
        let mut std_abs = [0.0; 3];
        for p in &pts {
            for k in 0..3 {
                std_abs[k] += (p.position_error_m[k].abs() - mean_abs[k]).powi(2) / n;
            }
        }
        let std_abs = std_abs.map(f64::sqrt);
        let yaw_mean = pts.iter().map(|p| p.yaw_error_rad.abs()).sum::<f64>() / n;
        let yaw_std = (pts
            .iter()
            .map(|p| (p.yaw_error_rad.abs() - yaw_mean).powi(2))
            .sum::<f64>()
            / n)
            .sqrt();
        let est: Vec<&&ErrorPoint> = pts.iter().filter(|p| p.has_estimate).collect();
        let ne = est.len().max(1) as f64;
        let rms = |f: &dyn Fn(&ErrorPoint) -> f64| {
            (est.iter().map(|p| f(p).powi(2)).sum::<f64>() / ne).sqrt()
        };
        let norm = |v: &[f64; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        HoverSummary {
            window_s: [
                pts.first().map(|p| p.t_s).unwrap_or(t0),
                pts.last().map(|p| p.t_s).unwrap_or(t0),
            ],
            points: pts.len() as u64,
            position_error_m: PositionError {
                rms: sq.sqrt(),
                max,
                mean_abs,
                std_abs,
            },
            yaw_error_rad: YawError {
                mean_abs: yaw_mean,
                std_abs: yaw_std,
            },
            estimation_error: EstimationError {
                position_rms_m: rms(&|p| norm(&p.est_position_error_m)),
                velocity_rms_mps: rms(&|p| norm(&p.est_velocity_error_mps)),
                attitude_rms_rad: rms(&|p| p.est_attitude_error_rad),
                points: est.len() as u64,
            },
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct PositionError {
    /// RMS of the 3-D error norm.
    pub rms: f64,
    pub max: f64,
    pub mean_abs: [f64; 3],
    pub std_abs: [f64; 3],
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct YawError {
    pub mean_abs: f64,
    pub std_abs: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct EstimationError {
    pub position_rms_m: f64,
    pub velocity_rms_mps: f64,
    pub attitude_rms_rad: f64,
    pub points: u64,
}

/// What plant-sim writes as `evaluation.json` and the supervisor folds into the summary.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct HoverSummary {
    pub window_s: [f64; 2],
    pub points: u64,
    pub position_error_m: PositionError,
    pub yaw_error_rad: YawError,
    pub estimation_error: EstimationError,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_errors_give_known_statistics() {
        let mut r = ErrorRecorder::new(4);
        // Six points into a ring of four: only the last four remain.
        for (i, ex) in [9.0, 9.0, 0.01, -0.03, 0.01, -0.03].iter().enumerate() {
            r.push(ErrorPoint {
                t_s: i as f64,
                position_error_m: [*ex, 0.0, 0.0],
                yaw_error_rad: if i % 2 == 0 { 0.01 } else { -0.01 },
                est_position_error_m: [0.0, 0.003, 0.004],
                has_estimate: true,
                ..Default::default()
            });
        }
        let s = r.summary(0.0);
        assert_eq!(s.points, 4);
        assert_eq!(s.window_s, [2.0, 5.0]);
        assert!((s.position_error_m.mean_abs[0] - 0.02).abs() < 1e-12);
        assert!((s.position_error_m.std_abs[0] - 0.01).abs() < 1e-12);
        assert!((s.position_error_m.max - 0.03).abs() < 1e-12);
        assert!((s.position_error_m.rms - (0.0005f64).sqrt()).abs() < 1e-12);
        assert!((s.yaw_error_rad.mean_abs - 0.01).abs() < 1e-12);
        assert!(s.yaw_error_rad.std_abs.abs() < 1e-12);
        assert!((s.estimation_error.position_rms_m - 0.005).abs() < 1e-12);
        // A later window start drops points.
        assert_eq!(r.summary(4.0).points, 2);
    }
}

pub mod transitions;
pub use transitions::{TransitionMonitor, TransitionReport};
