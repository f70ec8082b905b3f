//! Run one ensemble: validate the file (nothing starts if it does not), spawn every process,
//! wait until each reports ready, give the go, supervise (heartbeats, deaths, trial outputs,
//! control requests into the [`Supervisor`]; its table out to the bus; its events printed),
//! stop everything on Ctrl-C or at the end, and write the summary. `up`, `profile` and
//! `experiment` all run through [`run`].

use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use aerograsp_bus::{Bus, OutputWatch, Publisher, Subscriber};
use aerograsp_config::{Ensemble, Mode, PlacementPlan, Sched, DEFAULT_ENSEMBLE, SWAPPABLE_ROLES};
use aerograsp_metrics::FlightOutcome;
use aerograsp_protocol::*;
use aerograsp_runtime::liveness::SUPERVISOR_BEAT_NS;
use aerograsp_runtime::{monotonic_ns, ServiceArgs};
use aerograsp_samples::Reject;
use anyhow::{Context, Result};

use super::census::{Census, CENSUS_PERIOD};
use super::control_server::{self, ControlPort};
use super::events::Event;
use super::ground_link::GroundLink;
use super::journal::{self, Entry, Journal};
use super::logs::LogTail;
use super::members::{Part, Processes};
use super::probes::{spawn_probes, stop_probes};
use super::recording::{finish_recording, RecorderChild, Recording};
use super::recovery::FaultSpec;
use super::summary;
use super::supervisor::Supervisor;
use super::{paths, verdict};

/// Everything a run of an ensemble can be asked for.
#[derive(Debug, Default, Clone)]
pub struct RunOptions {
    /// Ensemble file (TOML); None: the embedded default ensemble.
    pub config: Option<PathBuf>,
    pub mode: Option<Mode>,
    /// Seconds to run (sim seconds in lockstep); None: the file's; 0 = until Ctrl-C.
    pub duration: Option<f64>,
    pub seed: Option<u64>,
    pub summary: Option<PathBuf>,
    pub prefix: Option<String>,
    pub run_dir: Option<PathBuf>,
    pub quiet: bool,
    /// Planned faults (`--kill-at`, `--fault-at`): a signal to a process at a mission time.
    pub kill_at: Vec<FaultSpec>,
    /// Children record HDR histograms and write their profiles.
    pub profile: bool,
    /// Scheduling forced on every process (and probe), overriding the ensemble file.
    pub sched: Option<Sched>,
    /// Run a reference probe at each distinct loop rate beside the ensemble, and cyclictest at
    /// the attitude loop's rate and CPU (ensemble/cyclictest.rs).
    pub probes: bool,
    /// SIGHUP stops the run like Ctrl-C (default: ignored, so a closed terminal or `nohup`
    /// never ends a flight).
    pub stop_on_hup: bool,
    /// Print where each process would run and at which priority, and start nothing.
    pub print_placement: bool,
    /// Record every topic into this MCAP file (`--record`), from the first sample.
    pub record: Option<PathBuf>,
    /// `aerograsp replay`: these processes play this recording back instead of running.
    pub play_back: Option<(PathBuf, std::collections::BTreeSet<String>)>,
    /// No ground link whatever the file's `[zenoh]` says (replays and experiments: a replayed
    /// or swept flight is not the vehicle, and parallel runs would fight over its port).
    pub no_ground_link: bool,
}

/// How a run ended.
pub struct Outcome {
    /// 0 clean, 1 a process failed, 2 configuration refused (nothing started), 3 the flight was
    /// lost (`verdict::EXIT_FLIGHT_LOST`).
    pub code: i32,
    /// A process failed with nothing to stand in for it, a swap was aborted or the run could
    /// not start (exit 1), whatever the flight did: a lost flight's exit 3 hides it.
    pub software_failed: bool,
    pub summary: Option<serde_json::Value>,
    pub run_dir: Option<PathBuf>,
    pub ensemble: Option<Ensemble>,
}

impl Outcome {
    pub(crate) fn early(code: i32) -> Self {
        Self {
            code,
            software_failed: code == 1,
            summary: None,
            run_dir: None,
            ensemble: None,
        }
    }
}

/// The supervisor's own ports.
pub(crate) struct Ports {
    /// The supervisor's iceoryx2 node: its ports live as long as it.
    _node: Bus,
    heartbeats: Subscriber<Heartbeat>,
    command: Publisher<SupervisorCommand>,
    /// The run state in force and its stamp (the go's epoch), republished every
    /// SUPERVISOR_BEAT_NS with a fresh t_publish: the beat by which children know the
    /// supervisor lives.
    run_state: (SupervisorCommand, u64),
    command_beat: Republish,
    table: Publisher<ActiveGenerations>,
    /// The table is republished unchanged on the same beat, so a forged one is overwritten
    /// within one beat (the same revision changes nothing a consumer does).
    table_beat: Republish,
    /// One deep watch per swappable role's output topic (the role table's rows): a swap's new
    /// generation is judged on what it publishes there.
    trials: Vec<Box<dyn OutputWatch>>,
    control: ControlPort,
    /// Who is attached to the ensemble's services (census.rs).
    census: Census,
    /// Intruders killed whose ports are still to be freed, and when each was killed.
    evicted: Vec<(u32, u64)>,
    /// What happens, as it happens (journal.rs).
    pub(crate) journal: Journal,
}

/// When a sample the supervisor keeps republishing unchanged (its command, its table) was last
/// published: again every SUPERVISOR_BEAT_NS.
#[derive(Debug, Default)]
struct Republish {
    last_ns: Option<u64>,
}

impl Republish {
    /// Due at `now_ns` (never before a first publish).
    fn due(&self, now_ns: u64) -> bool {
        self.last_ns
            .is_some_and(|t| now_ns >= t + SUPERVISOR_BEAT_NS)
    }

    fn published(&mut self, now_ns: u64) {
        self.last_ns = Some(now_ns);
    }
}

impl Ports {
    pub(crate) fn open(
        prefix: &str,
        journal: Journal,
        token: [u8; aerograsp_protocol::CONTROL_TOKEN_LEN],
    ) -> Result<Self> {
        let bus = Bus::new(prefix, "supervisor", u32::MAX, 0)?;
        Ok(Self {
            heartbeats: bus.subscriber()?,
            command: bus.publisher()?,
            run_state: (SupervisorCommand::default(), 0),
            command_beat: Republish::default(),
            table: bus.publisher()?,
            table_beat: Republish::default(),
            trials: trial_watches(&bus)?,
            control: ControlPort::new(&bus, token)?,
            census: Census::start(prefix, CENSUS_PERIOD),
            evicted: Vec::new(),
            journal,
            _node: bus,
        })
    }

