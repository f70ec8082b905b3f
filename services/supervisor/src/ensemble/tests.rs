//! The supervisor's decisions, driven with a fake [`Children`]: swap commit and the three ways a
//! swap aborts, fail-over to the standby and its restart, the fixed fallback standby, restart
//! back-off, the generation residue rule, and the lockstep hold of a planned fault.

use aerograsp_config::{Ensemble, Mode};
use aerograsp_protocol::{ControlReply, Heartbeat, ProcessState, SwapResult};
use aerograsp_samples::{Reject, SampleHeader};

use super::events::{CallId, Event};
use super::members::{Exit, Part};
use super::recovery::FaultSpec;
use super::supervisor::Supervisor;
use super::testing::{default_ensemble, ensemble_with, Call, FakeChildren};

const MS: u64 = 1_000_000;
const S: u64 = 1_000_000_000;

fn heartbeat(slot: usize, generation: u32, state: ProcessState, clock_ns: u64) -> Heartbeat {
    let mut h = Heartbeat {
        state: state as u32,
        clock_ns,
        ..Default::default()
    };
    h.header.producer = slot as u32;
    h.header.generation = generation;
    h
}

/// A heartbeat from the process the table lists for its producer and generation.
fn beat(sup: &mut Supervisor<FakeChildren>, h: Heartbeat) {
    let pid = sup
        .table
        .get()
        .pid_of(h.header.producer as usize, h.header.generation)
        .unwrap_or(0);
    sup.on_heartbeat(&h, pid);
}

/// A supervisor with every initial process spawned and ready, the go given at `t0`. These tests
/// feed no heartbeats after the start: the heartbeat watchdog is given all the time in the
/// world, except in the tests of it (`with_heartbeat_watch`).
fn started(ens: Ensemble, mode: Mode, kill_plan: &[FaultSpec]) -> Supervisor<FakeChildren> {
    let mut ens = ens;
    ens.supervisor.heartbeat_timeout_ms = 1e12;
    let mut sup = Supervisor::new(ens, mode, "test", FakeChildren::default(), kill_plan);
    sup.spawn_all(0).unwrap();
    ready_all(&mut sup, 0);
    sup.epoch_ns = S;
    sup.tick(S);
    sup.take_events();
    sup.children.calls.clear();
    sup
}

fn ready_all(sup: &mut Supervisor<FakeChildren>, clock_ns: u64) {
    let live: Vec<(usize, u32)> = sup
        .members
        .iter()
        .filter(|m| m.alive())
        .map(|m| (m.slot, m.generation))
        .collect();
    for (slot, g) in live {
        beat(sup, heartbeat(slot, g, ProcessState::Running, clock_ns));
    }
}

fn valid_outputs(sup: &mut Supervisor<FakeChildren>, slot: usize, generation: u32, n: u32) {
    let h = SampleHeader {
        producer: slot as u32,
        generation,
        ..Default::default()
    };
    for _ in 0..n {
        sup.on_trial_output(&h, Ok(()));
    }
}

fn attitude(sup: &Supervisor<FakeChildren>) -> usize {
    sup.ens.role("attitude").unwrap().0
}

fn part_of(sup: &Supervisor<FakeChildren>, slot: usize, generation: u32) -> Part {
    sup.members
        .iter()
        .find(|m| m.slot == slot && m.generation == generation)
        .map(|m| m.part)
        .unwrap()
}

fn reply(events: &[Event], call: CallId) -> &ControlReply {
    events
        .iter()
        .find_map(|e| match e {
            Event::Reply { call: c, reply } if *c == call => Some(reply),
            _ => None,
        })
        .expect("a reply to the call")
}

#[test]
fn a_swap_commits_after_its_trial_and_the_old_generation_retires() {
    let mut sup = started(default_ensemble(), Mode::Realtime, &[]);
    let slot = attitude(&sup);
    let t = 2 * S;
    sup.request_swap("attitude", "hinf-af", Some(CallId(7)), t);
    // Generation 1 active, 2 the standby: the incoming one is 3.
    assert_eq!(
        sup.children.calls,
        vec![Call::Spawn {
            slot,
            generation: 3,
            variant: Some("hinf-af".into())
        }]
    );
    beat(&mut sup, heartbeat(slot, 3, ProcessState::Ready, t));
    sup.tick(t + MS);
    let trial = sup.ens.swap.trial_cycles;
    valid_outputs(&mut sup, slot, 3, trial - 1);
    sup.tick(t + 2 * MS);
    assert_eq!(
        sup.table.get().active[slot],
        1,
        "not before the trial is complete"
    );
    valid_outputs(&mut sup, slot, 3, 1);
    let now = t + 3 * MS;
    sup.tick(now);
    let g = sup.table.get();
    assert_eq!((g.active[slot], g.previous[slot]), (3, 1));
    let margin = (sup.ens.swap.commit_margin_ms * 1e6) as u64;
    assert_eq!(g.effective_ns[slot], now + margin);
    let events = sup.take_events();
    match reply(&events, CallId(7)) {
        ControlReply::Swap(r) => {
            assert_eq!(r.result, SwapResult::Committed);
            assert_eq!((r.from_generation, r.to_generation), (Some(1), Some(3)));
        }
        other => panic!("{other:?}"),
    }
    // The standby of the old variant is replaced by one of the new.
    assert!(sup.children.calls.contains(&Call::Spawn {
        slot,
        generation: 4,
        variant: Some("hinf-af".into())
    }));
    assert_eq!(part_of(&sup, slot, 2), Part::Retiring);
    // The old generation leaves the members after retire_after_ms.
    let retire = (sup.ens.swap.retire_after_ms * 1e6) as u64;
    sup.tick(now + margin + retire - MS);
    assert!(sup.table.get().is_member(slot, 1));
    sup.tick(now + margin + retire);
    assert!(!sup.table.get().is_member(slot, 1));
    assert_eq!(part_of(&sup, slot, 1), Part::Retiring);
    assert_eq!(sup.swap_records.len(), 1);
}

