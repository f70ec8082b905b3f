//! The error-state Kalman filter: IMU prediction, delayed pose fusion with re-propagation of the
//! buffered IMU samples, χ² gating, counters, and snapshot/restore for hot-swap handover.

use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::history::{History, HistoryEntry};
use crate::kinematics::{
    all_finite, apply_pose_update, initial_covariance, pose_innovation, propagate, reinflate_pose,
    ErrorCovariance, ImuSample, Nominal, PoseNoise, ProcessNoise, IBA, IP, ITH,
};
use crate::{EskfConfig, EstimationError};

/// Poses stamped slightly after the newest IMU sample are held in this many slots until the IMU
/// catches up (the two streams arrive independently, so this is normal at low latency).
pub const PENDING_CAPACITY: usize = 4;

/// How far ahead of the newest IMU sample a pose may be stamped and still be held for later;
/// anything further ahead points at a clock fault and is refused as [`FuseOutcome::FromFuture`].
pub const MAX_DEFER_NS: u64 = 20_000_000;

/// After this many consecutive gate rejections the filter concludes that it, not the motion
/// capture, is wrong, and re-seeds position and attitude from the next rejected pose. Without
/// this a diverged filter would reject every measurement forever.
pub const GATE_LOCKOUT_REJECTIONS: u32 = 50;

/// Largest time step between two IMU samples the filter integrates. A jump beyond it, forward or
/// back (a stalled estimator, a sample stamped far in the future, the samples after such a
/// one), re-seeds the filter at the new sample's time from its current state with the initial
/// covariance, so the next poses correct it. Without this one sample 10 s ahead made every
/// later one "not increasing": the filter froze while its output still looked fresh.
pub const MAX_IMU_STEP_NS: u64 = 1_000_000_000;

/// Largest deviation from unit norm accepted for an incoming quaternion before renormalising.
const QUATERNION_NORM_TOLERANCE: f64 = 1.0e-3;

/// Navigation solution at the newest IMU sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NavState {
    /// Time of the newest integrated IMU sample, ns.
    pub t_ns: u64,
    /// Position of the body reference point in NED, m.
    pub position_m: Vector3<f64>,
    /// Velocity in NED, m/s.
    pub velocity_mps: Vector3<f64>,
    /// Body → world rotation.
    pub attitude: UnitQuaternion<f64>,
    /// Newest gyro sample with the estimated bias removed, body frame, rad/s.
    pub body_rate_radps: Vector3<f64>,
    pub accel_bias: Vector3<f64>,
    pub gyro_bias: Vector3<f64>,
    /// One-sigma position uncertainty per world axis, m.
    pub position_std_m: Vector3<f64>,
    /// One-sigma attitude uncertainty per body axis, rad.
    pub attitude_std_rad: Vector3<f64>,
}

impl NavState {
    /// What [`Eskf::state`] reports before initialisation: zeros with infinite uncertainty, so a
    /// consumer that checks the standard deviations cannot mistake it for a fix.
    const UNINITIALISED: Self = Self {
        t_ns: 0,
        position_m: Vector3::new(0.0, 0.0, 0.0),
        velocity_mps: Vector3::new(0.0, 0.0, 0.0),
        attitude: Nominal::ZERO.attitude,
        body_rate_radps: Vector3::new(0.0, 0.0, 0.0),
        accel_bias: Vector3::new(0.0, 0.0, 0.0),
        gyro_bias: Vector3::new(0.0, 0.0, 0.0),
        position_std_m: Vector3::new(f64::INFINITY, f64::INFINITY, f64::INFINITY),
        attitude_std_rad: Vector3::new(f64::INFINITY, f64::INFINITY, f64::INFINITY),
    };
}

/// What happened to a pose handed to [`Eskf::fuse_pose`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FuseOutcome {
    /// Fused at its sample time; the state has been re-propagated to now.
    Fused,
    /// Older than the history buffer, or not after the last fused pose (fusing it would discard
    /// that pose's correction when re-propagating).
    TooOld,
    /// Failed the innovation χ² gate; `nis` is the normalised innovation squared (6 dof).
    RejectedByGate { nis: f64 },
    /// Stamped more than [`MAX_DEFER_NS`] after the newest IMU sample (or every pending slot is
    /// taken).
    FromFuture,
    /// Stamped after the newest IMU sample but within [`MAX_DEFER_NS`]: held, and fused by the
    /// first [`Eskf::predict`] that reaches its time (the result then shows in the counters).
    Deferred,
    /// [`Eskf::initialise`] has not been called yet.
    NotInitialised,
    /// Non-finite position or a quaternion far from unit norm.
    InvalidInput,
}

