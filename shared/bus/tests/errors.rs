//! Bus errors a caller can match on: the failures DESIGN.md warns about come back as a
//! [`BusErrorKind`] with the service named, not as text.

use aerograsp_bus::{Bus, BusErrorKind, BusOperation, Topic};
use aerograsp_samples::{ImuSample, MocapPose};

mod common;
use common::Prefix;

fn prefix(tag: &str) -> Prefix {
    Prefix::new("bus-err", tag)
}

#[test]
fn one_publisher_more_than_the_topic_allows_is_too_many_publishers() {
    let p = prefix("pubs");
    let bus = Bus::new(&p, "producer", 1, 1).expect("bus");
    let allowed: Vec<_> = (0..ImuSample::MAX_PUBLISHERS)
        .map(|_| bus.publisher::<ImuSample>().expect("within the limit"))
        .collect();
    let Err(e) = bus.publisher::<ImuSample>() else {
        panic!("publisher {} accepted", allowed.len() + 1);
    };
    assert_eq!(e.kind(), BusErrorKind::TooManyPublishers, "{e:#}");
    assert_eq!(e.operation(), BusOperation::CreatePublisher);
    let service = format!("{p}/imu");
    assert_eq!(e.name(), service);
    let message = e.to_string();
    assert_eq!(
        message,
        format!("creating a publisher on {service:?} failed: too many publishers")
    );
    assert!(
        std::error::Error::source(&e).is_some(),
        "iceoryx2 error kept"
    );
    drop(allowed);
    // Once the others are gone there is room again.
    bus.publisher::<ImuSample>().expect("room after the drop");
}

#[test]
fn another_payload_type_on_the_same_service_is_incompatible_type() {
    let p = prefix("type");
    let bus = Bus::new(&p, "x", 1, 1).expect("bus");
    let _imu = bus.publisher_on::<ImuSample>("shared").expect("first type");
    let e = bus
        .subscriber_on::<MocapPose>("shared")
        .err()
        .expect("a second payload type on one service is refused");
    assert_eq!(e.kind(), BusErrorKind::IncompatibleType, "{e:#}");
    assert_eq!(e.operation(), BusOperation::OpenService);
    assert_eq!(e.name(), format!("{p}/shared"));
}

#[test]
fn a_bad_prefix_is_an_invalid_name_that_says_the_rule() {
    let e = Bus::new("two words", "x", 1, 1)
        .err()
        .expect("a space is refused");
    assert_eq!(e.kind(), BusErrorKind::InvalidName);
    assert_eq!(
        e.to_string(),
        "checking ensemble prefix \"two words\" failed: invalid name \
         (use 1–48 characters of [A-Za-z0-9._-], not dots alone)"
    );
    // Names become folder names: `..` would be the parent.
    for dots in [".", ".."] {
        let e = Bus::new(dots, "x", 1, 1)
            .err()
            .expect("dots alone are refused");
        assert_eq!(e.kind(), BusErrorKind::InvalidName);
    }
}