fn aborted_reason(sup: &mut Supervisor<FakeChildren>) -> String {
    let events = sup.take_events();
    match reply(&events, CallId(1)) {
        ControlReply::Swap(r) => {
            assert_eq!(r.result, SwapResult::Aborted);
            r.reason.clone().unwrap()
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn a_swap_whose_new_process_exits_is_aborted_and_the_old_keeps_control() {
    let mut sup = started(default_ensemble(), Mode::Realtime, &[]);
    let slot = attitude(&sup);
    sup.request_swap("attitude", "hinf-af", Some(CallId(1)), 2 * S);
    sup.on_exit(slot, 3, Exit::Code(3), 2 * S + MS);
    sup.tick(2 * S + MS);
    assert_eq!(
        aborted_reason(&mut sup),
        "the new process exited during start-up (exit code 3)"
    );
    assert_eq!(sup.table.get().active[slot], 1);
    assert!(sup.active_of(slot).is_some_and(|m| m.generation == 1));
}

#[test]
fn a_swap_whose_new_process_is_not_ready_in_time_is_aborted_and_killed() {
    let mut sup = started(default_ensemble(), Mode::Realtime, &[]);
    let slot = attitude(&sup);
    sup.request_swap("attitude", "hinf-af", Some(CallId(1)), 2 * S);
    let timeout = (sup.ens.swap.ready_timeout_s * 1e9) as u64;
    sup.tick(2 * S + timeout);
    assert!(sup
        .take_events()
        .iter()
        .all(|e| !matches!(e, Event::Reply { .. })));
    sup.tick(2 * S + timeout + MS);
    assert!(aborted_reason(&mut sup).contains("not ready within"));
    assert!(sup.children.calls.contains(&Call::Kill {
        slot,
        generation: 3
    }));
    assert_eq!(sup.table.get().active[slot], 1);
}

#[test]
fn a_swap_whose_new_process_publishes_an_invalid_output_is_aborted() {
    let mut sup = started(default_ensemble(), Mode::Realtime, &[]);
    let slot = attitude(&sup);
    sup.request_swap("attitude", "hinf-af", Some(CallId(1)), 2 * S);
    beat(&mut sup, heartbeat(slot, 3, ProcessState::Ready, 2 * S));
    valid_outputs(&mut sup, slot, 3, 3);
    let h = SampleHeader {
        producer: slot as u32,
        generation: 3,
        ..Default::default()
    };
    sup.on_trial_output(&h, Err(Reject::NotFinite));
    valid_outputs(&mut sup, slot, 3, 20);
    sup.tick(2 * S + MS);
    assert_eq!(
        aborted_reason(&mut sup),
        "published an invalid output (NotFinite)"
    );
    assert_eq!(sup.table.get().active[slot], 1);
}

#[test]
fn unknown_roles_and_variants_are_refused_without_starting_anything() {
    let mut sup = started(default_ensemble(), Mode::Realtime, &[]);
    sup.request_swap("yaw", "x", Some(CallId(1)), 2 * S);
    sup.request_swap("attitude", "nope", Some(CallId(2)), 2 * S);
    let events = sup.take_events();
    for call in [CallId(1), CallId(2)] {
        assert!(matches!(reply(&events, call), ControlReply::Refused(_)));
    }
    assert!(sup.children.calls.is_empty());
}

#[test]
fn the_death_of_the_active_controller_fails_over_to_the_standby_and_a_new_standby_starts() {
    let mut sup = started(default_ensemble(), Mode::Realtime, &[]);
    let slot = attitude(&sup);
    let t = 5 * S;
    assert!(sup.on_exit(slot, 1, Exit::Signal(9), t));
    let g = sup.table.get();
    assert_eq!((g.active[slot], g.effective_ns[slot]), (2, 0));
    assert!(!g.is_member(slot, 1));
    assert_eq!(sup.failover_records.len(), 1);
    let r = &sup.failover_records[0];
    assert_eq!((r.from_generation, r.to_generation), (1, 2));
    assert!(r.cause.contains("killed by signal 9"), "{}", r.cause);
    // restart = "on-failure", restart_delay_s = 0.2: the new standby is generation 3.
    sup.tick(t + 199 * MS);
    assert!(sup.children.calls.is_empty());
    sup.tick(t + 200 * MS);
    assert_eq!(
        sup.children.calls,
        vec![Call::Spawn {
            slot,
            generation: 3,
            variant: Some("hinf".into())
        }]
    );
    assert_eq!(part_of(&sup, slot, 3), Part::Standby);
    assert!(!sup.degraded, "a fail-over to a standby is handled");
}

#[test]
fn a_fixed_fallback_standby_is_kept_through_swaps_and_restarted_as_itself() {
    let text = aerograsp_config::DEFAULT_ENSEMBLE.replace(
        "standby = true ",
        "standby = true\nstandby_variant = \"hinf\" ",
    );
    assert_ne!(text, aerograsp_config::DEFAULT_ENSEMBLE);
    let mut sup = started(ensemble_with(&text), Mode::Realtime, &[]);
    let slot = attitude(&sup);
    sup.request_swap("attitude", "hinf-af", Some(CallId(1)), 2 * S);
    beat(&mut sup, heartbeat(slot, 3, ProcessState::Ready, 2 * S));
    valid_outputs(&mut sup, slot, 3, 10);
    sup.tick(2 * S + MS);
    // Committed; the fallback standby (generation 2) is not replaced.
    assert_eq!(sup.table.get().active[slot], 3);
    assert_eq!(part_of(&sup, slot, 2), Part::Standby);
    assert_eq!(sup.children.calls.len(), 1);
    // The swapped-in controller dies: the fallback takes over, and the new standby runs the
    // fallback variant, not the one that was in control.
    sup.on_exit(slot, 3, Exit::Signal(9), 3 * S);
    assert_eq!(sup.table.get().active[slot], 2);
    sup.tick(3 * S + 200 * MS);
    assert_eq!(
        sup.children.calls.last(),
        Some(&Call::Spawn {
            slot,
            generation: 4,
            variant: Some("hinf".into())
        })
    );
}

#[test]
fn restarts_back_off_doubling_and_stop_after_max_restarts_in_the_window() {
    let mut sup = started(default_ensemble(), Mode::Realtime, &[]);
    let slot = attitude(&sup);
    let mut t = 10 * S;
    let mut spawned = Vec::new();
    // Kill the active one each time right after its replacement standby started.
    for delay_ms in [200u64, 400, 800, 1600, 3200] {
        let active = sup.active_of(slot).unwrap().generation;
        sup.on_exit(slot, active, Exit::Signal(9), t);
        sup.tick(t + delay_ms * MS - MS);
        let before = sup.children.calls.len();
        sup.tick(t + delay_ms * MS);
        assert_eq!(
            sup.children.calls.len(),
            before + 1,
            "restart after {delay_ms} ms"
        );
        t += delay_ms * MS;
        let g = sup.members.last().unwrap().generation;
        beat(&mut sup, heartbeat(slot, g, ProcessState::Running, t));
        sup.tick(t);
        spawned.push(g);
        t += MS;
    }
    assert_eq!(spawned, vec![3, 4, 5, 6, 7]);
    // The sixth death within the 60 s window: no restart.
    let active = sup.active_of(slot).unwrap().generation;
    sup.on_exit(slot, active, Exit::Signal(9), t);
    let events = sup.take_events();
    assert!(events.iter().any(|e| matches!(
        e,
        Event::RestartsExhausted {
            max_restarts: 5,
            ..
        }
    )));
    let before = sup.children.calls.len();
    sup.tick(t + 10 * S);
    assert_eq!(sup.children.calls.len(), before);
    // Now the last one in control dies too: nothing else holds the slot, so it is restarted
    // anyway, at the longest back-off (5 s), rather than leaving the role down.
    t += 10 * S;
    let active = sup.active_of(slot).unwrap().generation;
    sup.on_exit(slot, active, Exit::Signal(9), t);
    let events = sup.take_events();
    assert!(
        events.iter().any(|e| matches!(
            e,
            Event::RestartsExhausted {
                anyway_after_s: Some(after),
                ..
            } if *after == 5.0
        )),
        "{events:#?}"
    );
    assert!(
        !events.iter().any(|e| matches!(e, Event::RoleDown { .. })),
        "{events:#?}"
    );
    let before = sup.children.calls.len();
    sup.tick(t + 5 * S - MS);
    assert_eq!(sup.children.calls.len(), before, "not before the back-off");
    sup.tick(t + 5 * S);
    assert_eq!(sup.children.calls.len(), before + 1, "restarted after 5 s");
}

#[test]
fn generations_skip_residues_of_live_members() {
    let mut sup = started(default_ensemble(), Mode::Realtime, &[]);
    let slot = attitude(&sup);
    // Generations 1 and 2 live; numbers 3..=16 used and gone: the next candidate is 17 ≡ 1.
    for g in 3..=16 {
        sup.request_swap("attitude", "hinf-af", None, 2 * S);
        sup.on_exit(slot, g, Exit::Code(1), 2 * S);
        sup.tick(2 * S);
    }
    sup.request_swap("attitude", "hinf-af", None, 2 * S);
    let last = sup.members.last().unwrap().generation;
    assert_eq!(last, 19, "17 and 18 share residues with the live 1 and 2");
}

#[test]
fn a_lockstep_planned_fault_holds_the_clock_until_the_fail_over_and_the_join_are_in_the_table() {
    let plan = vec![FaultSpec::kill(10.0, "attitude-ctl")];
    let mut sup = started(default_ensemble(), Mode::Lockstep, &plan);
    let slot = attitude(&sup);
    let plant = sup.plant_slot;
    assert_eq!(sup.table.get().hold_at(10 * S), Some(0));
    // The clock runs up to the hold tick: nothing yet.
    beat(
        &mut sup,
        heartbeat(plant, 1, ProcessState::Running, 9_900 * MS),
    );
    sup.tick(100 * S);
    assert!(sup.children.calls.is_empty());
    // Waiting at the hold: the active controller is killed, the hold is not released.
    beat(&mut sup, heartbeat(plant, 1, ProcessState::Running, 10 * S));
    sup.tick(101 * S);
    assert_eq!(
        sup.children.calls,
        vec![Call::Kill {
            slot,
            generation: 1
        }]
    );
    assert_eq!(sup.table.get().holds_released, 0);
    // Its death (wall-clock whenever): fail-over, the restart's join announced at the hold
    // tick + the back-off in sim time, and the hold released in the same table.
    sup.on_exit(slot, 1, Exit::Signal(9), 105 * S);
    sup.tick(105 * S);
    let g = sup.table.get();
    assert_eq!(g.active[slot], 2);
    assert_eq!(g.holds_released, 1);
    assert_eq!(g.join_of(slot, 3), Some(10 * S + 200 * MS));
    assert!(sup.children.calls.contains(&Call::Spawn {
        slot,
        generation: 3,
        variant: Some("hinf".into())
    }));
    // Ready early, it is listed, but the clock does not wake it before its tick.
    beat(&mut sup, heartbeat(slot, 3, ProcessState::Ready, 0));
    sup.tick(106 * S);
    let g = sup.table.get();
    assert!(g.is_member(slot, 3));
    assert!(!g.wakes(slot, 3, 10_100 * MS));
    assert!(g.wakes(slot, 3, 10_200 * MS));
}

#[test]
fn a_lockstep_scheduled_swap_retires_the_old_generation_at_its_flip_and_announces_the_new_standby()
{
    let text = aerograsp_config::DEFAULT_ENSEMBLE.replace(
        "[scenario]\n",
        "[scenario]\nswaps = [{ at_s = 10.0, role = \"attitude\", to = \"hinf-af\" }]\n",
    );
    let mut sup = started(ensemble_with(&text), Mode::Lockstep, &[]);
    let slot = attitude(&sup);
    let plant = sup.plant_slot;
    let (join, flip) = sup.schedule_ticks[0];
    // A lockstep scheduled swap starts at once (the clock waits for it at its join tick).
    assert_eq!(part_of(&sup, slot, 3), Part::Incoming);
    beat(&mut sup, heartbeat(slot, 3, ProcessState::Ready, 0));
    sup.tick(2 * S);
    assert!(
        !sup.table.get().is_member(slot, 3),
        "joins only at its tick"
    );
    beat(&mut sup, heartbeat(plant, 1, ProcessState::Running, join));
    sup.tick(3 * S);
    assert!(sup.table.get().is_member(slot, 3));
    assert_eq!(sup.table.get().swaps_joined, 1);
    valid_outputs(&mut sup, slot, 3, 50);
    beat(&mut sup, heartbeat(plant, 1, ProcessState::Running, flip));
    sup.tick(4 * S);
    let g = sup.table.get();
    assert_eq!(
        (g.active[slot], g.effective_ns[slot], g.swaps_settled),
        (3, flip, 1)
    );
    assert!(
        !g.is_member(slot, 1) && !g.is_member(slot, 2),
        "old ones leave at the flip"
    );
    assert_eq!(
        g.join_of(slot, 4),
        Some(flip),
        "the new standby joins at the flip tick"
    );
}

#[test]
fn a_lockstep_restart_that_never_gets_ready_is_killed_so_the_clock_does_not_wait_forever() {
    let plan = vec![FaultSpec::kill(10.0, "attitude-ctl")];
    let mut sup = started(default_ensemble(), Mode::Lockstep, &plan);
    let slot = attitude(&sup);
    let plant = sup.plant_slot;
    beat(&mut sup, heartbeat(plant, 1, ProcessState::Running, 10 * S));
    sup.tick(100 * S);
    sup.on_exit(slot, 1, Exit::Signal(9), 100 * S);
    sup.tick(100 * S);
    assert!(sup.table.get().join_of(slot, 3).is_some());
    sup.children.calls.clear();
    let timeout = (sup.ens.ensemble.ready_timeout_s * 1e9) as u64;
    sup.tick(100 * S + timeout);
    assert!(sup.children.calls.is_empty());
    sup.tick(100 * S + timeout + MS);
    assert_eq!(
        sup.children.calls,
        vec![Call::Kill {
            slot,
            generation: 3
        }]
    );
    // Its death clears the announcement: the clock goes on.
    sup.on_exit(slot, 3, Exit::Signal(9), 100 * S + timeout + 2 * MS);
    sup.tick(100 * S + timeout + 2 * MS);
    assert_eq!(sup.table.get().join_of(slot, 3), None);
}

// The watchdogs: hung, silent, invalid outputs, the stalled lockstep clock; and degradation.

/// An output of (slot, generation) published at `t_ns`.
fn output(
    sup: &mut Supervisor<FakeChildren>,
    slot: usize,
    generation: u32,
    t_ns: u64,
    verdict: Result<(), Reject>,
) {
    let h = SampleHeader {
        producer: slot as u32,
        generation,
        t_publish_ns: t_ns,
        ..Default::default()
    };
    sup.on_output(&h, verdict, t_ns);
}

/// Both attitude generations (1 active, 2 standby) publish every period from `from` to `to`.
fn attitude_outputs(sup: &mut Supervisor<FakeChildren>, gens: &[u32], from: u64, to: u64) {
    let slot = attitude(sup);
    let period = sup.ens.processes[slot].timing.period_ns();
    let mut t = from;
    while t <= to {
        for g in gens {
            output(sup, slot, *g, t, Ok(()));
        }
        t += period;
    }
}

#[test]
fn a_hung_active_controller_fails_over_in_the_first_pass_after_its_output_is_overdue() {
    let mut sup = started(default_ensemble(), Mode::Realtime, &[]);
    let slot = attitude(&sup);
    let period = sup.ens.processes[slot].timing.period_ns();
    let timeout = sup.ens.supervisor.output_timeout_ns(period);
    // Both publish until 5 s; then generation 1 stops (SIGSTOP), the standby goes on.
    attitude_outputs(&mut sup, &[1, 2], 2 * S, 5 * S);
    attitude_outputs(&mut sup, &[2], 5 * S + period, 5 * S + timeout + period);
    sup.tick(5 * S + timeout);
    assert_eq!(sup.table.get().active[slot], 1, "not before it is overdue");
    assert!(sup.children.calls.is_empty());
    // Passes come every half period: the first one after the output is overdue acts.
    let now = 5 * S + timeout + period / 2;
    sup.tick(now);
    assert_eq!(sup.table.get().active[slot], 2);
    assert!(!sup.table.get().is_member(slot, 1));
    assert_eq!(
        sup.children.calls,
        vec![Call::Kill {
            slot,
            generation: 1
        }]
    );
    let r = &sup.failover_records[0];
    assert!(r.cause.contains("hung"), "{}", r.cause);
    // requested_s is when it was detectable: the last output + the timeout.
    assert!((r.requested_s - sup.mission_s(5 * S + timeout)).abs() < 1e-9);
    assert!(sup
        .take_events()
        .iter()
        .any(|e| matches!(e, Event::WatchdogKill { .. })));
    // Its death is expected; the restart policy brings a new standby.
    assert!(sup.on_exit(slot, 1, Exit::Signal(9), now + MS));
    assert_eq!(sup.failover_records.len(), 1, "no second fail-over");
    sup.tick(now + 200 * MS);
    assert!(sup.children.calls.contains(&Call::Spawn {
        slot,
        generation: 3,
        variant: Some("hinf".into())
    }));
}

#[test]
fn a_controller_starved_of_input_is_not_hung_when_its_standby_is_starved_too() {
    let mut sup = started(default_ensemble(), Mode::Realtime, &[]);
    let slot = attitude(&sup);
    attitude_outputs(&mut sup, &[1, 2], 2 * S, 5 * S);
    sup.tick(6 * S);
    assert_eq!(sup.table.get().active[slot], 1);
    assert!(sup.children.calls.is_empty());
}

#[test]
fn a_burst_of_invalid_outputs_fails_over_and_one_stray_one_does_not() {
    let mut sup = started(default_ensemble(), Mode::Realtime, &[]);
    let slot = attitude(&sup);
    let period = sup.ens.processes[slot].timing.period_ns();
    attitude_outputs(&mut sup, &[1, 2], 2 * S, 3 * S);
    // One stray NaN among valid outputs: no fault.
    output(&mut sup, slot, 1, 3 * S + period, Err(Reject::NotFinite));
    attitude_outputs(&mut sup, &[1, 2], 3 * S + 2 * period, 4 * S);
    sup.tick(4 * S);
    assert_eq!(sup.table.get().active[slot], 1);
    // NaN from then on: the third invalid output within the window is the fault.
    let limit = sup.ens.supervisor.invalid_limit as u64;
    for k in 1..=limit {
        output(
            &mut sup,
            slot,
            1,
            4 * S + k * period,
            Err(Reject::NotFinite),
        );
        output(&mut sup, slot, 2, 4 * S + k * period, Ok(()));
        sup.tick(4 * S + k * period);
        let expect = if k < limit { 1 } else { 2 };
        assert_eq!(
            sup.table.get().active[slot],
            expect,
            "after {k} NaN outputs"
        );
    }
    let r = &sup.failover_records[0];
    assert!(r.cause.contains("invalid outputs"), "{}", r.cause);
    assert!(r.cause.contains("NotFinite"), "{}", r.cause);
    assert!(sup.children.calls.contains(&Call::Kill {
        slot,
        generation: 1
    }));
}

#[test]
fn without_a_standby_a_nan_emitting_controller_is_killed_and_restarted_under_the_failsafe() {
    let mut sup = started(default_ensemble(), Mode::Realtime, &[]);
    let (slot, _) = sup.ens.role("position").unwrap();
    let period = sup.ens.processes[slot].timing.period_ns();
    for k in 1..=3 {
        output(
            &mut sup,
            slot,
            1,
            2 * S + k * period,
            Err(Reject::NotFinite),
        );
    }
    sup.tick(2 * S + 3 * period);
    assert_eq!(
        sup.children.calls,
        vec![Call::Kill {
            slot,
            generation: 1
        }]
    );
    sup.tick(2 * S + 4 * period);
    assert_eq!(sup.children.calls.len(), 1, "killed once");
    sup.on_exit(slot, 1, Exit::Signal(9), 2 * S + 5 * period);
    let events = sup.take_events();
    assert!(
        events
            .iter()
            .any(|e| matches!(e, Event::RestartingWithoutStandby { what } if what.contains("invalid outputs"))),
        "{events:?}"
    );
    assert!(events.iter().all(|e| !matches!(e, Event::Fatal(_))));
}

#[test]
fn a_silent_process_is_killed_and_restarted_and_the_plant_is_never_judged() {
    let mut sup = started(default_ensemble(), Mode::Realtime, &[]);
    sup.ens.supervisor.heartbeat_timeout_ms = 500.0;
    let (observer, _) = sup.ens.process("wind-observer").unwrap();
    let plant = sup.plant_slot;
    let beat_at = |sup: &mut Supervisor<FakeChildren>, slot: usize, t: u64| {
        let mut h = heartbeat(slot, 1, ProcessState::Running, t);
        h.header.t_publish_ns = t;
        beat(sup, h);
    };
    let live: Vec<usize> = (0..sup.ens.processes.len()).collect();
    for slot in &live {
        beat_at(&mut sup, *slot, 2 * S);
    }
    // Everyone but the observer (and the plant) goes on beating.
    for slot in live.iter().filter(|s| **s != observer && **s != plant) {
        beat_at(&mut sup, *slot, 2 * S + 400 * MS);
    }
    {
        let a = attitude(&sup);
        let mut h = heartbeat(a, 2, ProcessState::Running, 2 * S + 400 * MS);
        h.header.t_publish_ns = 2 * S + 400 * MS;
        beat(&mut sup, h);
    }
    sup.tick(2 * S + 500 * MS);
    assert!(sup.children.calls.is_empty(), "not before the timeout");
    sup.tick(2 * S + 501 * MS);
    assert_eq!(
        sup.children.calls,
        vec![Call::Kill {
            slot: observer,
            generation: 1
        }]
    );
    sup.on_exit(observer, 1, Exit::Signal(9), 2 * S + 502 * MS);
    let events = sup.take_events();
    assert!(events.iter().all(|e| !matches!(e, Event::Fatal(_))));
    assert!(events
        .iter()
        .any(|e| matches!(e, Event::Degraded(d) if d.restarting)));
}

#[test]
fn in_lockstep_a_stopped_member_that_holds_the_clock_is_killed_by_wall_time() {
    let mut sup = started(default_ensemble(), Mode::Lockstep, &[]);
    let slot = attitude(&sup);
    let plant = sup.plant_slot;
    beat(&mut sup, heartbeat(plant, 1, ProcessState::Running, 3 * S));
    sup.tick(10 * S);
    let stall = sup.ens.supervisor.lockstep_stall_ns();
    // The clock stands; nobody is stopped: nothing to do (a slow machine is not a fault).
    sup.tick(10 * S + stall + MS);
    assert!(sup.children.calls.is_empty());
    // The active attitude controller is SIGSTOPped: killed, its standby takes over.
    sup.children.stopped.push((slot, 1));
    sup.tick(10 * S + stall + 2 * MS);
    assert_eq!(
        sup.children.calls,
        vec![Call::Kill {
            slot,
            generation: 1
        }]
    );
    assert_eq!(sup.table.get().active[slot], 2);
    assert!(
        !sup.table.get().is_member(slot, 1),
        "the clock stops waiting"
    );
}

#[test]
fn a_lockstep_clock_that_moves_is_never_judged_stalled() {
    let mut sup = started(default_ensemble(), Mode::Lockstep, &[]);
    let slot = attitude(&sup);
    sup.children.stopped.push((slot, 1));
    let plant = sup.plant_slot;
    let stall = sup.ens.supervisor.lockstep_stall_ns();
    for k in 1..10u64 {
        beat(
            &mut sup,
            heartbeat(plant, 1, ProcessState::Running, k * 100 * MS),
        );
        sup.tick(10 * S + k * stall / 2);
    }
    assert!(sup.children.calls.is_empty());
}

#[test]
fn losing_the_wind_observer_degrades_and_restarts_it_and_a_failed_restart_leaves_it_down() {
    let mut sup = started(default_ensemble(), Mode::Realtime, &[]);
    let (observer, _) = sup.ens.process("wind-observer").unwrap();
    assert!(sup.on_exit(observer, 1, Exit::Signal(9), 5 * S));
    let events = sup.take_events();
    assert!(
        events.iter().all(|e| !matches!(e, Event::Fatal(_))),
        "{events:?}"
    );
    let d = &sup.degradations[0];
    assert_eq!(
        (d.process.as_str(), d.criticality.as_str(), d.restarting),
        ("wind-observer", "degradable", true)
    );
    assert!(d.effect.contains("ramp acceleration feedback out"));
    // The default restart of a degradable kind is on-failure, after restart_delay_s.
    sup.tick(5 * S + 200 * MS);
    assert_eq!(
        sup.children.calls,
        vec![Call::Spawn {
            slot: observer,
            generation: 2,
            variant: None
        }]
    );
    // Killed again, and this time its binary is gone: it stays down, the run goes on.
    sup.children.failing_slots.push(observer);
    sup.on_exit(observer, 2, Exit::Signal(9), 6 * S);
    sup.tick(6 * S + S);
    let events = sup.take_events();
    assert!(
        events.iter().all(|e| !matches!(e, Event::Fatal(_))),
        "{events:?}"
    );
    let last = sup.degradations.last().unwrap();
    assert!(last.reason.starts_with("restart failed"), "{}", last.reason);
    assert!(!last.restarting);
}

#[test]
fn only_the_critical_plant_ends_the_run_when_it_dies() {
    let mut sup = started(default_ensemble(), Mode::Realtime, &[]);
    let (estimator, _) = sup.ens.process("state-estimator").unwrap();
    sup.on_exit(estimator, 1, Exit::Signal(9), 5 * S);
    assert!(sup
        .take_events()
        .iter()
        .all(|e| !matches!(e, Event::Fatal(_))));
    let plant = sup.plant_slot;
    sup.on_exit(plant, 1, Exit::Signal(9), 6 * S);
    assert!(sup
        .take_events()
        .iter()
        .any(|e| matches!(e, Event::Fatal(_))));
}

#[test]
fn the_process_state_is_read_after_the_command_name() {
    use super::members::process_stopped;
    assert!(process_stopped("123 (attitude-ctl) T 1 2"));
    assert!(process_stopped("123 (gdb'd) t 1 2"));
    assert!(!process_stopped("123 (odd) T name) S 1 2"));
    assert!(!process_stopped("123 (aerograsp) R 1"));
}

#[test]
fn a_heartbeat_from_a_process_not_listed_for_its_generation_is_refused_and_counted() {
    let mut sup = super::testing::spawned_supervisor();
    let h = heartbeat(0, 1, ProcessState::Ready, 0);
    let listed = sup
        .table
        .get()
        .pid_of(0, 1)
        .expect("generation 1 of slot 0 is listed");
    sup.on_heartbeat(&h, listed + 12345);
    assert!(!sup.members[0].ready, "a forged heartbeat made it ready");
    assert_eq!(sup.rejects.foreign_publisher, 1);
    sup.on_heartbeat(&h, listed);
    assert!(sup.members[0].ready);
    assert_eq!(sup.rejects.foreign_publisher, 1);
}

#[test]
fn a_controller_that_exits_cleanly_unasked_is_restarted_and_says_when_it_is_back() {
    // SIGTERM from someone else: the service stops cleanly, exit 0. `on-failure` must still
    // restart it: only the supervisor decides when a controller ends.
    let mut sup = started(default_ensemble(), Mode::Realtime, &[]);
    let (slot, _) = sup.ens.role("position").unwrap();
    assert!(sup.on_exit(slot, 1, Exit::Code(0), 5 * S));
    sup.tick(5 * S + 200 * MS);
    assert_eq!(
        sup.children.calls,
        vec![Call::Spawn {
            slot,
            generation: 2,
            variant: Some("hinf".into())
        }]
    );
    sup.take_events();
    let g = sup.members.last().unwrap().generation;
    sup.members.last_mut().unwrap().ready = true;
    sup.tick(5 * S + 300 * MS);
    let events = sup.take_events();
    assert!(
        events
            .iter()
            .any(|e| matches!(e, Event::Rejoined { generation, .. } if *generation == g)),
        "{events:?}"
    );
}

#[test]
fn a_planned_hang_stops_the_victim_and_continues_it_when_its_time_is_up() {
    let plan = vec![FaultSpec::parse("10:hang-300:attitude-ctl/standby").unwrap()];
    let mut sup = started(default_ensemble(), Mode::Realtime, &plan);
    let slot = attitude(&sup);
    sup.tick(S + 10 * S);
    let stop = Call::Signal {
        slot,
        generation: 2,
        signal: libc::SIGSTOP,
    };
    assert_eq!(sup.children.calls, vec![stop.clone()]);
    sup.tick(S + 10 * S + 200 * MS);
    assert_eq!(sup.children.calls.len(), 1, "not continued before 300 ms");
    sup.tick(S + 10 * S + 301 * MS);
    assert_eq!(
        sup.children.calls,
        vec![
            stop,
            Call::Signal {
                slot,
                generation: 2,
                signal: libc::SIGCONT
            }
        ]
    );
}

/// `on_miss = "fail-over"` on attitude; from 2 s to 5 s generation 1 (active) and 2 (standby)
/// report `per_s` deadline misses a second each, and publish if listed in `publishing`.
/// Returns the supervisor and its events.
fn deadline_run(
    active_per_s: u64,
    standby_per_s: u64,
    publishing: &[u32],
) -> (Supervisor<FakeChildren>, Vec<Event>) {
    let text = aerograsp_config::DEFAULT_ENSEMBLE.replace(
        "standby = true                         # a hot standby takes over at once if it dies",
        "standby = true\non_miss = \"fail-over\"\nmiss_limit = 50",
    );
    assert!(text.contains("on_miss"));
    let mut sup = started(ensemble_with(&text), Mode::Realtime, &[]);
    let slot = attitude(&sup);
    let step = 100 * MS;
    let mut events = Vec::new();
    let mut t = 2 * S;
    while t <= 5 * S {
        attitude_outputs(&mut sup, publishing, t - step, t);
        let elapsed = (t - 2 * S) / step;
        for (g, per_s) in [(1, active_per_s), (2, standby_per_s)] {
            let mut h = heartbeat(slot, g, ProcessState::Running, t);
            h.header.t_publish_ns = t;
            h.deadline_misses = per_s * elapsed / 10;
            beat(&mut sup, h);
        }
        sup.tick(t);
        events.extend(sup.take_events());
        t += step;
    }
    (sup, events)
}

/// Nothing was killed, and a warning containing `why` said so.
fn kept_with_a_warning(sup: &Supervisor<FakeChildren>, events: &[Event], why: &str) {
    assert!(!sup
        .children
        .calls
        .iter()
        .any(|c| matches!(c, Call::Kill { .. })));
    let warnings: Vec<&String> = events
        .iter()
        .filter_map(|e| match e {
            Event::Warning(w) => Some(w),
            _ => None,
        })
        .collect();
    assert!(warnings.iter().any(|w| w.contains(why)), "{warnings:?}");
}

#[test]
fn the_deadline_policy_fails_over_a_late_controller_whose_standby_keeps_up() {
    let (mut sup, events) = deadline_run(300, 0, &[1, 2]);
    let slot = attitude(&sup);
    assert!(sup.children.calls.contains(&Call::Kill {
        slot,
        generation: 1
    }));
    assert!(events
        .iter()
        .any(|e| matches!(e, Event::DeadlineKill { why } if why.contains("missed more than 50 deadlines"))));
    // Its standby takes over when the kill is reaped.
    sup.on_exit(slot, 1, Exit::Signal(9), 5 * S);
    assert_eq!(sup.table.get().active[slot], 2);
    assert_eq!(sup.failover_records.len(), 1);
}

#[test]
fn the_deadline_policy_keeps_a_late_controller_when_its_standby_is_as_late_or_missing() {
    // An overloaded machine: both miss (found under SCHED_OTHER beside CPU hogs, where the
    // policy used to kill every controller in turn).
    let (sup, events) = deadline_run(120, 100, &[1, 2]);
    let slot = attitude(&sup);
    assert_eq!(sup.table.get().active[slot], 1);
    assert!(sup.failover_records.is_empty());
    kept_with_a_warning(&sup, &events, "overloaded");
    // No healthy standby (its outputs stopped): killing the late one would leave the fail-safe.
    let (sup, events) = deadline_run(300, 0, &[1]);
    assert_eq!(sup.table.get().active[slot], 1);
    kept_with_a_warning(&sup, &events, "no healthy standby");
}
