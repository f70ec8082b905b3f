//! The supervisor's state while an ensemble runs and the pass that moves it on. It owns no
//! ports and no processes: the run loop ([`super::run`]) feeds it heartbeats, exits, trial
//! outputs and control requests, calls [`Supervisor::tick`] with the wall clock, publishes the
//! table when it changed and prints the [`Event`]s it returns. Everything it does to processes
//! goes through [`Children`], so unit tests drive it with a fake.
//!
//! Its concerns have their own rooms: swaps in [`super::swap`], fail-over, restarts, the
//! deadline policy and planned faults in [`super::recovery`], the table in [`super::table`].

use aerograsp_config::{Ensemble, Mode, ServiceKind};
use aerograsp_protocol::{
    FailoverRecord, Heartbeat, ProcessState, ProcessStatus, RoleStatus, StatusReport, SwapRecord,
};
use aerograsp_samples::{Reject, SampleHeader};

use super::events::Event;
use super::members::{Children, Member, Part, SpawnError};
use super::recovery::{Backoff, FaultSpec, MissWindow, PlannedFault};
use super::swap::SwapOp;
use super::table::{next_generation, Table};
use super::watchdog::Watchdog;

/// Per-slot state across generations.
#[derive(Debug)]
pub(crate) struct Slot {
    pub role: Option<String>,
    /// The variant in control (swaps change it).
    pub variant: Option<String>,
    pub next_generation: u32,
    pub backoff: Backoff,
    /// Ensemble clock at which a planned restart is due.
    pub pending_restart: Option<u64>,
    /// Down with no one in control (no standby, no restart allowed).
    pub down: bool,
    pub miss_window: Option<MissWindow>,
}

pub struct Supervisor<C: Children> {
    pub ens: Ensemble,
    pub mode: Mode,
    pub prefix: String,
    pub children: C,
    pub members: Vec<Member>,
    pub(crate) slots: Vec<Slot>,
    pub table: Table,
    pub(crate) swaps: Vec<SwapOp>,
    /// The scenario's swaps started so far.
    pub(crate) next_scheduled: usize,
    pub(crate) schedule_ticks: Vec<(u64, u64)>,
    pub swap_records: Vec<SwapRecord>,
    pub failover_records: Vec<FailoverRecord>,
    /// Ensemble-clock epoch of the mission (the go), real time.
    pub epoch_ns: u64,
    /// Something failed during the run (exit code 1 at the end).
    pub degraded: bool,
    pub(crate) plant_slot: usize,
    pub(crate) faults: Vec<PlannedFault>,
    /// The watchdogs' view of each judged generation's outputs.
    pub(crate) watch: Watchdog,
    /// Processes lost or not restarted, the run going on without them.
    pub degradations: Vec<aerograsp_protocol::DegradationRecord>,
    /// Samples the supervisor refused: heartbeats and controller outputs from a process other
    /// than the one the table lists for the producer and generation they claim.
    pub rejects: aerograsp_samples::RejectCounters,
    /// Processes not of the ensemble found attached to its services, and what was done.
    pub intruders: Vec<super::census::IntruderRecord>,
    /// Processes the run's owner asked to be counted as observers (`aerograsp record`
    /// attaching): never judged intruders.
    pub observers: std::collections::BTreeSet<u32>,
    events: Vec<Event>,
}

impl<C: Children> Supervisor<C> {
    /// `kill_plan`: planned faults (`up --kill-at`, `--fault-at`). In lockstep the clock waits
    /// at each one's tick while it is carried out.
    pub fn new(
        ens: Ensemble,
        mode: Mode,
        prefix: &str,
        children: C,
        kill_plan: &[FaultSpec],
    ) -> Self {
        let slots = ens
            .processes
            .iter()
            .map(|p| Slot {
                role: p.role.clone(),
                variant: p.variant.clone(),
                next_generation: if p.standby { 3 } else { 2 },
                backoff: Backoff::new(p),
                pending_restart: None,
                down: false,
                miss_window: None,
            })
            .collect();
        let plant_slot = ens
            .processes
            .iter()
            .position(|p| p.service == ServiceKind::PlantSim)
            .unwrap_or(0);
        let dt = ens.physics_dt_ns();
        let schedule_ticks = aerograsp_runtime::service::lockstep_swap_ticks(&ens, dt);
        let faults = PlannedFault::plan(kill_plan, mode, dt);
        let holds: Vec<u64> = faults.iter().filter_map(|f| f.hold_ns).collect();
        Self {
            table: Table::initial(&ens, &holds),
            ens,
            mode,
            prefix: prefix.to_string(),
            children,
            members: Vec::new(),
            slots,
            swaps: Vec::new(),
            next_scheduled: 0,
            schedule_ticks,
            swap_records: Vec::new(),
            failover_records: Vec::new(),
            epoch_ns: 0,
            degraded: false,
            plant_slot,
            faults,
            watch: Watchdog::default(),
            degradations: Vec::new(),
            rejects: Default::default(),
            intruders: Vec::new(),
            observers: Default::default(),
            events: Vec::new(),
        }
    }