    /// This supervisor's process id as iceoryx2 stamps it on every sample it publishes: the
    /// one its children take run state and table from.
    pub(crate) fn pid(&self) -> u32 {
        self._node.pid()
    }

    /// Say who the supervisor is: `<run-dir>/supervisor.pid`, which children read before they
    /// follow a new supervisor (see `aerograsp_runtime::trust`). Written before the first
    /// publish.
    pub(crate) fn announce(&self, run_dir: &Path) -> Result<()> {
        aerograsp_runtime::trust::write_pid_file(run_dir, self.pid()).with_context(|| {
            format!(
                "writing {}",
                run_dir
                    .join(aerograsp_runtime::trust::SUPERVISOR_PID_FILE)
                    .display()
            )
        })
    }

    /// Set (and publish) the run state; `t_sample_ns` is what children read from it (the go's
    /// epoch).
    pub(crate) fn set_run_state(&mut self, run_state: u32, t_sample_ns: u64) -> Result<()> {
        let command = SupervisorCommand {
            run_state,
            ..Default::default()
        };
        self.run_state = (command, t_sample_ns);
        self.publish_run_state(monotonic_ns())
    }

    fn publish_run_state(&mut self, now_ns: u64) -> Result<()> {
        let (command, t_sample) = self.run_state;
        self.command.publish(command, t_sample, now_ns)?;
        self.command_beat.published(now_ns);
        Ok(())
    }

    /// Republish the run state when a beat is due.
    fn beat(&mut self) -> Result<()> {
        let now = monotonic_ns();
        if self.command_beat.due(now) {
            self.publish_run_state(now)?;
        }
        Ok(())
    }

    /// Publish the table if it changed, or unchanged when its beat is due.
    pub(crate) fn publish_table(&mut self, sup: &mut Supervisor<Processes>) -> Result<()> {
        let now = monotonic_ns();
        let table = match sup.table.take_dirty() {
            Some(t) => t,
            None if self.table_beat.due(now) => *sup.table.get(),
            None => return Ok(()),
        };
        self.table.publish(table, now, now)?;
        self.table_beat.published(now);
        Ok(())
    }

    /// Kill what the census found attached to the ensemble's services without being of it,
    /// then free its ports: its node is removed once the OS reports it dead (or, failing that,
    /// 2 s after the kill). The node list is read only then, not on every pass meanwhile.
    fn evict_intruders(&mut self, sup: &mut Supervisor<Processes>, wall: u64) {
        if let Some(holders) = self.census.latest() {
            for pid in sup.on_census(&holders, self.pid(), wall) {
                // SAFETY: kill(2) of a pid found attached to this ensemble's services and
                // checked to be in this pid namespace (census::spare_reason).
                unsafe {
                    libc::kill(pid as i32, libc::SIGKILL);
                }
                self.evicted.push((pid, wall));
            }
        }
        let before = self.evicted.len();
        self.evicted.retain(|(pid, killed)| {
            aerograsp_runtime::trust::process_alive(*pid)
                && wall.saturating_sub(*killed) <= 2_000_000_000
        });
        if self.evicted.len() < before {
            warn_cleanup(aerograsp_bus::cleanup_dead_nodes(&sup.prefix));
        }
    }

    fn read_heartbeats(&mut self, sup: &mut Supervisor<Processes>) -> Result<()> {
        self.heartbeats
            .drain_from(|h, origin| sup.on_heartbeat(h, origin.pid))?;
        Ok(())
    }

    /// One pass: everything new goes into the supervisor, its decisions come out. Returns the
    /// fatal reason if the run must end.
    fn pass(&mut self, sup: &mut Supervisor<Processes>) -> Result<Option<String>> {
        // Processes started during the run (swaps, standbys, restarts) get the go and the
        // table from the publishers' history once these connect to them; they send rarely.
        self.command.update_connections()?;
        self.table.update_connections()?;
        self.beat()?;
        self.read_heartbeats(sup)?;
        let wall = monotonic_ns();
        let mut unexpected = false;
        for (slot, generation, exit) in sup.children.reap() {
            unexpected |= sup.on_exit(slot, generation, exit, wall);
        }
        if unexpected {
            // A fail-over reaches the consumers first; the cleanup (milliseconds) after.
            self.publish_table(sup)?;
            // A killed process's ports count against the services' limits until removed.
            warn_cleanup(aerograsp_bus::cleanup_dead_nodes(&sup.prefix));
        }
        self.evict_intruders(sup, wall);
        // Trial outputs after the heartbeats: every output published before the plant's
        // newest heartbeat is in (the lockstep flip tick relies on it).
        // Every output is judged twice: a swap's trial, and the watchdogs of the generations
        // in control and standing by.
        for watch in &mut self.trials {
            watch.drain_verdicts(&mut |h, verdict, origin| {
                // An impostor's output must neither fail a healthy controller over nor pass
                // a trial for it.
                if !sup.is_listed_sender(h, origin.pid) {
                    sup.rejects.count(Reject::ForeignPublisher);
                    return;
                }
                sup.on_trial_output(h, verdict);
                sup.on_output(h, verdict, wall);
            })?;
        }
        self.control.serve(sup, wall)?;
        sup.tick(wall);
        self.publish_table(sup)?;
        let mut fatal = None;
        let t_s = sup.mission_now_s(wall);
        for e in sup.take_events() {
            match &e {
                Event::Reply { call, reply } => self.control.answer(*call, reply),
                Event::Fatal(what) => {
                    self.print_event(&e, "\n", wall, t_s);
                    fatal = Some(what.clone());
                }
                _ => self.print_event(&e, "\n", wall, t_s),
            }
        }
        self.journal.sync(sup, wall);
        Ok(fatal)
    }

    /// Print an event on its own line and journal it.
    fn print_event(&mut self, e: &Event, lead: &str, wall_ns: u64, t_s: Option<f64>) {
        let text = e.to_string();
        eprintln!("{lead}aerograsp: {text}");
        let t_s = e.mission_s().or(t_s);
        self.journal.write(&Entry::Event { wall_ns, t_s, text });
    }
}

/// The trial watches of every row of the role table, in its order.
fn trial_watches(bus: &Bus) -> Result<Vec<Box<dyn OutputWatch>>> {
    SWAPPABLE_ROLES
        .iter()
        .map(|row| {
            aerograsp_bus::output_watch(bus, row.output_topic)?.with_context(|| {
                format!(
                    "role {:?}: its output topic {:?} is not a controller output ({})",
                    row.role,
                    row.output_topic,
                    aerograsp_bus::CONTROLLER_OUTPUTS.join(", ")
                )
            })
        })
        .collect()
}

