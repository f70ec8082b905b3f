//! The seeded fault plan of a campaign: which fault, aimed at what, when, in which run.
//! Pure, so the same seed always gives the same campaign.

use aerograsp_config::{Ensemble, Mode, ServiceKind};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::rogue::Attack;

/// The target name of the supervisor itself.
pub const SUPERVISOR: &str = "supervisor";

/// What is done to the target.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    /// SIGKILL (`kill -9`).
    Kill9,
    /// SIGSTOP, then SIGCONT a while later (a hung process).
    Hang,
    /// SIGTERM from someone other than the supervisor.
    Sigterm,
    /// A foreign process on the bus (`aerograsp-rogue`); the target names the attack.
    Rogue,
    /// A hot swap of a role (soak runs only); the target is `ROLE:VARIANT`.
    Swap,
}

impl FaultKind {
    pub fn name(self) -> &'static str {
        match self {
            FaultKind::Kill9 => "kill9",
            FaultKind::Hang => "hang",
            FaultKind::Sigterm => "sigterm",
            FaultKind::Rogue => "rogue",
            FaultKind::Swap => "swap",
        }
    }
}

/// One fault of the plan.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Fault {
    pub kind: FaultKind,
    /// A `[[process]]` name (in control), `NAME/standby`, `supervisor`, a rogue attack's
    /// name, or `ROLE:VARIANT` for a swap.
    pub target: String,
    /// Mission time of the injection, s.
    pub at_s: f64,
}

impl Fault {
    /// The process a process fault is aimed at (without `/standby`).
    pub fn process(&self) -> &str {
        self.target.strip_suffix("/standby").unwrap_or(&self.target)
    }

    pub fn at_standby(&self) -> bool {
        self.target.ends_with("/standby")
    }

    /// Whether this fault ends the run by design: the plant's death (the vehicle is the
    /// plant) and a SIGTERM of the supervisor (a stop request, as Ctrl-C).
    pub fn ends_run(&self, ens: &Ensemble) -> bool {
        match self.kind {
            FaultKind::Sigterm if self.target == SUPERVISOR => true,
            FaultKind::Kill9 | FaultKind::Sigterm => ens
                .process(self.process())
                .is_some_and(|(_, p)| p.service == ServiceKind::PlantSim),
            _ => false,
        }
    }
}

/// One ensemble run of the campaign and the faults injected into it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Episode {
    pub faults: Vec<Fault>,
    /// The run's `--duration`, s.
    pub duration_s: f64,
}

/// When and how densely faults come.
#[derive(Debug, Clone, Copy)]
pub struct Pacing {
    /// Mission time of each run's first fault, s (after take-off and settling).
    pub first_at_s: f64,
    /// Between two faults of one run, s (each fault's effect is measured until the next).
    pub spacing_s: f64,
    /// Faults per run at most.
    pub per_run: usize,
}

/// Every (kind, target) a campaign draws from. Lockstep has no supervisor faults (there the
/// children go with their supervisor: a simulation without a vehicle to keep) and no rogue
/// (its attacks are timed by the wall clock, which a lockstep run does not follow).
pub fn candidates(ens: &Ensemble, mode: Mode) -> Vec<(FaultKind, String)> {
    let kinds = [FaultKind::Kill9, FaultKind::Hang, FaultKind::Sigterm];
    let mut v = Vec::new();
    for p in &ens.processes {
        for k in kinds {
            v.push((k, p.name.clone()));
            if p.standby {
                v.push((k, format!("{}/standby", p.name)));
            }
        }
    }
    if mode == Mode::Realtime {
        for k in kinds {
            v.push((k, SUPERVISOR.to_string()));
        }
        for a in Attack::EACH {
            v.push((FaultKind::Rogue, a.name().to_string()));
        }
    }
    v
}