    /// Judge the census's newest list of who is attached to the ensemble's services: every
    /// process that is not a member (of any generation) or started by one, not this supervisor
    /// (`own_pid`, as iceoryx2 stamps it) and not a control-channel client is an intruder,
    /// judged once.
    /// Returns the pids to kill now.
    pub fn on_census(&mut self, holders: &[(u32, String)], own_pid: u32, wall_ns: u64) -> Vec<u32> {
        // Every member's pid, also one that ended since the census listed it, and each one as
        // iceoryx2 sees it: the table's identities, read once at spawn (not a /proc read per
        // member on every census, growing with every generation ever run).
        let mut known: std::collections::BTreeSet<u32> =
            self.members.iter().map(|m| m.pid).collect();
        known.extend(
            self.table
                .get()
                .identities
                .iter()
                .flatten()
                .filter(|i| i.generation != 0)
                .map(|i| i.pid),
        );
        known.insert(own_pid);
        known.extend(self.intruders.iter().map(|r| r.pid));
        known.extend(self.observers.iter().copied());
        let control = format!("{}/{}", self.prefix, aerograsp_bus::CONTROL_SERVICE);
        let mut kill = Vec::new();
        for intruder in super::census::intruders(holders, &known, &control) {
            // A process a member (or this supervisor) started is of the ensemble.
            if super::census::ancestors(intruder.pid)
                .iter()
                .any(|a| known.contains(a))
            {
                continue;
            }
            let command = super::census::command_of(intruder.pid);
            let same_view =
                command != "?" && aerograsp_bus::iceoryx_pid(intruder.pid) == intruder.pid;
            let spared = super::census::spare_reason(
                self.ens.supervisor.evict_foreign,
                same_view,
                &command,
                &self.prefix,
            );
            if spared.is_none() {
                kill.push(intruder.pid);
            }
            let record = super::census::IntruderRecord {
                pid: intruder.pid,
                command,
                services: intruder.services,
                t_s: self.mission_now_s(wall_ns),
                killed: spared.is_none(),
                spared,
            };
            self.intruders.push(record.clone());
            self.event(Event::Intruder(Box::new(record)));
        }
        kill
    }

    /// What happened since the last call, in order.
    pub fn take_events(&mut self) -> Vec<Event> {
        std::mem::take(&mut self.events)
    }

    pub(crate) fn event(&mut self, e: Event) {
        self.events.push(e);
    }

    /// Spawn every process of the file (and the standbys), generation 1 (standby 2). The
    /// table lists them all from the start: the go waits for every one.
    pub fn spawn_all(&mut self, wall_ns: u64) -> Result<(), SpawnError> {
        for slot in 0..self.ens.processes.len() {
            let variant = self.slots[slot].variant.clone();
            self.spawn(slot, 1, variant, Part::Active, wall_ns)?;
            if self.ens.processes[slot].standby {
                let v = self.standby_variant(slot);
                self.spawn(slot, 2, v, Part::Standby, wall_ns)?;
            }
        }
        for m in &mut self.members {
            m.in_table = true;
        }
        Ok(())
    }

    /// The next generation of `slot` (the lockstep residue rule, [`next_generation`]).
    pub(crate) fn take_generation(&mut self, slot: usize) -> u32 {
        let live: Vec<u32> = self
            .members
            .iter()
            .filter(|m| m.slot == slot && m.alive())
            .map(|m| m.generation)
            .collect();
        let g = next_generation(self.slots[slot].next_generation, &live);
        self.slots[slot].next_generation = g + 1;
        g
    }

    /// The variant a new standby of `slot` runs: the fixed fallback if configured, else the
    /// variant in control.
    pub(crate) fn standby_variant(&self, slot: usize) -> Option<String> {
        self.ens.processes[slot]
            .standby_variant
            .clone()
            .or_else(|| self.slots[slot].variant.clone())
    }

