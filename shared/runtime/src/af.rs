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
        Ok(Self {
            estimate: Input::new(ctx, max_age_ns)?.counting(Counting::RefusedOrMissing),
            term,
        })
    }

    /// Add `weight` × this loop's term of the fresh estimate to `raw` when `weight` > 0. The
    /// estimate is read (and a missing or refused one counted) only then; without a usable one
    /// `raw` is left as it is.
    pub fn add_weighted(
        &mut self,
        ctx: &mut ServiceContext,
        now_ns: u64,
        weight: f64,
        raw: &mut Vector3<f64>,
    ) -> Result<()> {
        if weight > 0.0 {
            if let Some(d) = ctx.fresh(&mut self.estimate, now_ns)? {
                *raw += weight * Vector3::from((self.term)(&d));
            }
        }
        Ok(())
    }
}
