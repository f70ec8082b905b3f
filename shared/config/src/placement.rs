//! `[placement]`: which CPU each process runs on, planned by the supervisor from the file and the
//! machine. A blocking hand-off between two processes on one CPU costs a few µs, across CPUs
//! ≈45 µs one way on this 2-vCPU machine (DESIGN.md, "Placement"); a lockstep tick is a chain of
//! such hand-offs, so the whole lockstep ensemble runs on one CPU unless told otherwise.

use serde::Deserialize;

use crate::check::require;
use crate::{Ensemble, FieldError, Mode, ProcessConfig, Sched, ServiceKind};

/// Where a lockstep ensemble runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum LockstepPlacement {
    /// Every process on one CPU (`lockstep_cpu`): each hand-off of the tick stays on it.
    #[default]
    OneCpu,
    /// Wherever the OS puts them (the processes' own `cpus` are real-time settings only).
    Os,
}

impl LockstepPlacement {
    pub fn as_str(&self) -> &'static str {
        match self {
            LockstepPlacement::OneCpu => "one-cpu",
            LockstepPlacement::Os => "os",
        }
    }
}

/// Where a real-time ensemble runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum RealtimePlacement {
    /// Each process's own `cpus` and `priority`, as the file says.
    #[default]
    File,
    /// The supervisor's plan: the sensing-to-actuation chain (plant-sim → state-estimator →
    /// attitude-ctl) together on one CPU, plant-sim above it (the vehicle's physics is never
    /// starved by a controller), the estimator and attitude loop with SCHED_FIFO priorities
    /// rising along it (a publish hands the CPU straight to its consumer); every other loop on
    /// another CPU, where it cannot delay the chain. The chain's priorities are the file's,
    /// redistributed; the file's `cpus` are not used.
    Chain,
}

impl RealtimePlacement {
    pub fn as_str(&self) -> &'static str {
        match self {
            RealtimePlacement::File => "file",
            RealtimePlacement::Chain => "chain",
        }
    }
}

/// `[placement]`.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlacementConfig {
    pub lockstep: LockstepPlacement,
    /// Real time: the file's placement or the supervisor's chain plan.
    pub realtime: RealtimePlacement,
    /// The CPU of `lockstep = "one-cpu"`; default the one of the CPUs the supervisor may run on
    /// (`taskset -c LIST aerograsp ...` narrows them) that the fewest other lockstep runs on
    /// this machine use, so that runs side by side (tests, `sweep`) spread over the CPUs.
    pub lockstep_cpu: Option<usize>,
}

/// CPU numbers a plan can name (the kernel's `CPU_SETSIZE`).
pub const MAX_CPU: usize = 1023;

impl PlacementConfig {
    pub(crate) fn validate(&self) -> Result<(), FieldError> {
        if let Some(c) = self.lockstep_cpu {
            require(c <= MAX_CPU, "placement.lockstep_cpu", || {
                format!("CPU {c} is beyond the highest CPU number Linux has ({MAX_CPU})")
            })?;
        }
        Ok(())
    }
}

/// Where one process runs and how it is scheduled: what the supervisor applies when it
/// spawns it (the affinity before the process's own code runs).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ProcessPlacement {
    pub name: String,
    /// The CPUs it may run on; empty: any the supervisor may.
    pub cpus: Vec<usize>,
    /// Its scheduling class (lockstep: always SCHED_OTHER, the sim clock paces it).
    pub sched: Sched,
    /// Its SCHED_FIFO priority (`None` under SCHED_OTHER).
    pub priority: Option<i32>,
    /// Why it runs there, in a few words (`--print-placement`).
    pub why: String,
}

/// The supervisor's plan for a run: every process, and the supervisor itself.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PlacementPlan {
    pub mode: Mode,
    /// The CPUs the supervisor may use (its affinity when it planned).
    pub machine_cpus: Vec<usize>,
    pub supervisor: ProcessPlacement,
    pub processes: Vec<ProcessPlacement>,
}

impl PlacementPlan {
    pub fn process(&self, name: &str) -> Option<&ProcessPlacement> {
        self.processes.iter().find(|p| p.name == name)
    }

