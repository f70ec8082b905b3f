//! A swappable controller's side of the handover (bumpless transfer across processes): the
//! generation in control publishes its state every cycle; any other generation of the same slot
//! (a standby, a swap's incoming one, a swapped-out one still draining) tracks it, so that the
//! first output after a flip continues the old one's.

use aerograsp_bus::Publisher;
use aerograsp_control::{Bumpless, Tracked};
use aerograsp_samples::{ControllerHandover, Validate};
use anyhow::Result;
use nalgebra::Vector3;

use crate::af::Feedback;
use crate::input::{Counting, Input};
use crate::service::ServiceContext;

pub struct Handover {
    /// Uncounted: another generation's handover is not an input this one refuses.
    input: Input<ControllerHandover>,
    publisher: Publisher<ControllerHandover>,
    slot: u32,
    /// The newest valid handover of this slot's generation in control.
    newest: Option<ControllerHandover>,
    /// This cycle's handover to track (set by `begin`; `None` while in control).
    tracking: Option<ControllerHandover>,
    /// AF weight and transfer offset of this generation.
    pub bumpless: Bumpless,
    dt_s: f64,
}

impl Handover {
    /// Ports and state; `af_on` is this variant's AF setting (its weight when in control).
    pub fn new(ctx: &mut ServiceContext, af_on: bool) -> Result<Self> {
        let c = &ctx.ensemble.control;
        let bumpless = Bumpless::new(af_on, c.af_ramp_s, c.bumpless_tau_s);
        let max_age_ns = ctx.max_input_age_ns();
        Ok(Self {
            input: Input::new(ctx, max_age_ns)?.counting(Counting::Never),
            publisher: ctx.bus.publisher()?,
            slot: ctx.index as u32,
            newest: None,
            tracking: None,
            bumpless,
            dt_s: 1.0 / ctx.process.timing.rate_hz,
        })
    }

    /// Start of a cycle: read the generation in control's handover (the context keeps only
    /// that generation's samples). Returns it when this generation is not in control, having
    /// taken over its AF weight; `None` when this one is in control (or nothing arrived yet).
    pub fn begin(
        &mut self,
        ctx: &mut ServiceContext,
        now_ns: u64,
        active: bool,
    ) -> Result<Option<ControllerHandover>> {
        let (slot, newest) = (self.slot, &mut self.newest);
        let max_age_ns = self.input.rule().max_age_ns;
        ctx.drain(&mut self.input, |h| {
            if h.header.producer == slot && h.validate(now_ns, max_age_ns).is_ok() {
                *newest = Some(*h);
            }
        })?;
        self.tracking = if active { None } else { self.newest };
        if let Some(h) = &self.tracking {
            self.bumpless.adopt_weight(h.af_weight);
        }
        Ok(self.tracking)
    }

    /// The ν to apply for this law's `raw` ν (computed with the current AF weight) from the
    /// state sample `state_t_sample_ns`; while tracking, the offset makes it the old one's.
    pub fn apply(&mut self, raw: &Vector3<f64>, state_t_sample_ns: u64) -> Vector3<f64> {
        if let Some(h) = &self.tracking {
            let same_input = h.state_t_sample_ns == state_t_sample_ns;
            self.bumpless.track(
                &Tracked {
                    af_weight: h.af_weight,
                    offset: Vector3::from(h.nu_offset),
                    applied_same_input: same_input.then(|| Vector3::from(h.nu_applied)),
                },
                raw,
            );
        }
        self.bumpless.apply(raw)
    }

    /// The ν to apply for the law's `raw` ν: plus the AF term weighted by this generation's
    /// current AF weight, then through `apply`.
    pub fn apply_with_af(
        &mut self,
        ctx: &mut ServiceContext,
        af: &mut Feedback,
        now_ns: u64,
        mut raw: Vector3<f64>,
        state_t_sample_ns: u64,
    ) -> Result<Vector3<f64>> {
        af.add_weighted(ctx, now_ns, self.bumpless.af_weight, &mut raw)?;
        Ok(self.apply(&raw, state_t_sample_ns))
    }

    /// End of a cycle in control: publish `state` (the service's own fields: output, epoch)
    /// completed with the AF weight, the offset and the ν applied, then, if `advance`, ramp AF
    /// and decay the offset for the next cycle.
    pub fn publish(
        &mut self,
        ctx: &ServiceContext,
        mut state: ControllerHandover,
        nu_applied: &Vector3<f64>,
        state_t_sample_ns: u64,
        advance: bool,
    ) -> Result<()> {
        state.af_weight = self.bumpless.af_weight;
        state.nu_offset = self.bumpless.offset.into();
        state.nu_applied = (*nu_applied).into();
        state.state_t_sample_ns = state_t_sample_ns;
        self.publisher
            .publish(state, state_t_sample_ns, ctx.now_ns())?;
        if advance {
            self.bumpless.advance(self.dt_s);
        }
        Ok(())
    }
}
