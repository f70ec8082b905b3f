//! What each fault of a run did, from what the run left behind: the plant's ground-truth
//! trace and actuator gaps, the supervisor's journal (its event lines carry mission time).
//! Pure, so the rules are unit-tested.

use serde::Serialize;

use super::plan::{Fault, FaultKind, SUPERVISOR};

/// Within this of the hover point the vehicle survived a fault, m (the 5 cm).
pub const SURVIVE_M: f64 = 0.05;
/// A run-ending fault ended its run if the supervisor exited within this long, s.
pub const END_WITHIN_S: f64 = 10.0;

/// One fault as it was carried out.
#[derive(Debug, Clone)]
pub struct Injection {
    pub fault: Fault,
    /// Mission time the signal went out (the planned time in lockstep, where the clock waits
    /// for it), s.
    pub at_s: f64,
    /// False when there was nothing to aim at (a standby not back yet): not counted.
    pub injected: bool,
    /// A hang's length, ms (SIGCONT after it, if the process still lived).
    pub hang_ms: Option<f64>,
    /// What the injector itself reports (the rogue's JSON line, a swap's exit, why not injected).
    pub note: Option<String>,
}

/// What a run left behind.
#[derive(Debug, Clone, Default)]
pub struct RunRecord {
    /// Ground truth against the setpoint, (mission s, error m), 100 Hz; None when the plant
    /// wrote none (it died).
    pub trace: Option<Vec<(f64, [f64; 3])>>,
    /// Actuator gaps with missed cycles, (start s, end s, missed).
    pub gaps: Vec<(f64, f64, u64)>,
    /// Every gap is in `gaps` (the plant keeps the first 4096 and counts the rest); when not,
    /// and when there is no evaluation at all, missed cycles per fault are unknown.
    pub gaps_complete: bool,
    /// The supervisor's event lines, (mission s, text).
    pub events: Vec<(f64, String)>,
    /// Mission times a new supervisor adopted the run.
    pub adopted_at_s: Vec<f64>,
    /// Total rejected samples of the live processes, (mission s, count), once a second.
    pub rejected: Vec<(f64, u64)>,
    /// The run's end (the plant's last tick), s.
    pub end_s: Option<f64>,
    /// Where it was meant to end (its --duration), s.
    pub planned_end_s: f64,
    /// The supervisor's exit code (the last one's, after an adoption).
    pub exit_code: Option<i32>,
    /// Mission time the (last) supervisor exited, s.
    pub ended_at_s: Option<f64>,
    /// No iceoryx2 node, service, shared-memory file or process left.
    pub clean: bool,
    /// `[flight] max_error_m`: beyond it the flight was lost, m.
    pub max_error_m: f64,
}

/// Per fault, as `chaos.json` has it.
#[derive(Debug, Clone, Serialize)]
pub struct FaultReport {
    pub kind: &'static str,
    pub target: String,
    pub at_s: f64,
    /// Injection to the supervisor's first word about it (None: nothing noticed it).
    pub detected_ms: Option<f64>,
    /// Injection to its function served again: the standby in control, the restarted one
    /// ready and listed, a hung one continued, a new supervisor attached (None: not
    /// recovered, or nothing to recover).
    pub recovered_ms: Option<f64>,
    /// Largest distance from the hover point from the injection to the next fault (or the
    /// run's end), m (None: no trace, the plant died).
    pub max_position_deviation_m: Option<f64>,
    /// None when the plant wrote no evaluation (it died) or kept too many gaps to list.
    pub missed_actuator_cycles: Option<u64>,
    /// survived, ended_clean (a fault that ends the run by design, and it did, cleanly),
    /// deviated (beyond 5 cm), lost_control (beyond max_error_m), run_ended (the run ended
    /// when it should not have), ended_unclean, did_not_end (a run-ending fault whose run flew
    /// on), swap_aborted, not_injected, run_failed (its run could not be flown).
    pub outcome: &'static str,
    /// The run it belongs to (its directory under --out).
    pub run: usize,
    /// The supervisor's lines about it.
    pub events: Vec<String>,
    /// Samples the processes rejected meanwhile (rogue attacks).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rejected_samples: Option<u64>,
    /// A rogue attack's own report (`{attack, sent, seconds, ...}`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rogue: Option<serde_json::Value>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
}

