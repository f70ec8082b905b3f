//! When a process fails: fail-over to a standby, restarts with capped exponential back-off
//! within a restart window, the deadline policy (`on_miss = "fail-over"`), retired processes
//! that linger, and planned faults (`up --kill-at`). Times are explicit: the ensemble clock
//! (sim time in lockstep, so restarts there are deterministic) and the wall clock.

use aerograsp_config::{Criticality, Mode, OnMiss, ProcessConfig, RestartPolicy, ServiceKind};
use aerograsp_protocol::{DegradationRecord, FailoverRecord, FlightEffect};

use super::events::Event;
use super::members::{Children, Part};
use super::supervisor::Supervisor;

/// What the restart policy says after an exit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RestartPlan {
    /// The policy does not restart after this exit.
    NotWanted,
    /// `max_restarts` within the window reached.
    Exhausted,
    /// Restart after this long (ns).
    After(u64),
}

/// A slot's restart policy and the restarts within its window.
#[derive(Debug, Clone)]
pub struct Backoff {
    policy: RestartPolicy,
    max_restarts: u32,
    delay_s: f64,
    delay_max_s: f64,
    window_ns: u64,
    /// Ensemble-clock instants of the restarts still inside the window.
    history: Vec<u64>,
}

impl Backoff {
    pub fn new(p: &ProcessConfig) -> Self {
        Self {
            policy: p.supervision.restart,
            max_restarts: p.supervision.max_restarts,
            delay_s: p.supervision.restart_delay_s,
            delay_max_s: p.supervision.restart_delay_max_s,
            window_ns: (p.supervision.restart_window_s * 1e9) as u64,
            history: Vec::new(),
        }
    }

    /// After an exit at `now_ns`: restart or not, and after how long — `restart_delay_s`
    /// doubling with each restart inside the window, capped at `restart_delay_max_s`.
    pub fn plan(&mut self, exit_success: bool, now_ns: u64) -> RestartPlan {
        let wanted = match self.policy {
            RestartPolicy::Never => false,
            RestartPolicy::OnFailure => !exit_success,
            RestartPolicy::Always => true,
        };
        if !wanted {
            return RestartPlan::NotWanted;
        }
        let window = self.window_ns;
        self.history.retain(|t| now_ns.saturating_sub(*t) < window);
        if self.history.len() as u32 >= self.max_restarts {
            return RestartPlan::Exhausted;
        }
        let delay = (self.delay_s * 2f64.powi(self.history.len() as i32)).min(self.delay_max_s);
        RestartPlan::After((delay * 1e9).round() as u64)
    }

    /// A restart happened at `at_ns`.
    pub fn record(&mut self, at_ns: u64) {
        self.history.push(at_ns);
    }

    /// Restarts inside the window (as of the last plan).
    pub fn restarts(&self) -> usize {
        self.history.len()
    }
}

/// `on_miss = "fail-over"`: the active generation's misses at the start of the current
/// one-second window (wall clock).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MissWindow {
    pub start_ns: u64,
    pub generation: u32,
    pub misses_at_start: u64,
    /// The healthy standby at the window's start and its misses then (generation, misses).
    pub standby: Option<(u32, u64)>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum FaultState {
    Pending,
    /// SIGKILL or SIGTERM sent; the hold is released once its exit was handled.
    Killed {
        slot: usize,
        generation: u32,
    },
    /// SIGSTOP sent; SIGCONT is due at this wall time (the hold is released at once: the
    /// stopped process stands the clock still by itself, which is the fault).
    Stopped {
        slot: usize,
        generation: u32,
        cont_at_ns: u64,
    },
    Done,
}

/// What a planned fault does to its victim.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FaultAction {
    /// SIGKILL, as `kill -9`.
    Kill,
    /// SIGTERM: someone else asks it to stop.
    Term,
    /// SIGSTOP, then SIGCONT this long (wall clock) later if it still lives: a hang.
    Hang { ms: f64 },
}

