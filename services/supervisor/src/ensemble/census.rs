//! Who is attached to the ensemble's services. Every topic admits a fixed number of publishers
//! and subscribers (4 to 24), so a process that is not of the ensemble and takes them would
//! keep a restarted controller from starting; its forgeries are refused one by one, its ports
//! are not. A thread lists the services' nodes every [`CENSUS_PERIOD`] (a few ms of shared
//! memory reads, kept off the supervisor's pass), and the pass judges each process attached:
//! a member, the supervisor itself, or a client of the control channel only, or else an
//! intruder — killed when `[supervisor] evict_foreign` (the default) and its ports freed.
//!
//! Listing every service's holders costs about 11 ms on the machine we measured (29 services:
//! each static config parsed, each dynamic config mapped): 5 % of a CPU at 200 ms, taken from
//! the flights of a sweep. Listing the root's nodes costs a tenth of that, and a newcomer must
//! make a node before it can take a port, so the full look runs when the nodes changed, for
//! [`SETTLE`] after (the newcomer may still be taking ports), and at least every
//! [`FULL_REFRESH`] (a process already judged, e.g. a control client, taking another port: found
//! within about 1.2 s, the refresh plus a period and the listing).

use std::collections::{BTreeMap, BTreeSet};
use std::sync::mpsc::{sync_channel, Receiver};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serde::Serialize;

use super::stop_signal::StopSignal;

/// How often the services' nodes are listed.
pub const CENSUS_PERIOD: Duration = Duration::from_millis(200);
/// How long after the root's nodes changed every period lists all holders.
pub const SETTLE: Duration = Duration::from_secs(1);
/// The longest time between two full listings when no node came or went.
pub const FULL_REFRESH: Duration = Duration::from_secs(1);

/// When a census period must list every service's holders and when the node fingerprint
/// ([`aerograsp_bus::node_fingerprint`]) shows nothing new.
#[derive(Debug, Default)]
pub struct LookPlan {
    nodes: Option<Vec<u128>>,
    changed_at: Option<Instant>,
    full_at: Option<Instant>,
}

impl LookPlan {
    /// Whether the period at `now`, which found `nodes`, must make the full listing. A failed
    /// node listing passes `None`: the full look is tried.
    pub fn needs_full(&mut self, nodes: Option<Vec<u128>>, now: Instant) -> bool {
        let Some(nodes) = nodes else {
            self.nodes = None;
            return true;
        };
        if self.nodes.as_ref() != Some(&nodes) {
            self.nodes = Some(nodes);
            self.changed_at = Some(now);
        }
        let settling = self
            .changed_at
            .is_none_or(|t| now.duration_since(t) < SETTLE);
        let stale = self
            .full_at
            .is_none_or(|t| now.duration_since(t) >= FULL_REFRESH);
        settling || stale
    }

    /// A full listing was made at `now`.
    pub fn full_done(&mut self, now: Instant) {
        self.full_at = Some(now);
    }
}

/// The census thread and the newest list it made.
pub struct Census {
    rx: Receiver<Vec<(u32, String)>>,
    stop: StopSignal,
    thread: Option<JoinHandle<()>>,
}

impl Census {
    /// List `prefix`'s service holders every `period` until dropped.
    pub fn start(prefix: &str, period: Duration) -> Self {
        let (tx, rx) = sync_channel(1);
        let stop = StopSignal::new();
        let thread = {
            let stop = stop.clone();
            let prefix = prefix.to_string();
            std::thread::Builder::new()
                .name("census".into())
                .spawn(move || {
                    // A thread inherits its creator's policy: the census must never run at the
                    // supervisor's real-time priority, above the controllers it watches; and a
                    // listing takes up to a few ms, which must not keep a SCHED_OTHER thread
                    // with a deadline (the recorder's drain, which the lockstep clock waits
                    // for) off its CPU: nice 10, still about a tenth of a CPU when contended.
                    aerograsp_runtime::realtime::set_background_thread();
                    let mut plan = LookPlan::default();
                    loop {
                        let nodes = aerograsp_bus::node_fingerprint(&prefix).ok();
                        let now = Instant::now();
                        // A failed list (a service being removed meanwhile) is tried again
                        // next period; a full channel means the pass has not read the last.
                        if plan.needs_full(nodes, now) {
                            if let Ok(holders) = aerograsp_bus::service_holders(&prefix) {
                                plan.full_done(now);
                                let _ = tx.try_send(holders);
                            }
                        }
                        if stop.wait(period) {
                            break;
                        }
                    }
                })
                .ok()
        };
        Self { rx, stop, thread }
    }