/// Start, monitor and stop one ensemble.
pub fn run(a: RunOptions) -> Result<Outcome> {
    let t_wall = Instant::now();
    // Configuration first: nothing starts unless it validates.
    let (ens, config_path, embedded) = match load_config(a.config.as_deref()) {
        Ok(v) => v,
        Err(msg) => {
            eprintln!("error: {msg}");
            return Ok(Outcome::early(2));
        }
    };
    let mode = a.mode.unwrap_or(ens.ensemble.mode);
    // `--mode` may ask for what the file's own mode was checked against.
    if let Err(e) = ens.check_mode(mode) {
        eprintln!("error: --mode {}: {}", mode.as_str(), ens.field_error(e));
        return Ok(Outcome::early(2));
    }
    let machine_cpus = aerograsp_runtime::realtime::allowed_cpus();
    // Held until the run ends: other lockstep runs then choose other CPUs.
    let cpu_claim = (mode == Mode::Lockstep
        && ens.placement.lockstep == aerograsp_config::LockstepPlacement::OneCpu
        && ens.placement.lockstep_cpu.is_none())
    .then(|| super::cpu_claim::claim(&machine_cpus))
    .flatten();
    let placement = match ens.placement(
        mode,
        a.sched,
        &machine_cpus,
        cpu_claim.as_ref().map(|c| c.cpu),
    ) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("error: {}", ens.field_error(e));
            return Ok(Outcome::early(2));
        }
    };
    if a.print_placement {
        print!("{}", placement.table());
        if mode == Mode::Realtime {
            println!("{}", cpu_dma_latency_line(&ens));
        }
        return Ok(Outcome::early(0));
    }
    let duration_s = a.duration.unwrap_or(ens.ensemble.duration_s);
    if !(duration_s.is_finite() && duration_s >= 0.0) {
        eprintln!("error: --duration must be >= 0, got {duration_s}");
        return Ok(Outcome::early(2));
    }
    if let Err(e) = ens.check_duration(duration_s) {
        eprintln!("error: --duration {e}");
        return Ok(Outcome::early(2));
    }
    if let Err(e) = probe_outputs(&a) {
        eprintln!("error: {e}");
        return Ok(Outcome::early(2));
    }
    if mode == Mode::Lockstep && duration_s == 0.0 {
        eprintln!(
            "error: lockstep needs a duration (--duration SECONDS): it runs faster than real time"
        );
        return Ok(Outcome::early(2));
    }
    for f in &a.kill_at {
        let name = &f.process;
        if ens.process(name).is_none() {
            eprintln!("error: --kill-at/--fault-at: no process {name:?} in the ensemble");
            return Ok(Outcome::early(2));
        }
        if f.standby && !ens.process(name).is_some_and(|(_, p)| p.standby) {
            eprintln!("error: --fault-at: {name:?} has no standby (standby = true)");
            return Ok(Outcome::early(2));
        }
    }
    let seed = a.seed.unwrap_or(ens.ensemble.seed);
    let prefix = a
        .prefix
        .clone()
        .unwrap_or_else(|| ens.ensemble.name.clone());
    if let Err(e) = aerograsp_bus::validate_prefix(&prefix) {
        eprintln!("error: --prefix: {e}");
        return Ok(Outcome::early(2));
    }
    // Leftovers of a crashed earlier run with this prefix go first; a live one is refused.
    aerograsp_bus::cleanup_dead_nodes(&prefix).context("cleaning dead iceoryx2 nodes")?;
    let alive: Vec<String> = aerograsp_bus::ensemble_nodes(&prefix)?
        .into_iter()
        .filter(|(_, alive)| *alive)
        .map(|(n, _)| n)
        .collect();
    if !alive.is_empty() {
        eprintln!(
            "error: an ensemble with prefix {prefix:?} is already running ({}); stop it or pass --prefix",
            alive.join(", ")
        );
        return Ok(Outcome::early(2));
    }
    let run_dir = a
        .run_dir
        .clone()
        .unwrap_or_else(|| default_run_dir(&prefix));
    prepare_run_dir(&run_dir)?;
    let config_path = if embedded {
        // The embedded default and its gains file, written beside each other for the children.
        aerograsp_config::write_embedded_gains(&run_dir)?;
        let p = run_dir.join("ensemble.toml");
        std::fs::write(&p, DEFAULT_ENSEMBLE)?;
        p
    } else {
        config_path
    };

    let journal = Journal::create(
        &run_dir,
        &Entry::Start {
            prefix: prefix.clone(),
            // Absolute: `up --adopt` may run from another directory.
            config: std::fs::canonicalize(&config_path).unwrap_or_else(|_| config_path.clone()),
            mode,
            seed,
            duration_s,
            supervisor_pid: std::process::id(),
            wall_ns: monotonic_ns(),
        },
    )
    .with_context(|| format!("creating the journal in {}", run_dir.display()))?;

    if mode == Mode::Realtime {
        let s = &ens.supervisor;
        let sched = a.sched.or(s.sched).unwrap_or(ens.realtime.sched);
        for w in aerograsp_runtime::realtime::apply_supervisor(
            sched,
            s.priority,
            &s.cpus,
            ens.realtime.lock_memory,
        ) {
            eprintln!("aerograsp: warning: supervisor: {w}");
        }
        // A deadline policy under SCHED_OTHER also fails over a healthy controller whenever
        // the machine is loaded (measured: README, "Faults").
        for p in &ens.processes {
            let sched = a.sched.unwrap_or(ens.sched_of(p));
            if p.supervision.on_miss == aerograsp_config::OnMiss::FailOver && sched == Sched::Other
            {
                eprintln!(
                    "aerograsp: warning: {}: on_miss = \"fail-over\" under SCHED_OTHER: load alone can make a healthy controller miss {} deadlines in a second (sched = \"fifo\" avoids it)",
                    p.name, p.supervision.miss_limit
                );
            }
        }
    }
    // Held until this function returns (or, if the supervisor dies, until the kernel closes
    // the file); `up --adopt` takes it again.
    let _cpu_dma_latency = hold_cpu_dma_latency_or_warn(&ens, mode, "aerograsp");
    let stop = stop_flag()?;
    // A new run starts un-stopped (experiments run several ensembles one after another).
    stop.store(false, Ordering::SeqCst);
    if !a.stop_on_hup {
        // A closed terminal (ssh dropped, nohup) does not end a flight: only Ctrl-C, SIGTERM,
        // the duration or `--stop-on-hup` do.
        aerograsp_runtime::realtime::ignore_hangup();
    }
    let token = control_server::create_token(&run_dir)?;
    control_server::point_to(&prefix, &run_dir);
    let exe = std::env::current_exe().context("locating the aerograsp executable")?;
    let log_tail = LogTail::start(&run_dir, false);
    // The recorder first: it listens on every topic before anything is published.
    let record = match &a.record {
        Some(out) => match RecorderChild::start(&exe, &prefix, &run_dir, out, &placement) {
            Ok(r) => Some(r),
            Err(e) => {
                eprintln!("error: --record {}: {e:#}", out.display());
                return Ok(Outcome::early(1));
            }
        },
        None => None,
    };
    let supervisor_published_before = aerograsp_bus::published_counts(&prefix);
    let mut ports = Ports::open(&prefix, journal, token)?;
    ports.announce(&run_dir)?;
    ports.set_run_state(RUN_STATE_WAIT, 0)?;
    // The ground link once the control channel answers, before any process: the ground sees
    // the run from its first status.
    let mut ground = match ens.zenoh.as_ref().filter(|_| !a.no_ground_link) {
        Some(z) => match GroundLink::start(&exe, &prefix, &run_dir, &config_path, &placement) {
            Ok(g) => {
                eprintln!(
                    "aerograsp: ground link on {} (Zenoh keys aerograsp/{prefix}/...)",
                    z.endpoint
                );
                Some(g)
            }
            Err(e) => {
                eprintln!("error: [zenoh]: {e:#}; nothing started");
                if let Some(r) = record {
                    r.abandon();
                }
                finish_cleanup(ports, &prefix);
                return Ok(Outcome::early(1));
            }
        },
        None => None,
    };

    eprintln!(
        "aerograsp: ensemble {:?} ({} processes, {}, seed {seed}, prefix {prefix:?})",
        ens.ensemble.name,
        ens.processes.len(),
        mode.as_str()
    );
    if let Some(cpu) = placement.chain_cpu() {
        eprintln!("aerograsp: lockstep chain on CPU {cpu} (`up --print-placement` shows the plan)");
    }
    let base_args = ServiceArgs {
        config: config_path.clone(),
        process: String::new(),
        prefix: prefix.clone(),
        mode,
        seed,
        duration_s,
        generation: 1,
        run_dir: run_dir.clone(),
        profile: a.profile,
        sched: a.sched,
        variant: None,
        supervisor_pid: Some(ports.pid()),
        planned_priority: None,
        planned_cpus: None,
        play_back: None,
    };
    let mut processes = Processes::new(ens.clone(), exe.clone(), base_args, placement.clone());
    if let Some((file, names)) = &a.play_back {
        processes.play_back(file.clone(), names.clone());
    }
    let mut sup = Supervisor::new(ens.clone(), mode, &prefix, processes, &a.kill_at);
    ports.publish_table(&mut sup)?;
    let shutdown_s = ens.ensemble.shutdown_timeout_s;
    if let Err(e) = sup.spawn_all(monotonic_ns()) {
        eprintln!("error: {e}");
        let exits = sup.children.stop_all(&mut ports.command, shutdown_s);
        sup.record_stop(&exits);
        drop(ground);
        if let Some(r) = record {
            r.abandon();
        }
        return Ok(Outcome::early(1));
    }
    // Every process's identity, before any of them can be given the go.
    ports.publish_table(&mut sup)?;

    let mut probes = if a.probes {
        spawn_probes(&exe, &prefix, &ens, a.sched, &run_dir)?
    } else {
        Vec::new()
    };

    // Wait until every process reports ready.
    if let Some(f) = wait_until_ready(&mut sup, &mut ports, &stop, ens.ensemble.ready_timeout_s)? {
        eprintln!("error: {f}");
        let exits = sup.children.stop_all(&mut ports.command, shutdown_s);
        sup.record_stop(&exits);
        stop_probes(&mut probes);
        drop(sup);
        drop(ground);
        // The recorder first: it holds every service until it has closed its file.
        if let Some(r) = record {
            r.abandon();
        }
        finish_cleanup(ports, &prefix);
        return Ok(Outcome::early(1));
    }
    if a.probes {
        // From the go on, as the services' own histograms: start-up's churn (processes
        // loading, services created) is not what the machine does while the ensemble flies.
        // Bounded by the run's own length, so a supervisor that dies cannot leave it running.
        let bound_s = (duration_s > 0.0).then_some(
            duration_s + ens.ensemble.ready_timeout_s + ens.ensemble.shutdown_timeout_s + 10.0,
        );
        probes.extend(super::cyclictest::spawn_beside(
            &ens, &placement, &run_dir, bound_s,
        ));
    }
    // No take-off without the ground link the file asks for.
    if let Some(status) = ground.as_mut().and_then(GroundLink::exited) {
        eprintln!("error: [zenoh]: the Zenoh bridge ended before the go ({status}); stopping");
        let exits = sup.children.stop_all(&mut ports.command, shutdown_s);
        sup.record_stop(&exits);
        stop_probes(&mut probes);
        drop(sup);
        if let Some(r) = record {
            r.abandon();
        }
        finish_cleanup(ports, &prefix);
        return Ok(Outcome::early(1));
    }
    let epoch = monotonic_ns();
    sup.epoch_ns = epoch;
    ports.set_run_state(RUN_STATE_GO, epoch)?;
    ports.journal.write(&Entry::Go { epoch_ns: epoch });
    eprintln!(
        "aerograsp: all {} processes ready; running",
        sup.members.len()
    );
    fly_and_land(
        sup,
        ports,
        Flight {
            stop: &stop,
            mode,
            seed,
            t_go: Instant::now(),
            duration_s,
            epoch,
            quiet: a.quiet,
            probes,
            shutdown_s,
            run_dir,
            prefix,
            ens,
            summary: a.summary.clone(),
            t_wall,
            placement,
            logs: Some(log_tail),
            ground,
            record: record.map(|child| Recording {
                child,
                config: config_path.clone(),
                supervisor_published_before,
                gains: super::recording::gains_files(&config_path),
                planned_faults: a.kill_at.len(),
            }),
        },
    )
}