    pub(crate) fn spawn(
        &mut self,
        slot: usize,
        generation: u32,
        variant: Option<String>,
        part: Part,
        wall_ns: u64,
    ) -> Result<(), SpawnError> {
        let pid = self.children.spawn(slot, generation, variant.as_deref())?;
        self.list_identity(slot, generation, pid);
        let name = self.ens.processes[slot].name.clone();
        self.members.push(Member::new(
            slot, name, generation, variant, part, pid, wall_ns,
        ));
        Ok(())
    }

    /// List process `pid` in the table as generation `generation` of `slot`, so consumers take
    /// that generation's samples from it and from no other process.
    pub(crate) fn list_identity(&mut self, slot: usize, generation: u32, pid: u32) {
        if let Err(e) = self
            .table
            .set_identity(slot, generation, aerograsp_bus::iceoryx_pid(pid))
        {
            self.event(Event::Warning(e.to_string()));
        }
    }

    /// SIGKILL member `i`, recording why (for its exit's report).
    pub(crate) fn kill_member(&mut self, i: usize, why: String) {
        let m = &mut self.members[i];
        m.kill_reason = Some(why);
        self.children.kill(m.slot, m.generation);
    }

    /// A heartbeat from process `origin_pid`; one from a process other than the one listed for
    /// the producer and generation it claims is refused and counted (a forged heartbeat must
    /// not make a healthy process look hung, nor a hung one healthy).
    pub fn on_heartbeat(&mut self, h: &Heartbeat, origin_pid: u32) {
        if !self.is_listed_sender(&h.header, origin_pid) {
            self.rejects.count(Reject::ForeignPublisher);
            return;
        }
        if let Some(m) = self
            .members
            .iter_mut()
            .find(|m| m.slot == h.header.producer as usize && m.generation == h.header.generation)
        {
            if ProcessState::from_u32(h.state).is_some_and(|s| s != ProcessState::Starting) {
                m.ready = true;
            }
            m.last = Some(*h);
        }
    }

    /// Whether a sample claiming `h`'s producer and generation comes from the process the
    /// table lists for them.
    pub(crate) fn is_listed_sender(&self, h: &SampleHeader, origin_pid: u32) -> bool {
        self.table.get().sent_by(h, origin_pid)
    }

    /// An output of a swap's new generation on trial, with its validation verdict.
    pub fn on_trial_output(&mut self, h: &SampleHeader, verdict: Result<(), Reject>) {
        if let Some(op) = self
            .swaps
            .iter_mut()
            .find(|o| o.slot == h.producer as usize && o.to == h.generation && o.on_trial())
        {
            op.judge(verdict);
        }
    }

    /// The initial members (generation 1 and standbys) that have not reported ready.
    pub fn not_ready(&self) -> Vec<String> {
        self.members
            .iter()
            .filter(|m| !m.ready)
            .map(Member::label)
            .collect()
    }

    /// The ensemble clock: CLOCK_MONOTONIC in real time, the plant's sim time in lockstep.
    pub fn clock_ns(&self, wall_ns: u64) -> u64 {
        match self.mode {
            Mode::Realtime => wall_ns,
            Mode::Lockstep => self.plant_clock_ns(),
        }
    }

    pub(crate) fn plant_clock_ns(&self) -> u64 {
        self.members
            .iter()
            .filter(|m| m.slot == self.plant_slot)
            .filter_map(|m| m.last.map(|h| h.clock_ns))
            .max()
            .unwrap_or(0)
    }

    /// Mission time (s since the go) of an ensemble-clock instant.
    pub fn mission_s(&self, t_ns: u64) -> f64 {
        match self.mode {
            Mode::Realtime => t_ns.saturating_sub(self.epoch_ns) as f64 * 1e-9,
            Mode::Lockstep => t_ns as f64 * 1e-9,
        }
    }

    /// Mission time at wall instant `wall_ns`, once the go was given (None before, in real
    /// time).
    pub fn mission_now_s(&self, wall_ns: u64) -> Option<f64> {
        match self.mode {
            Mode::Realtime => (self.epoch_ns != 0).then(|| self.mission_s(wall_ns)),
            Mode::Lockstep => Some(self.mission_s(self.plant_clock_ns())),
        }
    }

