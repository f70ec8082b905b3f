//! A periodic service: arguments from the supervisor, start-up (config, scheduling, bus), the
//! loop under either clock, heartbeats, and the final counters written on exit.
//!
//! Lockstep protocol (PX4 SITL style, deterministic): plant-sim is the clock master. At each
//! physics tick it runs its own step, publishes `sim_clock`, then wakes every process due at that
//! tick *in ensemble-file order* by passing it the baton (`baton.rs`: futex words in the run
//! directory, one "go" and one "done" per slot and generation residue) and waits for its done
//! before waking the next one. Each process therefore sees exactly the inputs its predecessors
//! produced in the same tick.
//!
//! Every generation joins the clock at a tick fixed by the sim clock, never by how fast its
//! process started: the initial ones (and standbys) at tick 0 (the go waits for all of them);
//! a scheduled swap's new one at its join tick; any other started during the run (a restart, a
//! replacement standby) at the tick the supervisor announces in the table (`joins`), chosen
//! while the clock waits at a tick it knows (a swap's flip, a planned fault's hold).

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use aerograsp_bus::{Bus, Origin, Publisher, Subscriber, WakeSet};
use aerograsp_config::{Ensemble, Mode, ProcessConfig, Sched};
use aerograsp_profiling::ProcessProfile;
use aerograsp_protocol::*;
use aerograsp_samples::*;
use anyhow::{bail, Context, Result};

use crate::baton::{Batons, MAX_ROUTE, MEMBER_POLL};
use crate::clock::{monotonic_ns, thread_cpu_ns, Cycle, PeriodicTimer};
use crate::input::{receive, Receipt, SequenceGuard};
use crate::liveness::{SupervisorChange, SupervisorLiveness};
use crate::stats::{CycleStats, FinalStats};
use crate::trust::{Admission, SupervisorTrust};
use aerograsp_alloc::InCycle;

/// A profiled real-time loop reads its thread's CPU time on one cycle in this many: a prime,
/// so the sampled cycles do not lock onto a process's own patterns (an IMU sample every second
/// plant tick, a pose every fifth estimator cycle). Those cycles' exec includes the two reads.
pub const CPU_TIME_EVERY: u64 = 37;

/// Heartbeat period, ensemble time.
const HEARTBEAT_NS: u64 = 100_000_000;
/// An orphaned process (supervisor lost) stops itself this long after the run's duration.
const ORPHAN_MARGIN_S: f64 = 5.0;

/// Whether a sample of a supervisor topic from `origin` is the supervisor's; a refusal counts
/// as a foreign publisher, a succession is said in the log.
fn from_supervisor(
    trust: &mut SupervisorTrust,
    rejects: &mut RejectCounters,
    origin: Origin,
    now_ns: u64,
) -> bool {
    match trust.admit(origin.pid, now_ns) {
        Admission::Trusted => true,
        Admission::Succeeded { previous } => {
            tracing::warn!(
                "supervisor pid {previous} is gone; following pid {} (it adopted the ensemble)",
                origin.pid
            );
            true
        }
        Admission::Refused => {
            rejects.count(Reject::ForeignPublisher);
            false
        }
    }
}

/// Periods in which a triggered loop ran no cycle, `gap_ns` having passed since its previous
/// start: none up to two periods (a late trigger), then every whole period but the current one.
pub fn stalled_periods(gap_ns: u64, period_ns: u64) -> u64 {
    let periods = gap_ns / period_ns.max(1);
    if gap_ns > 2 * period_ns {
        periods - 1
    } else {
        0
    }
}
/// How long a blocking wait lasts before the stop flag is checked again.
const POLL: Duration = Duration::from_millis(50);

/// The baton id of one generation of a slot: its slot and generation modulo 16 (256 ids). The
/// supervisor never gives two live generations of a slot the same residue.
pub fn lockstep_done_id(slot: usize, generation: u32) -> usize {
    (generation as usize % 16) * MAX_SLOTS + slot
}

/// Join and flip ticks (sim ns) of the scenario's scheduled swaps: the flip on the role's
/// cycle grid at or after `at_s`, the join `swap.lead_s` earlier on the same grid.
pub fn lockstep_swap_ticks(ens: &Ensemble, physics_dt_ns: u64) -> Vec<(u64, u64)> {
    ens.scenario
        .swaps
        .iter()
        .map(|s| {
            let period = ens
                .role(&s.role)
                .map(|(_, p)| p.timing.period_ns())
                .unwrap_or(physics_dt_ns)
                .max(physics_dt_ns);
            let at = (s.at_s * 1e9).round() as u64;
            let flip = at.div_ceil(period) * period;
            let lead = ((ens.swap.lead_s * 1e9).round() as u64).div_ceil(period) * period;
            (flip.saturating_sub(lead), flip)
        })
        .collect()
}

/// What the supervisor passes to every child it spawns.
#[derive(Debug, Clone)]
pub struct ServiceArgs {
    pub config: PathBuf,
    pub process: String,
    pub prefix: String,
    pub mode: Mode,
    pub seed: u64,
    pub duration_s: f64,
    pub generation: u32,
    pub run_dir: PathBuf,
    /// Record HDR histograms of every cycle and hop (real time only) and write them on exit.
    pub profile: bool,
    /// Scheduling class forced by `aerograsp profile --rt`, overriding the ensemble file.
    pub sched: Option<Sched>,
    /// The `[[variant]]` of the process's role to run as (AF, gains).
    pub variant: Option<String>,
    /// The supervisor's process id (as iceoryx2 records it): run state and table are taken
    /// only from it (`None`: started by hand, from anyone).
    pub supervisor_pid: Option<u32>,
    /// Real time: the SCHED_FIFO priority and CPUs of the supervisor's placement plan, which
    /// override the file's (`placement.realtime = "chain"` redistributes them). `None`: the
    /// file's.
    pub planned_priority: Option<i32>,
    pub planned_cpus: Option<Vec<usize>>,
    /// `aerograsp replay`: play this process's recorded outputs back from this folder of
    /// tracks (a recording split per publisher) instead of running its service (every
    /// process the replay does not test).
    pub play_back: Option<PathBuf>,
}