/// Lifetime counters, for the service's statistics.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FilterCounters {
    pub imu_steps: u64,
    /// IMU samples dropped: non-finite, or not later than the previous sample.
    pub imu_rejected: u64,
    pub poses_fused: u64,
    pub poses_gated: u64,
    pub poses_too_old: u64,
    pub poses_from_future: u64,
    /// Poses held for a later IMU sample (each is later also counted as fused, gated or too old).
    pub poses_deferred: u64,
    pub poses_invalid: u64,
    pub poses_before_init: u64,
    /// Times the gate lock-out re-seeded position and attitude from a pose.
    pub gate_resets: u64,
    /// Times an IMU sample more than [`MAX_IMU_STEP_NS`] from the newest re-seeded the filter.
    #[serde(default)]
    pub time_jumps: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
struct PendingPose {
    t_sample_ns: u64,
    position_m: Vector3<f64>,
    attitude: UnitQuaternion<f64>,
}

/// Error-state Kalman filter for IMU + delayed motion-capture pose.
#[derive(Debug, Clone)]
pub struct Eskf {
    config: EskfConfig,
    process_noise: ProcessNoise,
    pose_noise: PoseNoise,
    history: History,
    initialised: bool,
    /// Whether an IMU sample has been integrated since `initialise` (the initial entry borrows the
    /// first sample, since no sample exists at the initialisation instant).
    imu_seen: bool,
    last_fused_t_ns: Option<u64>,
    consecutive_gate_rejections: u32,
    pending: [Option<PendingPose>; PENDING_CAPACITY],
    /// IMU samples received before initialisation, replayed from the initialising pose's time
    /// (the first pose is always late, so the samples since it was taken already arrived).
    pre_init: [Option<(u64, ImuSample)>; PRE_INIT_CAPACITY],
    counters: FilterCounters,
}

/// IMU samples kept before initialisation (128 ms at 500 Hz: longer than any mocap latency).
pub const PRE_INIT_CAPACITY: usize = 64;

/// Accepts a quaternion that is finite and close to unit norm, renormalising it only when it is
/// measurably off (so a value that round-trips through a snapshot stays bit-identical).
fn normalised(attitude: &UnitQuaternion<f64>) -> Option<UnitQuaternion<f64>> {
    let q = attitude.quaternion();
    let deviation = (q.norm() - 1.0).abs();
    if !q.coords.iter().all(|c| c.is_finite()) || deviation > QUATERNION_NORM_TOLERANCE {
        None
    } else if deviation > 1.0e-12 {
        Some(UnitQuaternion::new_normalize(*q))
    } else {
        Some(*attitude)
    }
}

fn seconds(dt_ns: u64) -> f64 {
    dt_ns as f64 * 1.0e-9
}

impl Eskf {
    /// Validates the config and allocates the history buffer (the only allocation the filter
    /// makes outside `snapshot`).
    pub fn new(config: EskfConfig) -> Result<Self, EstimationError> {
        config.validate()?;
        Ok(Self {
            process_noise: ProcessNoise::from_config(&config),
            pose_noise: PoseNoise::from_config(&config),
            history: History::with_capacity(config.history_len),
            config,
            initialised: false,
            imu_seen: false,
            last_fused_t_ns: None,
            consecutive_gate_rejections: 0,
            pending: [None; PENDING_CAPACITY],
            pre_init: [None; PRE_INIT_CAPACITY],
            counters: FilterCounters::default(),
        })
    }

    /// Starts (or restarts) the filter at rest from a pose, typically the first mocap pose.
    /// A non-finite pose is counted as invalid and leaves the filter as it was.
    pub fn initialise(
        &mut self,
        t_ns: u64,
        position_m: Vector3<f64>,
        attitude: UnitQuaternion<f64>,
    ) {
        self.initialise_with_velocity(t_ns, position_m, Vector3::zeros(), attitude);
    }

