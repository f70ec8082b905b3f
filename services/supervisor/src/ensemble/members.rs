//! The processes of an ensemble: what the supervisor knows of each spawned generation
//! ([`Member`]), the [`Children`] it acts on (spawn, kill), and the real implementation
//! ([`Processes`]): `fork`/`exec` of `aerograsp service KIND` or a variant's own command, pidfds
//! so that a death wakes the supervisor at once, reaping, and the stop sequence.

use std::collections::BTreeSet;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::os::unix::process::CommandExt;
use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use aerograsp_bus::Publisher;
use aerograsp_config::{Ensemble, PlacementPlan, Sched};
use aerograsp_protocol::{Heartbeat, SupervisorCommand, RUN_STATE_STOP};
use aerograsp_runtime::realtime::CpuMask;
use aerograsp_runtime::{monotonic_ns, ServiceArgs};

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
    /// Failed over from by a watchdog and killed: its exit is expected, its restart planned.
    Killed,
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
            Part::Killed => "killed",
            Part::Exited => "exited",
        }
    }
}

/// How a process ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Exit {
    Code(i32),
    Signal(i32),
    Unknown,
    /// Ended, but not our child (adopted with `up --adopt`): its status cannot be read.
    Unwatched,
}

impl Exit {
    pub fn success(&self) -> bool {
        *self == Exit::Code(0)
    }

    /// An ending to report at the stop: anything but a clean exit, except an adopted process's
    /// (its status is not ours to read). A restart still counts `Unwatched` as a failure.
    pub fn abnormal(&self) -> bool {
        !matches!(self, Exit::Code(0) | Exit::Unwatched)
    }
}

impl From<ExitStatus> for Exit {
    fn from(s: ExitStatus) -> Self {
        use std::os::unix::process::ExitStatusExt;
        match (s.code(), s.signal()) {
            (Some(c), _) => Exit::Code(c),
            (None, Some(sig)) => Exit::Signal(sig),
            _ => Exit::Unknown,
        }
    }
}

impl std::fmt::Display for Exit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Exit::Code(c) => write!(f, "exit code {c}"),
            Exit::Signal(s) => write!(f, "killed by signal {s}"),
            Exit::Unknown => write!(f, "unknown status"),
            Exit::Unwatched => write!(f, "ended (status unknown: adopted, not our child)"),
        }
    }
}

/// `exit code N` / `killed by signal N`.
pub fn describe_exit(s: ExitStatus) -> String {
    Exit::from(s).to_string()
}

/// What the supervisor knows of one generation of one slot.
#[derive(Debug, Clone)]
pub struct Member {
    pub slot: usize,
    pub name: String,
    pub generation: u32,
    pub variant: Option<String>,
    pub part: Part,
    pub pid: u32,
    pub alive: bool,
    pub exit: Option<Exit>,
    pub ready: bool,
    pub last: Option<Heartbeat>,
    /// Wall clock (CLOCK_MONOTONIC) of the spawn.
    pub spawned_ns: u64,
    /// When it was told to go (retired or aborted), to kill it if it lingers.
    pub stop_sent_ns: Option<u64>,
    /// Listed among its slot's members in the table (only once ready: in lockstep the clock
    /// master waits for every member, so one that cannot answer yet must not be listed).
    pub in_table: bool,
    /// Why the supervisor killed it (deadline policy, planned fault), for the records.
    pub kill_reason: Option<String>,
    /// Started by a restart: it says when it is ready and listed (`Event::Rejoined`).
    pub restarted: bool,
    /// Lockstep: the tick it was announced to join the clock at (where it is back in sim
    /// time, however long it took to start).
    pub join_ns: Option<u64>,
}

impl Member {
    /// A process just started (or just adopted): alive, not ready yet, not in the table.
    pub fn new(
        slot: usize,
        name: String,
        generation: u32,
        variant: Option<String>,
        part: Part,
        pid: u32,
        spawned_ns: u64,
    ) -> Self {
        Self {
            slot,
            name,
            generation,
            variant,
            part,
            pid,
            alive: true,
            exit: None,
            ready: false,
            last: None,
            spawned_ns,
            stop_sent_ns: None,
            in_table: false,
            kill_reason: None,
            restarted: false,
            join_ns: None,
        }
    }