    /// The one CPU a lockstep chain runs on, if the plan put it on one.
    pub fn chain_cpu(&self) -> Option<usize> {
        match (self.mode, self.processes.first()) {
            (Mode::Lockstep, Some(p)) if p.cpus.len() == 1 => Some(p.cpus[0]),
            _ => None,
        }
    }

    /// The plan as a table (`aerograsp up --print-placement`).
    pub fn table(&self) -> String {
        let mut s = format!(
            "placement ({} mode; the supervisor may use CPUs {}):\n",
            self.mode.as_str(),
            cpu_list(&self.machine_cpus)
        );
        s += &format!(
            "  {:<18} {:<8} {:<6} {:>8}  why\n",
            "process", "cpus", "sched", "priority"
        );
        for p in std::iter::once(&self.supervisor).chain(&self.processes) {
            s += &format!(
                "  {:<18} {:<8} {:<6} {:>8}  {}\n",
                p.name,
                if p.cpus.is_empty() {
                    "any".to_string()
                } else {
                    cpu_list(&p.cpus)
                },
                p.sched.as_str(),
                p.priority.map(|v| v.to_string()).unwrap_or("-".into()),
                p.why
            );
        }
        s
    }
}

/// Where a service stands in the real-time chain plan after plant-sim (sensor side first);
/// `None`: off the chain.
fn chain_stage(kind: ServiceKind) -> Option<usize> {
    match kind {
        ServiceKind::StateEstimator => Some(0),
        ServiceKind::AttitudeCtl => Some(1),
        _ => None,
    }
}

/// `0-3,6` style.
pub fn cpu_list(cpus: &[usize]) -> String {
    let mut sorted = cpus.to_vec();
    sorted.sort_unstable();
    sorted.dedup();
    let mut parts: Vec<String> = Vec::new();
    let mut i = 0;
    while i < sorted.len() {
        let mut j = i;
        while j + 1 < sorted.len() && sorted[j + 1] == sorted[j] + 1 {
            j += 1;
        }
        parts.push(if j == i {
            sorted[i].to_string()
        } else {
            format!("{}-{}", sorted[i], sorted[j])
        });
        i = j + 1;
    }
    if parts.is_empty() {
        "none".into()
    } else {
        parts.join(",")
    }
}

impl Ensemble {
    /// Plan where every process runs in `mode` on a machine whose supervisor may use
    /// `machine_cpus`; `sched` overrides the file's class (`--rt`); `claimed` is the CPU the
    /// supervisor claimed for a lockstep run whose file names none (the least shared by other
    /// runs; default the first CPU). Err: the file asks for a CPU this machine does not give
    /// (the message names the field).
    pub fn placement(
        &self,
        mode: Mode,
        sched: Option<Sched>,
        machine_cpus: &[usize],
        claimed: Option<usize>,
    ) -> Result<PlacementPlan, FieldError> {
        self.check_placement(mode, machine_cpus)?;
        Ok(self.placement_within(mode, sched, machine_cpus, claimed))
    }

    /// The first CPU the file names for `mode` that this machine does not give, as its field.
    pub fn check_placement(&self, mode: Mode, machine_cpus: &[usize]) -> Result<(), FieldError> {
        let check = |field: &str, cpus: &[usize]| {
            let missing: Vec<usize> = cpus
                .iter()
                .copied()
                .filter(|c| !machine_cpus.contains(c))
                .collect();
            require(missing.is_empty(), field, || {
                format!(
                    "CPU(s) {} not among those this supervisor may use (CPUs {})",
                    cpu_list(&missing),
                    cpu_list(machine_cpus)
                )
            })
        };
        match mode {
            Mode::Lockstep => match (self.placement.lockstep, self.placement.lockstep_cpu) {
                (LockstepPlacement::OneCpu, Some(c)) => check("placement.lockstep_cpu", &[c]),
                _ => Ok(()),
            },
            Mode::Realtime => {
                if self.placement.realtime == RealtimePlacement::Chain {
                    self.check_chain_priorities()?;
                }
                check("supervisor.cpus", &self.supervisor.cpus)?;
                for (i, p) in self.processes.iter().enumerate() {
                    check(&format!("process[{i}].cpus"), &p.scheduling.cpus)?;
                }
                Ok(())
            }
        }
    }

