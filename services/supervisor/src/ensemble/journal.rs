//! The run's journal, `RUN_DIR/journal.jsonl`: one JSON object per line, appended as things
//! happen — the start, the go, every swap and fail-over record, every event the supervisor
//! printed, a snapshot of the members and the table whenever they change, the processes'
//! counters once a second, and the end. A supervisor that crashes loses none of it (each line is
//! written through to the kernel at once); the summary's swap and fail-over lists are read back
//! from it; and `up --adopt` rebuilds the supervisor's state from its last snapshot.
//!
//! Writing never stops a flight: a failed write is reported once and the run goes on.

use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

use aerograsp_config::Mode;
use aerograsp_protocol::{ActiveGenerations, FailoverRecord, SwapRecord, MAX_MEMBERS};
use serde::{Deserialize, Serialize};

use super::members::{Children, Member, Part};
use super::supervisor::{Slot, Supervisor};

/// The journal's file name inside the run directory.
pub const JOURNAL_FILE: &str = "journal.jsonl";
/// How often the processes' counters are journaled (wall clock).
const COUNTERS_EVERY_NS: u64 = 1_000_000_000;

/// One line of the journal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Entry {
    /// A supervisor started the run.
    Start {
        prefix: String,
        /// The ensemble file the children were given.
        config: PathBuf,
        mode: Mode,
        seed: u64,
        duration_s: f64,
        supervisor_pid: u32,
        wall_ns: u64,
    },
    /// Every process was ready; the mission epoch (CLOCK_MONOTONIC).
    Go {
        epoch_ns: u64,
    },
    /// A supervisor attached to the running ensemble (`up --adopt`).
    Adopted {
        supervisor_pid: u32,
        previous_pid: u32,
        wall_ns: u64,
    },
    /// Who is running and the table consumers obey, whenever either changed. Only the live
    /// members: one that ended is journaled once, as [`Entry::Retired`], so a snapshot does
    /// not grow with every generation the run ever had (nor the journal with its square).
    Snapshot(Snapshot),
    /// A member whose end was handled (once per generation).
    Retired {
        member: MemberImage,
    },
    Swap {
        record: SwapRecord,
    },
    Failover {
        record: FailoverRecord,
    },
    /// A line the supervisor printed.
    Event {
        wall_ns: u64,
        /// Mission time (sim time in lockstep), once the go was given.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        t_s: Option<f64>,
        text: String,
    },
    /// Each live process's counters (from its newest heartbeat).
    Counters {
        wall_ns: u64,
        processes: Vec<Counters>,
    },
    /// The supervisor stopped the run with this exit code.
    End {
        wall_ns: u64,
        code: i32,
    },
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Counters {
    pub name: String,
    pub generation: u32,
    pub cycles: u64,
    pub deadline_misses: u64,
    pub overruns: u64,
    pub rejected_samples: u64,
    /// The input refusals by reason, those not zero (a failure's journal says which input
    /// was refused and why; absent from journals written before).
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub rejects: std::collections::BTreeMap<String, u64>,
}

/// The supervisor's state that outlives it: enough for a new one to carry on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Snapshot {
    pub wall_ns: u64,
    pub table: TableImage,
    /// The members alive (or whose end is not handled yet); the others are `retired` entries.
    pub members: Vec<MemberImage>,
    pub slots: Vec<SlotImage>,
}

/// The parts of the active-generation table a new supervisor needs (real time; the lockstep
/// joins and holds belong to one supervisor's run).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TableImage {
    pub revision: u64,
    pub active: Vec<u32>,
    pub previous: Vec<u32>,
    pub effective_ns: Vec<u64>,
    pub members: Vec<[u32; MAX_MEMBERS]>,
}

impl TableImage {
    pub fn of(t: &ActiveGenerations, slots: usize) -> Self {
        Self {
            revision: t.revision,
            active: t.active[..slots].to_vec(),
            previous: t.previous[..slots].to_vec(),
            effective_ns: t.effective_ns[..slots].to_vec(),
            members: t.members[..slots].to_vec(),
        }
    }