    pub fn alive(&self) -> bool {
        self.alive
    }

    /// Its name with its part, for messages.
    pub fn label(&self) -> String {
        match self.part {
            Part::Standby => format!("{} (standby)", self.name),
            _ => self.name.clone(),
        }
    }
}

/// A process could not be started.
#[derive(Debug, thiserror::Error)]
#[error("cannot start {name} (generation {generation}): {source}")]
pub struct SpawnError {
    pub name: String,
    pub generation: u32,
    #[source]
    pub source: std::io::Error,
}

/// What the supervisor's decisions act on. The real one is [`Processes`]; unit tests use a
/// fake that records the calls.
pub trait Children {
    /// Start generation `generation` of slot `slot`, running `variant` (None: the file's).
    /// Returns its pid.
    fn spawn(
        &mut self,
        slot: usize,
        generation: u32,
        variant: Option<&str>,
    ) -> Result<u32, SpawnError>;
    /// SIGKILL, as `kill -9` would.
    fn kill(&mut self, slot: usize, generation: u32);
    /// Any other signal (planned faults: SIGTERM, SIGSTOP, SIGCONT).
    fn signal(&mut self, slot: usize, generation: u32, signal: i32);
    /// The OS reports it stopped (SIGSTOP, a debugger): it cannot run until continued.
    fn is_stopped(&self, slot: usize, generation: u32) -> bool;
}

struct Running {
    slot: usize,
    generation: u32,
    pid: u32,
    /// None for a process adopted from a dead supervisor (`up --adopt`): not our child, so
    /// its exit is seen on its pidfd and its status is unknown.
    child: Option<Child>,
    pidfd: Option<OwnedFd>,
}

impl Running {
    /// Its exit, if it has ended.
    fn try_exit(&mut self) -> Option<Exit> {
        match &mut self.child {
            Some(c) => c.try_wait().ok().flatten().map(Exit::from),
            // Adopted: `Processes::adopt` only keeps one with a pidfd.
            None => self
                .pidfd
                .as_ref()
                .is_some_and(|fd| pidfd_readable(fd, 0))
                .then_some(Exit::Unwatched),
        }
    }

    /// SIGKILL, as `kill -9` would.
    fn kill(&mut self) {
        match &mut self.child {
            Some(c) => {
                let _ = c.kill();
            }
            None => self.signal(libc::SIGKILL),
        }
    }

    fn signal(&self, sig: i32) {
        // SAFETY: a signal to a process of the ensemble.
        unsafe {
            libc::kill(self.pid as i32, sig);
        }
    }
}

/// A pidfd for `pid` (readable once the process has exited).
fn pidfd_open(pid: u32) -> Option<OwnedFd> {
    // SAFETY: pidfd_open returns a new fd or -1; the fd is owned from here on.
    let fd = unsafe { libc::syscall(libc::SYS_pidfd_open, pid as libc::c_int, 0) };
    (fd >= 0).then(|| unsafe { OwnedFd::from_raw_fd(fd as i32) })
}

fn pidfd_readable(fd: &OwnedFd, timeout_ms: i32) -> bool {
    let mut p = libc::pollfd {
        fd: fd.as_raw_fd(),
        events: libc::POLLIN,
        revents: 0,
    };
    // SAFETY: poll on one fd we own.
    unsafe { libc::poll(&mut p, 1, timeout_ms) > 0 && p.revents & libc::POLLIN != 0 }
}

/// The ensemble's real child processes.
pub struct Processes {
    ens: Ensemble,
    exe: PathBuf,
    base_args: ServiceArgs,
    /// Where each process runs: its CPU mask is set between fork and exec.
    placement: PlacementPlan,
    running: Vec<Running>,
    /// `aerograsp replay`: the recording's tracks, and the processes started as playbacks.
    play_back: Option<(PathBuf, BTreeSet<String>)>,
}