impl ServiceArgs {
    /// The command-line form, as `aerograsp service <kind>` parses it.
    pub fn to_args(&self) -> Vec<String> {
        let mut v = vec![
            "--config".into(),
            self.config.display().to_string(),
            "--process".into(),
            self.process.clone(),
            "--prefix".into(),
            self.prefix.clone(),
            "--mode".into(),
            self.mode.as_str().into(),
            "--seed".into(),
            self.seed.to_string(),
            "--duration".into(),
            self.duration_s.to_string(),
            "--generation".into(),
            self.generation.to_string(),
            "--run-dir".into(),
            self.run_dir.display().to_string(),
        ];
        if self.profile {
            v.push("--profile".into());
        }
        if let Some(s) = self.sched {
            v.push("--sched".into());
            v.push(s.as_str().into());
        }
        if let Some(var) = &self.variant {
            v.push("--variant".into());
            v.push(var.clone());
        }
        if let Some(pid) = self.supervisor_pid {
            v.push("--supervisor-pid".into());
            v.push(pid.to_string());
        }
        if let Some(p) = self.planned_priority {
            v.push("--priority".into());
            v.push(p.to_string());
        }
        if let Some(cpus) = self.planned_cpus.as_ref().filter(|c| !c.is_empty()) {
            v.push("--cpus".into());
            v.push(
                cpus.iter()
                    .map(|c| c.to_string())
                    .collect::<Vec<_>>()
                    .join(","),
            );
        }
        if let Some(file) = &self.play_back {
            v.push("--play-back".into());
            v.push(file.display().to_string());
        }
        v
    }
}

/// Why a loop ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LoopExit {
    /// SIGINT/SIGTERM or the supervisor's stop command.
    Stopped,
    /// The supervisor removed this generation (it was swapped out): drained and done.
    Retired,
    /// The lockstep duration was reached (plant-sim).
    Finished,
}

/// Everything a service needs at start-up.
pub struct ServiceContext {
    pub args: ServiceArgs,
    pub ensemble: Ensemble,
    pub index: usize,
    pub process: ProcessConfig,
    pub bus: Bus,
    stop: Arc<AtomicBool>,
    heartbeat: Publisher<Heartbeat>,
    command: Subscriber<SupervisorCommand>,
    pub stats: CycleStats,
    /// Samples this process's inputs refused, by reason (counted by `fresh` / `check`).
    pub(crate) rejects: RejectCounters,
    /// Refusals a law or filter counts itself (the estimator's innovation gate), as it reports.
    law_rejects: u64,
    last_heartbeat_ns: Option<u64>,
    /// Per-cycle histograms when profiling (allocated once at start-up).
    pub profile: Option<ProcessProfile>,
    /// t_publish of the newest trigger sample the step consumed (input-triggered loops).
    trigger_publish_ns: Option<u64>,
    /// Lockstep: the sim time of the current cycle.
    lockstep_now_ns: u64,
    /// Lockstep: the tick a generation started during the run (a restart, a replacement
    /// standby, a swap's new one) joined the clock at. It reads only samples stamped from
    /// then on: which earlier ones were still queued depends on how fast it started, and a
    /// lockstep run must not.
    lockstep_join_ns: Option<u64>,
    /// The supervisor's table of accepted generations (newest read).
    roster_sub: Subscriber<ActiveGenerations>,
    roster: Option<ActiveGenerations>,
    /// This generation has been a live member of its slot (so leaving it means retirement).
    was_member: bool,
    /// Samples skipped because their generation is not the one in control.
    pub foreign_samples: u64,
    /// Whether the supervisor still speaks (its command is republished every 100 ms).
    supervisor: SupervisorLiveness,
    /// Which process the supervisor's topics are taken from.
    trust: SupervisorTrust,
    /// The variant this process runs as, if any.
    pub variant: Option<aerograsp_config::VariantConfig>,
    /// Lockstep clock master: wall ns from the first tick to the newest.
    lockstep_wall_ns: u64,
    lockstep_recorder_wait_ns: u64,
    /// Lockstep follower: wall ns from each hand-off that woke it to its own hand-on.
    lockstep_held_ns: u64,
    /// Whether this process's allocator counts (`aerograsp_alloc`): else no count is reported.
    allocations_counted: bool,
}