impl FaultAction {
    /// The signal sent first.
    pub fn signal(&self) -> i32 {
        match self {
            FaultAction::Kill => libc::SIGKILL,
            FaultAction::Term => libc::SIGTERM,
            FaultAction::Hang { .. } => libc::SIGSTOP,
        }
    }
}

/// A fault the supervisor injects at a mission time (`up --kill-at`, `up --fault-at`, what
/// `aerograsp chaos` uses in lockstep, where only the clock's owner can time a fault).
#[derive(Debug, Clone, PartialEq)]
pub struct FaultSpec {
    pub at_s: f64,
    /// The `[[process]]` name.
    pub process: String,
    /// The standby of that process rather than the one in control.
    pub standby: bool,
    pub action: FaultAction,
}

impl FaultSpec {
    /// SIGKILL to the process in control (`--kill-at SECONDS:PROCESS`).
    pub fn kill(at_s: f64, process: &str) -> Self {
        Self {
            at_s,
            process: process.to_string(),
            standby: false,
            action: FaultAction::Kill,
        }
    }

    /// `SECONDS:ACTION:PROCESS[/standby]`, ACTION one of `kill`, `term`, `hang-MS`.
    pub fn parse(s: &str) -> Result<Self, String> {
        let bad = || {
            format!("{s:?}: expected SECONDS:ACTION:PROCESS[/standby] with ACTION kill, term or hang-MS")
        };
        let mut it = s.splitn(3, ':');
        let (Some(t), Some(action), Some(target)) = (it.next(), it.next(), it.next()) else {
            return Err(bad());
        };
        let at_s: f64 = t.parse().map_err(|_| bad())?;
        if !(at_s.is_finite() && at_s >= 0.0) {
            return Err(bad());
        }
        let action = match action {
            "kill" => FaultAction::Kill,
            "term" => FaultAction::Term,
            a => match a.strip_prefix("hang-").map(str::parse::<f64>) {
                Some(Ok(ms)) if ms.is_finite() && ms > 0.0 && ms <= 60_000.0 => {
                    FaultAction::Hang { ms }
                }
                _ => return Err(bad()),
            },
        };
        let (process, standby) = match target.strip_suffix("/standby") {
            Some(p) => (p, true),
            None => (target, false),
        };
        if process.is_empty() {
            return Err(bad());
        }
        Ok(Self {
            at_s,
            process: process.to_string(),
            standby,
            action,
        })
    }

    /// The argument `parse` reads back.
    pub fn to_arg(&self) -> String {
        let action = match self.action {
            FaultAction::Kill => "kill".to_string(),
            FaultAction::Term => "term".to_string(),
            FaultAction::Hang { ms } => format!("hang-{ms}"),
        };
        let standby = if self.standby { "/standby" } else { "" };
        format!("{}:{action}:{}{standby}", self.at_s, self.process)
    }
}

/// A planned fault as the supervisor carries it out.
#[derive(Debug, Clone)]
pub struct PlannedFault {
    pub at_s: f64,
    pub process: String,
    pub standby: bool,
    pub action: FaultAction,
    /// Lockstep: the tick the clock waits at while the fault is carried out.
    pub hold_ns: Option<u64>,
    pub(crate) hold_index: Option<u32>,
    pub(crate) state: FaultState,
}

impl PlannedFault {
    /// The faults in time order; in lockstep each gets a hold on the physics grid.
    pub fn plan(specs: &[FaultSpec], mode: Mode, physics_dt_ns: u64) -> Vec<Self> {
        let mut plan: Vec<FaultSpec> = specs.to_vec();
        plan.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
        let dt = physics_dt_ns.max(1);
        plan.into_iter()
            .enumerate()
            .map(|(k, f)| {
                let hold =
                    (mode == Mode::Lockstep && k < aerograsp_protocol::MAX_HOLDS).then(|| {
                        let t = (f.at_s * 1e9).round() as u64;
                        (t.div_ceil(dt) * dt, k as u32)
                    });
                PlannedFault {
                    at_s: f.at_s,
                    process: f.process,
                    standby: f.standby,
                    action: f.action,
                    hold_ns: hold.map(|h| h.0),
                    hold_index: hold.map(|h| h.1),
                    state: FaultState::Pending,
                }
            })
            .collect()
    }
}