    /// Like [`Eskf::initialise`] but with a known velocity (e.g. a restart in flight).
    pub fn initialise_with_velocity(
        &mut self,
        t_ns: u64,
        position_m: Vector3<f64>,
        velocity_mps: Vector3<f64>,
        attitude: UnitQuaternion<f64>,
    ) {
        let Some(attitude) = normalised(&attitude) else {
            self.counters.poses_invalid += 1;
            return;
        };
        if !all_finite(&position_m) || !all_finite(&velocity_mps) {
            self.counters.poses_invalid += 1;
            return;
        }
        self.history.clear();
        self.history.push(HistoryEntry {
            t_ns,
            imu: ImuSample::ZERO,
            nominal: Nominal {
                position_m,
                velocity_mps,
                attitude,
                ..Nominal::ZERO
            },
            cov: initial_covariance(&self.config),
        });
        self.initialised = true;
        self.imu_seen = false;
        // The initialising pose is the first "fused" one: nothing at or before it can be used.
        self.last_fused_t_ns = Some(t_ns);
        self.consecutive_gate_rejections = 0;
        self.pending = [None; PENDING_CAPACITY];
        // Catch up with the IMU samples taken after the initialising pose.
        let early = self.pre_init;
        self.pre_init = [None; PRE_INIT_CAPACITY];
        for (t, imu) in early.iter().flatten() {
            if *t > t_ns {
                self.predict(*t, imu.specific_force_mps2, imu.gyro_radps);
            }
        }
    }

    pub fn is_initialised(&self) -> bool {
        self.initialised
    }

    pub fn config(&self) -> &EskfConfig {
        &self.config
    }

    /// IMU step: integrates from the previous sample to this one (trapezoidal), stores the step
    /// for latency compensation, then fuses any held pose whose time has now been reached.
    /// Non-finite or non-increasing samples are counted and dropped; before initialisation
    /// samples are kept (up to `PRE_INIT_CAPACITY`) and replayed by `initialise`.
    pub fn predict(
        &mut self,
        t_ns: u64,
        specific_force_body: Vector3<f64>,
        gyro_body: Vector3<f64>,
    ) {
        let sample = ImuSample {
            specific_force_mps2: specific_force_body,
            gyro_radps: gyro_body,
        };
        if !sample.is_finite() {
            self.counters.imu_rejected += 1;
            return;
        }
        if !self.initialised {
            // Oldest first; the oldest is dropped when full.
            if self.pre_init[PRE_INIT_CAPACITY - 1].is_some() {
                self.pre_init.copy_within(1.., 0);
                self.pre_init[PRE_INIT_CAPACITY - 1] = None;
            }
            if let Some(slot) = self.pre_init.iter_mut().find(|s| s.is_none()) {
                *slot = Some((t_ns, sample));
            }
            return;
        }
        let Some(latest) = self.history.latest_mut() else {
            return;
        };
        if t_ns.abs_diff(latest.t_ns) > MAX_IMU_STEP_NS {
            self.reseed_at(t_ns, sample);
            return;
        }
        if t_ns <= latest.t_ns {
            self.counters.imu_rejected += 1;
            return;
        }
        if !self.imu_seen {
            latest.imu = sample;
        }
        let from = *latest;
        let dt_s = seconds(t_ns - from.t_ns);
        let (nominal, cov) = propagate(
            &from.nominal,
            &from.cov,
            &from.imu,
            &sample,
            dt_s,
            dt_s,
            &self.process_noise,
        );
        self.history.push(HistoryEntry {
            t_ns,
            imu: sample,
            nominal,
            cov,
        });
        self.imu_seen = true;
        self.counters.imu_steps += 1;
        self.fuse_due_pending(t_ns);
    }

    /// Restart the history at `t_ns` from the newest state (position, velocity, attitude and
    /// biases kept, covariance back to the initial one): nothing is integrated across a time
    /// jump, and poses before it (no longer in the history) are too old.
    fn reseed_at(&mut self, t_ns: u64, sample: ImuSample) {
        let Some(latest) = self.history.latest().copied() else {
            return;
        };
        self.history.clear();
        self.history.push(HistoryEntry {
            t_ns,
            imu: sample,
            nominal: latest.nominal,
            cov: initial_covariance(&self.config),
        });
        self.imu_seen = true;
        self.last_fused_t_ns = Some(t_ns);
        self.consecutive_gate_rejections = 0;
        self.pending = [None; PENDING_CAPACITY];
        self.counters.time_jumps += 1;
    }

