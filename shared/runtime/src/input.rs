//! A typed input of a service: its subscriber, profiling hop, freshness limit and how its refusals
//! count. The context reads it and owns the process's one set of reject counters, so a refused
//! sample is counted once, with the reason `Validate` gave, and no service keeps its own tally.

use aerograsp_bus::{Subscriber, Topic};
use aerograsp_protocol::{ActiveGenerations, MAX_SLOTS};
use aerograsp_samples::{from_the_future, Reject, RejectCounters, SampleHeader, Validate};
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

/// The newest accepted sequence number of each producer slot's generation in control, so that a
/// sample not newer than it (a replay) is refused. One entry per slot, fixed size: a flip to
/// another generation starts that generation's own count.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SequenceGuard {
    last: [(u32, u64); MAX_SLOTS],
}

impl SequenceGuard {
    /// Refuse `h` if its sequence is not above the last accepted one of its producer's
    /// generation; otherwise it becomes the last. `h.producer` must be below `MAX_SLOTS`.
    fn admit(&mut self, h: &SampleHeader) -> Result<(), Reject> {
        let entry = &mut self.last[h.producer as usize];
        if entry.0 == h.generation && h.sequence <= entry.1 {
            return Err(Reject::SequenceRegress);
        }
        *entry = (h.generation, h.sequence);
        Ok(())
    }
}

/// What becomes of one received sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Receipt {
    /// From the generation in control: usable (content and age are judged when it is read).
    Use,
    /// From a generation not in control of its slot (a standby, a swap's trial): skipped, not
    /// a refusal.
    NotInControl,
    /// Refused, counted by this reason.
    Refused(Reject),
}

/// Judge one received sample by its header and its publisher's process id (`origin_pid`, from
/// iceoryx2) against the supervisor's table, the consumer's clock `now_ns` (when it was
/// received) and the producer's sequence so far. Without a table (a process started by hand)
/// every producer is in control.
pub fn receive(
    roster: Option<&ActiveGenerations>,
    guard: &mut SequenceGuard,
    h: &SampleHeader,
    origin_pid: u32,
    now_ns: u64,
) -> Receipt {
    if let Some(r) = roster {
        // No slot outside the table and no generation 0 is ever assigned to anyone.
        if h.producer as usize >= MAX_SLOTS || h.generation == 0 {
            return Receipt::Refused(Reject::ForeignPublisher);
        }
        let slot = h.producer as usize;
        // The flip is a cycle boundary on the producer's clock.
        let in_control = r.accepts(h, h.t_publish_ns);
        match r.pid_of(slot, h.generation) {
            // Claiming a listed generation from another process: an impostor.
            Some(pid) if pid != origin_pid => return Receipt::Refused(Reject::ForeignPublisher),
            Some(_) => {}
            // The generation in control is always listed; one that is not listed and not in
            // control (gone, or not started yet) is skipped like a standby.
            None if in_control => return Receipt::Refused(Reject::ForeignPublisher),
            None => {}
        }
        if !in_control {
            return Receipt::NotInControl;
        }
    }
    if from_the_future(h.t_sample_ns, now_ns) {
        return Receipt::Refused(Reject::FutureTimestamp);
    }
    if (h.producer as usize) < MAX_SLOTS {
        if let Err(r) = guard.admit(h) {
            return Receipt::Refused(r);
        }
    }
    Receipt::Use
}