/// What the ensemble does while a process of `kind` is lost.
pub fn loss_effect(kind: ServiceKind) -> &'static str {
    match kind {
        ServiceKind::WindObserver => {
            "the controllers ramp acceleration feedback out over control.af_ramp_s"
        }
        ServiceKind::ArmCtl => "the arm holds its joints (the plant stops a stale joint command)",
        ServiceKind::StateEstimator | ServiceKind::PositionCtl | ServiceKind::AttitudeCtl => {
            "no fresh control: the plant's actuator fail-safe holds, then descends"
        }
        ServiceKind::MavlinkBridge => {
            "the autopilot's setpoints and the ensemble's sensors stop: the autopilot's \
             offboard-loss fail-safe flies"
        }
        ServiceKind::MocapUdp => {
            "no motion capture: the estimator dead-reckons on the IMU until it is back"
        }
        ServiceKind::PlantSim => "the run ends",
    }
}

impl<C: Children> Supervisor<C> {
    /// The active generation of `slot` exited (`what` says how). Only a critical process's
    /// death ends the run; any other is failed over, restarted, or left down (degraded).
    pub(crate) fn active_exited(
        &mut self,
        slot: usize,
        generation: u32,
        what: String,
        wall_ns: u64,
    ) {
        let criticality = self.ens.processes[slot].service.criticality();
        if slot == self.plant_slot || criticality == Criticality::Critical {
            self.event(Event::Fatal(what));
            return;
        }
        let standby = self
            .members
            .iter()
            .position(|m| m.slot == slot && m.part == Part::Standby && m.alive() && m.in_table);
        if let Some(sb) = standby {
            let t = self.clock_ns(wall_ns);
            self.fail_over(slot, generation, sb, &what, t, wall_ns);
            self.plan_restart(slot, wall_ns);
            return;
        }
        self.table.remove_member(slot, generation);
        let restarting = self.plan_restart(slot, wall_ns);
        self.degraded = true;
        match self.slots[slot].role.clone() {
            Some(_) if restarting => self.event(Event::RestartingWithoutStandby { what }),
            Some(role) => {
                self.slots[slot].down = true;
                self.event(Event::RoleDown { what, role });
            }
            None => {
                self.slots[slot].down = !restarting;
                self.degrade(slot, what, restarting, wall_ns);
            }
        }
    }

    /// Record and report that `slot` is lost (`restarting`: for now), the run going on.
    pub(crate) fn degrade(&mut self, slot: usize, reason: String, restarting: bool, wall_ns: u64) {
        let p = &self.ens.processes[slot];
        let record = DegradationRecord {
            process: p.name.clone(),
            criticality: p.service.criticality().as_str().to_string(),
            reason,
            effect: loss_effect(p.service).to_string(),
            at_s: self.mission_s(self.clock_ns(wall_ns)),
            restarting,
        };
        self.degradations.push(record.clone());
        self.event(Event::Degraded(Box::new(record)));
    }

    /// The standby (member index `sb`) takes over `slot` at once; `t_detect` (ensemble clock)
    /// is when the failure was detectable, the record's `requested_s`.
    pub(crate) fn fail_over(
        &mut self,
        slot: usize,
        dead: u32,
        sb: usize,
        cause: &str,
        t_detect: u64,
        wall_ns: u64,
    ) {
        let decided = self.clock_ns(wall_ns).max(t_detect);
        let to = self.members[sb].generation;
        self.members[sb].part = Part::Active;
        self.table.take_over(slot, to);
        self.table.remove_member(slot, dead);
        let committed = match self.mode {
            // The decision's own cost, measured.
            Mode::Realtime => aerograsp_runtime::monotonic_ns().max(decided),
            Mode::Lockstep => decided,
        };
        let record = FailoverRecord {
            role: self.slots[slot].role.clone().unwrap_or_default(),
            process: self.members[sb].name.clone(),
            from_generation: dead,
            to_generation: to,
            cause: cause.to_string(),
            requested_s: self.mission_s(t_detect),
            committed_s: self.mission_s(committed),
            handover_ms: committed.saturating_sub(t_detect) as f64 * 1e-6,
            effect: FlightEffect::default(),
        };
        self.failover_records.push(record.clone());
        self.event(Event::FailedOver(Box::new(record)));
    }

