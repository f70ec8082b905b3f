use super::*;

#[test]
fn a_generation_announced_to_join_is_woken_from_its_tick_on_and_waited_for_there() {
    let mut t = ActiveGenerations::default();
    t.members[3] = [1, 0, 0, 0];
    assert!(t.announce_join(3, 5, 2_000_000));
    // Not a member yet: not woken; the clock waits once it reaches the join tick.
    assert_eq!(t.join_due(1_000_000), None);
    assert_eq!(t.join_due(2_000_000), Some((3, 5)));
    t.members[3][1] = 5;
    // A member already (its process was ready early) but its tick has not come: not woken.
    assert!(!t.wakes(3, 5, 1_000_000));
    assert!(t.wakes(3, 5, 2_000_000));
    assert_eq!(t.join_due(2_000_000), None);
    // Members without an announcement are woken at every tick.
    assert!(t.wakes(3, 1, 0));
    t.retain_joins(|j| j.generation != 5);
    assert_eq!(t.join_of(3, 5), None);
}

#[test]
fn the_table_refuses_a_join_when_full() {
    let mut t = ActiveGenerations::default();
    for g in 0..MAX_JOINS as u32 {
        assert!(t.announce_join(1, 10 + g, 0));
    }
    assert!(!t.announce_join(1, 99, 0));
    // Announcing the same join twice takes no room.
    assert!(t.announce_join(1, 10, 0));
}

#[test]
fn holds_are_waited_for_in_order_until_released() {
    let mut t = ActiveGenerations::default();
    t.holds_ns[0] = 5_000;
    t.holds_ns[1] = 9_000;
    t.hold_count = 2;
    assert_eq!(t.hold_at(5_000), Some(0));
    assert_eq!(t.hold_at(7_000), None);
    t.holds_released = 1;
    assert_eq!(t.hold_at(5_000), None);
    assert_eq!(t.hold_at(9_000), Some(1));
    t.holds_released = 2;
    assert_eq!(t.hold_at(9_000), None);
}

#[test]
fn swap_records_keep_the_summary_keys() {
    let r = SwapRecord {
        role: "attitude".into(),
        process: Some("attitude-ctl".into()),
        from_generation: Some(1),
        to_generation: Some(3),
        from_variant: None,
        to_variant: "hinf-af".into(),
        result: SwapResult::Committed,
        reason: None,
        scheduled: true,
        requested_s: 9.9,
        committed_s: Some(10.0),
        handover_ms: Some(100.0),
        ready_ms: Some(12.5),
        trial_outputs: 50,
        effect: FlightEffect::default(),
    };
    let v = serde_json::to_value(&r).unwrap();
    for key in [
        "role",
        "process",
        "from_generation",
        "to_generation",
        "from_variant",
        "to_variant",
        "result",
        "scheduled",
        "requested_s",
        "committed_s",
        "handover_ms",
        "ready_ms",
        "trial_outputs",
        "missed_actuator_cycles",
        "max_position_deviation_m",
    ] {
        assert!(v.get(key).is_some(), "missing {key}: {v}");
    }
    assert_eq!(v["result"], "committed");
    let back: SwapRecord = serde_json::from_value(v).unwrap();
    assert_eq!(back, r);
}

#[test]
fn control_replies_round_trip_as_the_cli_reads_them() {
    let refused = ControlReply::Refused(Refusal::new("no role \"x\"", Some("x"), Some("y")));
    let text = refused.to_json();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(v["result"], "refused");
    assert_eq!(v["reason"], "no role \"x\"");
    assert_eq!(ControlReply::from_json(&text).unwrap(), refused);
}

#[test]
fn identities_are_kept_per_generation_and_only_gone_ones_make_room() {
    let mut t = ActiveGenerations::default();
    assert_eq!(t.pid_of(2, 1), None);
    assert!(t.set_identity(2, 1, 100));
    assert!(t.set_identity(2, 2, 200));
    assert_eq!(t.pid_of(2, 1), Some(100));
    assert_eq!(t.pid_of(2, 2), Some(200));
    // A restart of the same generation number (never happens, but the last one counts).
    assert!(t.set_identity(2, 1, 101));
    assert_eq!(t.pid_of(2, 1), Some(101));
    // Generation 0 and slots outside the table are nobody.
    assert!(!t.set_identity(2, 0, 5));
    assert!(!t.set_identity(MAX_SLOTS, 1, 5));
    assert_eq!(t.pid_of(2, 0), None);
    t.clear_identity(2, 1);
    assert_eq!(t.pid_of(2, 1), None);
    assert_eq!(t.pid_of(2, 2), Some(200));
    // Full: every entry of slot 3 taken, generations 10 (in control), 11 (before the flip),
    // 12 (a member) and 13 ... 15 (gone).
    t.active[3] = 10;
    t.previous[3] = 11;
    t.members[3] = [10, 12, 0, 0];
    for g in 10..10 + MAX_IDENTITIES as u32 {
        assert!(t.set_identity(3, g, g));
    }
    // Room is made by forgetting the oldest gone generation, never a live one.
    assert!(t.set_identity(3, 99, 99));
    assert_eq!(t.pid_of(3, 13), None);
    assert!(t.set_identity(3, 100, 100));
    assert_eq!(t.pid_of(3, 14), None);
    assert!(t.set_identity(3, 101, 101));
    assert_eq!(t.pid_of(3, 15), None);
    for g in [10, 11, 12] {
        assert_eq!(t.pid_of(3, g), Some(g));
    }
    // 99, 100, 101 are not members yet either: the oldest of them goes next.
    assert!(t.set_identity(3, 102, 102));
    assert_eq!(t.pid_of(3, 99), None);
    // Only live ones left: nothing is evicted.
    t.members[3] = [12, 100, 101, 102];
    assert!(!t.set_identity(3, 103, 103));
    for g in [10, 11, 12, 100, 101, 102] {
        assert_eq!(t.pid_of(3, g), Some(g));
    }
}