/// One input topic of a service, read through [`ServiceContext::fresh`] (or `latest` / `drain`
/// and [`ServiceContext::check`] where the service needs the sample before judging it).
pub struct Input<T: Topic> {
    sub: Subscriber<T>,
    hop: Hop,
    rule: InputRule,
    guard: SequenceGuard,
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
            guard: SequenceGuard::default(),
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
        self.latest_on(&mut input.sub, input.hop, &mut input.guard)
    }

    /// Hand every new sample of `input` to `f` in arrival order (not validated).
    pub fn drain<T: Topic>(&mut self, input: &mut Input<T>, f: impl FnMut(&T)) -> Result<usize> {
        self.drain_on(&mut input.sub, input.hop, &mut input.guard, f)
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

    fn header(producer: u32, generation: u32, sequence: u64, t_ns: u64) -> SampleHeader {
        SampleHeader {
            sequence,
            generation,
            producer,
            t_sample_ns: t_ns,
            t_publish_ns: t_ns,
        }
    }

    /// Slot 2 in control with generation 3; slot 5 has a standby (generation 4 active, 6 not).
    /// Generation g of slot s runs as process 10 s + g.
    fn table() -> ActiveGenerations {
        let mut t = ActiveGenerations::default();
        t.active[2] = 3;
        t.previous[2] = 3;
        t.active[5] = 4;
        t.previous[5] = 4;
        for (s, g) in [(2, 3), (2, 4), (5, 4), (5, 6)] {
            assert!(t.set_identity(s, g, pid(s as u32, g)));
        }
        t
    }

    fn pid(slot: u32, generation: u32) -> u32 {
        10 * slot + generation
    }

    /// A sample from the process its header claims to be.
    fn honest(
        t: Option<&ActiveGenerations>,
        g: &mut SequenceGuard,
        h: &SampleHeader,
        now: u64,
    ) -> Receipt {
        receive(t, g, h, pid(h.producer, h.generation), now)
    }

    #[test]
    fn increasing_sequences_are_used_and_a_replay_is_refused() {
        let t = table();
        let mut g = SequenceGuard::default();
        for seq in [1, 2, 5] {
            assert_eq!(
                honest(Some(&t), &mut g, &header(2, 3, seq, 10), 10),
                Receipt::Use
            );
        }
        for seq in [5, 4, 1] {
            assert_eq!(
                honest(Some(&t), &mut g, &header(2, 3, seq, 10), 10),
                Receipt::Refused(Reject::SequenceRegress)
            );
        }
        // The producer's next sample is still used: the replay did not move the count.
        assert_eq!(
            honest(Some(&t), &mut g, &header(2, 3, 6, 10), 10),
            Receipt::Use
        );
        // Another slot counts on its own.
        assert_eq!(
            honest(Some(&t), &mut g, &header(5, 4, 1, 10), 10),
            Receipt::Use
        );
    }

    #[test]
    fn a_new_generation_starts_its_own_count() {
        let mut t = table();
        let mut g = SequenceGuard::default();
        assert_eq!(
            honest(Some(&t), &mut g, &header(2, 3, 900, 10), 10),
            Receipt::Use
        );
        t.active[2] = 4;
        assert_eq!(
            honest(Some(&t), &mut g, &header(2, 4, 1, 10), 10),
            Receipt::Use
        );
        assert_eq!(honest(None, &mut g, &header(2, 4, 2, 10), 10), Receipt::Use);
        assert_eq!(
            honest(None, &mut g, &header(2, 4, 2, 10), 10),
            Receipt::Refused(Reject::SequenceRegress)
        );
    }

    #[test]
    fn a_sample_from_the_future_is_refused_and_does_not_move_the_count() {
        let t = table();
        let mut g = SequenceGuard::default();
        let ten_s = 10_000_000_000;
        assert_eq!(
            honest(Some(&t), &mut g, &header(2, 3, 1_000, 1_000 + ten_s), 1_000),
            Receipt::Refused(Reject::FutureTimestamp)
        );
        assert_eq!(
            honest(Some(&t), &mut g, &header(2, 3, 1, 1_000), 1_000),
            Receipt::Use
        );
        // Within the tolerance (a producer a little ahead of the clock read) it is used.
        let t_ok = 1_000 + aerograsp_samples::FUTURE_TOLERANCE_NS;
        assert_eq!(
            honest(Some(&t), &mut g, &header(2, 3, 2, t_ok), 1_000),
            Receipt::Use
        );
    }

    #[test]
    fn producers_outside_the_table_are_foreign_and_standbys_are_only_skipped() {
        let t = table();
        let mut g = SequenceGuard::default();
        let foreign = Receipt::Refused(Reject::ForeignPublisher);
        assert_eq!(honest(Some(&t), &mut g, &header(16, 1, 1, 10), 10), foreign);
        assert_eq!(
            honest(Some(&t), &mut g, &header(u32::MAX, 1, 1, 10), 10),
            foreign
        );
        // An empty slot's generation is 0: claiming it is claiming nobody.
        assert_eq!(honest(Some(&t), &mut g, &header(9, 0, 1, 10), 10), foreign);
        assert_eq!(
            honest(Some(&t), &mut g, &header(5, 6, 1, 10), 10),
            Receipt::NotInControl
        );
        // Without a table (started by hand) nothing is foreign.
        assert_eq!(
            honest(None, &mut g, &header(16, 1, 1, 10), 10),
            Receipt::Use
        );
    }

    #[test]
    fn a_process_claiming_another_generation_is_foreign_whatever_its_header_says() {
        let t = table();
        let mut g = SequenceGuard::default();
        let foreign = Receipt::Refused(Reject::ForeignPublisher);
        // The header of slot 2's generation in control, from process 999.
        assert_eq!(
            receive(Some(&t), &mut g, &header(2, 3, 1, 10), 999, 10),
            foreign
        );
        // ... of its standby: refused too, not merely skipped.
        assert_eq!(
            receive(Some(&t), &mut g, &header(5, 6, 1, 10), 999, 10),
            foreign
        );
        // ... from the standby's own process (a real process claiming another's generation).
        assert_eq!(
            receive(Some(&t), &mut g, &header(5, 4, 1, 10), pid(5, 6), 10),
            foreign
        );
        // The impostor moved nothing: the real producer's first sample is used.
        assert_eq!(
            honest(Some(&t), &mut g, &header(2, 3, 1, 10), 10),
            Receipt::Use
        );
        // A generation in control the table does not list is nobody's.
        let mut unlisted = t;
        unlisted.clear_identity(2, 3);
        assert_eq!(
            receive(Some(&unlisted), &mut g, &header(2, 3, 2, 10), pid(2, 3), 10),
            foreign
        );
        // An unlisted generation not in control (gone, or not started yet) is only skipped.
        assert_eq!(
            receive(Some(&t), &mut g, &header(2, 9, 1, 10), 999, 10),
            Receipt::NotInControl
        );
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