    /// Fuses a motion-capture pose taken at `t_sample_ns` (which may be up to the history length
    /// in the past): corrects the stored state at that time and re-propagates to now.
    pub fn fuse_pose(
        &mut self,
        t_sample_ns: u64,
        position_m: Vector3<f64>,
        attitude: UnitQuaternion<f64>,
    ) -> FuseOutcome {
        let Some(attitude) = normalised(&attitude).filter(|_| all_finite(&position_m)) else {
            self.counters.poses_invalid += 1;
            return FuseOutcome::InvalidInput;
        };
        if !self.initialised {
            self.counters.poses_before_init += 1;
            return FuseOutcome::NotInitialised;
        }
        let Some(latest_t_ns) = self.history.latest().map(|e| e.t_ns) else {
            self.counters.poses_before_init += 1;
            return FuseOutcome::NotInitialised;
        };
        if t_sample_ns > latest_t_ns {
            let free = self.pending.iter_mut().find(|slot| slot.is_none());
            return match free {
                Some(slot) if t_sample_ns - latest_t_ns <= MAX_DEFER_NS => {
                    *slot = Some(PendingPose {
                        t_sample_ns,
                        position_m,
                        attitude,
                    });
                    self.counters.poses_deferred += 1;
                    FuseOutcome::Deferred
                }
                _ => {
                    self.counters.poses_from_future += 1;
                    FuseOutcome::FromFuture
                }
            };
        }
        self.fuse_in_history(t_sample_ns, &position_m, &attitude)
    }

    fn fuse_due_pending(&mut self, now_ns: u64) {
        // Oldest first, so held poses keep their order.
        while let Some(index) = self
            .pending
            .iter()
            .enumerate()
            .filter_map(|(i, p)| {
                p.filter(|p| p.t_sample_ns <= now_ns)
                    .map(|p| (i, p.t_sample_ns))
            })
            .min_by_key(|&(_, t)| t)
            .map(|(i, _)| i)
        {
            if let Some(pose) = self.pending[index].take() {
                self.fuse_in_history(pose.t_sample_ns, &pose.position_m, &pose.attitude);
            }
        }
    }

    fn too_old(&mut self) -> FuseOutcome {
        self.counters.poses_too_old += 1;
        FuseOutcome::TooOld
    }

