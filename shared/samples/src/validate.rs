//! Consumer-side validation of samples: finite, in range, fresh. Rejects are counted, never acted on.

use crate::*;

/// Why a sample was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reject {
    NotFinite,
    OutOfRange,
    Stale,
    NeverWritten,
    /// From a publisher the supervisor did not assign to the topic and generation (or one
    /// claiming a producer or generation outside the table).
    ForeignPublisher,
    /// `t_sample` more than [`FUTURE_TOLERANCE_NS`] ahead of the consumer's clock.
    FutureTimestamp,
    /// A sequence number not above the producer's last accepted one (a replay).
    SequenceRegress,
}

/// How far ahead of the consumer's clock a sample's `t_sample` may be. Honest producers stamp
/// with the same clock no later than they publish (CLOCK_MONOTONIC, or the lockstep tick), so
/// this is only headroom; a sample beyond it would never look stale.
pub const FUTURE_TOLERANCE_NS: u64 = 1_000_000;

/// Counts of refused samples by reason. Fixed layout: heartbeats carry it to the supervisor.
#[repr(C)]
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    Eq,
    ZeroCopySend,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[type_name("aerograsp::RejectCounters")]
pub struct RejectCounters {
    pub not_finite: u64,
    pub out_of_range: u64,
    pub stale: u64,
    pub never_written: u64,
    pub foreign_publisher: u64,
    pub future_timestamp: u64,
    pub sequence_regress: u64,
}

impl RejectCounters {
    pub fn count(&mut self, r: Reject) {
        match r {
            Reject::NotFinite => self.not_finite += 1,
            Reject::OutOfRange => self.out_of_range += 1,
            Reject::Stale => self.stale += 1,
            Reject::NeverWritten => self.never_written += 1,
            Reject::ForeignPublisher => self.foreign_publisher += 1,
            Reject::FutureTimestamp => self.future_timestamp += 1,
            Reject::SequenceRegress => self.sequence_regress += 1,
        }
    }
    pub fn total(&self) -> u64 {
        self.by_reason().iter().map(|(_, n)| n).sum()
    }

    /// `by_reason` as a map (for the summary and `status`; allocates, never on a cycle).
    pub fn to_map(&self) -> std::collections::BTreeMap<String, u64> {
        self.by_reason()
            .iter()
            .map(|(k, n)| (k.to_string(), *n))
            .collect()
    }

    /// Every reason with its count, by the names the summary and `status --json` use.
    pub fn by_reason(&self) -> [(&'static str, u64); 7] {
        [
            ("not_finite", self.not_finite),
            ("out_of_range", self.out_of_range),
            ("stale", self.stale),
            ("never_written", self.never_written),
            ("foreign_publisher", self.foreign_publisher),
            ("future_timestamp", self.future_timestamp),
            ("sequence_regress", self.sequence_regress),
        ]
    }
}

/// Whether a sample stamped `t_sample_ns` is more than [`FUTURE_TOLERANCE_NS`] ahead of the
/// consumer's clock `now_ns` (judged when it is received, against the clock read then).
pub fn from_the_future(t_sample_ns: u64, now_ns: u64) -> bool {
    t_sample_ns > now_ns.saturating_add(FUTURE_TOLERANCE_NS)
}

/// Content checks of one sample; freshness is checked against the consumer's clock.
pub trait Validate: HasHeader {
    /// Checks of the payload itself (finite values, physical ranges).
    fn check_content(&self) -> Result<(), Reject>;

    /// Full check: written, content valid, and `t_sample` no older than `max_age_ns` at `now_ns`.
    fn validate(&self, now_ns: u64, max_age_ns: u64) -> Result<(), Reject> {
        let h = self.header();
        if h.sequence == 0 {
            return Err(Reject::NeverWritten);
        }
        self.check_content()?;
        if now_ns > h.t_sample_ns && now_ns - h.t_sample_ns > max_age_ns {
            return Err(Reject::Stale);
        }
        Ok(())
    }
}

fn finite(v: &[f64]) -> Result<(), Reject> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(Reject::NotFinite)
    }
}

