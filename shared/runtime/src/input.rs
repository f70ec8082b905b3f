//! A typed input of a service: its subscriber, profiling hop, freshness limit and how its refusals
//! count. The context reads it and owns the process's one set of reject counters, so a refused
//! sample is counted once, with the reason `Validate` gave, and no service keeps its own tally.

use aerograsp_bus::{Subscriber, Topic};
use aerograsp_samples::{Reject, RejectCounters, Validate};
use anyhow::Result;

use crate::service::{Hop, ServiceContext};

/// Which outcomes of reading an input count as rejected samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Counting {
    /// A refused sample counts; nothing received yet does not (the producer may start later).
    Refused,
    /// A refused sample counts, and so does nothing received yet (as `NeverWritten`): for an
    /// input that must be there whenever it is read (acceleration feedback while it is weighted).
    RefusedOrMissing,
    /// Nothing counts: an optional input the service does without when it is missing or stale.
    Never,
}

/// What makes a sample of an input usable: its maximum age and how refusals count. Pure (no
/// bus), so the rule the context applies is testable on its own.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct InputRule {
    pub max_age_ns: u64,
    pub counting: Counting,
}

impl InputRule {
    /// Whether `sample` is usable at `now_ns`; a refusal is counted in `rejects` (by its reason)
    /// unless the input counts nothing.
    pub fn check<T: Validate>(
        &self,
        sample: &T,
        now_ns: u64,
        rejects: &mut RejectCounters,
    ) -> bool {
        match sample.validate(now_ns, self.max_age_ns) {
            Ok(()) => true,
            Err(r) => {
                if self.counting != Counting::Never {
                    rejects.count(r);
                }
                false
            }
        }
    }

    /// The newest sample (`None`: nothing received yet) if it is usable at `now_ns`, counting a
    /// refusal, or a missing sample when the input requires one.
    pub fn admit<T: Validate>(
        &self,
        newest: Option<T>,
        now_ns: u64,
        rejects: &mut RejectCounters,
    ) -> Option<T> {
        match newest {
            Some(s) => self.check(&s, now_ns, rejects).then_some(s),
            None => {
                if self.counting == Counting::RefusedOrMissing {
                    rejects.count(Reject::NeverWritten);
                }
                None
            }
        }
    }
}

/// One input topic of a service, read through [`ServiceContext::fresh`] (or `latest` / `drain`
/// and [`ServiceContext::check`] where the service needs the sample before judging it).
pub struct Input<T: Topic> {
    sub: Subscriber<T>,
    hop: Hop,
    rule: InputRule,
}

impl<T: Topic + Validate> Input<T> {
    /// Subscribe to `T`'s topic and register its hop; samples older than `max_age_ns` are
    /// refused, and refusals count (`Counting::Refused`).
    pub fn new(ctx: &mut ServiceContext, max_age_ns: u64) -> Result<Self> {
        let sub = ctx.bus.subscriber::<T>()?;
        let hop = ctx.register_hop(T::NAME);
        Ok(Self {
            sub,
            hop,
            rule: InputRule {
                max_age_ns,
                counting: Counting::Refused,
            },
        })
    }

    /// The same input with another counting rule.
    pub fn counting(mut self, counting: Counting) -> Self {
        self.rule.counting = counting;
        self
    }

    pub fn rule(&self) -> InputRule {
        self.rule
    }
}

impl ServiceContext {
    /// The newest sample of `input` if one arrived and it validates at `now_ns`. A refused one
    /// (and a missing one, for `Counting::RefusedOrMissing`) is counted once, by its reason.
    pub fn fresh<T: Topic + Validate>(
        &mut self,
        input: &mut Input<T>,
        now_ns: u64,
    ) -> Result<Option<T>> {
        let newest = self.latest(input)?;
        Ok(input.rule.admit(newest, now_ns, &mut self.rejects))
    }

    /// Whether `sample` (read from `input` with `latest` or `drain`) is usable at `now_ns`;
    /// a refusal is counted as the input says.
    pub fn check<T: Topic + Validate>(
        &mut self,
        input: &Input<T>,
        sample: &T,
        now_ns: u64,
    ) -> bool {
        input.rule.check(sample, now_ns, &mut self.rejects)
    }

