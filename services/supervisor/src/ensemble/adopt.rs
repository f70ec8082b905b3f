//! `up --adopt PREFIX`: a new supervisor for a real-time ensemble whose supervisor died. The
//! children kept flying on the last table; this rebuilds the supervisor's state from the run's
//! journal (its last snapshot: members, pids, parts, the table, per-slot generation counters),
//! watches the processes again through pidfds, republishes the run state and the table, and
//! from then on swaps, fails over and restarts as the first one did. A process that died while
//! nobody watched is handled at once (fail-over to its standby, restart).

use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::time::Instant;

use aerograsp_config::{Ensemble, Mode};
use aerograsp_protocol::RUN_STATE_GO;
use aerograsp_runtime::{monotonic_ns, ServiceArgs};
use anyhow::{Context, Result};

use super::journal::{self, Entry, Journal, MemberImage, Snapshot};
use super::members::{Exit, Processes};
use super::run::{fly_and_land, stop_flag, warn_cleanup, Flight, Outcome, Ports};
use super::supervisor::Supervisor;
use super::table::Table;

/// What `up --adopt` is asked for.
#[derive(Debug, Clone, Default)]
pub struct AdoptOptions {
    pub prefix: String,
    /// Where the run's journal is; default: the run's default directory for `prefix`.
    pub run_dir: Option<PathBuf>,
    /// Stop the ensemble cleanly this many seconds after adopting it; default: at the end of
    /// the run's own duration (0 there: until Ctrl-C).
    pub duration: Option<f64>,
    pub summary: Option<PathBuf>,
    pub quiet: bool,
}

/// What the journal says of the run to adopt.
struct Orphan {
    start: journal::RunStart,
    epoch_ns: u64,
    snapshot: Snapshot,
    /// The pid of the supervisor that ran it last (the first, or the last to adopt it).
    previous_pid: u32,
    /// The rest of what the journal said (its records and retired members).
    scan: journal::Scan,
}

/// Why a run cannot be adopted: one line for the user.
fn orphan_of(prefix: &str, run_dir: &std::path::Path) -> Result<Orphan, String> {
    let path = run_dir.join(journal::JOURNAL_FILE);
    // Line by line, keeping what adoption needs: a long run's journal is megabytes, and a
    // supervisor that held all of it grew with every adoption (seen in a soak).
    let mut scan = journal::scan(&path).map_err(|e| {
        format!(
            "no journal of a run with prefix {prefix:?}: {e} (pass --run-dir if it ran elsewhere)"
        )
    })?;
    if let Some(code) = scan.end_code {
        return Err(format!(
            "the run in {} ended (exit code {code}): nothing to adopt",
            run_dir.display()
        ));
    }
    let start = scan
        .start
        .take()
        .ok_or_else(|| format!("{}: no start entry", path.display()))?;
    if start.prefix != prefix {
        return Err(format!(
            "{} is the journal of prefix {:?}, not {prefix:?}",
            path.display(),
            start.prefix
        ));
    }
    if start.mode == Mode::Lockstep {
        return Err(
            "a lockstep run ends with its supervisor (its children go with it): nothing to adopt"
                .into(),
        );
    }
    if let Some(pid) = scan
        .last_supervisor_pid
        .filter(|pid| supervisor_alive(*pid))
    {
        return Err(format!(
            "its supervisor (pid {pid}) is still running; adopt only an ensemble whose supervisor died"
        ));
    }
    let epoch_ns = scan
        .epoch_ns
        .ok_or("the run never started flying (no go in its journal)")?;
    let snapshot = scan
        .snapshot
        .take()
        .ok_or_else(|| format!("{}: no snapshot of the ensemble", path.display()))?;
    Ok(Orphan {
        start,
        epoch_ns,
        snapshot,
        previous_pid: scan.last_supervisor_pid.unwrap_or(0),
        scan,
    })
}

/// Whether `pid` is a live (not zombie) aerograsp process.
fn supervisor_alive(pid: u32) -> bool {
    if !aerograsp_runtime::trust::process_alive(pid) {
        return false;
    }
    std::fs::read(format!("/proc/{pid}/cmdline"))
        .map(|c| String::from_utf8_lossy(&c).contains("aerograsp"))
        .unwrap_or(false)
}