    /// Decide whether `slot` is restarted after `exit`; returns whether it is.
    /// Every exit that comes here is one the supervisor did not ask for (retired and stopped
    /// processes never do): a child that ends by itself — a SIGTERM from someone else, a clean
    /// exit it should not have made — has failed, whatever its status says. `on-failure` used
    /// to read the status, so one `kill PID` (exit 0) of position-ctl left the role down and the
    /// fail-safe landing the vehicle.
    pub(crate) fn plan_restart(&mut self, slot: usize, wall_ns: u64) -> bool {
        if slot == self.plant_slot {
            return false;
        }
        let now = self.clock_ns(wall_ns);
        match self.slots[slot].backoff.plan(false, now) {
            RestartPlan::NotWanted => false,
            RestartPlan::Exhausted => {
                // The budget guards against a crash loop of a standby beside a healthy process
                // in control. A slot with nobody alive is a role down (the fail-safe landing
                // the vehicle) or a lost function: safety over crash-loop protection, so it is
                // restarted anyway, at the longest back-off. Seen in a 30-minute soak: six
                // attitude faults within a minute left no attitude controller at all.
                let alone = !self.members.iter().any(|m| m.slot == slot && m.alive());
                let p = &self.ens.processes[slot];
                let after_s = p.supervision.restart_delay_max_s;
                let e = Event::RestartsExhausted {
                    name: p.name.clone(),
                    max_restarts: p.supervision.max_restarts,
                    window_s: p.supervision.restart_window_s,
                    anyway_after_s: alone.then_some(after_s),
                };
                self.event(e);
                if alone {
                    self.slots[slot].pending_restart = Some(now + (after_s * 1e9).round() as u64);
                }
                alone
            }
            RestartPlan::After(delay_ns) => {
                self.slots[slot].pending_restart = Some(now + delay_ns);
                true
            }
        }
    }

    /// Start the restarts that are due. In lockstep the process starts at once and joins the
    /// clock at the due tick (on its loop's grid), so the back-off is sim time and the join
    /// does not depend on how fast the process started.
    pub(crate) fn restarts_due(&mut self, wall_ns: u64) {
        let clock = self.clock_ns(wall_ns);
        for slot in 0..self.slots.len() {
            let Some(due) = self.slots[slot].pending_restart else {
                continue;
            };
            if self.mode == Mode::Realtime && clock < due {
                continue;
            }
            self.slots[slot].pending_restart = None;
            self.slots[slot].backoff.record(due);
            let generation = self.take_generation(slot);
            let has_active = self.active_of(slot).is_some();
            let (part, variant) = if has_active {
                (Part::Standby, self.standby_variant(slot))
            } else {
                (Part::Active, self.slots[slot].variant.clone())
            };
            if let Err(e) = self.spawn(slot, generation, variant, part, wall_ns) {
                // A restart that cannot start leaves the slot as it is (its standby in control,
                // or down: the fail-safe or the degraded mode), and the run going.
                self.degraded = true;
                if part == Part::Active {
                    self.slots[slot].down = true;
                }
                self.degrade(slot, format!("restart failed: {e}"), false, wall_ns);
                continue;
            }
            if part == Part::Active {
                // Nobody else is in control: the restarted one is, from its first output.
                self.table.take_over(slot, generation);
                self.slots[slot].down = false;
            }
            let mut join = None;
            if self.mode == Mode::Lockstep {
                let period = self.ens.processes[slot].timing.period_ns().max(1);
                let join_ns = due.div_ceil(period) * period;
                match self.table.announce_join(slot, generation, join_ns) {
                    Ok(()) => join = Some(join_ns),
                    Err(e) => self.event(Event::Warning(e.to_string())),
                }
            }
            if let Some(i) = self.member_index(slot, generation) {
                self.members[i].restarted = true;
                self.members[i].join_ns = join;
            }
            self.event(Event::Restarted {
                name: self.ens.processes[slot].name.clone(),
                generation,
                part: part.as_str(),
            });
        }
    }

