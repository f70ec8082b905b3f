//! The supervisor's book-keeping while an ensemble runs: every spawned process (one generation
//! of one `[[process]]` slot), the active-generation table consumers obey, hot swaps, fail-over
//! to a standby, restarts with back-off, and the control channel the CLI talks to.
//!
//! Swap protocol (DESIGN.md "Supervisor"): spawn the new generation first; it tracks the active
//! one's handover while its own output is ignored; once it has produced `swap.trial_cycles`
//! valid outputs the supervisor flips the table at one cycle boundary (`effective_ns`), so every
//! consumer switches at the same instant; the old generation is then removed from the members
//! and exits by itself. A new generation that exits, is not ready in time, or publishes invalid
//! output is killed and the old one never stops being in control.

use std::collections::BTreeMap;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use aerograsp_bus::{Bus, ControlCall, ControlServer, Publisher, Subscriber};
use aerograsp_config::{Ensemble, Mode, RestartPolicy, ServiceKind};
use aerograsp_runtime::{monotonic_ns, ServiceArgs};
use aerograsp_samples::*;
use anyhow::{Context, Result};
use serde_json::{json, Value};

use super::up::describe_exit;

/// What one spawned process is to its slot.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Part {
    /// Its output is the one consumers use.
    Active,
    /// Tracks the active one; takes over when it dies.
    Standby,
    /// A swap's new generation, not yet in control.
    Incoming,
    /// Swapped out (or an aborted incoming one): stopping, its exit is expected.
    Retiring,
    /// Gone.
    Exited,
}

impl Part {
    pub fn as_str(&self) -> &'static str {
        match self {
            Part::Active => "active",
            Part::Standby => "standby",
            Part::Incoming => "incoming",
            Part::Retiring => "retiring",
            Part::Exited => "exited",
        }
    }
}

/// One generation of one slot.
pub struct Member {
    pub slot: usize,
    pub name: String,
    pub generation: u32,
    pub variant: Option<String>,
    pub part: Part,
    child: Option<Child>,
    pidfd: Option<OwnedFd>,
    pub pid: u32,
    pub exit: Option<ExitStatus>,
    pub ready: bool,
    pub last: Option<Heartbeat>,
    pub spawned_at: Instant,
    /// When it was told to go (retired or aborted), to kill it if it lingers.
    stop_sent: Option<Instant>,
    /// Listed among its slot's members in the table (only once ready: in lockstep the clock
    /// master waits for every member, so one that cannot answer yet must not be listed).
    in_table: bool,
    /// Why the supervisor killed it (deadline policy), for the fail-over record.
    kill_reason: Option<String>,
}

impl Member {
    pub fn alive(&self) -> bool {
        self.child.is_some()
    }
}

/// Per-slot state across generations.
struct Slot {
    role: Option<String>,
    variant: Option<String>,
    next_generation: u32,
    restarts: Vec<Instant>,
    pending_restart: Option<Instant>,
    /// Down with no one in control (no standby, no restart allowed).
    down: bool,
    /// Deadline-miss monitoring for `on_miss = "fail-over"`: (window start, misses then).
    miss_window: Option<(Instant, u32, u64)>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum SwapPhase {
    Starting,
    Committed,
}

/// One swap in progress.
struct SwapOp {
    role: String,
    slot: usize,
    from: u32,
    to: u32,
    from_variant: Option<String>,
    to_variant: String,
    requested_ns: u64,
    requested_wall: Instant,
    call: Option<ControlCall>,
    /// Index into the scenario's swaps (lockstep: the clock waits for it).
    scheduled: Option<usize>,
    joined: bool,
    phase: SwapPhase,
    valid_outputs: u32,
    invalid: Option<String>,
    effective_ns: u64,
    ready_ms: Option<f64>,
}

/// How the run is going, for the loop in `up`.
pub enum Health {
    Fine,
    /// Stop the ensemble: this process died and nothing can stand in for it.
    Fatal(String),
}

pub struct Supervisor {
    pub ens: Ensemble,
    pub mode: Mode,
    exe: PathBuf,
    base_args: ServiceArgs,
    pub members: Vec<Member>,
    slots: Vec<Slot>,
    table: ActiveGenerations,
    table_pub: Publisher<ActiveGenerations>,
    rotor_trial: Subscriber<RotorCommand>,
    setpoint_trial: Subscriber<AttitudeSetpoint>,
    control: ControlServer,
    swaps: Vec<SwapOp>,
    /// The scenario's swaps started so far.
    next_scheduled: usize,
    schedule_ticks: Vec<(u64, u64)>,
    pub swap_records: Vec<Value>,
    pub failover_records: Vec<Value>,
    /// Ensemble-clock epoch of the mission (the go), real time.
    pub epoch_ns: u64,
    /// Something failed during the run (exit code 1 at the end).
    pub degraded: bool,
    plant_slot: usize,
    /// Fault injection (`up --kill-at`): SIGKILL the process in control of a slot at a
    /// mission time, as `kill -9` would.
    pub kill_plan: Vec<(f64, String)>,
}

impl Supervisor {
    pub fn new(
        ens: Ensemble,
        mode: Mode,
        exe: PathBuf,
        base_args: ServiceArgs,
        bus: &Bus,
    ) -> Result<Self> {
        let mut table = ActiveGenerations::default();
        let mut slots = Vec::new();
        for (i, p) in ens.processes.iter().enumerate() {
            table.active[i] = 1;
            table.previous[i] = 1;
            table.members[i][0] = 1;
            if p.standby {
                table.members[i][1] = 2;
            }
            slots.push(Slot {
                role: p.role.clone(),
                variant: p.variant.clone(),
                next_generation: if p.standby { 3 } else { 2 },
                restarts: Vec::new(),
                pending_restart: None,
                down: false,
                miss_window: None,
            });
        }
        let plant_slot = ens
            .processes
            .iter()
            .position(|p| p.service == ServiceKind::PlantSim)
            .unwrap_or(0);
        let schedule_ticks =
            aerograsp_runtime::service::lockstep_swap_ticks(&ens, ens.physics_dt_ns());
        let mut s = Self {
            ens,
            mode,
            exe,
            base_args,
            members: Vec::new(),
            slots,
            table,
            table_pub: bus.publisher()?,
            rotor_trial: bus.subscriber_deep()?,
            setpoint_trial: bus.subscriber_deep()?,
            control: ControlServer::new(bus).context("opening the control channel")?,
            swaps: Vec::new(),
            next_scheduled: 0,
            schedule_ticks,
            swap_records: Vec::new(),
            failover_records: Vec::new(),
            epoch_ns: 0,
            degraded: false,
            plant_slot,
            kill_plan: Vec::new(),
        };
        s.publish_table()?;
        Ok(s)
    }