    /// The plan, keeping only the CPUs of the file this machine gives (a process left with none
    /// runs where the OS puts it): [`Ensemble::placement`] once checked, and what `up --adopt`
    /// restarts by when a CPU went away since the run started.
    pub fn placement_within(
        &self,
        mode: Mode,
        sched: Option<Sched>,
        machine_cpus: &[usize],
        claimed: Option<usize>,
    ) -> PlacementPlan {
        let given = |cpus: &[usize]| -> Vec<usize> {
            cpus.iter()
                .copied()
                .filter(|c| machine_cpus.contains(c))
                .collect()
        };
        let entry = |name: &str, cpus: Vec<usize>, class: Sched, priority: i32, why: &str| {
            ProcessPlacement {
                name: name.into(),
                cpus,
                sched: class,
                priority: (class == Sched::Fifo).then_some(priority),
                why: why.into(),
            }
        };
        let (supervisor, processes) = match mode {
            Mode::Lockstep => {
                let (cpus, why) = match self.placement.lockstep {
                    LockstepPlacement::OneCpu => {
                        let cpu = self
                            .placement
                            .lockstep_cpu
                            .or(claimed)
                            .filter(|c| machine_cpus.contains(c))
                            .or(machine_cpus.iter().min().copied())
                            .unwrap_or(0);
                        (
                            vec![cpu],
                            "lockstep chain on one CPU: each hand-off stays on it; batch: \
                             a wake-up does not preempt the waker",
                        )
                    }
                    LockstepPlacement::Os => (
                        Vec::new(),
                        "placement.lockstep = \"os\"; batch: a wake-up does not preempt the waker",
                    ),
                };
                let supervisor = entry(
                    "supervisor",
                    Vec::new(),
                    Sched::Other,
                    0,
                    "off the tick: it reads heartbeats, the clock never waits for it",
                );
                let processes = self
                    .processes
                    .iter()
                    .map(|p| entry(&p.name, cpus.clone(), Sched::Batch, 0, why))
                    .collect();
                (supervisor, processes)
            }
            Mode::Realtime => {
                let s = &self.supervisor;
                let sup_cpus = given(&s.cpus);
                let sup_class = sched.or(s.sched).unwrap_or(self.realtime.sched);
                let supervisor = entry(
                    "supervisor",
                    sup_cpus.clone(),
                    sup_class,
                    s.priority,
                    "[supervisor]",
                );
                let processes = match self.placement.realtime {
                    RealtimePlacement::File => self
                        .processes
                        .iter()
                        .map(|p| {
                            let own = given(&p.scheduling.cpus);
                            // Children inherit the supervisor's affinity when they name none.
                            let (cpus, why) = if !own.is_empty() {
                                (own, "its [[process]] cpus")
                            } else if !sup_cpus.is_empty() {
                                (sup_cpus.clone(), "the supervisor's cpus (inherited)")
                            } else {
                                (Vec::new(), "left to the OS (no cpus in the file)")
                            };
                            let class = sched.unwrap_or(self.sched_of(p));
                            entry(&p.name, cpus, class, p.scheduling.priority, why)
                        })
                        .collect(),
                    RealtimePlacement::Chain => self.chain_plan(sched, machine_cpus),
                };
                (supervisor, processes)
            }
        };
        PlacementPlan {
            mode,
            machine_cpus: machine_cpus.to_vec(),
            supervisor,
            processes,
        }
    }

    /// The chain plan needs room for strict order: distinct priorities along the chain, one
    /// above it for plant-sim, one below it for the other loops.
    fn check_chain_priorities(&self) -> Result<(), FieldError> {
        let mut chain: Vec<(String, i32)> = self
            .processes
            .iter()
            .filter(|p| chain_stage(p.service).is_some())
            .map(|p| (p.name.clone(), p.scheduling.priority))
            .collect();
        chain.sort_by_key(|(_, prio)| *prio);
        let field = "placement.realtime";
        for pair in chain.windows(2) {
            require(pair[0].1 != pair[1].1, field, || {
                format!(
                    "\"chain\" needs distinct priorities along the chain to make them rise; {:?} and {:?} both have {}",
                    pair[0].0, pair[1].0, pair[0].1
                )
            })?;
        }
        if let (Some((_, low)), Some((high_name, high))) = (chain.first(), chain.last()) {
            require(*high < 99, field, || {
                format!("\"chain\" puts plant-sim above the chain, but {high_name:?} already has {high}")
            })?;
            require(*low > 1, field, || {
                format!("\"chain\" needs room below the chain's lowest priority ({low})")
            })?;
        }
        Ok(())
    }