fn within(v: &[f64], limit: f64) -> Result<(), Reject> {
    if v.iter().all(|x| x.abs() <= limit) {
        Ok(())
    } else {
        Err(Reject::OutOfRange)
    }
}

fn unit_quat(q: &[f64; 4]) -> Result<(), Reject> {
    if quat_is_unit(q) {
        Ok(())
    } else {
        Err(Reject::OutOfRange)
    }
}

// Range limits are generous physical bounds: beyond them a sensor or producer is broken.
const MAX_POSITION_M: f64 = 1.0e4;
const MAX_VELOCITY_MPS: f64 = 200.0;
const MAX_RATE_RADPS: f64 = 50.0;
const MAX_ACCEL_MPS2: f64 = 500.0;
const MAX_ROTOR_RADPS: f64 = 5000.0;
const MAX_THRUST_N: f64 = 1.0e4;

impl Validate for ImuSample {
    fn check_content(&self) -> Result<(), Reject> {
        finite(&self.specific_force_mps2)?;
        finite(&self.body_rate_radps)?;
        within(&self.specific_force_mps2, MAX_ACCEL_MPS2)?;
        within(&self.body_rate_radps, MAX_RATE_RADPS)
    }
}

impl Validate for MocapPose {
    fn check_content(&self) -> Result<(), Reject> {
        finite(&self.position_m)?;
        finite(&self.attitude_wxyz)?;
        within(&self.position_m, MAX_POSITION_M)?;
        unit_quat(&self.attitude_wxyz)
    }
}

impl Validate for JointState {
    fn check_content(&self) -> Result<(), Reject> {
        finite(&self.position_rad)?;
        finite(&self.velocity_radps)?;
        finite(&[self.gripper_opening_m])?;
        within(&self.position_rad, 2.0 * core::f64::consts::PI)?;
        within(&self.velocity_radps, MAX_RATE_RADPS)
    }
}

impl Validate for VehicleState {
    fn check_content(&self) -> Result<(), Reject> {
        finite(&self.position_m)?;
        finite(&self.velocity_mps)?;
        finite(&self.attitude_wxyz)?;
        finite(&self.body_rate_radps)?;
        finite(&self.euler_rad)?;
        finite(&self.euler_rate_radps)?;
        within(&self.position_m, MAX_POSITION_M)?;
        within(&self.velocity_mps, MAX_VELOCITY_MPS)?;
        within(&self.body_rate_radps, MAX_RATE_RADPS)?;
        unit_quat(&self.attitude_wxyz)
    }
}

impl Validate for AttitudeSetpoint {
    fn check_content(&self) -> Result<(), Reject> {
        finite(&[self.thrust_n])?;
        finite(&self.euler_d_rad)?;
        finite(&self.nu1_mps2)?;
        if !(0.0..=MAX_THRUST_N).contains(&self.thrust_n) {
            return Err(Reject::OutOfRange);
        }
        within(&self.euler_d_rad, core::f64::consts::PI + 1e-9)
    }
}

impl Validate for RotorCommand {
    fn check_content(&self) -> Result<(), Reject> {
        finite(&self.rotor_speed_radps)?;
        finite(&self.nu2_radps2)?;
        if self
            .rotor_speed_radps
            .iter()
            .all(|w| (0.0..=MAX_ROTOR_RADPS).contains(w))
        {
            Ok(())
        } else {
            Err(Reject::OutOfRange)
        }
    }
}

impl Validate for JointCommand {
    fn check_content(&self) -> Result<(), Reject> {
        finite(&self.velocity_radps)?;
        within(&self.velocity_radps, MAX_RATE_RADPS)
    }
}

impl Validate for TargetPose {
    fn check_content(&self) -> Result<(), Reject> {
        finite(&self.position_m)?;
        within(&self.position_m, MAX_POSITION_M)
    }
}

impl Validate for ArmStatus {
    fn check_content(&self) -> Result<(), Reject> {
        finite(&self.com_offset_m)?;
        within(&self.com_offset_m, 1.0)
    }
}

impl Validate for DisturbanceEstimate {
    fn check_content(&self) -> Result<(), Reject> {
        finite(&self.nu1_af_mps2)?;
        finite(&self.nu2_af_radps2)?;
        within(&self.nu1_af_mps2, MAX_ACCEL_MPS2)?;
        within(&self.nu2_af_radps2, 1.0e4)
    }
}