/// `n` faults drawn from `candidates` as a dealer deals cards (every candidate once per
/// shuffled deck, so a campaign of at least one deck covers every class), laid out in runs:
/// a fault that ends its run has a run of its own.
pub fn plan(
    ens: &Ensemble,
    candidates: &[(FaultKind, String)],
    n: usize,
    seed: u64,
    pacing: Pacing,
) -> Vec<Episode> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut deck: Vec<(FaultKind, String)> = Vec::new();
    let mut drawn = Vec::with_capacity(n);
    while drawn.len() < n && !candidates.is_empty() {
        if deck.is_empty() {
            deck = candidates.to_vec();
            deck.shuffle(&mut rng);
        }
        drawn.push(deck.pop().expect("refilled"));
    }
    let mut episodes = Vec::new();
    let mut current: Vec<Fault> = Vec::new();
    let close = |faults: &mut Vec<Fault>, episodes: &mut Vec<Episode>| {
        if let Some(last) = faults.last() {
            let duration_s = last.at_s + pacing.spacing_s + 1.0;
            episodes.push(Episode {
                faults: std::mem::take(faults),
                duration_s,
            });
        }
    };
    for (kind, target) in drawn {
        let mut f = Fault {
            kind,
            target,
            at_s: 0.0,
        };
        if f.ends_run(ens) {
            // Alone in its run: a killed plant writes no trace, and the faults before it
            // would lose theirs.
            close(&mut current, &mut episodes);
            f.at_s = pacing.first_at_s;
            current.push(f);
            close(&mut current, &mut episodes);
            continue;
        }
        f.at_s = pacing.first_at_s + current.len() as f64 * pacing.spacing_s;
        current.push(f);
        if current.len() >= pacing.per_run.max(1) {
            close(&mut current, &mut episodes);
        }
    }
    close(&mut current, &mut episodes);
    episodes
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ensemble::testing::default_ensemble;

    const PACING: Pacing = Pacing {
        first_at_s: 8.0,
        spacing_s: 3.0,
        per_run: 10,
    };

    #[test]
    fn the_same_seed_gives_the_same_campaign_and_a_deck_covers_every_class() {
        let ens = default_ensemble();
        let c = candidates(&ens, Mode::Realtime);
        // 5 processes x 3 kinds, the attitude standby x 3, the supervisor x 3, 8 attacks.
        assert_eq!(c.len(), 15 + 3 + 3 + 8);
        let a = plan(&ens, &c, c.len(), 1, PACING);
        assert_eq!(a, plan(&ens, &c, c.len(), 1, PACING));
        assert_ne!(a, plan(&ens, &c, c.len(), 2, PACING));
        let mut seen: Vec<(FaultKind, String)> = a
            .iter()
            .flat_map(|e| e.faults.iter().map(|f| (f.kind, f.target.clone())))
            .collect();
        seen.sort();
        let mut all = c.clone();
        all.sort();
        assert_eq!(seen, all);
    }

    #[test]
    fn a_fault_that_ends_its_run_has_it_alone_and_runs_are_paced() {
        let ens = default_ensemble();
        let c = candidates(&ens, Mode::Realtime);
        let eps = plan(&ens, &c, 100, 1, PACING);
        assert_eq!(eps.iter().map(|e| e.faults.len()).sum::<usize>(), 100);
        for e in &eps {
            assert!(e.faults.len() <= 10);
            for (j, f) in e.faults.iter().enumerate() {
                assert_eq!(f.at_s, 8.0 + 3.0 * j as f64);
                if f.ends_run(&ens) {
                    assert_eq!(e.faults.len(), 1, "{e:?}");
                }
            }
            let last = e.faults.last().unwrap();
            assert!(e.duration_s >= last.at_s + 3.0);
        }
    }

    #[test]
    fn lockstep_draws_no_supervisor_and_no_rogue_faults() {
        let ens = default_ensemble();
        let c = candidates(&ens, Mode::Lockstep);
        assert!(c
            .iter()
            .all(|(k, t)| *k != FaultKind::Rogue && t != SUPERVISOR));
        assert_eq!(c.len(), 18);
    }
}