    /// The member in control of `slot`.
    pub fn active_of(&self, slot: usize) -> Option<&Member> {
        self.members
            .iter()
            .find(|m| m.slot == slot && m.part == Part::Active && m.alive())
    }

    pub(crate) fn member_index(&self, slot: usize, generation: u32) -> Option<usize> {
        self.members
            .iter()
            .position(|m| m.slot == slot && m.generation == generation)
    }

    pub(crate) fn add_table_member(&mut self, slot: usize, generation: u32) {
        if let Err(e) = self.table.add_member(slot, generation) {
            self.event(Event::Warning(e.to_string()));
        }
    }

    /// One pass of supervision, after this pass's heartbeats, exits, trial outputs and control
    /// requests were fed in.
    pub fn tick(&mut self, wall_ns: u64) {
        self.planned_faults(wall_ns);
        self.sync_table_members();
        self.start_scheduled_swaps(wall_ns);
        self.advance_swaps(wall_ns);
        self.restarts_due(wall_ns);
        self.deadline_policy(wall_ns);
        self.watchdogs(wall_ns);
        self.linger_check(wall_ns);
        if self.mode == Mode::Lockstep {
            self.join_timeouts(wall_ns);
            let clock = self.plant_clock_ns();
            let members = &self.members;
            self.table.expire_joins(clock, |slot, g| {
                members
                    .iter()
                    .any(|m| m.slot == slot && m.generation == g && m.alive())
            });
        }
        self.release_handled_faults();
    }

    /// List members that became ready (a scheduled lockstep swap's new one joins at its tick).
    fn sync_table_members(&mut self) {
        for i in 0..self.members.len() {
            let m = &self.members[i];
            let eligible = m.alive()
                && m.ready
                && !m.in_table
                && match m.part {
                    Part::Active | Part::Standby => true,
                    Part::Incoming => {
                        self.mode == Mode::Realtime
                            || !self.swaps.iter().any(|o| {
                                o.slot == m.slot && o.to == m.generation && o.scheduled.is_some()
                            })
                    }
                    Part::Retiring | Part::Killed | Part::Exited => false,
                };
            if eligible {
                let (slot, g) = (m.slot, m.generation);
                self.add_table_member(slot, g);
                self.members[i].in_table = true;
                let m = &self.members[i];
                if m.restarted {
                    let e = Event::Rejoined {
                        name: m.name.clone(),
                        generation: g,
                        part: m.part.as_str(),
                        at_s: m.join_ns.map(|j| self.mission_s(j)),
                    };
                    self.event(e);
                }
            }
        }
    }

    /// A child exited: fail over, restart, abort a swap, or give up. Returns whether the exit
    /// was unexpected (its iceoryx2 resources are then cleaned).
    pub fn on_exit(
        &mut self,
        slot: usize,
        generation: u32,
        exit: super::members::Exit,
        wall_ns: u64,
    ) -> bool {
        let Some(i) = self.member_index(slot, generation) else {
            return false;
        };
        let part = self.members[i].part;
        {
            let m = &mut self.members[i];
            m.alive = false;
            m.exit = Some(exit);
            m.part = Part::Exited;
        }
        let what = match self.members[i].kill_reason.take() {
            Some(why) => format!("{why}; killed"),
            None => format!(
                "{} (generation {generation}) exited ({exit})",
                self.members[i].name
            ),
        };
        let unexpected = match part {
            Part::Retiring | Part::Exited => false,
            // Failed over from already and its restart planned: only its resources remain.
            Part::Killed => true,
            Part::Incoming => {
                if let Some(k) = self
                    .swaps
                    .iter()
                    .position(|o| o.slot == slot && o.to == generation)
                {
                    let why = format!("the new process exited during start-up ({exit})");
                    self.abort_swap(k, &why, wall_ns);
                }
                true
            }
            Part::Standby => {
                self.event(Event::StandbyExited { what });
                self.table.remove_member(slot, generation);
                self.plan_restart(slot, wall_ns);
                true
            }
            Part::Active => {
                self.active_exited(slot, generation, what, wall_ns);
                true
            }
        };
        // Lockstep: a restart starts at once and its join tick is announced now, in the same
        // table as the exit. The exit releases a clock that waited for the dead member; a join
        // announced later in the pass (after the dead node's cleanup) could find the clock past
        // it: a restarted estimator then joined 100–600 sim ms late, wall-time dependent (671
        // actuator cycles missed, 383 mm off, in one campaign).
        if unexpected && self.mode == Mode::Lockstep {
            self.restarts_due(wall_ns);
        }
        unexpected
    }