    /// Whether this is an image of `t` (its first `slots` slots).
    fn describes(&self, t: &ActiveGenerations, slots: usize) -> bool {
        self.revision == t.revision
            && self.active == t.active[..slots]
            && self.previous == t.previous[..slots]
            && self.effective_ns == t.effective_ns[..slots]
            && self.members == t.members[..slots]
    }

    /// The table this image was taken of (joins and holds empty).
    pub fn restore(&self) -> ActiveGenerations {
        let mut t = ActiveGenerations {
            revision: self.revision,
            ..Default::default()
        };
        for (slot, ((a, p), (e, m))) in self
            .active
            .iter()
            .zip(&self.previous)
            .zip(self.effective_ns.iter().zip(&self.members))
            .enumerate()
            .take(t.active.len())
        {
            t.active[slot] = *a;
            t.previous[slot] = *p;
            t.effective_ns[slot] = *e;
            t.members[slot] = *m;
        }
        t
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MemberImage {
    pub slot: usize,
    pub name: String,
    pub generation: u32,
    pub variant: Option<String>,
    pub part: String,
    pub pid: u32,
    pub alive: bool,
    pub ready: bool,
    pub in_table: bool,
}

impl MemberImage {
    fn of(m: &Member) -> Self {
        Self {
            slot: m.slot,
            name: m.name.clone(),
            generation: m.generation,
            variant: m.variant.clone(),
            part: m.part.as_str().to_string(),
            pid: m.pid,
            alive: m.alive,
            ready: m.ready,
            in_table: m.in_table,
        }
    }

    /// The member this is an image of, as a new supervisor takes it over at `wall_ns` (its
    /// spawn time, as far as the new one knows): alive, ready and listed as the image says.
    pub fn restore(&self, wall_ns: u64) -> Member {
        let part = Part::parse(&self.part).unwrap_or(Part::Exited);
        let mut m = Member::new(
            self.slot,
            self.name.clone(),
            self.generation,
            self.variant.clone(),
            part,
            self.pid,
            wall_ns,
        );
        m.alive = self.alive;
        m.ready = self.ready;
        m.in_table = self.in_table;
        m
    }

    /// Whether this is an image of `m` as it is now (compared in place: no allocation).
    fn describes(&self, m: &Member) -> bool {
        self.slot == m.slot
            && self.name == m.name
            && self.generation == m.generation
            && self.variant == m.variant
            && self.part == m.part.as_str()
            && self.pid == m.pid
            && self.alive == m.alive
            && self.ready == m.ready
            && self.in_table == m.in_table
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SlotImage {
    pub variant: Option<String>,
    pub next_generation: u32,
    pub down: bool,
}

impl SlotImage {
    fn of(s: &Slot) -> Self {
        Self {
            variant: s.variant.clone(),
            next_generation: s.next_generation,
            down: s.down,
        }
    }

    fn describes(&self, s: &Slot) -> bool {
        self.variant == s.variant
            && self.next_generation == s.next_generation
            && self.down == s.down
    }
}

impl Snapshot {
    pub fn of<C: Children>(sup: &Supervisor<C>, wall_ns: u64) -> Self {
        Self {
            wall_ns,
            table: TableImage::of(sup.table.get(), sup.ens.processes.len()),
            members: sup
                .members
                .iter()
                .filter(|m| m.alive())
                .map(MemberImage::of)
                .collect(),
            slots: sup.slots.iter().map(SlotImage::of).collect(),
        }
    }

    /// Whether `sup` is still as this snapshot shows it (but for the time). Compared in place,
    /// so that a pass with nothing new (most of them, every millisecond) allocates nothing.
    fn describes<C: Children>(&self, sup: &Supervisor<C>) -> bool {
        self.table
            .describes(sup.table.get(), sup.ens.processes.len())
            && self.members.len() == sup.members.iter().filter(|m| m.alive()).count()
            && self
                .members
                .iter()
                .zip(sup.members.iter().filter(|m| m.alive()))
                .all(|(i, m)| i.describes(m))
            && self.slots.len() == sup.slots.len()
            && self
                .slots
                .iter()
                .zip(&sup.slots)
                .all(|(i, s)| i.describes(s))
    }
}

/// A journal being written.
pub struct Journal {
    path: PathBuf,
    file: Option<File>,
    swaps_written: usize,
    failovers_written: usize,
    last_snapshot: Option<Snapshot>,
    /// Members journaled as retired, by (slot, generation).
    retired: std::collections::BTreeSet<(usize, u32)>,
    counters_at_ns: u64,
    /// A write failed (reported once).
    failed: bool,
}

/// The journal could not be read back.
#[derive(Debug, thiserror::Error)]
pub enum JournalError {
    #[error("reading {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}:{line}: {source}")]
    Line {
        path: PathBuf,
        line: usize,
        #[source]
        source: serde_json::Error,
    },
}

impl Journal {
    /// A new journal in `run_dir` (an earlier run's is replaced), opened with `start`.
    pub fn create(run_dir: &Path, start: &Entry) -> std::io::Result<Self> {
        let path = run_dir.join(JOURNAL_FILE);
        let file = File::create(&path)?;
        let mut j = Self::on(path, file, 0, 0);
        j.write(start);
        Ok(j)
    }

    /// Carry on the journal of a running ensemble (`up --adopt`), as `scan` read it: the
    /// records and retired members already in it are not written again.
    pub fn resume(run_dir: &Path, scan: &Scan) -> std::io::Result<Self> {
        let path = run_dir.join(JOURNAL_FILE);
        let file = OpenOptions::new().append(true).open(&path)?;
        let mut j = Self::on(path, file, scan.swaps, scan.failovers);
        j.retired = scan
            .retired
            .iter()
            .map(|m| (m.slot, m.generation))
            .collect();
        Ok(j)
    }

    fn on(path: PathBuf, file: File, swaps: usize, failovers: usize) -> Self {
        Self {
            path,
            file: Some(file),
            swaps_written: swaps,
            failovers_written: failovers,
            last_snapshot: None,
            retired: Default::default(),
            counters_at_ns: 0,
            failed: false,
        }
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Append one line, written through at once.
    pub fn write(&mut self, e: &Entry) {
        let Some(file) = &mut self.file else { return };
        let line = match serde_json::to_string(e) {
            Ok(l) => l + "\n",
            Err(err) => {
                eprintln!("aerograsp: warning: journal entry not written: {err}");
                return;
            }
        };
        if let Err(err) = file.write_all(line.as_bytes()) {
            if !self.failed {
                eprintln!(
                    "aerograsp: warning: cannot write the journal {}: {err}; the run goes on without it",
                    self.path.display()
                );
            }
            self.failed = true;
        }
    }

    /// Journal what changed since the last call: new swap and fail-over records, a snapshot
    /// if members or table changed, counters once a second.
    pub fn sync<C: Children>(&mut self, sup: &Supervisor<C>, wall_ns: u64) {
        for record in &sup.swap_records[self.swaps_written.min(sup.swap_records.len())..] {
            let e = Entry::Swap {
                record: record.clone(),
            };
            self.write(&e);
        }
        self.swaps_written = sup.swap_records.len();
        for record in
            &sup.failover_records[self.failovers_written.min(sup.failover_records.len())..]
        {
            let e = Entry::Failover {
                record: record.clone(),
            };
            self.write(&e);
        }
        self.failovers_written = sup.failover_records.len();
        // A member's end changes the live members a snapshot lists, so the pass that sees no
        // change (nearly every pass) needs no look at the retired ones either.
        if !self
            .last_snapshot
            .as_ref()
            .is_some_and(|s| s.describes(sup))
        {
            // Before the snapshot that no longer lists them.
            for m in sup.members.iter().filter(|m| !m.alive()) {
                if self.retired.insert((m.slot, m.generation)) {
                    self.write(&Entry::Retired {
                        member: MemberImage::of(m),
                    });
                }
            }
            let entry = Entry::Snapshot(Snapshot::of(sup, wall_ns));
            self.write(&entry);
            if let Entry::Snapshot(s) = entry {
                self.last_snapshot = Some(s);
            }
        }
        if wall_ns >= self.counters_at_ns + COUNTERS_EVERY_NS {
            self.counters_at_ns = wall_ns;
            let processes = sup
                .members
                .iter()
                .filter(|m| m.alive())
                .filter_map(|m| {
                    m.last.map(|h| Counters {
                        name: m.name.clone(),
                        generation: m.generation,
                        cycles: h.cycles,
                        deadline_misses: h.deadline_misses,
                        overruns: h.overruns,
                        rejected_samples: h.rejected_samples,
                        rejects: h
                            .rejects
                            .by_reason()
                            .iter()
                            .filter(|(_, n)| *n > 0)
                            .map(|(k, n)| (k.to_string(), *n))
                            .collect(),
                    })
                })
                .collect();
            self.write(&Entry::Counters { wall_ns, processes });
        }
    }
}

/// Every entry of the journal at `path` (see [`for_each`]).
pub fn read(path: &Path) -> Result<Vec<Entry>, JournalError> {
    let mut entries = Vec::new();
    for_each(path, |e| entries.push(e))?;
    Ok(entries)
}

/// Each entry of the journal at `path` in turn, read line by line (none kept), so that a long
/// run's journal (megabytes) costs no more memory than its longest line. A bad line is an error
/// naming it; a last line cut short (the writer died mid-line) is dropped.
pub fn for_each(path: &Path, mut f: impl FnMut(Entry)) -> Result<(), JournalError> {
    use std::io::BufRead;
    let io = |source| JournalError::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut reader = std::io::BufReader::new(File::open(path).map_err(io)?);
    let mut line = String::new();
    let mut number = 0;
    loop {
        line.clear();
        if reader.read_line(&mut line).map_err(io)? == 0 {
            return Ok(());
        }
        number += 1;
        if !line.ends_with('\n') {
            return Ok(()); // the writer died mid-line
        }
        if line.trim().is_empty() {
            continue;
        }
        let entry = serde_json::from_str(&line).map_err(|source| JournalError::Line {
            path: path.to_path_buf(),
            line: number,
            source,
        })?;
        f(entry);
    }
}

/// The swap and fail-over records of the journal at `path`, in the order they happened.
pub fn records(path: &Path) -> Result<(Vec<SwapRecord>, Vec<FailoverRecord>), JournalError> {
    let (mut swaps, mut failovers) = (Vec::new(), Vec::new());
    for_each(path, |e| match e {
        Entry::Swap { record } => swaps.push(record),
        Entry::Failover { record } => failovers.push(record),
        _ => {}
    })?;
    Ok((swaps, failovers))
}

/// How a run began, from its start entry.
#[derive(Debug, Clone, PartialEq)]
pub struct RunStart {
    pub prefix: String,
    pub config: PathBuf,
    pub mode: Mode,
    pub seed: u64,
    pub duration_s: f64,
}

/// What a journal says of its run, gathered line by line: what a new supervisor needs to carry
/// the run on (`up --adopt`).
#[derive(Debug, Default)]
pub struct Scan {
    pub start: Option<RunStart>,
    /// The go's mission epoch.
    pub epoch_ns: Option<u64>,
    /// The supervisor that ran it last (the first, or the last to adopt it).
    pub last_supervisor_pid: Option<u32>,
    /// The newest snapshot.
    pub snapshot: Option<Snapshot>,
    /// The members that ended, in the order they did.
    pub retired: Vec<MemberImage>,
    /// Swap and fail-over records in it.
    pub swaps: usize,
    pub failovers: usize,
    /// The exit code, if the run ended.
    pub end_code: Option<i32>,
}

/// Read the journal at `path` into a [`Scan`].
pub fn scan(path: &Path) -> Result<Scan, JournalError> {
    let mut s = Scan::default();
    for_each(path, |e| match e {
        Entry::Start {
            prefix,
            config,
            mode,
            seed,
            duration_s,
            supervisor_pid,
            ..
        } => {
            s.start = Some(RunStart {
                prefix,
                config,
                mode,
                seed,
                duration_s,
            });
            s.last_supervisor_pid = Some(supervisor_pid);
        }
        Entry::Adopted { supervisor_pid, .. } => s.last_supervisor_pid = Some(supervisor_pid),
        Entry::Go { epoch_ns } => s.epoch_ns = Some(epoch_ns),
        Entry::Snapshot(snapshot) => s.snapshot = Some(snapshot),
        Entry::Retired { member } => s.retired.push(member),
        Entry::Swap { .. } => s.swaps += 1,
        Entry::Failover { .. } => s.failovers += 1,
        Entry::End { code, .. } => s.end_code = Some(code),
        Entry::Event { .. } | Entry::Counters { .. } => {}
    })?;
    Ok(s)
}

impl Part {
    /// Every part, for reading them back by name.
    pub const ALL: [Part; 6] = [
        Part::Active,
        Part::Standby,
        Part::Incoming,
        Part::Retiring,
        Part::Killed,
        Part::Exited,
    ];

    /// The part named `s` (as [`Part::as_str`] writes it).
    pub fn parse(s: &str) -> Option<Part> {
        Part::ALL.into_iter().find(|p| p.as_str() == s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ensemble::testing::FakeChildren;

    fn supervisor() -> Supervisor<FakeChildren> {
        crate::ensemble::testing::spawned_supervisor()
    }

    fn dir(tag: &str) -> PathBuf {
        let d =
            std::env::temp_dir().join(format!("aerograsp-journal-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn start() -> Entry {
        Entry::Start {
            prefix: "p".into(),
            config: "/x.toml".into(),
            mode: Mode::Realtime,
            seed: 1,
            duration_s: 2.0,
            supervisor_pid: 42,
            wall_ns: 7,
        }
    }

    #[test]
    fn what_is_written_reads_back_and_a_cut_last_line_is_dropped() {
        let d = dir("roundtrip");
        let mut j = Journal::create(&d, &start()).unwrap();
        j.write(&Entry::Go { epoch_ns: 9 });
        j.write(&Entry::End {
            wall_ns: 10,
            code: 0,
        });
        let entries = read(j.path()).unwrap();
        assert_eq!(
            entries,
            vec![
                start(),
                Entry::Go { epoch_ns: 9 },
                Entry::End {
                    wall_ns: 10,
                    code: 0
                }
            ]
        );
        // A writer killed mid-line leaves a fragment: everything before it still counts.
        std::fs::write(
            j.path(),
            std::fs::read_to_string(j.path()).unwrap() + "{\"kind\":\"go\",\"epo",
        )
        .unwrap();
        assert_eq!(read(j.path()).unwrap().len(), 3);
        // A bad complete line is an error naming its line.
        std::fs::write(j.path(), "{\"kind\":\"go\",\"epoch_ns\":1}\nnot json\n").unwrap();
        let e = read(j.path()).unwrap_err().to_string();
        assert!(e.contains(":2:"), "{e}");
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn sync_journals_each_record_once_and_snapshots_only_changes() {
        let d = dir("sync");
        let mut sup = supervisor();
        let mut j = Journal::create(&d, &start()).unwrap();
        j.sync(&sup, 1);
        j.sync(&sup, 2);
        let failover = FailoverRecord {
            role: "attitude".into(),
            process: "attitude-ctl".into(),
            from_generation: 1,
            to_generation: 2,
            cause: "test".into(),
            requested_s: 1.0,
            committed_s: 1.0,
            handover_ms: 0.5,
            effect: Default::default(),
        };
        sup.failover_records.push(failover.clone());
        j.sync(&sup, 3);
        j.sync(&sup, 4);
        let entries = read(j.path()).unwrap();
        let snapshots = entries
            .iter()
            .filter(|e| matches!(e, Entry::Snapshot(_)))
            .count();
        assert_eq!(snapshots, 1, "no change, no new snapshot: {entries:#?}");
        assert_eq!(records(j.path()).unwrap().1, vec![failover]);
        // Resuming (adopt) does not write the same records again.
        let mut resumed = Journal::resume(&d, &scan(j.path()).unwrap()).unwrap();
        resumed.sync(&sup, 5);
        assert_eq!(records(resumed.path()).unwrap().1.len(), 1);
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_scan_gathers_what_a_new_supervisor_needs() {
        let d = dir("scan");
        let mut sup = supervisor();
        let mut j = Journal::create(&d, &start()).unwrap();
        j.write(&Entry::Go { epoch_ns: 9 });
        j.write(&Entry::Adopted {
            supervisor_pid: 43,
            previous_pid: 42,
            wall_ns: 11,
        });
        j.sync(&sup, 1);
        sup.members[0].alive = false;
        j.sync(&sup, 2);
        let s = scan(j.path()).unwrap();
        assert_eq!(s.start.as_ref().map(|r| r.prefix.as_str()), Some("p"));
        assert_eq!(s.start.as_ref().map(|r| r.seed), Some(1));
        assert_eq!(s.epoch_ns, Some(9));
        assert_eq!(s.last_supervisor_pid, Some(43), "the last to adopt it");
        assert_eq!(s.retired.len(), 1);
        assert_eq!(
            s.snapshot.as_ref().map(|n| n.members.len()),
            Some(sup.members.len() - 1)
        );
        assert_eq!((s.swaps, s.failovers, s.end_code), (0, 0, None));
        j.write(&Entry::End {
            wall_ns: 12,
            code: 3,
        });
        assert_eq!(scan(j.path()).unwrap().end_code, Some(3));
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn an_ended_member_is_journaled_once_and_snapshots_list_only_the_live() {
        let d = dir("retired");
        let mut sup = supervisor();
        let mut j = Journal::create(&d, &start()).unwrap();
        j.sync(&sup, 1);
        let live = sup.members.len();
        assert!(live >= 2);
        // Two generations end, one after the other: each is retired once, and the snapshots
        // shrink instead of carrying them for the rest of the run.
        sup.members[0].alive = false;
        j.sync(&sup, 2);
        j.sync(&sup, 3);
        sup.members[1].alive = false;
        j.sync(&sup, 4);
        let entries = read(j.path()).unwrap();
        let seen = scan(j.path()).unwrap();
        let gone = &seen.retired;
        assert_eq!(gone.len(), 2, "{entries:#?}");
        assert_eq!(
            (gone[0].slot, gone[0].generation),
            (sup.members[0].slot, sup.members[0].generation)
        );
        let newest = seen.snapshot.as_ref().unwrap();
        assert_eq!(newest.members.len(), live - 2);
        assert!(newest.members.iter().all(|m| m.alive));
        // An adopter carries on without writing them again.
        let mut resumed = Journal::resume(&d, &seen).unwrap();
        resumed.sync(&sup, 5);
        assert_eq!(scan(resumed.path()).unwrap().retired.len(), 2);
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_snapshot_restores_the_table_and_every_part_parses() {
        let sup = supervisor();
        let snap = Snapshot::of(&sup, 0);
        let restored = snap.table.restore();
        assert_eq!(restored.active, sup.table.get().active);
        assert_eq!(restored.members, sup.table.get().members);
        for p in Part::ALL {
            assert_eq!(Part::parse(p.as_str()), Some(p));
        }
        assert_eq!(Part::parse("flying"), None);
    }
}