/// What monitoring a flying ensemble and ending its run need besides the supervisor and its
/// ports (shared by `up` and `up --adopt`).
pub(crate) struct Flight<'a> {
    pub stop: &'a AtomicBool,
    pub mode: Mode,
    pub seed: u64,
    /// When this supervisor started watching the flight, and for how long it does (0: until
    /// Ctrl-C; lockstep: until the plant finishes).
    pub t_go: Instant,
    pub duration_s: f64,
    /// The mission epoch (CLOCK_MONOTONIC of the go).
    pub epoch: u64,
    pub quiet: bool,
    pub probes: Vec<super::probes::Beside>,
    pub shutdown_s: f64,
    pub run_dir: PathBuf,
    pub prefix: String,
    pub ens: Ensemble,
    pub summary: Option<PathBuf>,
    pub t_wall: Instant,
    /// Where the processes run (written to RUN_DIR/placement.json).
    pub placement: PlacementPlan,
    /// `--record`: the recorder started before the run.
    pub record: Option<Recording>,
    /// The children's log files copied to the terminal (ended once they have exited).
    pub logs: Option<LogTail>,
    /// `[zenoh]`: the ground link.
    pub ground: Option<GroundLink>,
}

/// Monitor until the run ends, stop everything, and write the summary.
pub(crate) fn fly_and_land(
    mut sup: Supervisor<Processes>,
    mut ports: Ports,
    f: Flight,
) -> Result<Outcome> {
    let Flight {
        stop,
        mode,
        seed,
        t_go,
        duration_s,
        epoch,
        quiet,
        mut probes,
        shutdown_s,
        run_dir,
        prefix,
        ens,
        summary: summary_path,
        t_wall,
        placement,
        record,
        logs,
        mut ground,
    } = f;
    // Beside the summary, not in it: which CPU a lockstep run took depends on what else ran,
    // and a lockstep summary is the same byte for byte for one file and seed.
    let placement_path = run_dir.join("placement.json");
    if let Err(e) = std::fs::write(
        &placement_path,
        serde_json::to_string_pretty(&summary::placement_json(&placement))? + "\n",
    ) {
        eprintln!(
            "aerograsp: warning: writing {}: {e}",
            placement_path.display()
        );
    }
    // Monitor, at a pass interval that lets the watchdogs act within their bound.
    let pass_interval = watch_pass_interval(&ens, mode);
    let tty = std::io::stderr().is_terminal() && !quiet;
    let mut progress = Progress::default();
    let mut exit_code = 0;
    // Under systemd (Type=notify): ready now that every process is, pinged from each pass.
    let mut notifier = super::sd_notify::Notifier::from_env();
    if let Some(n) = &notifier {
        let ready = format!(
            "READY=1\nSTATUS=flying: {} processes, prefix {prefix}",
            sup.members.len()
        );
        if let Err(e) = n.send(&ready) {
            eprintln!("aerograsp: warning: telling systemd we are ready: {e}");
        }
    }
    // What the host takes from a real-time flight (steal), to tell its stalls from ours.
    let mut host = (mode == Mode::Realtime).then(super::host_watch::HostSampler::new);
    loop {
        if let Some(n) = notifier.as_mut() {
            n.ping();
        }
        if let Some(h) = host.as_mut() {
            h.pass(sup.mission_now_s(monotonic_ns()));
        }
        if ports.pass(&mut sup)?.is_some() {
            exit_code = 1;
            break;
        }
        if stop.load(Ordering::SeqCst) {
            eprintln!("\naerograsp: Ctrl-C; stopping");
            break;
        }
        if ports.control.stop_requested() {
            eprintln!("\naerograsp: stop requested over the control channel; stopping");
            break;
        }
        let plant_state = sup
            .plant_last()
            .and_then(|h| ProcessState::from_u32(h.state));
        if mode == Mode::Lockstep && plant_state == Some(ProcessState::Finished) {
            break;
        }
        if mode == Mode::Realtime && duration_s > 0.0 && t_go.elapsed().as_secs_f64() >= duration_s
        {
            break;
        }
        if !quiet {
            progress.show(&sup, epoch, mode, duration_s, tty);
        }
        if let Some(g) = ground.as_mut() {
            if let Some(status) = g.exited() {
                // The ground loses its view; the vehicle goes on flying.
                ports.print_event(
                    &Event::Warning(format!(
                        "the Zenoh bridge ended ({status}): no ground link for the rest of the run"
                    )),
                    "",
                    monotonic_ns(),
                    sup.mission_now_s(monotonic_ns()),
                );
                g.death_reported = true;
            }
        }
        sup.children.wait(pass_interval);
    }
    if tty {
        eprintln!();
    }
    let wall_run = t_go.elapsed().as_secs_f64();
    if let Some(h) = host.as_mut() {
        h.finish(sup.mission_now_s(monotonic_ns()));
    }
    if let Some(n) = &notifier {
        let _ = n.send("STOPPING=1\nSTATUS=stopping the ensemble");
    }
    let exits = sup.children.stop_all(&mut ports.command, shutdown_s);
    // Every child has exited: the last of their lines before the supervisor's own report.
    drop(logs);
    let deaths = sup.record_stop(&exits);
    // Before the clean-up: the bridge holds ports on the ensemble's services.
    let mut ground_trouble = None;
    if let Some(g) = ground.as_mut() {
        if g.death_reported {
            ground_trouble = Some("the Zenoh bridge ended in flight".to_string());
        } else if let Err(e) = g.release() {
            ground_trouble = Some(format!("{e:#}"));
        }
    }
    let wall = monotonic_ns();
    let t_s = sup.mission_now_s(wall);
    for e in sup.take_events() {
        ports.print_event(&e, "", wall, t_s);
    }
    let refused = ports.control.refusals();
    if refused != Default::default() {
        let text = format!(
            "control channel: refused {} request(s) with a bad token, {} rate-limited",
            refused.bad_token, refused.rate_limited
        );
        ports.print_event(&Event::Warning(text), "", wall, t_s);
    }
    if deaths > 0 || sup.degraded {
        exit_code = 1;
    }
    if stop_probes(&mut probes) > 0 {
        exit_code = 1;
    }
    ports.journal.sync(&sup, wall);
    ports.journal.write(&Entry::End {
        wall_ns: wall,
        code: exit_code,
    });
    // The summary's records are the journal's (what a crash would have left), read back.
    let (mut swaps, mut failovers) = match journal::records(ports.journal.path()) {
        Ok(records) => records,
        Err(e) => {
            eprintln!("aerograsp: warning: {e}; the summary uses the supervisor's own records");
            (sup.swap_records.clone(), sup.failover_records.clone())
        }
    };
    attach_transitions(&sup.ens, &mut swaps, &mut failovers, &run_dir);
    let records = process_records(&sup);
    let degradations = sup.degradations.clone();
    let supervisor_rejects = sup.rejects.to_map();
    let intruders = std::mem::take(&mut sup.intruders);
    drop(sup);
    // Every process has stopped and published its last: what is queued is the rest.
    let mut record = record;
    let record_counts = match record.as_mut().map(|r| r.child.drain()) {
        Some(Ok(c)) => Some(c),
        Some(Err(e)) => {
            eprintln!("aerograsp: warning: the recording: {e:#}");
            exit_code = 1;
            None
        }
        None => None,
    };
    let journal_path = ports.journal.path().to_path_buf();
    // A recorder holds every service until it has closed its file: the cleanup waits for it.
    let mut ports = Some(ports);
    if record.is_none() {
        if let Some(p) = ports.take() {
            finish_cleanup(p, &prefix);
        }
    }

    // Summary.
    let s = summary::build(
        &ens,
        mode,
        seed,
        &run_dir,
        &records,
        t_wall.elapsed().as_secs_f64(),
        wall_run,
        &summary::Changes {
            swaps: &swaps,
            failovers: &failovers,
            degradations: &degradations,
        },
    )?;
    let mut s = s;
    // What the supervisor itself refused (heartbeats, outputs from unlisted processes).
    s["supervisor"] = serde_json::json!({
        "rejects": supervisor_rejects,
        "intruders": intruders,
    });
    let host_report = host.as_ref().and_then(|h| h.report());
    if let Some(r) = &host_report {
        s["host"] = serde_json::to_value(r)?;
    }
    let software_failed = exit_code == 1;
    let flight = verdict::attach(&mut s, &run_dir, exit_code != 0);
    summary::print_table(&s);
    eprintln!(
        "aerograsp: flight {}{}",
        s["flight"]["outcome"].as_str().unwrap_or("?"),
        s["flight"]["reasons"]
            .as_array()
            .filter(|r| !r.is_empty())
            .map(|r| format!(
                ": {}",
                r.iter()
                    .filter_map(|x| x.as_str())
                    .collect::<Vec<_>>()
                    .join("; ")
            ))
            .unwrap_or_default()
    );
    // Said where it may explain something: a flight not nominal, or a host taking 1 % or more.
    if let Some(line) = host_report
        .as_ref()
        .filter(|r| {
            flight != FlightOutcome::Nominal
                || r.steal_fraction >= aerograsp_metrics::host::NOTABLE_STEAL_FRACTION
        })
        .map(super::host_watch::stolen_line)
    {
        eprintln!("{line}");
    }
    if !flight.kept_control() {
        exit_code = verdict::EXIT_FLIGHT_LOST;
    }
    if let Some(rec) = record {
        if !finish_recording(
            rec,
            record_counts.as_ref(),
            &mut s,
            &records,
            &run_dir,
            &journal_path,
            &prefix,
            mode,
            seed,
            duration_s,
        ) {
            exit_code = exit_code.max(1);
        }
    }
    if let Some(p) = ports.take() {
        finish_cleanup(p, &prefix);
    }
    if let Some(g) = ground {
        // Published without its own `zenoh` section (the bridge's counts come back after).
        let died = g.death_reported;
        s["zenoh"] = match (ground_trouble, g.finish(&s, &run_dir)) {
            (None, Ok((report, None))) => {
                serde_json::json!({"bridge": report, "died_in_flight": died})
            }
            (trouble, Ok((report, exit))) => {
                let why = trouble.or(exit).unwrap_or_default();
                eprintln!("aerograsp: warning: the Zenoh bridge: {why}");
                serde_json::json!({"bridge": report, "died_in_flight": died, "error": why})
            }
            (trouble, Err(e)) => {
                let why = trouble.unwrap_or_else(|| format!("{e:#}"));
                eprintln!("aerograsp: warning: the Zenoh bridge: {why}");
                serde_json::json!({"bridge": null, "died_in_flight": died, "error": why})
            }
        };
    }
    if let Some(path) = &summary_path {
        std::fs::write(path, serde_json::to_string_pretty(&s)? + "\n")
            .with_context(|| format!("writing the summary {}", path.display()))?;
        eprintln!("aerograsp: summary written to {}", path.display());
    }
    Ok(Outcome {
        code: exit_code,
        software_failed,
        summary: Some(s),
        run_dir: Some(run_dir),
        ensemble: Some(ens),
    })
}