impl ServiceContext {
    /// Load the config, apply scheduling settings, connect to the bus, install signal handling.
    pub fn start(args: ServiceArgs) -> Result<Self> {
        // Real time: no PR_SET_PDEATHSIG. A child outlives its supervisor and keeps flying on
        // the last table (SupervisorLiveness reports the loss); the vehicle must not fall with
        // it. Lockstep is a simulation with no vehicle and a clock the supervisor's joins and
        // holds steer: its children go with the supervisor rather than linger.
        if args.mode == Mode::Lockstep {
            crate::realtime::die_with_parent();
        }
        let mut ensemble = Ensemble::load(&args.config).map_err(|e| anyhow::anyhow!("{e}"))?;
        let (index, process) = ensemble
            .process(&args.process)
            .map(|(i, p)| (i, p.clone()))
            .with_context(|| {
                format!(
                    "process {:?} is not in {}",
                    args.process,
                    args.config.display()
                )
            })?;
        let variant = match (&args.variant, &process.role) {
            (Some(v), Some(role)) => {
                ensemble
                    .apply_variant(role, v)
                    .map_err(|e| anyhow::anyhow!("{}: {e}", args.config.display()))?;
                ensemble.variant(role, v).cloned()
            }
            (Some(v), None) => bail!("--variant {v:?}: process {:?} has no role", process.name),
            (None, _) => None,
        };
        let stop = Arc::new(AtomicBool::new(false));
        {
            let stop = stop.clone();
            ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst))
                .context("installing the SIGINT/SIGTERM handler")?;
        }
        // A hang-up of the terminal (ssh dropped, nohup) must not stop a flying process: the
        // supervisor decides when the run ends. ctrlc's handler took SIGHUP; give it back.
        crate::realtime::ignore_hangup();
        if args.mode == Mode::Realtime {
            for w in crate::realtime::apply(
                args.sched.unwrap_or(ensemble.sched_of(&process)),
                args.planned_priority.unwrap_or(process.scheduling.priority),
                args.planned_cpus
                    .as_deref()
                    .unwrap_or(&process.scheduling.cpus),
                ensemble.lock_memory_of(&process),
            ) {
                tracing::warn!("{w}");
            }
        }
        let bus = Bus::new(&args.prefix, &process.name, index as u32, args.generation)?;
        let heartbeat = bus.publisher::<Heartbeat>()?;
        let command = bus.subscriber::<SupervisorCommand>()?;
        let roster_sub = bus.subscriber::<ActiveGenerations>()?;
        let profile = (args.profile && args.mode == Mode::Realtime).then(|| {
            // Room for a 10-minute delta-t series; longer runs keep the histograms only.
            let series = (process.timing.rate_hz * 600.0) as usize;
            ProcessProfile::new(&process.name, process.timing.rate_hz, series)
        });
        let trust = SupervisorTrust::new(args.supervisor_pid, &args.run_dir);
        Ok(Self {
            args,
            ensemble,
            index,
            process,
            bus,
            stop,
            heartbeat,
            command,
            stats: CycleStats::default(),
            rejects: RejectCounters::default(),
            law_rejects: 0,
            last_heartbeat_ns: None,
            profile,
            trigger_publish_ns: None,
            lockstep_now_ns: 0,
            lockstep_join_ns: None,
            roster_sub,
            roster: None,
            was_member: false,
            foreign_samples: 0,
            supervisor: SupervisorLiveness::default(),
            trust,
            variant,
            lockstep_wall_ns: 0,
            lockstep_recorder_wait_ns: 0,
            lockstep_held_ns: 0,
            allocations_counted: aerograsp_alloc::counting(),
        })
    }

    /// Inputs this process refused: every input's refusals plus those a law reported.
    pub fn rejected_samples(&self) -> u64 {
        self.rejects.total() + self.law_rejects
    }

    /// The running total of refusals a law or filter counts itself (not at an input).
    pub fn set_law_rejects(&mut self, total: u64) {
        self.law_rejects = total;
    }

    /// The ensemble's `control.max_input_age_ms`, the usual freshness limit of an input.
    pub fn max_input_age_ns(&self) -> u64 {
        (self.ensemble.control.max_input_age_ms * 1e6) as u64
    }

    pub fn generation(&self) -> u32 {
        self.args.generation
    }

    /// Read the supervisor's newest active-generation table. Returns false when this
    /// generation has been retired (it was a member of its slot and no longer is).
    pub fn refresh_roster(&mut self) -> Result<bool> {
        let (trust, rejects) = (&mut self.trust, &mut self.rejects);
        let now = monotonic_ns();
        let newest = self
            .roster_sub
            .latest_accepted(|_, o| from_supervisor(trust, rejects, o, now))?;
        if let Some(r) = newest.copied() {
            self.roster = Some(r);
            let member = r.is_member(self.index, self.args.generation);
            if member {
                self.was_member = true;
            } else if self.was_member {
                return Ok(false);
            }
        }
        Ok(true)
    }

    /// The newest active-generation table, if the supervisor published one.
    pub fn roster(&self) -> Option<&ActiveGenerations> {
        self.roster.as_ref()
    }

    /// Whether this generation's output is the one consumers use at `now_ns` (the ensemble
    /// clock of the cycle). Without a table (a process started by hand) generation 1 is.
    pub fn is_active(&self, now_ns: u64) -> bool {
        match &self.roster {
            Some(r) => r.accepted(self.index, now_ns) == self.args.generation,
            None => self.args.generation == 1,
        }
    }

    /// Mission time (s since the supervisor's go) of an ensemble-clock instant.
    pub fn mission_s(&mut self, now_ns: u64) -> f64 {
        let epoch = self.go_epoch_ns();
        now_ns.saturating_sub(epoch) as f64 * 1e-9
    }

    /// Fault injection of test variants (none on a vehicle): the fault acting at `now_ns`.
    /// An overrun is carried out here (the cycle takes 1.5 periods); NaN output is the
    /// caller's to write.
    pub fn inject_fault(&mut self, now_ns: u64) -> Option<aerograsp_config::Fault> {
        self.variant.as_ref()?.fault?;
        let t = self.mission_s(now_ns);
        let fault = self.variant.as_ref().and_then(|v| v.fault_at(t));
        if fault == Some(aerograsp_config::Fault::Overrun) {
            std::thread::sleep(Duration::from_nanos(self.period_ns() * 3 / 2));
        }
        fault
    }

    /// The mission epoch (ensemble clock) the supervisor's go carried; 0 in lockstep.
    pub fn go_epoch_ns(&mut self) -> u64 {
        match self.args.mode {
            Mode::Lockstep => 0,
            Mode::Realtime => match self.supervisor_command() {
                Some(c) if c.run_state == RUN_STATE_GO => c.header.t_sample_ns,
                _ => monotonic_ns(),
            },
        }
    }

    /// The ensemble clock now, for `t_publish` stamps: CLOCK_MONOTONIC in real time, the
    /// cycle's sim time in lockstep (so runs stay deterministic).
    pub fn now_ns(&self) -> u64 {
        match self.args.mode {
            Mode::Realtime => monotonic_ns(),
            Mode::Lockstep => self.lockstep_now_ns,
        }
    }

    pub fn mode(&self) -> Mode {
        self.args.mode
    }

    pub fn period_ns(&self) -> u64 {
        self.process.timing.period_ns()
    }

    /// True once SIGINT/SIGTERM arrived or the supervisor said stop.
    pub fn should_stop(&mut self) -> bool {
        if self.stop.load(Ordering::SeqCst) {
            return true;
        }
        if let Some(c) = self.supervisor_command() {
            if c.run_state == RUN_STATE_STOP {
                return true;
            }
        }
        false
    }

    fn go_given(&mut self) -> bool {
        matches!(self.supervisor_command(), Some(c) if c.run_state == RUN_STATE_GO)
    }

    /// The supervisor's newest run-state command, from its process only (a forged one is
    /// refused and counted).
    fn supervisor_command(&mut self) -> Option<SupervisorCommand> {
        let (trust, rejects) = (&mut self.trust, &mut self.rejects);
        let now = monotonic_ns();
        self.command
            .latest_accepted(|_, o| from_supervisor(trust, rejects, o, now))
            .ok()
            .flatten()
            .copied()
    }

    /// Publish a heartbeat now.
    pub fn send_heartbeat(&mut self, state: ProcessState, clock_ns: u64) -> Result<()> {
        // Wall clock for the window: in lockstep the sim clock runs ~25× faster.
        self.stats.window.roll(monotonic_ns());
        let s = &self.stats;
        let hb = Heartbeat {
            state: state as u32,
            cycles: s.cycles,
            deadline_misses: s.deadline_misses,
            overruns: s.overruns,
            slips: s.slips,
            long_cycles: s.long_cycles,
            rejected_samples: self.rejected_samples(),
            max_exec_ns: s.max_exec_ns,
            max_wake_latency_ns: s.max_wake_latency_ns,
            clock_ns,
            rejects: self.rejects,
            window_wake_p99_ns: s.window.wake_p99_ns,
            window_exec_p99_ns: s.window.exec_p99_ns,
            window_cycles: s.window.cycles,
            window_ns: s.window.length_ns,
            ..Default::default()
        };
        // Before its loop runs a process has no run time (`clock_ns` 0); in real time its header
        // still says when the beat went out, on the run's clock, instead of a 0 that put
        // real-time recordings' timelines at the epoch. (The watchdog judges the stamps of
        // Running beats only.)
        let stamp = match self.args.mode {
            Mode::Realtime if clock_ns == 0 => monotonic_ns(),
            _ => clock_ns,
        };
        self.heartbeat.publish(hb, stamp, stamp)?;
        Ok(())
    }

    /// Heart-beat if one is due at `clock_ns`; whether one went out.
    fn maybe_heartbeat(&mut self, clock_ns: u64) -> Result<bool> {
        let due = match self.last_heartbeat_ns {
            None => true,
            Some(t) => clock_ns >= t + HEARTBEAT_NS,
        };
        if due {
            self.last_heartbeat_ns = Some(clock_ns);
            self.send_heartbeat(ProcessState::Running, clock_ns)?;
            self.watch_supervisor();
        }
        Ok(due)
    }

    /// Say in the log when the supervisor went silent or came back (at heartbeats only: never
    /// inside a control cycle's work).
    fn watch_supervisor(&mut self) {
        let beat = self.supervisor_command().map(|c| c.header.t_publish_ns);
        match self.supervisor.observe(beat, monotonic_ns()) {
            Some(SupervisorChange::Lost { silent_s }) => tracing::warn!(
                "supervisor lost: no word for {silent_s:.1} s; flying on the last table \
                 (revision {}); `aerograsp up --adopt {}` attaches a new one",
                self.roster.map(|r| r.revision).unwrap_or(0),
                self.args.prefix
            ),
            Some(SupervisorChange::Back) => {
                tracing::info!("supervisor back; following it")
            }
            None => {}
        }
        // Orphaned past the run's planned end (plus a margin for the stop it would have sent):
        // nobody will stop this process, so it stops itself rather than linger.
        let duration_s = self.args.duration_s;
        if self.supervisor.lost() && duration_s > 0.0 {
            let now = self.now_ns();
            if self.mission_s(now) > duration_s + ORPHAN_MARGIN_S {
                tracing::warn!("supervisor lost and the run's {duration_s} s are over; stopping");
                self.stop.store(true, Ordering::SeqCst);
            }
        }
    }

    /// Block until the supervisor's go (every process ready), heart-beating `Ready` meanwhile.
    fn wait_for_go(&mut self) -> Result<bool> {
        let mut last = 0;
        loop {
            if self.should_stop() {
                return Ok(false);
            }
            if self.go_given() {
                return Ok(true);
            }
            let now = monotonic_ns();
            if now >= last + HEARTBEAT_NS {
                self.send_heartbeat(ProcessState::Ready, 0)?;
                last = now;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// Block until the supervisor's table has arrived (it is published before the go). False
    /// on stop.
    fn wait_for_roster(&mut self) -> Result<bool> {
        loop {
            self.refresh_roster()?;
            if self.roster.is_some() {
                return Ok(true);
            }
            if self.should_stop() {
                return Ok(false);
            }
            std::thread::sleep(Duration::from_micros(200));
        }
    }

    /// Run `step` periodically until stopped. Real time: absolute CLOCK_MONOTONIC deadlines.
    /// Lockstep: on each `go` from plant-sim, at the sim time it publishes.
    pub fn run_loop(
        &mut self,
        mut step: impl FnMut(&mut Self, &Cycle) -> Result<()>,
    ) -> Result<()> {
        match self.mode() {
            Mode::Realtime => self.run_realtime(&mut step),
            Mode::Lockstep => self.run_lockstep_follower(&mut step),
        }?;
        self.finish()
    }

    fn run_realtime(
        &mut self,
        step: &mut impl FnMut(&mut Self, &Cycle) -> Result<()>,
    ) -> Result<LoopExit> {
        if !self.wait_for_go()? {
            return Ok(LoopExit::Stopped);
        }
        match self.process.timing.trigger.clone() {
            Some(topic) => self.run_triggered(&topic, step),
            None => self.run_timed(step),
        }
    }

    fn run_timed(
        &mut self,
        step: &mut impl FnMut(&mut Self, &Cycle) -> Result<()>,
    ) -> Result<LoopExit> {
        let period = self.period_ns();
        let budget = self.process.timing.budget_ns();
        let mut timer = PeriodicTimer::start(period, self.process.timing.phase_ns());
        let mut index = 0u64;
        loop {
            let (scheduled, t0) = timer.wait();
            let _cycle = InCycle::enter();
            let cpu0 = self.profiled_cpu_ns(index);
            if self.should_stop() {
                return Ok(LoopExit::Stopped);
            }
            if !self.refresh_roster()? {
                return Ok(LoopExit::Retired);
            }
            let cycle = Cycle {
                index,
                now_ns: t0,
                scheduled_ns: scheduled,
                since_start_ns: t0.saturating_sub(timer.start_ns()),
            };
            step(self, &cycle)?;
            // Read inside [t0, t1]: a cycle's CPU time never exceeds its wall time.
            let cpu = cpu0.map(|c| thread_cpu_ns().saturating_sub(c));
            let t1 = monotonic_ns();
            self.record_cycle(scheduled, t0, t1, cpu, period, budget);
            self.maybe_heartbeat(t1)?;
            index += 1;
            self.stats.skipped_periods +=
                timer.advance(t1, self.process.timing.catch_up_cycles as u64);
        }
    }

    /// Input-triggered loop: a cycle runs when the trigger topic's producer publishes; its
    /// scheduled start is that sample's t_publish, so wake-up latency is the event's delivery
    /// time. Without a trigger for two periods the step still runs (counted as a slip), so stale
    /// inputs are seen and refused rather than the loop going silent.
    fn run_triggered(
        &mut self,
        topic: &str,
        step: &mut impl FnMut(&mut Self, &Cycle) -> Result<()>,
    ) -> Result<LoopExit> {
        let period = self.period_ns();
        let budget = self.process.timing.budget_ns();
        let listener = self.bus.listener(&format!("{topic}.wake"))?;
        let wakeset = WakeSet::new()?;
        let wake = wakeset.attach(&listener)?;
        let start = monotonic_ns();
        let mut last_start = start;
        let mut index = 0u64;
        loop {
            let mut woken = false;
            wake.wait(Duration::from_nanos(2 * period), |_| woken = true)?;
            let _cycle = InCycle::enter();
            let t0 = monotonic_ns();
            let cpu0 = self.profiled_cpu_ns(index);
            if self.should_stop() {
                return Ok(LoopExit::Stopped);
            }
            if !self.refresh_roster()? {
                return Ok(LoopExit::Retired);
            }
            self.trigger_publish_ns = None;
            let cycle = Cycle {
                index,
                now_ns: t0,
                scheduled_ns: t0,
                since_start_ns: t0.saturating_sub(start),
            };
            step(self, &cycle)?;
            let cpu = cpu0.map(|c| thread_cpu_ns().saturating_sub(c));
            let t1 = monotonic_ns();
            let scheduled = match (woken, self.trigger_publish_ns) {
                (true, Some(p)) if p <= t0 => p,
                // Timed out: the cycle was due one period after the previous one.
                _ => (last_start + period).min(t0),
            };
            let stalled = stalled_periods(t0 - last_start, period);
            self.stats.skipped_periods += stalled;
            if !woken {
                self.stats.slips += 1;
            } else {
                // Woken after a stall (the process was stopped or starved of CPU): the periods
                // in which no cycle ran are misses, though the trigger sample itself is fresh.
                self.stats.deadline_misses += stalled;
            }
            self.record_cycle(scheduled, t0, t1, cpu, period, budget);
            self.maybe_heartbeat(t1)?;
            last_start = t0;
            index += 1;
        }
    }

    /// The thread's CPU time at the start of cycle `index`, read only when profiling and then
    /// on one cycle in [`CPU_TIME_EVERY`]: a read is a system call (0.48–0.55 µs here, bench
    /// `thread_cpu_time_read`), two a cycle would be a tenth of a 10 µs cycle.
    fn profiled_cpu_ns(&self, index: u64) -> Option<u64> {
        (self.profile.is_some() && index.is_multiple_of(CPU_TIME_EVERY)).then(thread_cpu_ns)
    }

    /// One real-time cycle from `t0` to `t1` that ran `cpu_ns` of its thread's CPU time
    /// (profiling only).
    fn record_cycle(
        &mut self,
        scheduled: u64,
        t0: u64,
        t1: u64,
        cpu_ns: Option<u64>,
        period: u64,
        budget: u64,
    ) {
        self.stats.record(scheduled, t0, t1, period, budget);
        if let Some(p) = self.profile.as_mut() {
            p.record_cycle(t0, t0.saturating_sub(scheduled), t1 - t0);
            if let Some(cpu) = cpu_ns {
                p.record_exec_cpu(cpu);
            }
        }
    }

    fn run_lockstep_follower(
        &mut self,
        step: &mut impl FnMut(&mut Self, &Cycle) -> Result<()>,
    ) -> Result<LoopExit> {
        let batons = Batons::open(&self.args.run_dir)?;
        let id = lockstep_done_id(self.index, self.args.generation);
        let go = batons.go(id);
        let mut clock: Subscriber<SimClock> = self.bus.subscriber()?;
        // Read before saying ready: the master wakes this generation only once it is listed,
        // which is after its ready.
        let mut seen = go.load(Ordering::Acquire);
        self.send_heartbeat(ProcessState::Ready, 0)?;
        let mut index = 0u64;
        loop {
            // The signal flag every cycle; the supervisor's stop command (an iceoryx2 receive)
            // only while idle and at heartbeats: its SIGTERM follows the command anyway.
            if self.stop.load(Ordering::SeqCst) {
                return Ok(LoopExit::Stopped);
            }
            let now_go = Batons::wait(go, seen, POLL);
            let _cycle = InCycle::enter();
            if now_go == seen {
                if self.should_stop() {
                    return Ok(LoopExit::Stopped);
                }
                if !self.refresh_roster()? {
                    return Ok(LoopExit::Retired);
                }
                continue;
            }
            seen = now_go;
            let (ticket, handed_at) = (batons.ticket(id), batons.handed_at());
            // The table only when the master planned this tick from another revision than the
            // one held (a swap, a restart): one receive fewer per cycle otherwise.
            let revision = batons.revision();
            if self.roster.is_none_or(|r| r.revision as u32 != revision)
                && !self.refresh_roster()?
            {
                // Retired while the baton was on its way: the master hands on for it.
                return Ok(LoopExit::Retired);
            }
            // The clock only from the plant's listed process (a forged tick would move time).
            let roster = self.roster;
            let Some(c) = clock
                .latest_accepted(|c, o| roster.is_none_or(|r| r.sent_by(&c.header, o.pid)))?
                .copied()
            else {
                bail!("woken by plant-sim before any sim_clock sample");
            };
            let cycle = Cycle {
                index,
                now_ns: c.t_ns,
                scheduled_ns: c.t_ns,
                since_start_ns: c.t_ns,
            };
            self.lockstep_now_ns = c.t_ns;
            if index == 0 && c.t_ns > 0 {
                self.lockstep_join_ns = Some(c.t_ns);
            }
            let t0 = monotonic_ns();
            step(self, &cycle)?;
            self.stats.record_lockstep(monotonic_ns() - t0);
            if self.maybe_heartbeat(c.t_ns)? && self.should_stop() {
                return Ok(LoopExit::Stopped);
            }
            index += 1;
            // From the hand-off that woke it to its own: the wall time of the tick it held (the
            // wake it gives is the next one's).
            let t_on = monotonic_ns();
            self.lockstep_held_ns += t_on.saturating_sub(handed_at);
            batons.hand_on(ticket, t_on);
        }
    }

    /// Clock master (plant-sim) in lockstep: run `step` at each physics tick, then wake the
    /// processes due at that tick in order — every live generation of a slot (the active one,
    /// a standby, an incoming swap), in the supervisor's member order. Returns when the
    /// duration is reached or on stop.
    ///
    /// Scheduled swaps stay deterministic because the clock waits for the supervisor at two
    /// ticks of each: at the join tick (`at_s − swap.lead_s`) until the new generation is a
    /// member (or the swap was aborted), and at the flip tick (`at_s`) until the swap is
    /// settled; while waiting it heart-beats that tick's time so the supervisor knows.
    pub fn run_lockstep_master(
        &mut self,
        mut step: impl FnMut(&mut Self, &Cycle) -> Result<()>,
    ) -> Result<LoopExit> {
        let dt = self.ensemble.physics_dt_ns();
        let followers: Vec<(usize, String, u64)> = self
            .ensemble
            .processes
            .iter()
            .enumerate()
            .filter(|(i, _)| *i != self.index)
            .map(|(i, p)| (i, p.name.clone(), p.timing.period_ns()))
            .collect();
        let schedule = lockstep_swap_ticks(&self.ensemble, dt);
        let batons = Batons::open(&self.args.run_dir)?;
        // A recorded run: no tick starts while the recorder is too far behind to keep up.
        let record_gate = crate::record_gate::RecordGate::open_if_recorded(&self.args.run_dir)?;
        let mut clock_pub: Publisher<SimClock> = self.bus.publisher()?;
        if !self.wait_for_go()? {
            return Ok(LoopExit::Stopped);
        }
        // Tick 0 wakes the members the table lists (standbys included): without the table the
        // first tick would wake generation 1 alone, depending on when its history arrived.
        if !self.wait_for_roster()? {
            return Ok(LoopExit::Stopped);
        }
        let end_ns = (self.args.duration_s * 1e9).round() as u64;
        // The tick's route (baton ids in wake order) and, per entry, whose it is: sized once
        // here, never allocated on the tick path.
        let mut route = [0u32; MAX_ROUTE];
        let mut route_of = [(0usize, 0u32, 0usize); MAX_ROUTE];
        let t_first = monotonic_ns();
        let mut tick = 0u64;
        loop {
            // The whole tick, hand-offs included, is the clock master's cycle.
            let _cycle = InCycle::enter();
            self.lockstep_wall_ns = monotonic_ns() - t_first;
            let now = tick * dt;
            if end_ns > 0 && now > end_ns {
                return Ok(LoopExit::Finished);
            }
            if self.stop.load(Ordering::SeqCst) {
                return Ok(LoopExit::Stopped);
            }
            if let Some(gate) = &record_gate {
                self.lockstep_recorder_wait_ns += gate.before_tick(tick, &self.stop);
            }
            // Scheduled swaps: wait for the supervisor at their join and flip ticks.
            for (k, (join_ns, flip_ns)) in schedule.iter().enumerate() {
                let k = k as u32;
                if now == *join_ns && !self.wait_swap(now, |r| r.swaps_joined > k)? {
                    return Ok(LoopExit::Stopped);
                }
                if now == *flip_ns && !self.wait_swap(now, |r| r.swaps_settled > k)? {
                    return Ok(LoopExit::Stopped);
                }
            }
            self.refresh_roster()?;
            // Planned faults (`up --kill-at`): the supervisor acts while the clock waits here.
            if let Some(k) = self.roster.as_ref().and_then(|r| r.hold_at(now)) {
                if !self.wait_swap(now, |r| r.holds_released > k)? {
                    return Ok(LoopExit::Stopped);
                }
            }
            // Generations announced to join at this tick (restarts, replacement standbys) join
            // here however fast they started: the clock waits until they are members.
            if self
                .roster
                .as_ref()
                .is_some_and(|r| r.join_due(now).is_some())
                && !self.wait_swap(now, |r| r.join_due(now).is_none())?
            {
                return Ok(LoopExit::Stopped);
            }
            let cycle = Cycle {
                index: tick,
                now_ns: now,
                scheduled_ns: now,
                since_start_ns: now,
            };
            self.lockstep_now_ns = now;
            let t0 = monotonic_ns();
            step(self, &cycle)?;
            self.stats.record_lockstep(monotonic_ns() - t0);
            let c = SimClock {
                tick,
                t_ns: now,
                physics_dt_ns: dt,
                ..Default::default()
            };
            clock_pub.publish(c, now, now)?;
            // The processes due at this tick, in order: every live generation of each slot.
            let mut len = 0;
            for (k, (slot, _, period)) in followers.iter().enumerate() {
                if !now.is_multiple_of(*period) {
                    continue;
                }
                // A copy of the slot's row (no allocation on the tick path).
                let members = match &self.roster {
                    Some(r) => r.members[*slot],
                    None => [1, 0, 0, 0],
                };
                for generation in members.into_iter().filter(|g| *g != 0) {
                    // A member announced to join later is not woken before its tick.
                    // By reference: the table is ~700 bytes, copied per member per tick otherwise.
                    if self
                        .roster
                        .as_ref()
                        .is_some_and(|r| !r.wakes(*slot, generation, now))
                    {
                        continue;
                    }
                    route[len] = lockstep_done_id(*slot, generation) as u32;
                    route_of[len] = (*slot, generation, k);
                    len += 1;
                }
            }
            if len > 0
                && !self.run_chain(&batons, &route[..len], &route_of[..len], &followers, now)?
            {
                return Ok(LoopExit::Stopped);
            }
            self.maybe_heartbeat(now)?;
            tick += 1;
        }
    }

    /// Hand the tick's baton along `route` and wait until the last process hands it back.
    /// A process that holds it and is no longer a member (it died or was retired) is handed on
    /// for; one that is a member is waited for however long it takes, heart-beating the tick's
    /// time meanwhile. False on stop.
    fn run_chain(
        &mut self,
        batons: &Batons,
        route: &[u32],
        route_of: &[(usize, u32, usize)],
        followers: &[(usize, String, u64)],
        now: u64,
    ) -> Result<bool> {
        let revision = self.roster.map(|r| r.revision as u32).unwrap_or(0);
        let base = batons.start_tick(route, revision, monotonic_ns());
        let end = base.wrapping_add(route.len() as u32);
        let cursor = batons.cursor();
        // Since when the baton has not moved, and when the clock last said where it stands and
        // logged whom it waits for.
        let mut stalled: Option<(u32, u64)> = None;
        let (mut last_beat, mut last_log) = (None::<u64>, None::<u64>);
        loop {
            let at = cursor.load(Ordering::Acquire);
            // Past the end would be a hand-on too many (the tickets exclude it): over anyway.
            if at == end || at.wrapping_sub(base) >= route.len() as u32 {
                return Ok(true);
            }
            Batons::wait(cursor, at, MEMBER_POLL);
            if cursor.load(Ordering::Acquire) != at {
                continue;
            }
            let t = monotonic_ns();
            let since = match stalled {
                Some((a, since)) if a == at => since,
                _ => {
                    stalled = Some((at, t));
                    continue;
                }
            };
            if self.should_stop() {
                return Ok(false);
            }
            let position = at.wrapping_sub(base);
            let Some(&(slot, generation, k)) = route_of.get(position as usize) else {
                continue;
            };
            // A member that died or was retired is not waited for: hand on for it.
            self.refresh_roster()?;
            if let Some(r) = self.roster.filter(|r| !r.is_member(slot, generation)) {
                batons.take_over(base, position, r.revision as u32, t);
                continue;
            }
            // Say where the clock stands while it waits (as `wait_swap` does): the supervisor
            // times what it does about the stall (a kill, the restart's back-off) on this
            // clock, which must not depend on how long ago the last periodic heartbeat went out.
            if t >= last_beat.unwrap_or(since) + HEARTBEAT_NS {
                self.send_heartbeat(ProcessState::Running, now)?;
                last_beat = Some(t);
            }
            if t >= last_log.unwrap_or(since) + 10_000_000_000 {
                last_log = Some(t);
                tracing::warn!(
                    "lockstep: still waiting for {} (generation {generation}) at t = {:.3} s",
                    followers[k].1,
                    now as f64 * 1e-9
                );
            }
        }
    }

    /// Block at sim time `now` until the supervisor's table satisfies `ready` (a scheduled
    /// swap's join or flip, a planned fault, a generation joining), heart-beating `now` so that
    /// the supervisor sees where the clock stands. False on stop.
    fn wait_swap(&mut self, now: u64, ready: impl Fn(&ActiveGenerations) -> bool) -> Result<bool> {
        let mut last = 0;
        loop {
            self.refresh_roster()?;
            if self.roster.as_ref().is_some_and(&ready) {
                return Ok(true);
            }
            if self.should_stop() {
                return Ok(false);
            }
            let t = monotonic_ns();
            if t >= last + HEARTBEAT_NS / 10 {
                self.send_heartbeat(ProcessState::Running, now)?;
                last = t;
            }
            std::thread::sleep(Duration::from_micros(200));
        }
    }

    /// After the lockstep duration: report `Finished` and idle until told to stop.
    pub fn idle_until_stopped(&mut self, clock_ns: u64) -> Result<()> {
        self.send_heartbeat(ProcessState::Finished, clock_ns)?;
        let mut last = monotonic_ns();
        while !self.should_stop() {
            std::thread::sleep(Duration::from_millis(5));
            if monotonic_ns() > last + HEARTBEAT_NS {
                self.send_heartbeat(ProcessState::Finished, clock_ns)?;
                last = monotonic_ns();
            }
        }
        Ok(())
    }

    /// Final heartbeat and the counters file the supervisor reads for the summary.
    pub fn finish(&mut self) -> Result<()> {
        let clock = self.last_heartbeat_ns.unwrap_or(0);
        self.send_heartbeat(ProcessState::Stopped, clock)?;
        let s = &self.stats;
        let fin = FinalStats {
            name: self.process.name.clone(),
            generation: self.args.generation,
            cycles: s.cycles,
            deadline_misses: s.deadline_misses,
            overruns: s.overruns,
            slips: s.slips,
            long_cycles: s.long_cycles,
            skipped_periods: s.skipped_periods,
            rejected_samples: self.rejected_samples(),
            rejects: self.rejects.to_map(),
            max_exec_us: s.max_exec_ns as f64 * 1e-3,
            mean_exec_us: if s.cycles > 0 {
                s.sum_exec_ns as f64 * 1e-3 / s.cycles as f64
            } else {
                0.0
            },
            max_wake_latency_us: s.max_wake_latency_ns as f64 * 1e-3,
            sum_exec_ns: s.sum_exec_ns,
            lockstep_wall_ns: self.lockstep_wall_ns,
            lockstep_recorder_wait_ns: self.lockstep_recorder_wait_ns,
            lockstep_held_ns: self.lockstep_held_ns,
            cycle_allocations: self
                .allocations_counted
                .then(aerograsp_alloc::cycle_allocations),
            transport_allocations: self
                .allocations_counted
                .then(aerograsp_alloc::transport_allocations),
            // Read after the last heartbeat above: every sample this process sent.
            published: aerograsp_bus::published_counts(&self.args.prefix),
        };
        let path = self.stats_path();
        let text = serde_json::to_string_pretty(&fin)?;
        std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
        if let Some(p) = &self.profile {
            let path = profile_path(&self.args.run_dir, &self.process.name, self.args.generation);
            p.save(&path)
                .map_err(|e| anyhow::anyhow!("writing {}: {e}", path.display()))?;
        }
        Ok(())
    }

    /// Register a hop (an input topic) for latency profiling; start-up only.
    pub fn register_hop(&mut self, topic: &str) -> Hop {
        Hop {
            profiled: self.profile.as_mut().map(|p| p.register_hop(topic)),
            trigger: self.process.timing.trigger.as_deref() == Some(topic),
        }
    }

    /// Read the newest sample of `sub`, recording (when profiling) each new sample's hop latency
    /// (now − its t_publish) and the input age of the newest (now − its t_sample).
    pub(crate) fn latest_on<T: aerograsp_bus::Topic>(
        &mut self,
        sub: &mut Subscriber<T>,
        hop: Hop,
        guard: &mut SequenceGuard,
    ) -> Result<Option<T>> {
        self.drain_on(sub, hop, guard, |_| {})?;
        Ok(sub.last_seen().copied())
    }

    /// Like `latest_on` but hands every new sample to `f` in arrival order. Samples from a
    /// generation not in control of their producer's slot are skipped (and counted); samples
    /// `receive` refuses (foreign, from the future, a replay) are counted as rejects whatever
    /// the input's counting rule, since they tell of a misbehaving producer, not a missing one.
    pub(crate) fn drain_on<T: aerograsp_bus::Topic>(
        &mut self,
        sub: &mut Subscriber<T>,
        hop: Hop,
        guard: &mut SequenceGuard,
        mut f: impl FnMut(&T),
    ) -> Result<usize> {
        let realtime = self.args.mode == Mode::Realtime;
        let mut now = self.now_ns();
        let roster = &self.roster;
        let rejects = &mut self.rejects;
        let joined = self.lockstep_join_ns;
        let mut refused = 0usize;
        let mut before_join = 0usize;
        let accept = |s: &T, origin: Origin| {
            let h = s.header();
            if joined.is_some_and(|j| h.t_sample_ns < j) {
                before_join += 1;
                return false;
            }
            // The clock read before the drain can be older than an honest sample that arrived
            // during it: read it again before calling a sample early.
            if realtime && from_the_future(h.t_sample_ns, now) {
                now = monotonic_ns();
            }
            match receive(roster.as_ref(), guard, h, origin.pid, now) {
                Receipt::Use => true,
                Receipt::NotInControl => false,
                Receipt::Refused(r) => {
                    rejects.count(r);
                    refused += 1;
                    false
                }
            }
        };
        let (n, skipped) = match (self.profile.as_mut(), hop.profiled) {
            (Some(p), Some(h)) => {
                let now = monotonic_ns();
                let (n, skipped) = sub.drain_accepted(accept, |s| {
                    p.record_hop(h, now.saturating_sub(s.header().t_publish_ns));
                    f(s)
                })?;
                if n > 0 {
                    if let Some(s) = sub.last_seen() {
                        p.record_input_age(now.saturating_sub(s.header().t_sample_ns));
                    }
                }
                (n, skipped)
            }
            _ => sub.drain_accepted(accept, f)?,
        };
        self.foreign_samples += (skipped - refused - before_join) as u64;
        if hop.trigger && n > 0 {
            self.trigger_publish_ns = sub.last_seen().map(|s| s.header().t_publish_ns);
        }
        Ok(n)
    }

    /// Record a sensor-to-actuator latency (plant-sim, when profiling).
    pub fn record_end_to_end(&mut self, latency_ns: u64) {
        if let Some(p) = self.profile.as_mut() {
            p.record_end_to_end(latency_ns);
        }
    }

    pub fn stats_path(&self) -> PathBuf {
        stats_path(&self.args.run_dir, &self.process.name, self.args.generation)
    }

    /// Write this generation's own report (what a service counted beyond the common
    /// counters) to [`report_path`] under `kind`, the service's name; the summary reads it
    /// back by the same rule.
    pub fn write_report(&self, kind: &str, report: &serde_json::Value) -> Result<()> {
        let path = report_path(&self.args.run_dir, kind, self.args.generation);
        let text = serde_json::to_string_pretty(report)?;
        std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))
    }
}