    /// What `aerograsp status --json` prints.
    pub fn status(&self, wall_ns: u64) -> StatusReport {
        let processes = self
            .members
            .iter()
            .filter(|m| m.alive())
            .map(|m| {
                let p = &self.ens.processes[m.slot];
                let h = m.last.unwrap_or_default();
                ProcessStatus {
                    name: m.name.clone(),
                    role: p.role.clone(),
                    generation: m.generation,
                    pid: m.pid,
                    active: m.part == Part::Active,
                    state: m.part.as_str().to_string(),
                    variant: m.variant.clone(),
                    ready: m.ready,
                    rate_hz: p.timing.rate_hz,
                    budget_us: p.timing.budget_ns() as f64 * 1e-3,
                    cycles: h.cycles,
                    deadline_misses: h.deadline_misses,
                    overruns: h.overruns,
                    slips: h.slips,
                    rejected_samples: h.rejected_samples,
                    rejects: h.rejects.to_map(),
                    max_wake_latency_us: h.max_wake_latency_ns as f64 * 1e-3,
                    max_exec_us: h.max_exec_ns as f64 * 1e-3,
                    restarts: self.slots[m.slot].backoff.restarts(),
                    uptime_s: wall_ns.saturating_sub(m.spawned_ns) as f64 * 1e-9,
                    measured_rate_hz: if h.window_ns > 0 {
                        h.window_cycles as f64 * 1e9 / h.window_ns as f64
                    } else {
                        0.0
                    },
                    wake_p99_us: h.window_wake_p99_ns as f64 * 1e-3,
                    exec_p99_us: h.window_exec_p99_ns as f64 * 1e-3,
                }
            })
            .collect();
        let mut roles = std::collections::BTreeMap::new();
        for (slot, p) in self.ens.processes.iter().enumerate() {
            let Some(role) = &p.role else { continue };
            let active = self.active_of(slot);
            roles.insert(
                role.clone(),
                RoleStatus {
                    process: p.name.clone(),
                    active: active.map(|m| m.variant.clone().unwrap_or_else(|| "default".into())),
                    active_generation: active.map(|m| m.generation),
                    variants: self.ens.variants_of(role).map(|v| v.name.clone()).collect(),
                    standby: self
                        .members
                        .iter()
                        .filter(|m| m.slot == slot && m.part == Part::Standby && m.alive())
                        .map(|m| m.generation)
                        .collect(),
                    swap_in_progress: self.swaps.iter().any(|o| o.slot == slot),
                    down: self.slots[slot].down,
                    restarts: self.slots[slot].backoff.restarts(),
                },
            );
        }
        StatusReport {
            ensemble: self.ens.ensemble.name.clone(),
            prefix: self.prefix.clone(),
            mode: self.mode.as_str().to_string(),
            mission_time_s: self.mission_s(self.clock_ns(wall_ns)),
            processes,
            roles,
            swaps: self.swap_records.clone(),
            failovers: self.failover_records.clone(),
        }
    }

    /// Restarts of `slot` so far.
    pub fn restarts(&self, slot: usize) -> usize {
        self.slots[slot].backoff.restarts()
    }

    /// The plant's newest heartbeat (status line, lockstep progress).
    pub fn plant_last(&self) -> Option<Heartbeat> {
        self.members
            .iter()
            .filter(|m| m.slot == self.plant_slot)
            .filter_map(|m| m.last)
            .next_back()
    }

    /// After the stop sequence: record how each remaining child ended. Returns how many
    /// ended abnormally (processes retired or aborted on purpose are not counted).
    pub fn record_stop(&mut self, exits: &[(usize, u32, super::members::Exit, bool)]) -> usize {
        let mut abnormal = 0;
        for (slot, generation, exit, killed) in exits {
            let Some(i) = self.member_index(*slot, *generation) else {
                continue;
            };
            let m = &mut self.members[i];
            let expected = m.part == Part::Retiring || m.stop_sent_ns.is_some();
            if *killed {
                self.events.push(Event::DidNotStop {
                    name: m.name.clone(),
                    generation: *generation,
                });
                abnormal += 1;
            } else if exit.abnormal() && !expected && m.part != Part::Exited {
                abnormal += 1;
            }
            m.alive = false;
            m.exit = Some(*exit);
        }
        abnormal
    }
}