    /// `on_miss = "fail-over"`: an active process missing more than `miss_limit` deadlines
    /// (late starts plus overruns) within one second is killed and its standby takes over —
    /// only when that helps. Without a healthy standby it stays in control: a late controller
    /// still flies, a killed one leaves the vehicle to the fail-safe. And when the standby,
    /// which runs beside it on the same inputs, missed more than half as many in the same
    /// second, the machine is overloaded, not the controller. Found: under SCHED_OTHER beside
    /// three CPU hogs the policy killed one healthy controller after the other until none was
    /// left (3 runs of 3 ended in the fail-safe's descent; README, "Faults").
    pub(crate) fn deadline_policy(&mut self, wall_ns: u64) {
        fn misses_of(m: &super::members::Member) -> u64 {
            // A triggered loop that runs late shows as overruns rather than late starts.
            m.last.map(|h| h.deadline_misses + h.overruns).unwrap_or(0)
        }
        for slot in 0..self.slots.len() {
            let p = &self.ens.processes[slot];
            if p.supervision.on_miss != OnMiss::FailOver {
                continue;
            }
            let limit = p.supervision.miss_limit;
            let Some(active) = self.active_of(slot) else {
                continue;
            };
            let (misses, generation) = (misses_of(active), active.generation);
            let standby = self
                .healthy_standby(slot, wall_ns)
                .map(|i| (self.members[i].generation, misses_of(&self.members[i])));
            let fresh = MissWindow {
                start_ns: wall_ns,
                generation,
                misses_at_start: misses,
                standby,
            };
            let Some(w) = self.slots[slot].miss_window else {
                self.slots[slot].miss_window = Some(fresh);
                continue;
            };
            // A new generation in control or a new standby: a new window.
            if w.generation != generation || w.standby.map(|s| s.0) != standby.map(|s| s.0) {
                self.slots[slot].miss_window = Some(fresh);
                continue;
            }
            let missed = misses.saturating_sub(w.misses_at_start);
            if missed <= limit {
                if wall_ns.saturating_sub(w.start_ns) >= 1_000_000_000 {
                    self.slots[slot].miss_window = Some(fresh);
                }
                continue;
            }
            self.slots[slot].miss_window = Some(fresh);
            let Some(i) = self.member_index(slot, generation) else {
                continue;
            };
            let name = self.members[i].name.clone();
            let standby_missed = match (w.standby, standby) {
                (Some((_, at_start)), Some((_, now))) => Some(now.saturating_sub(at_start)),
                _ => None,
            };
            match standby_missed {
                None => self.event(Event::Warning(format!(
                    "{name} (generation {generation}) missed {missed} deadlines within 1 s (more than {limit}), but no healthy standby can take over: it stays in control"
                ))),
                Some(sb) if sb.saturating_mul(2) > limit => self.event(Event::Warning(format!(
                    "{name} (generation {generation}) missed {missed} deadlines within 1 s and its standby {sb}: the machine is overloaded, not the controller; it stays in control"
                ))),
                Some(_) => {
                    let why = format!(
                        "{name} (generation {generation}) missed more than {limit} deadlines within 1 s"
                    );
                    self.kill_member(i, why.clone());
                    self.event(Event::DeadlineKill { why });
                }
            }
        }
    }