impl FaultReport {
    /// The report of `f` at `at_s` before anything is measured: `outcome`, no figures.
    pub fn unmeasured(
        f: &Fault,
        at_s: f64,
        run: usize,
        outcome: &'static str,
        note: Option<String>,
    ) -> Self {
        Self {
            kind: f.kind.name(),
            target: f.target.clone(),
            at_s,
            detected_ms: None,
            recovered_ms: None,
            max_position_deviation_m: None,
            missed_actuator_cycles: None,
            outcome,
            run,
            events: Vec::new(),
            rejected_samples: None,
            rogue: None,
            note,
        }
    }

    pub fn survived(&self) -> bool {
        matches!(self.outcome, "survived" | "ended_clean")
    }
}

fn is_injection_line(text: &str) -> bool {
    text.starts_with("--kill-at:") || text.starts_with("--fault-at:")
}

fn is_recovery_line(text: &str) -> bool {
    text.contains("is ready and listed again") || text.starts_with("restarted ")
}

/// Mentions process `name` as a word (not `x-name`).
fn mentions(text: &str, name: &str) -> bool {
    text.match_indices(name).any(|(i, _)| {
        let before = text[..i].chars().next_back();
        let after = text[i + name.len()..].chars().next();
        !before.is_some_and(|c| c.is_alphanumeric() || c == '-')
            && !after.is_some_and(|c| c.is_alphanumeric() || c == '-')
    })
}