impl Validate for GroundTruth {
    fn check_content(&self) -> Result<(), Reject> {
        finite(&self.position_m)?;
        finite(&self.attitude_wxyz)?;
        Ok(())
    }
}

impl Validate for ControllerHandover {
    fn check_content(&self) -> Result<(), Reject> {
        finite(&[self.af_weight])?;
        finite(&self.nu_offset)?;
        finite(&self.nu_applied)?;
        finite(&self.last_output)?;
        if !(0.0..=1.0).contains(&self.af_weight) {
            return Err(Reject::OutOfRange);
        }
        within(&self.nu_offset, MAX_ACCEL_MPS2)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn written<T: HasHeader + Default>(t_sample_ns: u64) -> T {
        let mut s = T::default();
        s.header_mut().sequence = 1;
        s.header_mut().t_sample_ns = t_sample_ns;
        s
    }

    #[test]
    fn never_written_is_rejected() {
        let s = ImuSample::default();
        assert_eq!(s.validate(0, 1_000), Err(Reject::NeverWritten));
    }

    #[test]
    fn nan_is_rejected_before_it_is_used() {
        let mut s: ImuSample = written(10);
        s.body_rate_radps[1] = f64::NAN;
        assert_eq!(s.validate(10, 1_000), Err(Reject::NotFinite));
        let mut c: RotorCommand = written(10);
        c.rotor_speed_radps[0] = f64::INFINITY;
        assert_eq!(c.validate(10, 1_000), Err(Reject::NotFinite));
    }

    #[test]
    fn out_of_range_and_stale() {
        let mut s: VehicleState = written(0);
        s.attitude_wxyz = [1.0, 0.0, 0.0, 0.0];
        assert_eq!(s.validate(5_000, 10_000), Ok(()));
        assert_eq!(s.validate(20_000, 10_000), Err(Reject::Stale));
        s.attitude_wxyz = [2.0, 0.0, 0.0, 0.0];
        assert_eq!(s.validate(5_000, 10_000), Err(Reject::OutOfRange));
        let mut c: RotorCommand = written(0);
        c.rotor_speed_radps[3] = -1.0;
        assert_eq!(c.check_content(), Err(Reject::OutOfRange));
    }

    #[test]
    fn a_sample_from_the_future_is_rejected_beyond_the_tolerance_only() {
        let now = 10_000_000;
        assert!(!from_the_future(now, now));
        assert!(!from_the_future(now + FUTURE_TOLERANCE_NS, now));
        assert!(from_the_future(now + FUTURE_TOLERANCE_NS + 1, now));
        // Ten seconds ahead validates (it is never stale), so only this check keeps it out.
        let s: ImuSample = written(10_000_000_000);
        assert_eq!(s.validate(0, 1_000), Ok(()));
        assert!(from_the_future(s.header().t_sample_ns, 0));
        assert!(!from_the_future(u64::MAX, u64::MAX));
    }

    #[test]
    fn counters_add_up() {
        let mut c = RejectCounters::default();
        c.count(Reject::Stale);
        c.count(Reject::NotFinite);
        c.count(Reject::NotFinite);
        assert_eq!(c.total(), 3);
        assert_eq!(c.not_finite, 2);
        c.count(Reject::ForeignPublisher);
        c.count(Reject::FutureTimestamp);
        c.count(Reject::SequenceRegress);
        assert_eq!(c.total(), 6);
        // Each reason lands in exactly one named entry (total is the entries' sum).
        for r in [
            Reject::NotFinite,
            Reject::OutOfRange,
            Reject::Stale,
            Reject::NeverWritten,
            Reject::ForeignPublisher,
            Reject::FutureTimestamp,
            Reject::SequenceRegress,
        ] {
            let mut one = RejectCounters::default();
            one.count(r);
            let hits: Vec<_> = one
                .by_reason()
                .into_iter()
                .filter(|(_, n)| *n == 1)
                .collect();
            assert_eq!(hits.len(), 1, "{r:?}");
        }
    }
}