/// `[realtime] cpu_dma_latency_us`'s request for a run in `mode`, held while the guard lives;
/// `None` in lockstep, where the file asks for none, or (with a warning under `lead`) where the
/// kernel refuses it: the flight goes on under the machine's own idle policy, as a refused
/// SCHED_FIFO does.
pub(crate) fn hold_cpu_dma_latency_or_warn(
    ens: &Ensemble,
    mode: Mode,
    lead: &str,
) -> Option<aerograsp_runtime::realtime::CpuDmaLatency> {
    if mode != Mode::Realtime {
        return None;
    }
    let us = ens.realtime.cpu_dma_latency_us?;
    match aerograsp_runtime::realtime::hold_cpu_dma_latency(us) {
        Ok(held) => Some(held),
        Err(e) => {
            eprintln!(
                "{lead}: warning: realtime.cpu_dma_latency_us = {us}: {} refused: {e} (idle CPUs may sleep deeper; wake-ups slower)",
                aerograsp_runtime::realtime::CPU_DMA_LATENCY
            );
            None
        }
    }
}

/// What `--print-placement` says of the idle-state request.
fn cpu_dma_latency_line(ens: &Ensemble) -> String {
    match ens.realtime.cpu_dma_latency_us {
        Some(0) => format!(
            "idle CPUs: {} held at 0 us while the ensemble runs (idle CPUs poll: fastest wake-ups, busy CPUs)",
            aerograsp_runtime::realtime::CPU_DMA_LATENCY
        ),
        Some(us) => format!(
            "idle CPUs: {} held at {us} us while the ensemble runs",
            aerograsp_runtime::realtime::CPU_DMA_LATENCY
        ),
        None => "idle CPUs: the machine's own idle policy (realtime.cpu_dma_latency_us unset)".into(),
    }
}

