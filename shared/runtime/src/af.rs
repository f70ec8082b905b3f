//! Acceleration feedback (the paper's AF) as both controllers apply it: the law's ν plus the
//! observer's Q(s)·Δ̂ term for that loop, weighted (1 when on, ramping after a swap that
//! switches it).

use aerograsp_samples::DisturbanceEstimate;
use anyhow::Result;
use nalgebra::Vector3;

use crate::input::{Counting, Input};
use crate::service::ServiceContext;

/// The wind-observer's estimate as one loop reads it, and which of its terms is that loop's.
pub struct Feedback {
    /// While AF is weighted the estimate must be there: a missing one counts (`NeverWritten`)
    /// as well as a refused one.
    estimate: Input<DisturbanceEstimate>,
    term: fn(&DisturbanceEstimate) -> [f64; 3],
    /// Ramps the term out when the observer is lost, back in when it returns.
    availability: Availability,
}

/// How much of the observer's term a loop applies: all of it while fresh estimates arrive; when
/// they stop (wind-observer lost) the last term ramps out over `control.af_ramp_s`, and back in
/// when they return — bumpless both ways, where dropping the term at once would step ν.
#[derive(Debug, Clone)]
pub struct Availability {
    level: f64,
    step: f64,
    last: Option<Vector3<f64>>,
}

impl Availability {
    /// For a loop of period `dt_s`.
    pub fn new(af_ramp_s: f64, dt_s: f64) -> Self {
        Self {
            level: 1.0,
            step: if af_ramp_s > 0.0 {
                dt_s / af_ramp_s
            } else {
                1.0
            },
            last: None,
        }
    }

    /// This cycle's term from the fresh one (`None`: missing or refused); `None` until a first
    /// estimate arrived.
    pub fn term(&mut self, fresh: Option<Vector3<f64>>) -> Option<Vector3<f64>> {
        match fresh {
            Some(t) => {
                self.level = (self.level + self.step).min(1.0);
                self.last = Some(t);
            }
            None => self.level = (self.level - self.step).max(0.0),
        }
        Some(self.level * self.last?)
    }

    /// 1 while fresh, down to 0 when lost.
    pub fn level(&self) -> f64 {
        self.level
    }
}

impl Feedback {
    /// The position loop's ν1af.
    pub fn translational(ctx: &mut ServiceContext) -> Result<Self> {
        Self::new(ctx, |d| d.nu1_af_mps2)
    }

    /// The attitude loop's ν2af.
    pub fn rotational(ctx: &mut ServiceContext) -> Result<Self> {
        Self::new(ctx, |d| d.nu2_af_radps2)
    }

    fn new(ctx: &mut ServiceContext, term: fn(&DisturbanceEstimate) -> [f64; 3]) -> Result<Self> {
        let max_age_ns = ctx.max_input_age_ns();
        let dt_s = 1.0 / ctx.process.timing.rate_hz;
        Ok(Self {
            estimate: Input::new(ctx, max_age_ns)?.counting(Counting::RefusedOrMissing),
            term,
            availability: Availability::new(ctx.ensemble.control.af_ramp_s, dt_s),
        })
    }

    /// Add `weight` × this loop's term of the fresh estimate to `raw` when `weight` > 0. The
    /// estimate is read (and a missing or refused one counted) only then; without a usable one
    /// the last term ramps out ([`Availability`]).
    pub fn add_weighted(
        &mut self,
        ctx: &mut ServiceContext,
        now_ns: u64,
        weight: f64,
        raw: &mut Vector3<f64>,
    ) -> Result<()> {
        if weight > 0.0 {
            let fresh = ctx
                .fresh(&mut self.estimate, now_ns)?
                .map(|d| Vector3::from((self.term)(&d)));
            if let Some(term) = self.availability.term(fresh) {
                *raw += weight * term;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_lost_observer_ramps_its_term_out_over_the_ramp_and_back_in() {
        // 100 Hz loop, 1 s ramp: 1 % per cycle.
        let mut a = Availability::new(1.0, 0.01);
        assert_eq!(a.term(None), None, "nothing before a first estimate");
        let t = Vector3::new(0.2, -0.4, 1.0);
        assert_eq!(a.term(Some(t)), Some(t), "applied whole while fresh");
        let mut prev = t;
        for _ in 0..50 {
            let now = a.term(None).unwrap();
            assert!((now - prev).norm() <= 0.01 * t.norm() + 1e-12, "no step");
            prev = now;
        }
        assert!((a.level() - 0.5).abs() < 1e-9);
        for _ in 0..60 {
            a.term(None);
        }
        assert_eq!(a.term(None), Some(Vector3::zeros()));
        // Back: ramps in from 0, one step a cycle.
        let back = a.term(Some(t)).unwrap();
        assert!((back - 0.01 * t).norm() < 1e-12);
    }
}