    fn publish_table(&mut self) -> Result<()> {
        self.table.revision += 1;
        let t = monotonic_ns();
        self.table_pub.publish(self.table, t, t)?;
        Ok(())
    }

    /// Spawn every process of the file (and the standbys), generation 1 (standby 2).
    pub fn spawn_all(&mut self) -> Result<()> {
        for slot in 0..self.ens.processes.len() {
            let variant = self.slots[slot].variant.clone();
            self.spawn(slot, 1, variant, Part::Active)?;
            if self.ens.processes[slot].standby {
                let v = self.standby_variant(slot);
                self.spawn(slot, 2, v, Part::Standby)?;
            }
        }
        // The table listed them before they were spawned (the go waits for all of them).
        for m in &mut self.members {
            m.in_table = true;
        }
        Ok(())
    }

    /// The next generation of `slot`. Lockstep `done` event ids carry the generation modulo
    /// 16, so one that would share them with a live member of the slot is skipped.
    fn take_generation(&mut self, slot: usize) -> u32 {
        let live: Vec<u32> = self
            .members
            .iter()
            .filter(|m| m.slot == slot && m.alive())
            .map(|m| m.generation % 16)
            .collect();
        let mut g = self.slots[slot].next_generation;
        while live.contains(&(g % 16)) {
            g += 1;
        }
        self.slots[slot].next_generation = g + 1;
        g
    }

    /// The variant a new standby of `slot` runs: the fixed fallback if configured, else the
    /// variant in control.
    fn standby_variant(&self, slot: usize) -> Option<String> {
        self.ens.processes[slot]
            .standby_variant
            .clone()
            .or_else(|| self.slots[slot].variant.clone())
    }

    fn spawn(
        &mut self,
        slot: usize,
        generation: u32,
        variant: Option<String>,
        part: Part,
    ) -> Result<()> {
        let p = &self.ens.processes[slot];
        let command: Vec<String> = match (&variant, &p.role) {
            (Some(v), Some(role)) => self
                .ens
                .variant(role, v)
                .map(|v| v.command.clone())
                .filter(|c| !c.is_empty())
                .unwrap_or_else(|| p.command.clone()),
            _ => p.command.clone(),
        };
        let mut args = self.base_args.clone();
        args.process = p.name.clone();
        args.generation = generation;
        args.variant = variant.clone();
        let mut cmd = if command.is_empty() {
            let mut c = Command::new(&self.exe);
            c.arg("service").arg(p.service.as_str());
            c
        } else {
            let mut c = Command::new(&command[0]);
            c.args(&command[1..]);
            c
        };
        cmd.args(args.to_args()).stdin(Stdio::null());
        let child = cmd
            .spawn()
            .with_context(|| format!("cannot start {} (generation {generation})", p.name))?;
        let pid = child.id();
        // A pidfd becomes readable the moment the child exits: deaths wake the loop at once.
        // SAFETY: pidfd_open on our own child's pid; the fd is owned from here on.
        let fd = unsafe { libc::syscall(libc::SYS_pidfd_open, pid as libc::c_int, 0) };
        let pidfd = (fd >= 0).then(|| unsafe { OwnedFd::from_raw_fd(fd as i32) });
        self.members.push(Member {
            slot,
            name: p.name.clone(),
            generation,
            variant,
            part,
            child: Some(child),
            pidfd,
            pid,
            exit: None,
            ready: false,
            last: None,
            spawned_at: Instant::now(),
            stop_sent: None,
            in_table: false,
            kill_reason: None,
        });
        Ok(())
    }