    /// Lockstep: a generation announced to join that is not ready within the ensemble's
    /// `ready_timeout_s` is killed (the clock would otherwise wait for it forever); its death
    /// is then handled like any other.
    pub(crate) fn join_timeouts(&mut self, wall_ns: u64) {
        let timeout_ns = (self.ens.ensemble.ready_timeout_s * 1e9) as u64;
        let table = self.table.get();
        let late: Vec<(usize, u32)> = self
            .members
            .iter()
            .filter(|m| m.alive() && !m.ready && m.kill_reason.is_none())
            .filter(|m| table.join_of(m.slot, m.generation).is_some())
            .filter(|m| wall_ns.saturating_sub(m.spawned_ns) > timeout_ns)
            .map(|m| (m.slot, m.generation))
            .collect();
        for (slot, generation) in late {
            if let Some(i) = self.member_index(slot, generation) {
                let why = format!(
                    "{} (generation {generation}) was not ready within {} s of its start",
                    self.members[i].name, self.ens.ensemble.ready_timeout_s
                );
                self.kill_member(i, why.clone());
                self.event(Event::Warning(why));
            }
        }
    }

    /// Processes told to go that are still there after the shutdown timeout are killed.
    pub(crate) fn linger_check(&mut self, wall_ns: u64) {
        let timeout_ns = (self.ens.ensemble.shutdown_timeout_s * 1e9) as u64;
        let mut lingering = Vec::new();
        for m in &mut self.members {
            if let Some(t) = m.stop_sent_ns {
                if m.alive() && wall_ns.saturating_sub(t) > timeout_ns {
                    m.stop_sent_ns = None;
                    lingering.push((m.slot, m.generation, m.name.clone()));
                }
            }
        }
        for (slot, generation, name) in lingering {
            self.children.kill(slot, generation);
            self.event(Event::Lingered { name, generation });
        }
    }

    /// Planned faults that are due: the signal to the process in control (or its standby), as
    /// `kill` from a shell would. In lockstep the clock waits at the fault's tick until a killed
    /// victim's exit has been handled; a hung one is continued when its time is up.
    pub(crate) fn planned_faults(&mut self, wall_ns: u64) {
        if self.mode == Mode::Realtime && self.epoch_ns == 0 {
            return;
        }
        let clock = self.clock_ns(wall_ns);
        let t = self.mission_s(clock);
        for k in 0..self.faults.len() {
            if let FaultState::Stopped {
                slot,
                generation,
                cont_at_ns,
            } = self.faults[k].state
            {
                if wall_ns >= cont_at_ns {
                    // Continued only if nothing killed it meanwhile (a watchdog may have).
                    if self
                        .member_index(slot, generation)
                        .is_some_and(|i| self.members[i].alive())
                    {
                        self.children.signal(slot, generation, libc::SIGCONT);
                    }
                    self.faults[k].state = FaultState::Done;
                }
            }
        }
        for k in 0..self.faults.len() {
            let f = &self.faults[k];
            if f.state != FaultState::Pending {
                continue;
            }
            let due = match f.hold_ns {
                // The clock cannot pass the hold: reaching it means waiting there.
                Some(h) => self.plant_clock_ns() >= h,
                None => t >= f.at_s,
            };
            if !due {
                // Holds come in time order: a later one is not due before this one.
                break;
            }
            let part = if f.standby {
                Part::Standby
            } else {
                Part::Active
            };
            let victim = self
                .members
                .iter()
                .find(|m| m.name == f.process && m.part == part && m.alive())
                .map(|m| (m.slot, m.generation, m.pid));
            let action = f.action;
            match victim {
                Some((slot, generation, pid)) => {
                    match action {
                        FaultAction::Kill => self.children.kill(slot, generation),
                        a => self.children.signal(slot, generation, a.signal()),
                    }
                    self.faults[k].state = match action {
                        FaultAction::Hang { ms } => FaultState::Stopped {
                            slot,
                            generation,
                            cont_at_ns: wall_ns + (ms * 1e6) as u64,
                        },
                        _ => FaultState::Killed { slot, generation },
                    };
                    let name = self.faults[k].process.clone();
                    self.event(Event::InjectedFault {
                        name,
                        generation,
                        pid,
                        at_s: t,
                        action,
                    });
                }
                None => self.faults[k].state = FaultState::Done,
            }
        }
    }