    /// Core of the delayed update; `t_sample_ns` is known not to be after the newest IMU sample.
    fn fuse_in_history(
        &mut self,
        t_sample_ns: u64,
        position_m: &Vector3<f64>,
        attitude: &UnitQuaternion<f64>,
    ) -> FuseOutcome {
        let last_fused = self.last_fused_t_ns.unwrap_or(0);
        if self.last_fused_t_ns.is_some() && t_sample_ns <= last_fused {
            return self.too_old();
        }
        let Some(k) = self.history.index_at_or_before(t_sample_ns) else {
            return self.too_old();
        };
        let Some(&at_k) = self.history.get(k) else {
            return self.too_old();
        };
        // The last pose was fused inside the interval after `at_k`; `at_k` does not contain that
        // correction, so re-propagating from it would silently undo it.
        if self.last_fused_t_ns.is_some() && at_k.t_ns < last_fused {
            return self.too_old();
        }

        // State at the exact sample time: the stored step itself, or a partial IMU step into the
        // following interval with the IMU value interpolated at the pose time.
        let mut split = None;
        let (prior, prior_cov) = if at_k.t_ns == t_sample_ns {
            (at_k.nominal, at_k.cov)
        } else {
            let Some(&next) = self.history.get(k + 1) else {
                return self.too_old();
            };
            let interval_s = seconds(next.t_ns - at_k.t_ns);
            let before_s = seconds(t_sample_ns - at_k.t_ns);
            let imu_at_sample = at_k.imu.lerp(&next.imu, before_s / interval_s);
            split = Some((imu_at_sample, next, interval_s));
            propagate(
                &at_k.nominal,
                &at_k.cov,
                &at_k.imu,
                &imu_at_sample,
                before_s,
                interval_s,
                &self.process_noise,
            )
        };

        let Some(innovation) =
            pose_innovation(&prior, &prior_cov, position_m, attitude, &self.pose_noise)
        else {
            // S not positive definite: there is no meaningful gate value, so the pose cannot pass.
            self.counters.poses_gated += 1;
            return FuseOutcome::RejectedByGate { nis: f64::INFINITY };
        };
        let gate = self.config.innovation_gate_sigma * self.config.innovation_gate_sigma;
        let (posterior, posterior_cov) = if innovation.nis > gate {
            self.consecutive_gate_rejections += 1;
            if self.consecutive_gate_rejections < GATE_LOCKOUT_REJECTIONS {
                self.counters.poses_gated += 1;
                return FuseOutcome::RejectedByGate {
                    nis: innovation.nis,
                };
            }
            self.counters.gate_resets += 1;
            let reseeded = Nominal {
                position_m: *position_m,
                attitude: *attitude,
                ..prior
            };
            (reseeded, reinflate_pose(&prior_cov, &self.config))
        } else {
            apply_pose_update(&prior, &prior_cov, &innovation, &self.pose_noise)
        };
        self.consecutive_gate_rejections = 0;

        let first_rewritten = match split {
            None => {
                if let Some(entry) = self.history.get_mut(k) {
                    entry.nominal = posterior;
                    entry.cov = posterior_cov;
                }
                k
            }
            Some((imu_at_sample, next, interval_s)) => {
                let (nominal, cov) = propagate(
                    &posterior,
                    &posterior_cov,
                    &imu_at_sample,
                    &next.imu,
                    seconds(next.t_ns - t_sample_ns),
                    interval_s,
                    &self.process_noise,
                );
                if let Some(entry) = self.history.get_mut(k + 1) {
                    entry.nominal = nominal;
                    entry.cov = cov;
                }
                k + 1
            }
        };
        self.repropagate_after(first_rewritten);
        self.last_fused_t_ns = Some(t_sample_ns);
        self.counters.poses_fused += 1;
        FuseOutcome::Fused
    }

    /// Re-runs the stored IMU samples after logical index `from` so every later entry reflects
    /// the correction made at or before it.
    fn repropagate_after(&mut self, from: usize) {
        for j in from + 1..self.history.len() {
            let (Some(&prev), Some(&current)) = (self.history.get(j - 1), self.history.get(j))
            else {
                return;
            };
            let dt_s = seconds(current.t_ns - prev.t_ns);
            let (nominal, cov) = propagate(
                &prev.nominal,
                &prev.cov,
                &prev.imu,
                &current.imu,
                dt_s,
                dt_s,
                &self.process_noise,
            );
            if let Some(entry) = self.history.get_mut(j) {
                entry.nominal = nominal;
                entry.cov = cov;
            }
        }
    }

    /// Navigation solution at the newest IMU sample.
    pub fn state(&self) -> NavState {
        let Some(entry) = self.history.latest().filter(|_| self.initialised) else {
            return NavState::UNINITIALISED;
        };
        let n = &entry.nominal;
        let std3 = |start: usize| {
            Vector3::from_fn(|i, _| entry.cov[(start + i, start + i)].max(0.0).sqrt())
        };
        NavState {
            t_ns: entry.t_ns,
            position_m: n.position_m,
            velocity_mps: n.velocity_mps,
            attitude: n.attitude,
            body_rate_radps: if self.imu_seen {
                entry.imu.gyro_radps - n.gyro_bias
            } else {
                Vector3::zeros()
            },
            accel_bias: n.accel_bias,
            gyro_bias: n.gyro_bias,
            position_std_m: std3(IP),
            attitude_std_rad: std3(ITH),
        }
    }

    /// Full 15×15 error-state covariance at the newest IMU sample (order δp, δv, δθ, δb_a, δb_g).
    pub fn covariance(&self) -> Option<ErrorCovariance> {
        self.history
            .latest()
            .filter(|_| self.initialised)
            .map(|e| e.cov)
    }