    /// The newest list since the last call, if any.
    pub fn latest(&self) -> Option<Vec<(u32, String)>> {
        self.rx.try_iter().last()
    }
}

impl Drop for Census {
    fn drop(&mut self) {
        self.stop.stop();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// A process attached to the ensemble's services that is not of the ensemble.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Intruder {
    pub pid: u32,
    /// The services it is attached to, sorted.
    pub services: Vec<String>,
}

/// The holders that are neither `known` (members, the supervisor) nor attached to
/// `control_service` alone (the CLI: `status`, `swap`, `stop`).
pub fn intruders(
    holders: &[(u32, String)],
    known: &BTreeSet<u32>,
    control_service: &str,
) -> Vec<Intruder> {
    let mut by_pid: BTreeMap<u32, Vec<String>> = BTreeMap::new();
    for (pid, service) in holders {
        if *pid != 0 && !known.contains(pid) {
            by_pid.entry(*pid).or_default().push(service.clone());
        }
    }
    by_pid
        .into_iter()
        .filter(|(_, services)| services.iter().any(|s| s != control_service))
        .map(|(pid, mut services)| {
            services.sort();
            services.dedup();
            Intruder { pid, services }
        })
        .collect()
}

/// What the supervisor did about one intruder (the summary's `supervisor.intruders`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct IntruderRecord {
    pub pid: u32,
    /// Its command line (up to 200 characters).
    pub command: String,
    pub services: Vec<String>,
    /// Mission time it was found, s (None before the go).
    pub t_s: Option<f64>,
    /// Killed (SIGKILL) and its ports freed.
    pub killed: bool,
    /// Why it was left running, if it was.
    pub spared: Option<String>,
}

/// Why an intruder must not be killed, if it must not: eviction turned off, a pid that is not
/// the one this process sees (another pid namespace: killing it could hit someone else), or a
/// service process of this very ensemble the table does not list (an orphan of a supervisor
/// that died before journaling it, which flies like the others).
pub fn spare_reason(
    evict: bool,
    same_pid_view: bool,
    command: &str,
    prefix: &str,
) -> Option<String> {
    if !evict {
        return Some("evict_foreign = false".into());
    }
    if !same_pid_view {
        return Some("its pid is from another pid namespace".into());
    }
    let args: Vec<&str> = command.split(' ').collect();
    let ours = args.get(1) == Some(&"service")
        && args
            .windows(2)
            .any(|w| w[0] == "--prefix" && w[1] == prefix);
    if ours {
        return Some("a service process of this ensemble the table does not list".into());
    }
    None
}

/// The parent, grandparent, ... of `pid` (up to 8 levels, from `/proc/PID/status`): a process a
/// member started (a variant's `command` that is a wrapper script) is part of that member.
pub fn ancestors(pid: u32) -> Vec<u32> {
    let mut chain = Vec::new();
    let mut at = pid;
    for _ in 0..8 {
        let parent = std::fs::read_to_string(format!("/proc/{at}/status"))
            .ok()
            .and_then(|s| {
                s.lines()
                    .find_map(|l| l.strip_prefix("PPid:"))
                    .and_then(|v| v.trim().parse::<u32>().ok())
            });
        match parent {
            Some(p) if p > 1 => {
                chain.push(p);
                at = p;
            }
            _ => break,
        }
    }
    chain
}