    /// Release the lockstep holds of faults whose victims' exits were handled (or that had no
    /// victim), after this pass's fail-over and restart decisions are in the table.
    pub(crate) fn release_handled_faults(&mut self) {
        for k in 0..self.faults.len() {
            if let FaultState::Killed { slot, generation } = self.faults[k].state {
                let gone = self
                    .member_index(slot, generation)
                    .is_none_or(|i| !self.members[i].alive());
                if gone {
                    self.faults[k].state = FaultState::Done;
                }
            }
            let released = matches!(
                self.faults[k].state,
                FaultState::Done | FaultState::Stopped { .. }
            );
            if released {
                if let Some(h) = self.faults[k].hold_index.take() {
                    self.table.release_hold(h);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn backoff(policy: RestartPolicy) -> Backoff {
        Backoff {
            policy,
            max_restarts: 3,
            delay_s: 0.5,
            delay_max_s: 1.5,
            window_ns: 10_000_000_000,
            history: Vec::new(),
        }
    }

    #[test]
    fn the_back_off_doubles_up_to_its_cap_and_stops_at_max_restarts_in_the_window() {
        let mut b = backoff(RestartPolicy::OnFailure);
        let s = 1_000_000_000u64;
        assert_eq!(b.plan(false, 0), RestartPlan::After(s / 2));
        b.record(0);
        assert_eq!(b.plan(false, s), RestartPlan::After(s));
        b.record(s);
        // 0.5 · 2² = 2 s, capped at 1.5 s.
        assert_eq!(b.plan(false, 2 * s), RestartPlan::After(3 * s / 2));
        b.record(2 * s);
        assert_eq!(b.plan(false, 3 * s), RestartPlan::Exhausted);
        // The first restart leaves the 10 s window at t = 10 s: one more is allowed, and the
        // delay counts only the restarts still inside.
        assert_eq!(b.plan(false, 10 * s), RestartPlan::After(3 * s / 2));
        assert_eq!(b.restarts(), 2);
        assert_eq!(b.plan(false, 13 * s), RestartPlan::After(s / 2));
    }

    #[test]
    fn the_policy_decides_which_exits_restart() {
        assert_eq!(
            backoff(RestartPolicy::Never).plan(false, 0),
            RestartPlan::NotWanted
        );
        assert_eq!(
            backoff(RestartPolicy::OnFailure).plan(true, 0),
            RestartPlan::NotWanted
        );
        assert!(matches!(
            backoff(RestartPolicy::Always).plan(true, 0),
            RestartPlan::After(_)
        ));
    }

    #[test]
    fn fault_specs_parse_and_print_back_and_bad_ones_are_refused() {
        for arg in [
            "9:kill:attitude-ctl",
            "9.5:term:position-ctl",
            "12:hang-300:attitude-ctl/standby",
        ] {
            let f = FaultSpec::parse(arg).unwrap();
            assert_eq!(FaultSpec::parse(&f.to_arg()).unwrap(), f);
        }
        let f = FaultSpec::parse("12:hang-300:attitude-ctl/standby").unwrap();
        assert!(f.standby);
        assert_eq!(f.action, FaultAction::Hang { ms: 300.0 });
        for bad in [
            "9:kill",
            "x:kill:a",
            "-1:kill:a",
            "9:nuke:a",
            "9:hang-0:a",
            "9:hang-1e9:a",
            "9:kill:/standby",
        ] {
            assert!(FaultSpec::parse(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn lockstep_faults_hold_the_clock_on_the_physics_grid_in_time_order() {
        let plan = vec![FaultSpec::kill(10.0004, "b"), FaultSpec::kill(2.0, "a")];
        let f = PlannedFault::plan(&plan, Mode::Lockstep, 1_000_000);
        assert_eq!(f[0].process, "a");
        assert_eq!(f[0].hold_ns, Some(2_000_000_000));
        assert_eq!(f[1].hold_ns, Some(10_001_000_000));
        assert_eq!(f[1].hold_index, Some(1));
        let rt = PlannedFault::plan(&plan, Mode::Realtime, 1_000_000);
        assert!(rt.iter().all(|f| f.hold_ns.is_none()));
    }
}
