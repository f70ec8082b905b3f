//! A subscriber created after the last publish still gets that sample once the publisher
//! updates its connections (how processes started mid-run read the supervisor's go).

mod common;

use aerograsp_bus::Bus;
use aerograsp_protocol::{SupervisorCommand, RUN_STATE_GO};

#[test]
fn late_subscriber_gets_the_history_after_update_connections() {
    let prefix = common::Prefix::new("hist", "late");
    let bus = Bus::new(&prefix, "pub", 0, 1).unwrap();
    let mut p = bus.publisher::<SupervisorCommand>().unwrap();
    p.publish(
        SupervisorCommand {
            run_state: RUN_STATE_GO,
            ..Default::default()
        },
        1,
        1,
    )
    .unwrap();
    for _ in 0..3 {
        p.update_connections().unwrap();
    }
    let other = Bus::new(&prefix, "sub", 1, 1).unwrap();
    let mut s = other.subscriber::<SupervisorCommand>().unwrap();
    assert!(s.latest().unwrap().is_none(), "not connected yet");
    for _ in 0..3 {
        p.update_connections().unwrap();
    }
    let got = s.latest().unwrap().copied();
    assert_eq!(got.map(|c| c.run_state), Some(RUN_STATE_GO));
}
