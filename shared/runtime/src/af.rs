//! Acceleration feedback (the paper's AF) as both controllers apply it: the law's ν plus the
//! observer's Q(s)·Δ̂ term, weighted (1 when on, ramping after a swap that switches it).

use aerograsp_samples::DisturbanceEstimate;
use anyhow::Result;
use nalgebra::Vector3;

use crate::input::{Counting, Input};
use crate::service::ServiceContext;

/// The wind-observer's estimate as a controller reads it: while AF is weighted the estimate must
/// be there, so a missing one counts (`NeverWritten`) as well as a refused one.
pub fn estimate_input(ctx: &mut ServiceContext) -> Result<Input<DisturbanceEstimate>> {
    let max_age_ns = ctx.max_input_age_ns();
    Ok(Input::new(ctx, max_age_ns)?.counting(Counting::RefusedOrMissing))
}

/// Add `weight` × `term` of the fresh estimate to `raw` when `weight` > 0. The estimate is read
/// (and a missing or refused one counted) only then; without a usable one `raw` is left as it is.
pub fn add_weighted(
    ctx: &mut ServiceContext,
    estimate: &mut Input<DisturbanceEstimate>,
    now_ns: u64,
    weight: f64,
    raw: &mut Vector3<f64>,
    term: impl Fn(&DisturbanceEstimate) -> [f64; 3],
) -> Result<()> {
    if weight > 0.0 {
        if let Some(d) = ctx.fresh(estimate, now_ns)? {
            *raw += weight * Vector3::from(term(&d));
        }
    }
    Ok(())
}