impl Supervisor<Processes> {
    /// Take over the state of `snapshot`: members (watching the live ones again), per-slot
    /// variants and generation counters, and the table. Returns the members that died while
    /// unwatched, to be handled as exits.
    fn resume(
        &mut self,
        snapshot: &Snapshot,
        retired: &[MemberImage],
        wall_ns: u64,
    ) -> Vec<(usize, u32)> {
        // The generations that ended before, for the records (never watched again).
        for m in retired {
            if snapshot
                .members
                .iter()
                .any(|s| s.slot == m.slot && s.generation == m.generation)
            {
                continue;
            }
            let mut member = m.restore(wall_ns);
            member.alive = false;
            member.in_table = false;
            self.members.push(member);
        }
        let mut dead = Vec::new();
        for m in &snapshot.members {
            let alive = m.alive && self.children.adopt(m.slot, m.generation, m.pid);
            if m.alive && !alive {
                dead.push((m.slot, m.generation));
            }
            // A dead one is reported through on_exit, which needs it alive until then.
            self.members.push(m.restore(wall_ns));
        }
        for (slot, s) in self.slots.iter_mut().zip(&snapshot.slots) {
            slot.variant = s.variant.clone();
            slot.next_generation = s.next_generation;
            slot.down = s.down;
        }
        self.table = Table::resumed(snapshot.table.restore());
        // Who each live generation is: the journal's pids (the image keeps no identities).
        for m in snapshot.members.iter().filter(|m| m.alive) {
            self.list_identity(m.slot, m.generation, m.pid);
        }
        dead
    }
}