/// A registered input topic of a profiled process (inert when not profiling).
#[derive(Debug, Clone, Copy)]
pub struct Hop {
    profiled: Option<usize>,
    /// This input is the one that triggers the loop.
    trigger: bool,
}

/// Where a process's profile goes.
pub fn profile_path(run_dir: &std::path::Path, name: &str, generation: u32) -> PathBuf {
    run_dir.join(format!("{name}.g{generation}.profile.json"))
}

/// Where a service's own report goes (`ServiceContext::write_report`).
pub fn report_path(run_dir: &std::path::Path, kind: &str, generation: u32) -> PathBuf {
    run_dir.join(format!("{kind}.g{generation}.json"))
}

/// Where a process's final counters go.
pub fn stats_path(run_dir: &std::path::Path, name: &str, generation: u32) -> PathBuf {
    run_dir.join(format!("{name}.g{generation}.stats.json"))
}

#[cfg(test)]
mod stall_tests {
    use super::stalled_periods;

    #[test]
    fn a_stall_counts_the_periods_without_a_cycle_and_jitter_counts_none() {
        let p = 2_000_000;
        assert_eq!(stalled_periods(p, p), 0);
        assert_eq!(stalled_periods(2 * p, p), 0);
        // A 300 ms SIGSTOP of a 500 Hz loop: 149 periods had no cycle.
        assert_eq!(stalled_periods(300_000_000, p), 149);
    }
}