    /// `placement.realtime = "chain"`: see [`RealtimePlacement::Chain`].
    fn chain_plan(&self, sched: Option<Sched>, machine_cpus: &[usize]) -> Vec<ProcessPlacement> {
        let mut cpus = machine_cpus.to_vec();
        cpus.sort_unstable();
        // The chain on the highest CPU, the other loops on the lowest; one CPU holds both.
        let chain_cpu = cpus.last().copied().unwrap_or(0);
        let other_cpu = cpus.first().copied().unwrap_or(chain_cpu);
        // The chain's order after the plant: sensor side first. Its priorities are the file's
        // own for these processes, sorted, so that the last stage gets the highest.
        let mut chain: Vec<&ProcessConfig> = self
            .processes
            .iter()
            .filter(|p| chain_stage(p.service).is_some())
            .collect();
        chain.sort_by_key(|p| chain_stage(p.service));
        let mut rising: Vec<i32> = chain.iter().map(|p| p.scheduling.priority).collect();
        rising.sort_unstable();
        let (lowest, highest) = (rising.first().copied(), rising.last().copied());
        self.processes
            .iter()
            .map(|p| {
                // plant-sim takes the chain's class, so that a FIFO chain never starves it.
                let class = match chain.last() {
                    Some(c) if p.service == ServiceKind::PlantSim => {
                        sched.unwrap_or(self.sched_of(c))
                    }
                    _ => sched.unwrap_or(self.sched_of(p)),
                };
                let place = |cpu: usize, priority: i32, why: String| ProcessPlacement {
                    name: p.name.clone(),
                    cpus: vec![cpu],
                    sched: class,
                    priority: (class == Sched::Fifo).then_some(priority.clamp(1, 99)),
                    why,
                };
                if p.service == ServiceKind::PlantSim {
                    let own = p.scheduling.priority;
                    let top = highest.map_or(own, |h| own.max(h + 1));
                    return place(
                        chain_cpu,
                        top,
                        "chain plan: the physics first, above the chain: never starved by it"
                            .into(),
                    );
                }
                if let Some(k) = chain.iter().position(|c| c.name == p.name) {
                    return place(
                        chain_cpu,
                        rising[k],
                        format!(
                            "chain plan: stage {} of {} after the plant, priorities rising",
                            k + 1,
                            chain.len()
                        ),
                    );
                }
                let own = p.scheduling.priority;
                match lowest {
                    // Sharing the chain's only CPU: below the chain.
                    Some(l) if other_cpu == chain_cpu && own >= l => place(
                        other_cpu,
                        l - 1,
                        format!("chain plan: off the chain, below it (file: {own})"),
                    ),
                    _ => place(other_cpu, own, "chain plan: off the chain's CPU".into()),
                }
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::DEFAULT_ENSEMBLE;
    use std::path::Path;

    fn default_with(extra: &str) -> Ensemble {
        // One folder per call: tests run in parallel threads, and two writing the same gains
        // file while a third parses it read a half-written file (a flake seen in CI).
        static CALLS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
        let n = CALLS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let dir =
            std::env::temp_dir().join(format!("aerograsp-placement-{}-{n}", std::process::id(),));
        std::fs::create_dir_all(&dir).unwrap();
        crate::write_embedded_gains(&dir).unwrap();
        Ensemble::parse(
            &format!("{DEFAULT_ENSEMBLE}\n{extra}"),
            &dir.join("ensemble.toml"),
        )
        .unwrap()
    }

    #[test]
    fn lockstep_puts_every_process_on_the_first_cpu_the_supervisor_may_use() {
        let ens = default_with("");
        let plan = ens
            .placement(Mode::Lockstep, None, &[3, 1, 2], None)
            .unwrap();
        assert_eq!(plan.processes.len(), ens.processes.len());
        assert!(plan.processes.iter().all(|p| p.cpus == vec![1]));
        assert!(plan.supervisor.cpus.is_empty());
        // SCHED_BATCH along the chain, the supervisor off it as it is.
        assert!(plan.processes.iter().all(|p| p.sched == Sched::Batch));
        assert!(plan.processes.iter().all(|p| p.priority.is_none()));
        assert_eq!(plan.supervisor.sched, Sched::Other);
        // A claimed CPU is taken, one the machine does not give is not.
        let claimed = ens
            .placement(Mode::Lockstep, None, &[1, 2], Some(2))
            .unwrap();
        assert!(claimed.processes.iter().all(|p| p.cpus == vec![2]));
        let stray = ens
            .placement(Mode::Lockstep, None, &[1, 2], Some(7))
            .unwrap();
        assert!(stray.processes.iter().all(|p| p.cpus == vec![1]));
    }

    #[test]
    fn lockstep_cpu_is_taken_when_the_machine_has_it_and_refused_otherwise() {
        let ens = default_with("[placement]\nlockstep_cpu = 1\n");
        let plan = ens
            .placement(Mode::Lockstep, None, &[0, 1], Some(0))
            .unwrap();
        assert!(plan.processes.iter().all(|p| p.cpus == vec![1]));
        let e = ens.placement(Mode::Lockstep, None, &[0], None).unwrap_err();
        assert_eq!(e.field, "placement.lockstep_cpu");
        assert!(e.message.contains("CPUs 0"), "{}", e.message);
    }

    #[test]
    fn a_plan_within_the_machine_drops_the_cpus_it_lacks() {
        let ens = default_with("[supervisor]\ncpus = [0, 3]\n");
        let e = ens.check_placement(Mode::Realtime, &[0, 1]).unwrap_err();
        assert_eq!(e.field, "supervisor.cpus");
        assert!(e.message.contains("CPU(s) 3"), "{}", e.message);
        let plan = ens.placement_within(Mode::Realtime, None, &[0, 1], None);
        assert_eq!(plan.supervisor.cpus, vec![0]);
        assert!(plan.processes.iter().all(|p| p.cpus == vec![0]));
        assert_eq!(plan.chain_cpu(), None);
        let lockstep = ens.placement_within(Mode::Lockstep, None, &[0, 1], Some(1));
        assert_eq!(lockstep.chain_cpu(), Some(1));
    }

    #[test]
    fn lockstep_os_leaves_placement_to_the_scheduler() {
        let ens = default_with("[placement]\nlockstep = \"os\"\n");
        let plan = ens
            .placement(Mode::Lockstep, None, &[0, 1], Some(0))
            .unwrap();
        assert!(plan.processes.iter().all(|p| p.cpus.is_empty()));
        assert!(plan.processes.iter().all(|p| p.sched == Sched::Batch));
    }

    #[test]
    fn the_realtime_chain_plan_keeps_the_plant_on_top_and_priorities_rising_along_the_chain() {
        let ens = default_with("[placement]\nrealtime = \"chain\"\n");
        let plan = ens
            .placement(Mode::Realtime, Some(Sched::Fifo), &[0, 1], None)
            .unwrap();
        let at = |n: &str| {
            let p = plan.process(n).unwrap();
            (p.cpus.clone(), p.priority.unwrap())
        };
        let (plant, est, att) = (at("plant-sim"), at("state-estimator"), at("attitude-ctl"));
        // The chain together on the highest CPU, the plant first, then rising.
        assert_eq!(
            (plant.0.clone(), est.0.clone(), att.0.clone()),
            (vec![1], vec![1], vec![1])
        );
        assert!(
            plant.1 > att.1 && att.1 > est.1,
            "{plant:?} {est:?} {att:?}"
        );
        // The chain's priorities are the file's (85 and 80 in the default), redistributed.
        assert_eq!((est.1, att.1), (80, 85));
        // Every other loop on the other CPU, where it cannot delay the chain.
        for name in ["position-ctl", "wind-observer"] {
            assert_eq!(at(name).0, vec![0], "{name}");
        }
        // On one CPU, the others go below the chain.
        let one = ens
            .placement(Mode::Realtime, Some(Sched::Fifo), &[3], None)
            .unwrap();
        let p = |n: &str| one.process(n).unwrap().priority.unwrap();
        assert!(one.processes.iter().all(|p| p.cpus == vec![3]));
        assert!(p("wind-observer") < p("state-estimator"), "{}", one.table());
        assert!(p("position-ctl") < p("state-estimator"));
        // A FIFO chain beside a plant-sim the file leaves SCHED_OTHER: the plant takes the
        // chain's class, never starvable by it.
        let mut mixed = default_with("[placement]\nrealtime = \"chain\"\n");
        for p in mixed.processes.iter_mut() {
            if matches!(
                p.service,
                ServiceKind::StateEstimator | ServiceKind::AttitudeCtl
            ) {
                p.scheduling.sched = Some(Sched::Fifo);
            }
        }
        let plan = mixed
            .placement(Mode::Realtime, None, &[0, 1], None)
            .unwrap();
        let plant = plan.process("plant-sim").unwrap();
        assert_eq!((plant.sched, plant.priority), (Sched::Fifo, Some(90)));
        assert_eq!(plan.process("position-ctl").unwrap().sched, Sched::Other);
        // The file's placement stays the default.
        let file = default_with("")
            .placement(Mode::Realtime, Some(Sched::Fifo), &[0, 1], None)
            .unwrap();
        assert_eq!(file.process("attitude-ctl").unwrap().priority, Some(80));
    }

    #[test]
    fn a_chain_plan_without_room_for_strict_order_is_refused() {
        // The default's attitude-ctl (80) raised to the estimator's 85.
        let mut ens = default_with("[placement]\nrealtime = \"chain\"\n");
        for p in ens.processes.iter_mut() {
            if p.service == ServiceKind::AttitudeCtl {
                p.scheduling.priority = 85;
            }
        }
        let e = ens.check_placement(Mode::Realtime, &[0, 1]).unwrap_err();
        assert_eq!(e.field, "placement.realtime");
        assert!(e.message.contains("distinct"), "{}", e.message);
        for p in ens.processes.iter_mut() {
            if p.service == ServiceKind::AttitudeCtl {
                p.scheduling.priority = 99;
            }
        }
        let e = ens.check_placement(Mode::Realtime, &[0, 1]).unwrap_err();
        assert!(e.message.contains("above the chain"), "{}", e.message);
        // Lockstep does not use it.
        assert!(ens.check_placement(Mode::Lockstep, &[0, 1]).is_ok());
    }

    #[test]
    fn realtime_follows_the_file_and_the_rt_override() {
        let ens = default_with("");
        let plan = ens.placement(Mode::Realtime, None, &[0, 1], None).unwrap();
        assert!(plan.processes.iter().all(|p| p.sched == Sched::Other));
        assert!(plan.processes.iter().all(|p| p.priority.is_none()));
        let fifo = ens
            .placement(Mode::Realtime, Some(Sched::Fifo), &[0, 1], None)
            .unwrap();
        let att = fifo.process("attitude-ctl").unwrap();
        assert_eq!((att.sched, att.priority), (Sched::Fifo, Some(80)));
        assert_eq!(fifo.supervisor.priority, Some(89));
    }

    #[test]
    fn an_unknown_placement_key_or_mode_is_refused_with_its_line() {
        let dir =
            std::env::temp_dir().join(format!("aerograsp-placement-bad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        crate::write_embedded_gains(&dir).unwrap();
        let text = format!("{DEFAULT_ENSEMBLE}\n[placement]\nlockstep = \"two-cpus\"\n");
        let e = Ensemble::parse(&text, &dir.join("e.toml")).unwrap_err();
        assert!(e.field.contains("lockstep"), "{e}");
        assert!(e.message.contains("one-cpu"), "{e}");
        assert_eq!(e.line, Some(text.lines().count()), "{e}");
        let _ = Path::new(&dir);
    }

    #[test]
    fn cpu_lists_read_as_ranges() {
        assert_eq!(cpu_list(&[0, 1, 2, 5, 7, 8]), "0-2,5,7-8");
        assert_eq!(cpu_list(&[1]), "1");
        assert_eq!(cpu_list(&[]), "none");
    }
}