    /// One-sigma accelerometer-bias uncertainty, m/s².
    pub fn accel_bias_std(&self) -> Option<Vector3<f64>> {
        self.covariance()
            .map(|p| Vector3::from_fn(|i, _| p[(IBA + i, IBA + i)].max(0.0).sqrt()))
    }

    /// Poses not fused for any reason (gate, too old, from the future, invalid, before
    /// initialisation); [`Eskf::counters`] has the breakdown.
    pub fn rejected_count(&self) -> u64 {
        let c = &self.counters;
        c.poses_gated
            + c.poses_too_old
            + c.poses_from_future
            + c.poses_invalid
            + c.poses_before_init
    }

    pub fn counters(&self) -> FilterCounters {
        self.counters
    }

    /// Copies the complete filter (config, history buffer, held poses, counters) into a
    /// serialisable value. Allocates: meant for handover, not for the loop.
    pub fn snapshot(&self) -> EskfSnapshot {
        EskfSnapshot {
            config: self.config.clone(),
            initialised: self.initialised,
            imu_seen: self.imu_seen,
            history: self.history.iter().copied().collect(),
            pending: self.pending.iter().flatten().copied().collect(),
            last_fused_t_ns: self.last_fused_t_ns,
            consecutive_gate_rejections: self.consecutive_gate_rejections,
            counters: self.counters,
        }
    }

    /// Rebuilds a filter from a snapshot, checking it is internally consistent, so that a new
    /// process generation continues exactly where the old one stopped.
    pub fn restore(snapshot: EskfSnapshot) -> Result<Self, EstimationError> {
        let mut filter = Self::new(snapshot.config)?;
        if snapshot.history.len() > filter.history.capacity() {
            return Err(EstimationError::InvalidSnapshot(
                "history longer than history_len",
            ));
        }
        if snapshot.initialised == snapshot.history.is_empty() {
            return Err(EstimationError::InvalidSnapshot(
                "history must be non-empty exactly when initialised",
            ));
        }
        if snapshot.pending.len() > PENDING_CAPACITY {
            return Err(EstimationError::InvalidSnapshot("too many pending poses"));
        }
        let mut previous_t_ns = None;
        for entry in &snapshot.history {
            if previous_t_ns.is_some_and(|t| entry.t_ns <= t) {
                return Err(EstimationError::InvalidSnapshot(
                    "history times not strictly increasing",
                ));
            }
            previous_t_ns = Some(entry.t_ns);
            let attitude = normalised(&entry.nominal.attitude).ok_or(
                EstimationError::InvalidSnapshot("history attitude not a unit quaternion"),
            )?;
            if !entry.nominal.is_finite()
                || !entry.imu.is_finite()
                || !entry.cov.iter().all(|c| c.is_finite())
            {
                return Err(EstimationError::InvalidSnapshot("non-finite history entry"));
            }
            let mut entry = *entry;
            entry.nominal.attitude = attitude;
            filter.history.push(entry);
        }
        for (slot, pose) in filter.pending.iter_mut().zip(&snapshot.pending) {
            let attitude = normalised(&pose.attitude)
                .filter(|_| all_finite(&pose.position_m))
                .ok_or(EstimationError::InvalidSnapshot("invalid pending pose"))?;
            *slot = Some(PendingPose { attitude, ..*pose });
        }
        filter.initialised = snapshot.initialised;
        filter.imu_seen = snapshot.imu_seen;
        filter.last_fused_t_ns = snapshot.last_fused_t_ns;
        filter.consecutive_gate_rejections = snapshot.consecutive_gate_rejections;
        filter.counters = snapshot.counters;
        Ok(filter)
    }
}

/// Serialisable copy of a whole [`Eskf`], produced by [`Eskf::snapshot`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EskfSnapshot {
    config: EskfConfig,
    initialised: bool,
    imu_seen: bool,
    history: Vec<HistoryEntry>,
    pending: Vec<PendingPose>,
    last_fused_t_ns: Option<u64>,
    consecutive_gate_rejections: u32,
    counters: FilterCounters,
}

impl EskfSnapshot {
    /// Time of the newest IMU step held, if any.
    pub fn t_ns(&self) -> Option<u64> {
        self.history.last().map(|e| e.t_ns)
    }
}