/// The reports of one run's injections, in order. `has_standby(name)`: whether that process
/// runs with a hot standby.
pub fn measure(
    injections: &[Injection],
    run: &RunRecord,
    run_index: usize,
    has_standby: impl Fn(&str) -> bool,
    ends_run: impl Fn(&Fault) -> bool,
) -> Vec<FaultReport> {
    let mut out = Vec::with_capacity(injections.len());
    let end_s = run.end_s.unwrap_or(f64::INFINITY);
    for (j, inj) in injections.iter().enumerate() {
        let f = &inj.fault;
        let from = inj.at_s;
        let until = injections[j + 1..]
            .iter()
            .find(|n| n.injected)
            .map(|n| n.at_s)
            // The last one's window runs on past the run's end: a run-ending fault's own
            // lines come after the plant's last tick.
            .unwrap_or(f64::INFINITY);
        let mut r = FaultReport::unmeasured(f, from, run_index, "not_injected", inj.note.clone());
        if f.kind == FaultKind::Rogue {
            if let Some(v) = inj
                .note
                .as_deref()
                .and_then(|n| serde_json::from_str::<serde_json::Value>(n).ok())
            {
                r.rogue = Some(v);
                r.note = None;
            }
        }
        if !inj.injected {
            out.push(r);
            continue;
        }
        let ms = |t: f64| ((t - from) * 1e3).max(0.0);
        let window: Vec<&(f64, String)> = run
            .events
            .iter()
            .filter(|(t, text)| *t >= from - 1e-9 && *t < until && !is_injection_line(text))
            .collect();
        let name = f.process();
        let about: Vec<&(f64, String)> = match f.kind {
            FaultKind::Kill9 | FaultKind::Hang | FaultKind::Sigterm if f.target != SUPERVISOR => {
                window
                    .iter()
                    .copied()
                    .filter(|(_, t)| mentions(t, name))
                    .collect()
            }
            FaultKind::Swap => window
                .iter()
                .copied()
                .filter(|(_, t)| t.starts_with("swap "))
                .collect(),
            _ => Vec::new(),
        };
        r.events = about
            .iter()
            .map(|(t, s)| format!("{t:.3} s: {s}"))
            .collect();
        r.detected_ms = about
            .iter()
            .find(|(_, t)| !is_recovery_line(t) && f.kind != FaultKind::Swap)
            .map(|(t, _)| ms(*t));
        r.recovered_ms = match f.kind {
            FaultKind::Swap => about
                .iter()
                .find(|(_, t)| t.contains("committed"))
                .map(|(t, _)| ms(*t)),
            FaultKind::Rogue => None,
            _ if f.target == SUPERVISOR => match f.kind {
                FaultKind::Kill9 => run
                    .adopted_at_s
                    .iter()
                    .find(|t| **t >= from)
                    .map(|t| ms(*t)),
                FaultKind::Hang => inj.hang_ms,
                _ => None,
            },
            _ => {
                // In control with a standby: the fail-over (or, with the standby gone at that
                // moment, the restart, whichever came first); otherwise the restart.
                let back = about.iter().find(|(_, t)| {
                    t.contains("is ready and listed again")
                        || (has_standby(name) && !f.at_standby() && t.contains("took over"))
                });
                match back {
                    Some((t, _)) => Some(ms(*t)),
                    // A hang nobody acted on ended when it was continued.
                    None if f.kind == FaultKind::Hang => inj.hang_ms,
                    None => None,
                }
            }
        };
        if let Some(trace) = &run.trace {
            r.max_position_deviation_m = trace
                .iter()
                .filter(|(t, _)| *t >= from && *t < until)
                .map(|(_, e)| (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt())
                .fold(None, |m: Option<f64>, d| Some(m.map_or(d, |m| m.max(d))));
        }
        // A gap belongs to the fault whose window holds its middle: its start is the last
        // command before it, which can precede the injection by a cycle or two.
        r.missed_actuator_cycles = run.gaps_complete.then(|| {
            run.gaps
                .iter()
                .filter(|(s, e, _)| (from..until).contains(&((s + e) / 2.0)))
                .map(|(_, _, m)| m)
                .sum()
        });
        if f.kind == FaultKind::Rogue {
            let before = run
                .rejected
                .iter()
                .rev()
                .find(|(t, _)| *t <= from)
                .map(|x| x.1);
            let after = run
                .rejected
                .iter()
                .rev()
                .find(|(t, _)| *t < until)
                .map(|x| x.1);
            r.rejected_samples = match (before, after) {
                (Some(b), Some(a)) => Some(a.saturating_sub(b)),
                (None, Some(a)) => Some(a),
                _ => None,
            };
        }
        r.outcome = if ends_run(f) {
            // It ended the run, promptly (not at the run's planned end, nor by our SIGINT).
            let ended = run.ended_at_s.is_some_and(|e| e - from < END_WITHIN_S);
            if !ended {
                "did_not_end"
            } else if run.exit_code.is_some() && run.clean {
                "ended_clean"
            } else {
                "ended_unclean"
            }
        } else if f.kind == FaultKind::Swap && r.recovered_ms.is_none() {
            "swap_aborted"
        } else if run.trace.is_none() || (end_s < run.planned_end_s - 0.5 && until >= end_s) {
            // The run stopped early, and this was the last fault before it did.
            "run_ended"
        } else {
            match r.max_position_deviation_m {
                Some(d) if d > run.max_error_m => "lost_control",
                Some(d) if d > SURVIVE_M => "deviated",
                Some(_) => "survived",
                None => "run_ended",
            }
        };
        out.push(r);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn inj(kind: FaultKind, target: &str, at_s: f64) -> Injection {
        Injection {
            fault: Fault {
                kind,
                target: target.into(),
                at_s,
            },
            at_s,
            injected: true,
            hang_ms: (kind == FaultKind::Hang).then_some(300.0),
            note: None,
        }
    }

    fn flat_trace(until: f64, bump: Option<(f64, f64)>) -> Vec<(f64, [f64; 3])> {
        (0..(until * 100.0) as usize)
            .map(|i| {
                let t = i as f64 * 0.01;
                let z = match bump {
                    Some((at, d)) if (t - at).abs() < 0.05 => d,
                    _ => 0.002,
                };
                (t, [0.0, 0.0, z])
            })
            .collect()
    }

    fn record(events: &[(f64, &str)], trace: Vec<(f64, [f64; 3])>) -> RunRecord {
        RunRecord {
            trace: Some(trace),
            // The last one starts before the second fault (its last command) but is its.
            gaps: vec![(8.0, 8.006, 2), (10.998, 11.3, 150), (11.5, 11.7, 99)],
            gaps_complete: true,
            events: events.iter().map(|(t, s)| (*t, s.to_string())).collect(),
            end_s: Some(20.0),
            planned_end_s: 20.0,
            exit_code: Some(0),
            ended_at_s: Some(20.5),
            clean: true,
            max_error_m: 0.5,
            ..Default::default()
        }
    }

    #[test]
    fn a_fail_over_is_detected_and_recovered_at_the_flip_and_windows_end_at_the_next_fault() {
        let injections = [
            inj(FaultKind::Kill9, "attitude-ctl", 8.0),
            inj(FaultKind::Kill9, "position-ctl", 11.0),
        ];
        let run = record(
            &[
                (8.0015, "attitude-ctl generation 1 (pid 9) exited: signal 9; standby generation 2 took over role \"attitude\""),
                (8.25, "restarted attitude-ctl as generation 3 (standby)"),
                (8.6, "attitude-ctl generation 3 is ready and listed again (standby)"),
                (11.002, "position-ctl generation 1 (pid 7) exited: signal 9; no standby: restarting it"),
                (11.4, "position-ctl generation 2 is ready and listed again (active)"),
            ],
            flat_trace(20.0, Some((12.0, 0.07))),
        );
        let r = measure(&injections, &run, 0, |n| n == "attitude-ctl", |_| false);
        assert!((r[0].detected_ms.unwrap() - 1.5).abs() < 1e-6, "{r:?}");
        assert!((r[0].recovered_ms.unwrap() - 1.5).abs() < 1e-6);
        assert_eq!(r[0].missed_actuator_cycles, Some(2));
        assert_eq!(r[0].outcome, "survived");
        assert_eq!(r[0].events.len(), 3);
        assert!((r[1].recovered_ms.unwrap() - 400.0).abs() < 1e-6);
        assert_eq!(r[1].missed_actuator_cycles, Some(249));
        assert_eq!(r[1].outcome, "deviated");
        assert!((r[1].max_position_deviation_m.unwrap() - 0.07).abs() < 1e-12);
    }

    #[test]
    fn without_its_standby_at_that_moment_a_restart_is_the_recovery_and_a_noticed_hang_resumes() {
        let injections = [
            inj(FaultKind::Kill9, "attitude-ctl", 8.0),
            inj(FaultKind::Hang, "position-ctl", 11.0),
        ];
        let run = record(
            &[
                (
                    8.002,
                    "attitude-ctl generation 3 exited: signal 9; no standby: restarting it",
                ),
                (
                    8.2,
                    "attitude-ctl generation 5 is ready and listed again (active)",
                ),
                (11.25, "warning: position-ctl missed 12 deadlines"),
            ],
            flat_trace(20.0, None),
        );
        let r = measure(&injections, &run, 0, |n| n == "attitude-ctl", |_| false);
        assert!((r[0].recovered_ms.unwrap() - 200.0).abs() < 1e-6, "{r:?}");
        assert!((r[1].detected_ms.unwrap() - 250.0).abs() < 1e-6);
        assert_eq!(r[1].recovered_ms, Some(300.0));
    }

    #[test]
    fn an_unnoticed_hang_recovers_when_continued_and_names_do_not_match_inside_words() {
        let injections = [inj(FaultKind::Hang, "wind-observer", 8.0)];
        let run = record(&[(8.1, "x-wind-observer-y exited")], flat_trace(20.0, None));
        let r = measure(&injections, &run, 0, |_| false, |_| false);
        assert_eq!(r[0].detected_ms, None);
        assert_eq!(r[0].recovered_ms, Some(300.0));
        assert_eq!(r[0].outcome, "survived");
    }

    #[test]
    fn the_plants_death_ends_the_run_clean_or_not_and_a_run_that_ends_early_is_named() {
        let injections = [inj(FaultKind::Kill9, "plant-sim", 8.0)];
        let mut run = record(
            &[(
                8.001,
                "plant-sim generation 1 (pid 3) exited: signal 9; stopping the ensemble",
            )],
            flat_trace(8.0, None),
        );
        run.trace = None;
        run.exit_code = Some(1);
        run.ended_at_s = Some(8.1);
        let r = measure(&injections, &run, 0, |_| false, |_| true);
        assert_eq!(r[0].outcome, "ended_clean");
        assert!(r[0].survived());
        // A supervisor that flew on to its planned end after the fault did not end the run.
        run.ended_at_s = Some(30.0);
        let r = measure(&injections, &run, 0, |_| false, |_| true);
        assert_eq!(r[0].outcome, "did_not_end");
        run.ended_at_s = Some(8.1);
        run.clean = false;
        let r = measure(&injections, &run, 0, |_| false, |_| true);
        assert_eq!(r[0].outcome, "ended_unclean");
        let injections = [inj(FaultKind::Sigterm, "position-ctl", 8.0)];
        let mut run = record(&[], flat_trace(8.2, None));
        run.end_s = Some(8.2);
        let r = measure(&injections, &run, 0, |_| false, |_| false);
        assert_eq!(r[0].outcome, "run_ended");
    }

    #[test]
    fn adoption_recovers_a_killed_supervisor_and_rogue_rejections_are_counted() {
        let injections = [
            inj(FaultKind::Kill9, "supervisor", 8.0),
            inj(FaultKind::Rogue, "impostor", 11.0),
        ];
        let mut run = record(&[], flat_trace(20.0, None));
        run.adopted_at_s = vec![8.9];
        run.rejected = vec![(10.5, 3), (11.5, 200), (12.5, 480), (14.5, 481)];
        let r = measure(&injections, &run, 0, |_| false, |_| false);
        assert!((r[0].recovered_ms.unwrap() - 900.0).abs() < 1e-6);
        assert_eq!(r[1].rejected_samples, Some(478));
        assert_eq!(r[1].recovered_ms, None);
        assert_eq!(r[1].outcome, "survived");
    }
}