    /// List members that became ready (a scheduled lockstep swap's new one joins at its tick).
    fn sync_table_members(&mut self) -> Result<()> {
        let mut changed = false;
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
                    Part::Retiring | Part::Exited => false,
                };
            if eligible {
                let (slot, g) = (m.slot, m.generation);
                self.add_table_member(slot, g);
                self.members[i].in_table = true;
                changed = true;
            }
        }
        if changed {
            self.publish_table()?;
        }
        Ok(())
    }

    /// Sleep up to `timeout`, waking as soon as any child exits.
    pub fn wait(&self, timeout: Duration) {
        let mut fds: Vec<libc::pollfd> = self
            .members
            .iter()
            .filter(|m| m.alive())
            .filter_map(|m| m.pidfd.as_ref())
            .map(|fd| libc::pollfd {
                fd: fd.as_raw_fd(),
                events: libc::POLLIN,
                revents: 0,
            })
            .collect();
        if fds.is_empty() {
            std::thread::sleep(timeout);
            return;
        }
        // SAFETY: poll on fds we own, for at most `timeout`.
        unsafe {
            libc::poll(
                fds.as_mut_ptr(),
                fds.len() as libc::nfds_t,
                timeout.as_millis() as i32,
            );
        }
    }

    pub fn read_heartbeats(&mut self, sub: &mut Subscriber<Heartbeat>) -> Result<()> {
        let members = &mut self.members;
        sub.drain(|h| {
            if let Some(m) = members.iter_mut().find(|m| {
                m.slot == h.header.producer as usize && m.generation == h.header.generation
            }) {
                if let Some(s) = ProcessState::from_u32(h.state) {
                    if s != ProcessState::Starting {
                        m.ready = true;
                    }
                }
                m.last = Some(*h);
            }
        })?;
        Ok(())
    }

    /// The initial members (generation 1 and standbys) that have not reported ready.
    pub fn not_ready(&self) -> Vec<String> {
        self.members
            .iter()
            .filter(|m| !m.ready)
            .map(|m| match m.part {
                Part::Standby => format!("{} (standby)", m.name),
                _ => m.name.clone(),
            })
            .collect()
    }

    /// The first start-up death, if any.
    pub fn startup_death(&mut self) -> Option<String> {
        for m in &mut self.members {
            if let Some(c) = m.child.as_mut() {
                if let Ok(Some(status)) = c.try_wait() {
                    m.exit = Some(status);
                    m.child = None;
                    m.part = Part::Exited;
                    return Some(format!("{} exited ({})", m.name, describe_exit(status)));
                }
            }
        }
        None
    }

    /// The ensemble clock: CLOCK_MONOTONIC in real time, the plant's sim time in lockstep.
    pub fn clock_ns(&self) -> u64 {
        match self.mode {
            Mode::Realtime => monotonic_ns(),
            Mode::Lockstep => self.plant_clock_ns(),
        }
    }

    fn plant_clock_ns(&self) -> u64 {
        self.members
            .iter()
            .filter(|m| m.slot == self.plant_slot)
            .filter_map(|m| m.last.map(|h| h.clock_ns))
            .max()
            .unwrap_or(0)
    }

    /// Mission time (s since the go) of an ensemble-clock instant.
    fn mission_s(&self, t_ns: u64) -> f64 {
        match self.mode {
            Mode::Realtime => t_ns.saturating_sub(self.epoch_ns) as f64 * 1e-9,
            Mode::Lockstep => t_ns as f64 * 1e-9,
        }
    }

    /// The member in control of `slot`.
    pub fn active_of(&self, slot: usize) -> Option<&Member> {
        self.members
            .iter()
            .find(|m| m.slot == slot && m.part == Part::Active && m.alive())
    }

    fn member_index(&self, slot: usize, generation: u32) -> Option<usize> {
        self.members
            .iter()
            .position(|m| m.slot == slot && m.generation == generation)
    }

    fn add_table_member(&mut self, slot: usize, generation: u32) {
        let m = &mut self.table.members[slot];
        if m.contains(&generation) {
            return;
        }
        if let Some(free) = m.iter_mut().find(|g| **g == 0) {
            *free = generation;
        } else {
            eprintln!(
                "aerograsp: warning: slot {slot} has {MAX_MEMBERS} live generations; not adding {generation}"
            );
        }
    }

    fn remove_table_member(&mut self, slot: usize, generation: u32) {
        let m = &mut self.table.members[slot];
        let kept: Vec<u32> = m
            .iter()
            .copied()
            .filter(|g| *g != 0 && *g != generation)
            .collect();
        *m = [0; MAX_MEMBERS];
        for (i, g) in kept.into_iter().enumerate() {
            m[i] = g;
        }
    }

    /// One pass of supervision; called every few ms by `up`'s loop.
    pub fn tick(
        &mut self,
        heartbeats: &mut Subscriber<Heartbeat>,
        command: &Publisher<SupervisorCommand>,
    ) -> Result<Health> {
        // Processes started during the run (swaps, standbys, restarts) get the go and the
        // table from the publishers' history once these connect to them; they send rarely.
        command.update_connections()?;
        self.table_pub.update_connections()?;
        self.read_heartbeats(heartbeats)?;
        self.injected_kills();
        self.sync_table_members()?;
        self.check_trial_outputs()?;
        if let Health::Fatal(why) = self.reap()? {
            return Ok(Health::Fatal(why));
        }
        self.serve_control()?;
        self.start_scheduled_swaps()?;
        self.advance_swaps()?;
        self.restarts_due()?;
        self.deadline_policy()?;
        self.linger_check();
        Ok(Health::Fine)
    }

    fn injected_kills(&mut self) {
        if self.kill_plan.is_empty() || (self.mode == Mode::Realtime && self.epoch_ns == 0) {
            return;
        }
        let t = self.mission_s(self.clock_ns());
        let due: Vec<String> = self
            .kill_plan
            .iter()
            .filter(|(at, _)| t >= *at)
            .map(|(_, n)| n.clone())
            .collect();
        self.kill_plan.retain(|(at, _)| t < *at);
        for name in due {
            if let Some(m) = self
                .members
                .iter()
                .find(|m| m.name == name && m.part == Part::Active && m.alive())
            {
                eprintln!(
                    "\naerograsp: --kill-at: SIGKILL to {name} (generation {}, pid {}) at t = {t:.3} s",
                    m.generation, m.pid
                );
                // SAFETY: a signal to our own child.
                unsafe {
                    libc::kill(m.pid as i32, libc::SIGKILL);
                }
            }
        }
    }

    /// Validate what incoming generations publish while on trial.
    fn check_trial_outputs(&mut self) -> Result<()> {
        // Every sample goes straight to its swap (if on trial): nothing is collected per tick.
        let swaps = &mut self.swaps;
        let mut judge = |h: &SampleHeader, verdict: Result<(), Reject>| {
            let Some(op) = swaps.iter_mut().find(|o| {
                o.slot == h.producer as usize
                    && o.to == h.generation
                    && o.phase == SwapPhase::Starting
            }) else {
                return;
            };
            match verdict {
                Ok(()) => op.valid_outputs += 1,
                Err(r) => {
                    if op.invalid.is_none() {
                        op.invalid = Some(format!("published an invalid output ({r:?})"));
                    }
                }
            }
        };
        self.rotor_trial
            .drain(|c| judge(&c.header, c.check_content()))?;
        self.setpoint_trial
            .drain(|c| judge(&c.header, c.check_content()))?;
        Ok(())
    }

    /// Collect exited children and act: fail over, restart, abort a swap, or give up.
    fn reap(&mut self) -> Result<Health> {
        let mut exits = Vec::new();
        for (i, m) in self.members.iter_mut().enumerate() {
            if let Some(c) = m.child.as_mut() {
                if let Ok(Some(status)) = c.try_wait() {
                    m.exit = Some(status);
                    m.child = None;
                    exits.push((i, status));
                }
            }
        }
        let mut cleanup = false;
        for (i, status) in exits {
            let (slot, generation, part) = {
                let m = &self.members[i];
                (m.slot, m.generation, m.part)
            };
            self.members[i].part = Part::Exited;
            let what = match self.members[i].kill_reason.take() {
                Some(why) => format!("{why}; killed"),
                None => format!(
                    "{} (generation {generation}) exited ({})",
                    self.members[i].name,
                    describe_exit(status)
                ),
            };
            match part {
                Part::Retiring | Part::Exited => {}
                Part::Incoming => {
                    cleanup = true;
                    if let Some(k) = self
                        .swaps
                        .iter()
                        .position(|o| o.slot == slot && o.to == generation)
                    {
                        let why = format!(
                            "the new process exited during start-up ({})",
                            describe_exit(status)
                        );
                        self.abort_swap(k, &why)?;
                    }
                }
                Part::Standby => {
                    cleanup = true;
                    eprintln!("\naerograsp: standby {what}");
                    self.remove_table_member(slot, generation);
                    self.publish_table()?;
                    self.plan_restart(slot, status)?;
                }
                Part::Active => {
                    cleanup = true;
                    if slot == self.plant_slot {
                        return Ok(Health::Fatal(what));
                    }
                    let standby = self.members.iter().position(|m| {
                        m.slot == slot && m.part == Part::Standby && m.alive() && m.in_table
                    });
                    match standby {
                        Some(sb) => {
                            self.fail_over(slot, generation, sb, &what)?;
                            self.plan_restart(slot, status)?;
                        }
                        None => {
                            self.remove_table_member(slot, generation);
                            self.publish_table()?;
                            let restarting = self.plan_restart(slot, status)?;
                            if self.slots[slot].role.is_none() && !restarting {
                                return Ok(Health::Fatal(what));
                            }
                            self.degraded = true;
                            if !restarting {
                                self.slots[slot].down = true;
                                eprintln!(
                                    "\naerograsp: {what}; no standby and no restart: the role {:?} is down, the plant's actuator fail-safe is in control",
                                    self.slots[slot].role.as_deref().unwrap_or("?")
                                );
                            } else {
                                eprintln!("\naerograsp: {what}; no standby: restarting it (the plant's fail-safe holds meanwhile)");
                            }
                        }
                    }
                }
            }
        }
        if cleanup {
            // A killed process's ports count against the services' limits until removed.
            let _ = aerograsp_bus::cleanup_dead_nodes(&self.base_args.prefix);
        }
        Ok(Health::Fine)
    }

    /// The standby `sb` takes over `slot` at once.
    fn fail_over(&mut self, slot: usize, dead: u32, sb: usize, cause: &str) -> Result<()> {
        let t_detect = self.clock_ns();
        let to = self.members[sb].generation;
        self.members[sb].part = Part::Active;
        self.table.active[slot] = to;
        self.table.previous[slot] = to;
        self.table.effective_ns[slot] = 0;
        self.remove_table_member(slot, dead);
        self.publish_table()?;
        let committed = self.clock_ns();
        let role = self.slots[slot].role.clone().unwrap_or_default();
        eprintln!("\naerograsp: {cause}; standby generation {to} took over role {role:?}");
        self.failover_records.push(json!({
            "role": role,
            "process": self.members[sb].name,
            "from_generation": dead,
            "to_generation": to,
            "cause": cause,
            "requested_s": self.mission_s(t_detect),
            "committed_s": self.mission_s(committed),
            "handover_ms": committed.saturating_sub(t_detect) as f64 * 1e-6,
            "missed_actuator_cycles": Value::Null,
            "max_position_deviation_m": Value::Null,
        }));
        Ok(())
    }

    /// Decide whether `slot` is restarted after an exit with `status`; returns whether it is.
    fn plan_restart(&mut self, slot: usize, status: ExitStatus) -> Result<bool> {
        let p = &self.ens.processes[slot];
        let wanted = match p.restart {
            RestartPolicy::Never => false,
            RestartPolicy::OnFailure => !status.success(),
            RestartPolicy::Always => true,
        };
        if !wanted || slot == self.plant_slot {
            return Ok(false);
        }
        let now = Instant::now();
        let window = Duration::from_secs_f64(p.restart_window_s);
        let s = &mut self.slots[slot];
        s.restarts.retain(|t| now.duration_since(*t) < window);
        if s.restarts.len() as u32 >= p.max_restarts {
            eprintln!(
                "\naerograsp: {} restarted {} times within {} s: not restarting it again",
                p.name, p.max_restarts, p.restart_window_s
            );
            return Ok(false);
        }
        // Capped exponential back-off over the restarts in the window.
        let delay =
            (p.restart_delay_s * 2f64.powi(s.restarts.len() as i32)).min(p.restart_delay_max_s);
        s.pending_restart = Some(now + Duration::from_secs_f64(delay));
        Ok(true)
    }

    fn restarts_due(&mut self) -> Result<()> {
        let now = Instant::now();
        for slot in 0..self.slots.len() {
            let due = self.slots[slot].pending_restart.is_some_and(|t| now >= t);
            if !due {
                continue;
            }
            self.slots[slot].pending_restart = None;
            self.slots[slot].restarts.push(now);
            let generation = self.take_generation(slot);
            let has_active = self.active_of(slot).is_some();
            let (part, variant) = if has_active {
                (Part::Standby, self.standby_variant(slot))
            } else {
                (Part::Active, self.slots[slot].variant.clone())
            };
            self.spawn(slot, generation, variant, part)?;
            if part == Part::Active {
                // Nobody else is in control: the restarted one is, from its first output.
                self.table.active[slot] = generation;
                self.table.previous[slot] = generation;
                self.table.effective_ns[slot] = 0;
                self.slots[slot].down = false;
            }
            self.publish_table()?;
            eprintln!(
                "\naerograsp: restarted {} as generation {generation} ({})",
                self.ens.processes[slot].name,
                part.as_str()
            );
        }
        Ok(())
    }

    /// `on_miss = "fail-over"`: an active process missing more than `miss_limit` deadlines in
    /// one second is killed and its standby takes over.
    fn deadline_policy(&mut self) -> Result<()> {
        let now = Instant::now();
        for slot in 0..self.slots.len() {
            let p = &self.ens.processes[slot];
            if p.on_miss != aerograsp_config::OnMiss::FailOver {
                continue;
            }
            let Some(active) = self.active_of(slot) else {
                continue;
            };
            let (generation, misses) = (
                active.generation,
                // A triggered loop that runs late shows as overruns rather than late starts.
                active
                    .last
                    .map(|h| h.deadline_misses + h.overruns)
                    .unwrap_or(0),
            );
            let limit = p.miss_limit;
            let w = &mut self.slots[slot].miss_window;
            match *w {
                Some((start, g, base)) if g == generation => {
                    if misses.saturating_sub(base) > limit {
                        *w = None;
                        if let Some(i) = self.member_index(slot, generation) {
                            let why = format!(
                                "{} (generation {generation}) missed more than {limit} deadlines within 1 s",
                                self.members[i].name
                            );
                            eprintln!("\naerograsp: {why}: failing over");
                            self.members[i].kill_reason = Some(why);
                            if let Some(c) = self.members[i].child.as_mut() {
                                let _ = c.kill();
                            }
                        }
                    } else if now.duration_since(start) >= Duration::from_secs(1) {
                        *w = Some((now, generation, misses));
                    }
                }
                _ => *w = Some((now, generation, misses)),
            }
        }
        Ok(())
    }

    /// Processes told to go that are still there after the shutdown timeout are killed.
    fn linger_check(&mut self) {
        let timeout = Duration::from_secs_f64(self.ens.ensemble.shutdown_timeout_s);
        for m in &mut self.members {
            if let (Some(t), Some(c)) = (m.stop_sent, m.child.as_mut()) {
                if t.elapsed() > timeout {
                    eprintln!(
                        "\naerograsp: {} (generation {}) did not exit after being retired; killing it",
                        m.name, m.generation
                    );
                    let _ = c.kill();
                    m.stop_sent = None;
                }
            }
        }
    }

    /// Start a swap of `role` to `variant`. Err(message) when it cannot even begin.
    fn start_swap(
        &mut self,
        role: &str,
        variant: &str,
        call: &mut Option<ControlCall>,
        scheduled: Option<usize>,
    ) -> std::result::Result<(), String> {
        let Some((slot, _)) = self.ens.role(role) else {
            let roles: Vec<String> = self
                .ens
                .processes
                .iter()
                .filter_map(|p| p.role.clone())
                .collect();
            return Err(format!(
                "no role {role:?} in this ensemble (roles: {})",
                roles.join(", ")
            ));
        };
        if self.ens.variant(role, variant).is_none() {
            let names: Vec<&str> = self
                .ens
                .variants_of(role)
                .map(|v| v.name.as_str())
                .collect();
            return Err(format!(
                "no variant {variant:?} of role {role:?} (variants: {})",
                names.join(", ")
            ));
        }
        if self.swaps.iter().any(|o| o.slot == slot) {
            return Err(format!("a swap of role {role:?} is already in progress"));
        }
        let Some(active) = self.active_of(slot) else {
            return Err(format!(
                "role {role:?} has no process in control to swap from"
            ));
        };
        let from = active.generation;
        let from_variant = active.variant.clone();
        let to = self.take_generation(slot);
        if let Err(e) = self.spawn(slot, to, Some(variant.to_string()), Part::Incoming) {
            return Err(format!("{e:#}"));
        }
        let requested_ns = match (self.mode, scheduled) {
            (Mode::Lockstep, Some(k)) => self.schedule_ticks[k].0,
            _ => self.clock_ns(),
        };
        eprintln!(
            "\naerograsp: swap of role {role:?}: generation {to} ({variant}) starting beside generation {from}"
        );
        self.swaps.push(SwapOp {
            role: role.to_string(),
            slot,
            from,
            to,
            from_variant,
            to_variant: variant.to_string(),
            requested_ns,
            requested_wall: Instant::now(),
            call: call.take(),
            scheduled,
            joined: self.mode == Mode::Realtime,
            phase: SwapPhase::Starting,
            valid_outputs: 0,
            invalid: None,
            effective_ns: 0,
            ready_ms: None,
        });
        Ok(())
    }

    /// The scenario's swaps: lockstep starts the next one as soon as the previous settled (the
    /// clock waits at its ticks); real time starts each one second before its time.
    fn start_scheduled_swaps(&mut self) -> Result<()> {
        let Some(s) = self.ens.scenario.swaps.get(self.next_scheduled).cloned() else {
            return Ok(());
        };
        let k = self.next_scheduled;
        let due = match self.mode {
            Mode::Lockstep => !self.swaps.iter().any(|o| o.scheduled.is_some()),
            Mode::Realtime => {
                self.epoch_ns > 0
                    && self.mission_s(monotonic_ns()) >= s.at_s - 1.0
                    && !self.swaps.iter().any(|o| o.role == s.role)
            }
        };
        if !due {
            return Ok(());
        }
        self.next_scheduled += 1;
        if let Err(msg) = self.start_swap(&s.role, &s.to, &mut None, Some(k)) {
            eprintln!(
                "\naerograsp: scheduled swap {k} at {} s not started: {msg}",
                s.at_s
            );
            self.swap_records.push(json!({
                "role": s.role, "to_variant": s.to, "result": "aborted", "reason": msg,
                "requested_s": s.at_s, "committed_s": Value::Null,
            }));
            self.settle_schedule(k)?;
        }
        Ok(())
    }

    /// Lockstep: let the clock past both waits of scheduled swap `k`.
    fn settle_schedule(&mut self, k: usize) -> Result<()> {
        if self.mode == Mode::Lockstep {
            self.table.swaps_joined = self.table.swaps_joined.max(k as u32 + 1);
            self.table.swaps_settled = self.table.swaps_settled.max(k as u32 + 1);
            self.publish_table()?;
        }
        Ok(())
    }

    fn advance_swaps(&mut self) -> Result<()> {
        let mut k = 0;
        while k < self.swaps.len() {
            let before = self.swaps.len();
            self.advance_swap(k)?;
            if self.swaps.len() == before {
                k += 1;
            }
        }
        Ok(())
    }

    fn advance_swap(&mut self, k: usize) -> Result<()> {
        let now = self.clock_ns();
        let timeout = Duration::from_secs_f64(self.ens.swap.ready_timeout_s);
        let op = &self.swaps[k];
        let (slot, to, from) = (op.slot, op.to, op.from);
        let member_ready = self
            .member_index(slot, to)
            .map(|i| self.members[i].ready && self.members[i].alive())
            .unwrap_or(false);
        match op.phase {
            SwapPhase::Starting => {
                if let Some(why) = op.invalid.clone() {
                    return self.abort_swap(k, &why);
                }
                if member_ready && op.ready_ms.is_none() {
                    let ms = op.requested_wall.elapsed().as_secs_f64() * 1e3;
                    self.swaps[k].ready_ms = Some(ms);
                }
                let op = &self.swaps[k];
                match (self.mode, op.scheduled) {
                    (Mode::Lockstep, Some(idx)) => {
                        let (join_ns, flip_ns) = self.schedule_ticks[idx];
                        let plant = self.plant_clock_ns();
                        if !op.joined {
                            if op.requested_wall.elapsed() > timeout && !member_ready {
                                return self.abort_swap(
                                    k,
                                    &format!(
                                        "the new process was not ready within {} s",
                                        self.ens.swap.ready_timeout_s
                                    ),
                                );
                            }
                            // Join only while the clock waits at the join tick: deterministic.
                            if member_ready && plant >= join_ns {
                                self.swaps[k].joined = true;
                                if let Some(i) = self.member_index(slot, to) {
                                    self.members[i].in_table = true;
                                }
                                self.add_table_member(slot, to);
                                self.table.swaps_joined = idx as u32 + 1;
                                self.publish_table()?;
                            }
                        } else if plant >= flip_ns {
                            // The clock waits at the flip tick: every trial output is out.
                            self.check_trial_outputs()?;
                            let op = &self.swaps[k];
                            if let Some(why) = op.invalid.clone() {
                                return self.abort_swap(k, &why);
                            }
                            if op.valid_outputs < self.ens.swap.trial_cycles {
                                let why = format!(
                                    "only {} valid outputs (of {} required) before the flip",
                                    op.valid_outputs, self.ens.swap.trial_cycles
                                );
                                return self.abort_swap(k, &why);
                            }
                            self.commit(k, flip_ns)?;
                            self.table.swaps_settled = idx as u32 + 1;
                            self.publish_table()?;
                        }
                    }
                    _ => {
                        if op.requested_wall.elapsed() > timeout {
                            let why = if member_ready {
                                format!(
                                    "only {} valid outputs (of {}) within {} s",
                                    op.valid_outputs,
                                    self.ens.swap.trial_cycles,
                                    self.ens.swap.ready_timeout_s
                                )
                            } else {
                                format!(
                                    "the new process was not ready within {} s",
                                    self.ens.swap.ready_timeout_s
                                )
                            };
                            return self.abort_swap(k, &why);
                        }
                        let at_ok = match op.scheduled {
                            Some(idx) => {
                                self.mission_s(now) >= self.ens.scenario.swaps[idx].at_s - 0.01
                            }
                            None => true,
                        };
                        if member_ready && op.valid_outputs >= self.ens.swap.trial_cycles && at_ok {
                            // The flip lands a margin ahead, so every consumer has read it.
                            let margin = (self.ens.swap.commit_margin_ms * 1e6) as u64;
                            self.commit(k, now + margin)?;
                        }
                    }
                }
            }
            SwapPhase::Committed => {
                let retire_ns = op.effective_ns + (self.ens.swap.retire_after_ms * 1e6) as u64;
                if now >= retire_ns {
                    self.retire(slot, from);
                    self.remove_table_member(slot, from);
                    self.publish_table()?;
                    self.swaps.remove(k);
                }
            }
        }
        Ok(())
    }

    /// Flip `slot` to the swap's new generation at `effective_ns`.
    fn commit(&mut self, k: usize, effective_ns: u64) -> Result<()> {
        let (slot, from, to) = (self.swaps[k].slot, self.swaps[k].from, self.swaps[k].to);
        self.table.active[slot] = to;
        self.table.previous[slot] = from;
        self.table.effective_ns[slot] = effective_ns;
        self.publish_table()?;
        if let Some(i) = self.member_index(slot, to) {
            self.members[i].part = Part::Active;
        }
        if let Some(i) = self.member_index(slot, from) {
            // Still running until retired, but no longer in control.
            self.members[i].part = Part::Retiring;
        }
        let variant = self.swaps[k].to_variant.clone();
        self.slots[slot].variant = Some(variant.clone());
        let requested_s = self.mission_s(self.swaps[k].requested_ns);
        let committed_s = self.mission_s(effective_ns);
        let op = &mut self.swaps[k];
        op.phase = SwapPhase::Committed;
        op.effective_ns = effective_ns;
        let record = json!({
            "role": op.role,
            "process": self.ens.processes[slot].name,
            "from_generation": from,
            "to_generation": to,
            "from_variant": op.from_variant,
            "to_variant": op.to_variant,
            "result": "committed",
            "scheduled": op.scheduled.is_some(),
            "requested_s": requested_s,
            "committed_s": committed_s,
            "handover_ms": effective_ns.saturating_sub(op.requested_ns) as f64 * 1e-6,
            "ready_ms": op.ready_ms,
            "trial_outputs": op.valid_outputs,
            "missed_actuator_cycles": Value::Null,
            "max_position_deviation_m": Value::Null,
        });
        eprintln!(
            "\naerograsp: swap of role {:?} committed: generation {to} ({variant}) in control from t = {committed_s:.3} s",
            op.role,
        );
        if let Some(call) = op.call.take() {
            let _ = self.control.reply(&call, &record.to_string());
        }
        self.swap_records.push(record);
        // A standby of the old variant is replaced by one of the new (unless it is a fixed
        // fallback controller).
        if self.ens.processes[slot].standby && self.ens.processes[slot].standby_variant.is_none() {
            let old_standbys: Vec<u32> = self
                .members
                .iter()
                .filter(|m| m.slot == slot && m.part == Part::Standby && m.alive())
                .map(|m| m.generation)
                .collect();
            for g in old_standbys {
                self.retire(slot, g);
                self.remove_table_member(slot, g);
            }
            let g = self.take_generation(slot);
            self.spawn(slot, g, Some(variant), Part::Standby)?;
            self.publish_table()?;
        }
        Ok(())
    }

    /// Tell generation `generation` of `slot` to go: it leaves the members and exits by itself.
    fn retire(&mut self, slot: usize, generation: u32) {
        if let Some(i) = self.member_index(slot, generation) {
            let m = &mut self.members[i];
            if m.alive() {
                m.part = Part::Retiring;
                m.stop_sent = Some(Instant::now());
            }
        }
    }

    fn abort_swap(&mut self, k: usize, why: &str) -> Result<()> {
        let op = self.swaps.remove(k);
        if let Some(i) = self.member_index(op.slot, op.to) {
            let m = &mut self.members[i];
            if let Some(c) = m.child.as_mut() {
                let _ = c.kill();
            }
            if m.part != Part::Exited {
                m.part = Part::Retiring;
            }
        }
        self.remove_table_member(op.slot, op.to);
        if let (Mode::Lockstep, Some(idx)) = (self.mode, op.scheduled) {
            self.table.swaps_joined = self.table.swaps_joined.max(idx as u32 + 1);
            self.table.swaps_settled = self.table.swaps_settled.max(idx as u32 + 1);
        }
        self.publish_table()?;
        self.degraded |= op.scheduled.is_some();
        eprintln!(
            "\naerograsp: swap of role {:?} to {:?} ABORTED: {why}; generation {} stays in control",
            op.role, op.to_variant, op.from
        );
        let record = json!({
            "role": op.role,
            "process": self.ens.processes[op.slot].name,
            "from_generation": op.from,
            "to_generation": op.to,
            "from_variant": op.from_variant,
            "to_variant": op.to_variant,
            "result": "aborted",
            "reason": why,
            "scheduled": op.scheduled.is_some(),
            "requested_s": self.mission_s(op.requested_ns),
            "committed_s": Value::Null,
            "handover_ms": Value::Null,
            "trial_outputs": op.valid_outputs,
        });
        if let Some(call) = op.call {
            let _ = self.control.reply(&call, &record.to_string());
        }
        self.swap_records.push(record);
        Ok(())
    }

    fn serve_control(&mut self) -> Result<()> {
        while let Some(call) = self.control.receive()? {
            let req = *call.payload();
            match req.kind {
                CONTROL_STATUS => {
                    let s = self.status_json();
                    let _ = self.control.reply(&call, &s.to_string());
                }
                CONTROL_SWAP => {
                    let (role, variant) = (req.role(), req.variant());
                    let mut call = Some(call);
                    if let Err(msg) = self.start_swap(&role, &variant, &mut call, None) {
                        eprintln!("\naerograsp: swap request refused: {msg}");
                        if let Some(call) = call {
                            let reply = json!({"result": "refused", "reason": msg,
                                               "role": role, "to_variant": variant});
                            let _ = self.control.reply(&call, &reply.to_string());
                        }
                    }
                }
                other => {
                    let reply = json!({"result": "refused",
                                       "reason": format!("unknown request kind {other}")});
                    let _ = self.control.reply(&call, &reply.to_string());
                }
            }
        }
        Ok(())
    }

    /// What `aerograsp status --json` prints.
    pub fn status_json(&self) -> Value {
        let processes: Vec<Value> = self
            .members
            .iter()
            .filter(|m| m.alive())
            .map(|m| {
                let p = &self.ens.processes[m.slot];
                let h = m.last.unwrap_or_default();
                json!({
                    "name": m.name,
                    "role": p.role,
                    "generation": m.generation,
                    "pid": m.pid,
                    "active": m.part == Part::Active,
                    "state": m.part.as_str(),
                    "variant": m.variant,
                    "ready": m.ready,
                    "rate_hz": p.rate_hz,
                    "budget_us": p.budget_ns() as f64 * 1e-3,
                    "cycles": h.cycles,
                    "deadline_misses": h.deadline_misses,
                    "overruns": h.overruns,
                    "slips": h.slips,
                    "rejected_samples": h.rejected_samples,
                    "max_wake_latency_us": h.max_wake_latency_ns as f64 * 1e-3,
                    "max_exec_us": h.max_exec_ns as f64 * 1e-3,
                    "restarts": self.slots[m.slot].restarts.len(),
                    "uptime_s": m.spawned_at.elapsed().as_secs_f64(),
                })
            })
            .collect();
        let mut roles = serde_json::Map::new();
        for (slot, p) in self.ens.processes.iter().enumerate() {
            let Some(role) = &p.role else { continue };
            let active = self.active_of(slot);
            roles.insert(
                role.clone(),
                json!({
                    "process": p.name,
                    "active": active.map(|m| m.variant.clone().unwrap_or_else(|| "default".into())),
                    "active_generation": active.map(|m| m.generation),
                    "variants": self.ens.variants_of(role).map(|v| v.name.clone()).collect::<Vec<_>>(),
                    "standby": self.members.iter().filter(|m| m.slot == slot && m.part == Part::Standby && m.alive()).map(|m| m.generation).collect::<Vec<_>>(),
                    "swap_in_progress": self.swaps.iter().any(|o| o.slot == slot),
                    "down": self.slots[slot].down,
                    "restarts": self.slots[slot].restarts.len(),
                }),
            );
        }
        json!({
            "ensemble": self.ens.ensemble.name,
            "prefix": self.base_args.prefix,
            "mode": self.mode.as_str(),
            "mission_time_s": self.mission_s(self.clock_ns()),
            "processes": processes,
            "roles": roles,
            "swaps": self.swap_records,
            "failovers": self.failover_records,
        })
    }

    /// Stop request, SIGTERM, wait, SIGKILL what is left. Returns how many ended abnormally
    /// (processes that were retired or aborted on purpose are not counted).
    pub fn stop_all(
        &mut self,
        command: &mut Publisher<SupervisorCommand>,
        timeout_s: f64,
    ) -> usize {
        let t = monotonic_ns();
        let _ = command.publish(
            SupervisorCommand {
                run_state: RUN_STATE_STOP,
                ..Default::default()
            },
            t,
            t,
        );
        for m in &self.members {
            if let Some(c) = &m.child {
                // SAFETY: SIGTERM to our own child.
                unsafe {
                    libc::kill(c.id() as i32, libc::SIGTERM);
                }
            }
        }
        let deadline = Instant::now() + Duration::from_secs_f64(timeout_s);
        loop {
            for m in &mut self.members {
                if let Some(c) = m.child.as_mut() {
                    if let Ok(Some(status)) = c.try_wait() {
                        m.exit = Some(status);
                        m.child = None;
                    }
                }
            }
            if self.members.iter().all(|m| m.child.is_none()) || Instant::now() > deadline {
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        let mut abnormal = 0;
        for m in &mut self.members {
            let expected = matches!(m.part, Part::Retiring) || m.stop_sent.is_some();
            if let Some(mut c) = m.child.take() {
                eprintln!(
                    "aerograsp: {} (generation {}) did not stop within {timeout_s} s; killing it",
                    m.name, m.generation
                );
                let _ = c.kill();
                m.exit = c.wait().ok();
                abnormal += 1;
            } else if let Some(s) = m.exit {
                if !s.success() && !expected && m.part != Part::Exited {
                    abnormal += 1;
                }
            }
        }
        abnormal
    }

    /// Fill the swap and fail-over records' effect on the flight from plant-sim's evaluation.
    pub fn attach_transitions(&mut self, run_dir: &Path) {
        let eval: Value = std::fs::read_to_string(run_dir.join("evaluation.json"))
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok())
            .unwrap_or(Value::Null);
        let Some(transitions) = eval["transitions"].as_array() else {
            return;
        };
        let names: BTreeMap<String, usize> = self
            .ens
            .processes
            .iter()
            .enumerate()
            .map(|(i, p)| (p.name.clone(), i))
            .collect();
        for rec in self
            .swap_records
            .iter_mut()
            .chain(self.failover_records.iter_mut())
        {
            let Some(slot) = rec["process"].as_str().and_then(|n| names.get(n)) else {
                continue;
            };
            let to = rec["to_generation"].as_u64();
            if let Some(t) = transitions.iter().find(|t| {
                t["slot"].as_u64() == Some(*slot as u64) && t["to_generation"].as_u64() == to
            }) {
                for key in [
                    "missed_actuator_cycles",
                    "max_position_deviation_m",
                    "max_command_gap_ms",
                    "hover_error_before_m",
                ] {
                    rec[key] = t[key].clone();
                }
                rec["seen_by_plant_s"] = t["effective_s"].clone();
                rec["window_complete"] = t["complete"].clone();
            }
        }
    }

    /// Records of every generation for the summary.
    pub fn records(&self) -> Vec<super::summary::ProcessRecord> {
        self.members
            .iter()
            .map(|m| super::summary::ProcessRecord {
                name: m.name.clone(),
                slot: m.slot,
                generation: m.generation,
                part: m.part.as_str().to_string(),
                variant: m.variant.clone(),
                exit: m.exit.map(describe_exit),
                last: m.last,
                restarts: self.slots[m.slot].restarts.len(),
            })
            .collect()
    }

    /// The plant's newest heartbeat (status line, lockstep progress).
    pub fn plant_last(&self) -> Option<Heartbeat> {
        self.members
            .iter()
            .filter(|m| m.slot == self.plant_slot)
            .filter_map(|m| m.last)
            .next_back()
    }
}