/// How long the monitor loop may sleep between passes: half the shortest period of a role with
/// a standby (a hang is acted on within 3 periods of being detectable), else 5 ms.
fn watch_pass_interval(ens: &Ensemble, mode: Mode) -> Duration {
    let shortest = ens
        .processes
        .iter()
        .filter(|p| p.standby && mode == Mode::Realtime)
        .map(|p| p.timing.period_ns() / 2)
        .min()
        .unwrap_or(5_000_000);
    Duration::from_nanos(shortest.clamp(500_000, 5_000_000))
}

/// `--summary` and `--run-dir` can be written (before anything starts).
fn probe_outputs(a: &RunOptions) -> Result<(), String> {
    if let Some(p) = &a.summary {
        paths::probe_file("--summary", p)?;
    }
    if let Some(d) = &a.run_dir {
        paths::probe_dir("--run-dir", d)?;
    }
    Ok(())
}

/// Block until every spawned process reports ready; the reason if it failed.
fn wait_until_ready(
    sup: &mut Supervisor<Processes>,
    ports: &mut Ports,
    stop: &AtomicBool,
    timeout_s: f64,
) -> Result<Option<String>> {
    // Validation bounds the timeout; a value beyond Duration's range still waits, not panics.
    let deadline = Instant::now()
        + Duration::try_from_secs_f64(timeout_s).unwrap_or(Duration::from_secs(3600));
    loop {
        ports.beat()?;
        // The table carries the identities consumers check from the first sample on.
        ports.table.update_connections()?;
        ports.publish_table(sup)?;
        ports.read_heartbeats(sup)?;
        if let Some((slot, generation, exit)) = sup.children.reap().into_iter().next() {
            let name = sup
                .members
                .iter()
                .find(|m| m.slot == slot && m.generation == generation)
                .map(|m| m.name.clone())
                .unwrap_or_default();
            sup.on_exit(slot, generation, exit, monotonic_ns());
            sup.take_events();
            return Ok(Some(format!("{name} exited ({exit}) during start-up")));
        }
        let waiting = sup.not_ready();
        if waiting.is_empty() {
            return Ok(None);
        }
        if stop.load(Ordering::SeqCst) {
            return Ok(Some("interrupted during start-up".into()));
        }
        if Instant::now() > deadline {
            // Where each one is stuck, so a hang at start-up can be told from a slow start.
            eprintln!(
                "aerograsp: at the start-up timeout: {} heartbeat(s) received, {} refused as from an unlisted process",
                ports.heartbeats.received(),
                sup.rejects.foreign_publisher
            );
            for m in sup.members.iter().filter(|m| !m.ready && m.alive) {
                eprintln!(
                    "aerograsp: {} (pid {}) at the start-up timeout: {}",
                    m.label(),
                    m.pid,
                    where_stuck(m.pid)
                );
            }
            return Ok(Some(format!(
                "not ready within {timeout_s} s: {}",
                waiting.join(", ")
            )));
        }
        sup.children.wait(Duration::from_millis(5));
    }
}