    /// The newest sample of `input`, not validated (for a service that must read several inputs
    /// before it judges any of them).
    pub fn latest<T: Topic>(&mut self, input: &mut Input<T>) -> Result<Option<T>> {
        self.latest_on(&mut input.sub, input.hop)
    }

    /// Hand every new sample of `input` to `f` in arrival order (not validated).
    pub fn drain<T: Topic>(&mut self, input: &mut Input<T>, f: impl FnMut(&T)) -> Result<usize> {
        self.drain_on(&mut input.sub, input.hop, f)
    }

    /// Every refusal counted at this process's inputs, by reason.
    pub fn rejects(&self) -> &RejectCounters {
        &self.rejects
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use aerograsp_samples::{HasHeader, VehicleState};

    const MAX_AGE: u64 = 1_000;

    fn state(t_sample_ns: u64) -> VehicleState {
        let mut s = VehicleState {
            attitude_wxyz: [1.0, 0.0, 0.0, 0.0],
            ..Default::default()
        };
        s.header_mut().sequence = 1;
        s.header_mut().t_sample_ns = t_sample_ns;
        s
    }

    fn rule(counting: Counting) -> InputRule {
        InputRule {
            max_age_ns: MAX_AGE,
            counting,
        }
    }

    #[test]
    fn a_fresh_sample_is_admitted_and_nothing_is_counted() {
        let mut rejects = RejectCounters::default();
        let got = rule(Counting::Refused).admit(Some(state(5_000)), 5_500, &mut rejects);
        assert_eq!(got.map(|s| s.header().t_sample_ns), Some(5_000));
        assert_eq!(rejects.total(), 0);
    }

    #[test]
    fn a_stale_sample_is_refused_and_counted_as_stale() {
        let mut rejects = RejectCounters::default();
        let got = rule(Counting::Refused).admit(Some(state(1_000)), 5_000, &mut rejects);
        assert!(got.is_none());
        assert_eq!(rejects.stale, 1);
        assert_eq!(rejects.total(), 1);
    }

    #[test]
    fn a_nan_sample_is_counted_as_not_finite_not_stale() {
        let mut rejects = RejectCounters::default();
        let mut s = state(5_000);
        s.velocity_mps[1] = f64::NAN;
        assert!(rule(Counting::Refused)
            .admit(Some(s), 5_000, &mut rejects)
            .is_none());
        assert_eq!(rejects.not_finite, 1);
        assert_eq!(rejects.stale, 0);
    }

    #[test]
    fn nothing_received_counts_only_when_the_input_requires_a_sample() {
        let mut rejects = RejectCounters::default();
        assert!(rule(Counting::Refused)
            .admit::<VehicleState>(None, 5_000, &mut rejects)
            .is_none());
        assert_eq!(rejects.total(), 0);
        assert!(rule(Counting::RefusedOrMissing)
            .admit::<VehicleState>(None, 5_000, &mut rejects)
            .is_none());
        assert_eq!(rejects.never_written, 1);
        assert_eq!(rejects.total(), 1);
    }

    #[test]
    fn an_uncounted_input_refuses_without_counting() {
        let mut rejects = RejectCounters::default();
        let never = rule(Counting::Never);
        assert!(never
            .admit(Some(state(1_000)), 5_000, &mut rejects)
            .is_none());
        assert!(never
            .admit::<VehicleState>(None, 5_000, &mut rejects)
            .is_none());
        assert!(!never.check(&state(1_000), 5_000, &mut rejects));
        assert_eq!(rejects.total(), 0);
    }

    #[test]
    fn check_counts_each_refusal_once() {
        let mut rejects = RejectCounters::default();
        let r = rule(Counting::RefusedOrMissing);
        assert!(r.check(&state(4_500), 5_000, &mut rejects));
        assert!(!r.check(&state(1_000), 5_000, &mut rejects));
        assert!(!r.check(&state(1_000), 6_000, &mut rejects));
        assert_eq!(rejects.stale, 2);
        assert_eq!(rejects.total(), 2);
    }
}