/// Attach to the running ensemble `a.prefix` and supervise it until its end.
pub fn adopt(a: AdoptOptions) -> Result<Outcome> {
    let t_wall = Instant::now();
    if let Err(e) = aerograsp_bus::validate_prefix(&a.prefix) {
        eprintln!("error: --adopt: {e}");
        return Ok(Outcome::early(2));
    }
    if let Some(d) = a.duration {
        if !(d.is_finite() && d >= 0.0) {
            eprintln!("error: --duration must be >= 0, got {d}");
            return Ok(Outcome::early(2));
        }
    }
    let run_dir = a
        .run_dir
        .clone()
        .unwrap_or_else(|| super::run::default_run_dir(&a.prefix));
    let orphan = match orphan_of(&a.prefix, &run_dir) {
        Ok(o) => o,
        Err(e) => {
            eprintln!("error: --adopt {}: {e}", a.prefix);
            return Ok(Outcome::early(2));
        }
    };
    let ens = match Ensemble::load(&orphan.start.config) {
        Ok(e) => e,
        Err(e) => {
            eprintln!("error: --adopt {}: {e}", a.prefix);
            return Ok(Outcome::early(2));
        }
    };
    let stop = stop_flag()?;
    stop.store(false, Ordering::SeqCst);
    aerograsp_runtime::realtime::ignore_hangup();
    // The dead supervisor's idle-state request died with it; the flight's file still asks.
    let _cpu_dma_latency =
        super::run::hold_cpu_dma_latency_or_warn(&ens, orphan.start.mode, "aerograsp");
    // The dead supervisor's ports still count against every service's limits; a clean-up that
    // fails is said, not fatal.
    warn_cleanup(aerograsp_bus::cleanup_dead_nodes(&a.prefix));

    let exe = std::env::current_exe().context("locating the aerograsp executable")?;
    let base_args = ServiceArgs {
        config: orphan.start.config.clone(),
        process: String::new(),
        prefix: a.prefix.clone(),
        mode: orphan.start.mode,
        seed: orphan.start.seed,
        duration_s: orphan.start.duration_s,
        generation: 1,
        run_dir: run_dir.clone(),
        profile: false,
        sched: None,
        variant: None,
        // The pid iceoryx2 will stamp on this process's samples (its node opens below).
        supervisor_pid: Some(aerograsp_bus::iceoryx_pid(std::process::id())),
        planned_priority: None,
        planned_cpus: None,
        play_back: None,
    };
    // Restarts go where the original plan put them; a plan the machine no longer allows (a CPU
    // gone) must not keep this supervisor from adopting a flying ensemble: then the OS decides.
    let machine = aerograsp_runtime::realtime::allowed_cpus();
    if let Err(e) = ens.check_placement(orphan.start.mode, &machine) {
        eprintln!(
            "aerograsp: warning: {}; restarted processes run on the CPUs that are left",
            ens.field_error(e)
        );
    }
    let placement = ens.placement_within(orphan.start.mode, None, &machine, None);
    let processes = Processes::new(ens.clone(), exe, base_args, placement.clone());
    let mut sup = Supervisor::new(ens.clone(), orphan.start.mode, &a.prefix, processes, &[]);
    sup.epoch_ns = orphan.epoch_ns;
    let wall = monotonic_ns();
    let dead = sup.resume(&orphan.snapshot, &orphan.scan.retired, wall);
    let previous_pid = orphan.previous_pid;
    let mut journal = Journal::resume(&run_dir, &orphan.scan)
        .with_context(|| format!("opening the journal in {}", run_dir.display()))?;
    journal.write(&Entry::Adopted {
        supervisor_pid: std::process::id(),
        previous_pid,
        wall_ns: wall,
    });
    let token = match super::control_server::read_token(&run_dir) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("aerograsp: warning: {e}; a new control token is written");
            super::control_server::create_token(&run_dir)?
        }
    };
    // The children's logs from here on, before anything is published: a child answers this
    // supervisor's first sample within milliseconds ("following pid ..."), and a tail started
    // later would count that line as already shown. What they wrote while no supervisor ran
    // ("supervisor lost") is in RUN_DIR/logs, not shown again.
    let logs = super::logs::LogTail::start(&run_dir, true);
    let mut ports = Ports::open(&a.prefix, journal, token)?;
    // Before anything is published: children follow this process only once the file names it.
    ports.announce(&run_dir)?;
    ports.set_run_state(RUN_STATE_GO, orphan.epoch_ns)?;
    let elapsed_s = wall.saturating_sub(orphan.epoch_ns) as f64 * 1e-9;
    let alive = sup.members.iter().filter(|m| m.alive()).count();
    eprintln!(
        "aerograsp: adopted ensemble {:?} (prefix {:?}, {alive} processes, supervisor pid {previous_pid} gone); t = {elapsed_s:.1} s",
        ens.ensemble.name,
        a.prefix,
    );
    for (slot, generation) in dead {
        let name = &ens.processes[slot].name;
        eprintln!("aerograsp: {name} (generation {generation}) died while unsupervised");
        sup.on_exit(slot, generation, Exit::Unwatched, wall);
    }
    ports.publish_table(&mut sup)?;

    let duration_s = match a.duration {
        Some(d) => d,
        // The rest of the run's own duration (at least a moment, to stop it cleanly).
        None if orphan.start.duration_s > 0.0 => (orphan.start.duration_s - elapsed_s).max(1e-3),
        None => 0.0,
    };
    let shutdown_s = ens.ensemble.shutdown_timeout_s;
    // The old supervisor's bridge ends with it (EOF on its stdin): a new one, not waited for
    // (supervising the flight comes first), trying for 5 s to take the port the old one may
    // still hold. In the air a bridge that cannot start costs the ground its view, not the
    // vehicle its flight: its end is reported as a bridge lost in flight.
    let ground = ens.zenoh.as_ref().and_then(|_| {
        let exe = std::env::current_exe().ok()?;
        match super::ground_link::GroundLink::spawn(
            &exe,
            &a.prefix,
            &run_dir,
            &orphan.start.config,
            &placement,
            5.0,
        ) {
            Ok(g) => Some(g),
            Err(e) => {
                eprintln!("aerograsp: warning: [zenoh]: {e:#}; flying on without a ground link");
                None
            }
        }
    });
    fly_and_land(
        sup,
        ports,
        Flight {
            stop: &stop,
            mode: orphan.start.mode,
            seed: orphan.start.seed,
            t_go: Instant::now(),
            duration_s,
            epoch: orphan.epoch_ns,
            quiet: a.quiet,
            probes: Vec::new(),
            shutdown_s,
            run_dir,
            prefix: a.prefix,
            ens,
            summary: a.summary,
            t_wall,
            placement,
            // An adopted run keeps the recorder it had, if any, as it was (its own child).
            record: None,
            logs: Some(logs),
            ground,
        },
    )
}