/// `/proc/PID/cmdline` with spaces, cut to 200 characters ("?" if it is gone).
pub fn command_of(pid: u32) -> String {
    match std::fs::read(format!("/proc/{pid}/cmdline")) {
        Ok(raw) => {
            let text: String = String::from_utf8_lossy(&raw)
                .trim_end_matches('\0')
                .replace('\0', " ");
            text.chars().take(200).collect()
        }
        Err(_) => "?".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_full_look_runs_on_a_new_node_while_it_settles_and_at_the_refresh() {
        let t0 = Instant::now();
        let at = |ms: u64| t0 + Duration::from_millis(ms);
        let mut plan = LookPlan::default();
        let look = |plan: &mut LookPlan, nodes: &[u128], ms: u64| {
            let full = plan.needs_full(Some(nodes.to_vec()), at(ms));
            if full {
                plan.full_done(at(ms));
            }
            full
        };
        // The first period, and every period of the first second (the members still coming).
        assert!(look(&mut plan, &[1, 2], 0));
        assert!(look(&mut plan, &[1, 2], 800));
        // Settled, and listed less than FULL_REFRESH ago: the fingerprint is enough.
        assert!(!look(&mut plan, &[1, 2], 1000));
        assert!(!look(&mut plan, &[1, 2], 1600));
        // FULL_REFRESH after the last full look, with nothing new: listed again.
        assert!(look(&mut plan, &[1, 2], 1800));
        assert!(!look(&mut plan, &[1, 2], 2000));
        // A newcomer: listed at once and every period for SETTLE, then quiet again.
        assert!(look(&mut plan, &[1, 2, 9], 2200));
        assert!(look(&mut plan, &[1, 2, 9], 2400));
        assert!(look(&mut plan, &[1, 2, 9], 3000));
        assert!(!look(&mut plan, &[1, 2, 9], 3200));
        // One that leaves changes the set too.
        assert!(look(&mut plan, &[1, 2], 3400));
        // A failed node listing never skips the full look.
        assert!(plan.needs_full(None, at(3600)));
    }

    fn holders(v: &[(u32, &str)]) -> Vec<(u32, String)> {
        v.iter().map(|(p, s)| (*p, s.to_string())).collect()
    }

    #[test]
    fn members_the_supervisor_and_control_clients_are_not_intruders() {
        let known: BTreeSet<u32> = [10, 11].into();
        let h = holders(&[
            (10, "p/imu"),
            (11, "p/rotor_command"),
            (20, "p/control"),
            (30, "p/rotor_command"),
            (30, "p/rotor_command.wake"),
            (30, "p/control"),
            (0, "p/imu"),
        ]);
        assert_eq!(
            intruders(&h, &known, "p/control"),
            vec![Intruder {
                pid: 30,
                services: vec![
                    "p/control".into(),
                    "p/rotor_command".into(),
                    "p/rotor_command.wake".into()
                ],
            }]
        );
    }

    #[test]
    fn a_process_knows_its_ancestors() {
        let me = std::process::id();
        let chain = ancestors(me);
        let parent = std::os::unix::process::parent_id();
        assert_eq!(chain.first().copied(), (parent > 1).then_some(parent));
        assert!(!chain.contains(&me));
    }

    #[test]
    fn only_a_foreign_process_in_this_pid_namespace_is_killed() {
        let rogue = "/x/aerograsp rogue --prefix p --attack ports";
        assert_eq!(spare_reason(true, true, rogue, "p"), None);
        assert!(spare_reason(false, true, rogue, "p")
            .unwrap()
            .contains("evict_foreign"));
        assert!(spare_reason(true, false, rogue, "p")
            .unwrap()
            .contains("namespace"));
        let orphan = "/x/aerograsp service attitude-ctl --process attitude-ctl --prefix p";
        assert!(spare_reason(true, true, orphan, "p").is_some());
        // A service process of another ensemble is no member of this one.
        assert_eq!(spare_reason(true, true, orphan, "q"), None);
    }
}