/// What `/proc` says of a process that has not come up: the program it runs (a child still in
/// the supervisor's image never reached exec), its state and, per thread, the kernel function
/// it sleeps in.
fn where_stuck(pid: u32) -> String {
    let proc_dir = std::path::PathBuf::from(format!("/proc/{pid}"));
    let exe = std::fs::read_link(proc_dir.join("exe"))
        .map(|p| p.display().to_string())
        .unwrap_or_else(|_| "?".into());
    let mut threads = Vec::new();
    if let Ok(tasks) = std::fs::read_dir(proc_dir.join("task")) {
        for task in tasks.flatten() {
            let read = |f: &str| {
                std::fs::read_to_string(task.path().join(f))
                    .map(|t| t.trim().to_string())
                    .unwrap_or_default()
            };
            // stat: "tid (comm) S ..." — the state follows the last ')'.
            let stat = read("stat");
            let state = stat
                .rsplit_once(')')
                .and_then(|(_, rest)| rest.split_whitespace().next())
                .unwrap_or("?")
                .to_string();
            let comm = read("comm");
            let wchan = read("wchan");
            let syscall = read("syscall");
            let syscall = syscall.split_whitespace().next().unwrap_or("?");
            threads.push(format!(
                "{comm} {state} wchan={} syscall={syscall}",
                if wchan.is_empty() || wchan == "0" {
                    "-"
                } else {
                    &wchan
                }
            ));
        }
    }
    format!("exe {exe}; threads: {}", threads.join("; "))
}

/// Records of every generation for the summary.
fn process_records(sup: &Supervisor<Processes>) -> Vec<summary::ProcessRecord> {
    sup.members
        .iter()
        .map(|m| summary::ProcessRecord {
            name: m.name.clone(),
            slot: m.slot,
            generation: m.generation,
            part: m.part.as_str().to_string(),
            variant: m.variant.clone(),
            exit: m.exit.map(|e| e.to_string()),
            last: m.last,
            restarts: sup.restarts(m.slot),
        })
        .collect()
}

/// Fill the swap and fail-over records' effect on the flight from plant-sim's evaluation.
fn attach_transitions(
    ens: &Ensemble,
    swaps: &mut [SwapRecord],
    failovers: &mut [FailoverRecord],
    run_dir: &Path,
) {
    let transitions: Vec<TransitionReport> =
        std::fs::read_to_string(run_dir.join("evaluation.json"))
            .ok()
            .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
            .and_then(|v| serde_json::from_value(v["transitions"].clone()).ok())
            .unwrap_or_default();
    let slot_of: BTreeMap<String, u32> = ens
        .processes
        .iter()
        .enumerate()
        .map(|(i, p)| (p.name.clone(), i as u32))
        .collect();
    let find = |process: &str, to: u32| {
        let slot = slot_of.get(process)?;
        transitions
            .iter()
            .find(|t| t.slot == *slot && t.to_generation == to)
            .map(FlightEffect::from_report)
    };
    for r in swaps.iter_mut() {
        if let (Some(p), Some(to)) = (&r.process, r.to_generation) {
            if let Some(e) = find(p, to) {
                r.effect = e;
            }
        }
    }
    for r in failovers.iter_mut() {
        if let Some(e) = find(&r.process, r.to_generation) {
            r.effect = e;
        }
    }
}

/// Where a run with `prefix` keeps its files unless told otherwise.
pub fn default_run_dir(prefix: &str) -> PathBuf {
    std::env::temp_dir().join("aerograsp").join(prefix)
}

/// The process-wide Ctrl-C flag (the handler can be installed once only).
pub(crate) fn stop_flag() -> Result<Arc<AtomicBool>> {
    static FLAG: std::sync::OnceLock<Arc<AtomicBool>> = std::sync::OnceLock::new();
    if let Some(f) = FLAG.get() {
        return Ok(f.clone());
    }
    let flag = Arc::new(AtomicBool::new(false));
    let handler_flag = flag.clone();
    ctrlc::set_handler(move || handler_flag.store(true, Ordering::SeqCst))
        .context("installing the Ctrl-C handler")?;
    Ok(FLAG.get_or_init(|| flag).clone())
}

/// The file to run: the one named, or the embedded default (validated against its embedded
/// gains in a scratch directory). The error is one line naming file, line and field.
pub fn load_config(config: Option<&Path>) -> Result<(Ensemble, PathBuf, bool), String> {
    match config {
        Some(p) => Ensemble::load(p)
            .map(|e| (e, p.to_path_buf(), false))
            .map_err(|e| e.to_string()),
        None => {
            let dir =
                std::env::temp_dir().join(format!("aerograsp-default-{}", std::process::id()));
            let r = (|| {
                aerograsp_config::write_embedded_gains(&dir).map_err(|e| e.to_string())?;
                Ensemble::parse(DEFAULT_ENSEMBLE, &dir.join("default.toml"))
                    .map_err(|e| e.to_string())
            })();
            let _ = std::fs::remove_dir_all(&dir);
            r.map(|e| (e, PathBuf::from("(embedded default)"), true))
        }
    }
}