impl Processes {
    pub fn new(
        ens: Ensemble,
        exe: PathBuf,
        base_args: ServiceArgs,
        placement: PlacementPlan,
    ) -> Self {
        Self {
            ens,
            exe,
            base_args,
            placement,
            running: Vec::new(),
            play_back: None,
        }
    }

    /// Start the processes named in `processes` as playbacks of the tracks in `file` (the built-in
    /// service's playback, whatever command their variant names).
    pub fn play_back(&mut self, file: PathBuf, processes: BTreeSet<String>) {
        self.play_back = Some((file, processes));
    }

    /// Sleep up to `timeout`, waking as soon as any child exits.
    pub fn wait(&self, timeout: Duration) {
        let mut fds: Vec<libc::pollfd> = self
            .running
            .iter()
            .filter_map(|r| r.pidfd.as_ref())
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

    /// Children that exited since the last call: (slot, generation, how).
    pub fn reap(&mut self) -> Vec<(usize, u32, Exit)> {
        let mut exits = Vec::new();
        self.running.retain_mut(|r| match r.try_exit() {
            Some(exit) => {
                exits.push((r.slot, r.generation, exit));
                false
            }
            None => true,
        });
        exits
    }

    /// Watch a running process this supervisor did not start (`up --adopt`). False if `pid`
    /// is gone already.
    pub fn adopt(&mut self, slot: usize, generation: u32, pid: u32) -> bool {
        let Some(pidfd) = pidfd_open(pid) else {
            return false;
        };
        if pidfd_readable(&pidfd, 0) {
            return false;
        }
        self.running.push(Running {
            slot,
            generation,
            pid,
            child: None,
            pidfd: Some(pidfd),
        });
        true
    }

    /// Stop command, SIGTERM, wait up to `timeout_s`, SIGKILL what is left. Returns every
    /// exit, with whether it had to be killed.
    pub fn stop_all(
        &mut self,
        command: &mut Publisher<SupervisorCommand>,
        timeout_s: f64,
    ) -> Vec<(usize, u32, Exit, bool)> {
        let t = monotonic_ns();
        let stop = SupervisorCommand {
            run_state: RUN_STATE_STOP,
            ..Default::default()
        };
        let _ = command.publish(stop, t, t);
        for r in &self.running {
            r.signal(libc::SIGTERM);
        }
        // Validation bounds the timeout; one beyond Duration's range still stops, not panics.
        let timeout = Duration::try_from_secs_f64(timeout_s).unwrap_or(Duration::from_secs(3600));
        let deadline = Instant::now() + timeout;
        let mut exits: Vec<(usize, u32, Exit, bool)> = Vec::new();
        while !self.running.is_empty() && Instant::now() <= deadline {
            exits.extend(self.reap().into_iter().map(|(s, g, e)| (s, g, e, false)));
            std::thread::sleep(Duration::from_millis(5));
        }
        for mut r in self.running.drain(..) {
            r.kill();
            let exit = match &mut r.child {
                Some(c) => c.wait().map(Exit::from).unwrap_or(Exit::Unknown),
                None => {
                    if let Some(fd) = &r.pidfd {
                        pidfd_readable(fd, 1000);
                    }
                    Exit::Unwatched
                }
            };
            exits.push((r.slot, r.generation, exit, true));
        }
        exits
    }
}

impl Children for Processes {
    fn spawn(
        &mut self,
        slot: usize,
        generation: u32,
        variant: Option<&str>,
    ) -> Result<u32, SpawnError> {
        let p = &self.ens.processes[slot];
        let play_back = self
            .play_back
            .as_ref()
            .filter(|(_, names)| names.contains(&p.name))
            .map(|(file, _)| file.clone());
        // A playback is always the built-in one, whatever command the variant names.
        let command: Vec<String> = match (variant, &p.role) {
            _ if play_back.is_some() => Vec::new(),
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
        args.variant = variant.map(str::to_string);
        args.play_back = play_back;
        // The plan's priority and CPUs, which the process applies itself (real time).
        let planned = self.placement.process(&p.name);
        args.planned_priority = planned.and_then(|pp| pp.priority);
        // ... and its class: the chain plan gives plant-sim the chain's, whatever the file says
        // of plant-sim (a SCHED_OTHER plant beside a FIFO chain would be starved). Real time
        // only: a lockstep chain's SCHED_BATCH is set below, before exec.
        if args.mode == aerograsp_config::Mode::Realtime {
            if let Some(pp) = planned.filter(|pp| pp.sched != Sched::Batch) {
                args.sched = Some(pp.sched);
            }
        }
        args.planned_cpus = planned.map(|pp| pp.cpus.clone()).filter(|c| !c.is_empty());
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
        // Its output into RUN_DIR/logs/NAME.gGEN.log, which the supervisor tails (logs.rs);
        // where the file cannot be made, the supervisor's own stderr as before.
        match super::logs::open_log(&self.base_args.run_dir, &p.name, generation)
            .and_then(|f| Ok((f.try_clone()?, f)))
        {
            Ok((out, err)) => {
                cmd.stdout(out).stderr(err);
            }
            Err(e) => eprintln!(
                "aerograsp: warning: {} g{generation}: no log file ({e}); its output goes to this terminal",
                p.name
            ),
        }
        let mask = planned.and_then(|pp| CpuMask::of(&pp.cpus));
        // SCHED_BATCH (a lockstep chain) is set here too; FIFO the process sets itself, with a
        // warning where it is refused.
        let batch = planned.is_some_and(|pp| pp.sched == Sched::Batch);
        if mask.is_some() || batch {
            // SAFETY: the closure only makes system calls (async-signal-safe). Their failure
            // is ignored: a restart mid-flight must start even if a CPU went away; it runs
            // where the OS puts it (the plan was checked against the machine at start), and a
            // refused SCHED_BATCH only makes the hand-offs slower.
            unsafe {
                cmd.pre_exec(move || {
                    if let Some(mask) = &mask {
                        let _ = mask.apply();
                    }
                    if batch {
                        let _ = aerograsp_runtime::realtime::set_sched_batch();
                    }
                    Ok(())
                });
            }
        }
        let child = cmd.spawn().map_err(|source| SpawnError {
            name: p.name.clone(),
            generation,
            source,
        })?;
        let pid = child.id();
        // A pidfd becomes readable the moment the child exits: deaths wake the loop at once.
        let pidfd = pidfd_open(pid);
        self.running.push(Running {
            slot,
            generation,
            pid,
            child: Some(child),
            pidfd,
        });
        Ok(pid)
    }

    fn kill(&mut self, slot: usize, generation: u32) {
        if let Some(r) = self
            .running
            .iter_mut()
            .find(|r| r.slot == slot && r.generation == generation)
        {
            r.kill();
        }
    }

    fn signal(&mut self, slot: usize, generation: u32, signal: i32) {
        if let Some(r) = self
            .running
            .iter()
            .find(|r| r.slot == slot && r.generation == generation)
        {
            r.signal(signal);
        }
    }

    fn is_stopped(&self, slot: usize, generation: u32) -> bool {
        self.running
            .iter()
            .find(|r| r.slot == slot && r.generation == generation)
            .and_then(|r| std::fs::read_to_string(format!("/proc/{}/stat", r.pid)).ok())
            .is_some_and(|stat| process_stopped(&stat))
    }
}

/// `/proc/PID/stat` says stopped (`T`) or traced-stopped (`t`). The state follows the
/// command name's closing parenthesis (the name itself may hold spaces and parentheses).
pub fn process_stopped(stat: &str) -> bool {
    matches!(proc_state(stat), Some("T" | "t"))
}

pub use aerograsp_runtime::trust::proc_state;