fn prepare_run_dir(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    // Stale files of an earlier run must not leak into this run's summary.
    // Its children's logs start empty (an earlier run's would be shown again).
    let logs = super::logs::logs_dir(dir);
    if logs.is_dir() {
        std::fs::remove_dir_all(&logs).with_context(|| format!("emptying {}", logs.display()))?;
    }
    for entry in std::fs::read_dir(dir)? {
        let entry = entry?;
        let name = entry.file_name();
        let name = name.to_string_lossy();
        // The lockstep baton file too: its words must start from a run of their own.
        // The recorder's gate too: an unrecorded run must not find one.
        if name.ends_with(".stats.json")
            || name == "evaluation.json"
            || name == "lockstep.baton"
            || name == "recorder.gate"
        {
            std::fs::remove_file(entry.path())?;
        }
    }
    Ok(())
}

/// Drop the supervisor's own ports and remove whatever killed children left in iceoryx2.
fn finish_cleanup(ports: Ports, prefix: &str) {
    drop(ports);
    match aerograsp_bus::cleanup_dead_nodes(prefix) {
        Ok(0) => {}
        Ok(n) => eprintln!("aerograsp: removed the iceoryx2 resources of {n} dead process(es)"),
        Err(e) => eprintln!("aerograsp: warning: iceoryx2 cleanup: {e}"),
    }
    if let Ok(left) = aerograsp_bus::ensemble_services(prefix) {
        if !left.is_empty() {
            eprintln!(
                "aerograsp: warning: iceoryx2 services still present for {prefix:?}: {}",
                left.join(", ")
            );
            return;
        }
    }
    // Nothing of the ensemble is left in iceoryx2: its root directory and global segment go.
    if let Err(e) = aerograsp_bus::root::remove_ensemble_files(prefix) {
        eprintln!("aerograsp: warning: removing the ensemble's iceoryx2 root: {e}");
    }
}

/// The live status line (a terminal) or progress lines (not a terminal).
#[derive(Default)]
struct Progress {
    last: Option<Instant>,
    last_decile: u32,
    last_misses: BTreeMap<String, u64>,
}

impl Progress {
    fn show(
        &mut self,
        sup: &Supervisor<Processes>,
        epoch: u64,
        mode: Mode,
        duration_s: f64,
        tty: bool,
    ) {
        if self
            .last
            .is_some_and(|t| t.elapsed() < Duration::from_secs(1))
        {
            return;
        }
        self.last = Some(Instant::now());
        let t = match mode {
            Mode::Lockstep => sup.plant_last().map(|h| h.clock_ns).unwrap_or(0) as f64 * 1e-9,
            Mode::Realtime => monotonic_ns().saturating_sub(epoch) as f64 * 1e-9,
        };
        if tty {
            let line = status_line(sup, t, duration_s);
            eprint!("\r{}\x1b[K", fit(&line, terminal_width()));
            return;
        }
        // Not a terminal: progress every 10 % of a lockstep run.
        if mode == Mode::Lockstep {
            let decile = (10.0 * t / duration_s).floor() as u32;
            if decile > self.last_decile {
                self.last_decile = decile;
                eprintln!("aerograsp: {}", progress_bar(t, duration_s));
            }
        }
        // One line a second, only when deadline misses grew.
        let mut grew = Vec::new();
        for m in sup.members.iter().filter(|m| m.alive()) {
            if let Some(h) = m.last {
                let key = format!("{}.g{}", m.name, m.generation);
                let prev = self.last_misses.insert(key, h.deadline_misses);
                if prev.is_some_and(|p| h.deadline_misses > p) {
                    grew.push(format!(
                        "{} {} ({} overruns, {} slips)",
                        m.name, h.deadline_misses, h.overruns, h.slips
                    ));
                }
            }
        }
        if !grew.is_empty() {
            eprintln!("aerograsp: deadline misses so far: {}", grew.join("; "));
        }
    }
}

/// `[#####.....]  45 %  27.0 / 60.0 s`: how far a run of known length is.
pub fn progress_bar(t_s: f64, duration_s: f64) -> String {
    const WIDTH: usize = 24;
    let frac = (t_s / duration_s).clamp(0.0, 1.0);
    let filled = (frac * WIDTH as f64).round() as usize;
    format!(
        "[{}{}] {:3.0} % {:6.1} / {:.1} s",
        "#".repeat(filled),
        ".".repeat(WIDTH - filled),
        frac * 100.0,
        t_s,
        duration_s
    )
}

/// Progress, then per live process `name[part] cycles/misses/overruns`, compactly.
fn status_line(sup: &Supervisor<Processes>, t: f64, duration_s: f64) -> String {
    let mut s = if duration_s > 0.0 {
        progress_bar(t, duration_s)
    } else {
        format!("t={t:7.1}s")
    };
    for m in sup.members.iter().filter(|m| m.alive()) {
        if let Some(h) = m.last {
            let tag = match m.part {
                Part::Active => "",
                Part::Standby => "[sb]",
                Part::Incoming => "[in]",
                Part::Retiring | Part::Killed | Part::Exited => "[out]",
            };
            s.push_str(&format!(
                " | {}{tag} {}/{}/{}",
                m.name, h.cycles, h.deadline_misses, h.overruns
            ));
        }
    }
    s
}

/// `line` cut to `width` characters (an ellipsis marks the cut), so that the line never wraps.
pub fn fit(line: &str, width: usize) -> String {
    let n = line.chars().count();
    if n <= width {
        return line.to_string();
    }
    let keep = width.saturating_sub(1);
    let mut out: String = line.chars().take(keep).collect();
    out.push('…');
    out
}

/// Columns of the terminal on stderr (80 when it cannot be read).
fn terminal_width() -> usize {
    // SAFETY: TIOCGWINSZ fills a winsize we own.
    let mut ws: libc::winsize = unsafe { std::mem::zeroed() };
    let ok = unsafe { libc::ioctl(libc::STDERR_FILENO, libc::TIOCGWINSZ, &mut ws) } == 0;
    if ok && ws.ws_col > 0 {
        // The last column is left free: some terminals wrap when it is written.
        ws.ws_col as usize - 1
    } else {
        79
    }
}

/// A clean-up of dead nodes that failed in flight or at adoption (iceoryx2 did not return in
/// time): said, and the supervisor goes on, since the children fly on and need it; a restart
/// that then finds its ports still counted says so itself.
pub(super) fn warn_cleanup(result: aerograsp_bus::Result<usize>) {
    if let Err(e) = result {
        eprintln!("aerograsp: warning: cleaning dead iceoryx2 nodes: {e}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_status_line_is_cut_to_the_terminal() {
        let line = "x".repeat(250);
        assert_eq!(fit(&line, 79).chars().count(), 79);
        assert!(fit(&line, 79).ends_with('…'));
        assert_eq!(fit("short", 79), "short");
    }

    #[test]
    fn the_progress_bar_is_clamped() {
        assert!(progress_bar(90.0, 60.0).contains("100 %"));
        assert!(progress_bar(0.0, 60.0).starts_with("[....."));
    }
}
