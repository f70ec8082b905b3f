//! The bus in one process: typed round trip with a stamped header, ensemble isolation by prefix,
//! wake-up events, and nothing left in iceoryx2 once the ports are dropped.

use std::time::Duration;

use aerograsp_bus::{ensemble_nodes, ensemble_services, Bus, WakeSet};
use aerograsp_samples::{HasHeader, ImuSample, Validate};

mod common;
use common::Prefix;

fn prefix(tag: &str) -> Prefix {
    Prefix::new("bus-test", tag)
}

#[test]
fn round_trip_stamps_header_and_keeps_newest() {
    let p = prefix("rt");
    {
        let a = Bus::new(&p, "producer", 3, 7).expect("bus");
        let b = Bus::new(&p, "consumer", 4, 1).expect("bus");
        let mut publisher = a.publisher::<ImuSample>().expect("pub");
        let mut subscriber = b.subscriber::<ImuSample>().expect("sub");
        for k in 1..=3u64 {
            let s = ImuSample {
                body_rate_radps: [k as f64, 0.0, 0.0],
                ..Default::default()
            };
            publisher.publish(s, 100 * k, 100 * k + 5).expect("publish");
        }
        let mut seen = Vec::new();
        subscriber
            .drain(|s| seen.push(s.header().sequence))
            .expect("drain");
        assert_eq!(seen, vec![1, 2, 3]);
        let last = subscriber.last_seen().copied().expect("newest");
        assert_eq!(last.body_rate_radps[0], 3.0);
        assert_eq!(last.header.generation, 7);
        assert_eq!(last.header.producer, 3);
        assert_eq!(last.header.t_sample_ns, 300);
        assert_eq!(last.header.t_publish_ns, 305);
        assert!(last.validate(305, 1_000).is_ok());
        let names = ensemble_services(&p).expect("list");
        // The data service and the wake-up event every publish rings.
        assert_eq!(names, vec![format!("{p}/imu"), format!("{p}/imu.wake")]);
        assert_eq!(ensemble_nodes(&p).expect("nodes").len(), 2);
    }
    assert!(
        ensemble_services(&p).expect("list").is_empty(),
        "services left behind"
    );
    assert!(
        ensemble_nodes(&p).expect("nodes").is_empty(),
        "nodes left behind"
    );
    // What is left is the ensemble's root and its global segment, removed with no node alive.
    let removed = aerograsp_bus::root::remove_ensemble_files(&p)
        .expect("remove")
        .expect("no node alive");
    assert!(removed.root && removed.shm_files >= 1, "{removed:?}");
    assert!(aerograsp_bus::root::ensemble_shm_files(&p).is_empty());
    assert!(!aerograsp_bus::root::ensemble_root(&p).exists());
}

#[test]
fn an_ensemble_keeps_its_files_owner_only_and_a_live_one_is_not_removed() {
    use std::os::unix::fs::PermissionsExt;
    let p = prefix("modes");
    let bus = Bus::new(&p, "producer", 1, 1).expect("bus");
    let _publisher = bus.publisher::<ImuSample>().expect("pub");
    let root = aerograsp_bus::root::ensemble_root(&p);
    let mode =
        |path: &std::path::Path| std::fs::metadata(path).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode(&root), 0o700);
    assert_eq!(mode(root.parent().unwrap()), 0o700);
    let files = aerograsp_bus::root::ensemble_shm_files(&p);
    assert!(
        files.iter().any(|f| f.ends_with(".global_mgmt")),
        "{files:?}"
    );
    assert!(files.len() >= 3, "segments of the service too: {files:?}");
    for f in &files {
        let m = mode(&std::path::Path::new("/dev/shm").join(f));
        assert_eq!(m & 0o077, 0, "{f}: {m:o}");
    }
    assert_eq!(
        aerograsp_bus::root::remove_ensemble_files(&p).expect("remove"),
        None
    );
    assert!(root.exists(), "removed under a live node");
}

#[test]
fn two_prefixes_never_meet() {
    let (p1, p2) = (prefix("one"), prefix("two"));
    let a = Bus::new(&p1, "x", 0, 1).expect("bus");
    let b = Bus::new(&p2, "x", 0, 1).expect("bus");
    let mut publisher = a.publisher::<ImuSample>().expect("pub");
    let mut other = b.subscriber::<ImuSample>().expect("sub");
    publisher
        .publish(ImuSample::default(), 1, 1)
        .expect("publish");
    assert!(other.latest().expect("latest").is_none());
}

#[test]
fn events_wake_a_listener_with_their_id() {
    let p = prefix("ev");
    let bus = Bus::new(&p, "x", 0, 1).expect("bus");
    let listener = bus.listener("wake").expect("listener");
    let notifier = bus.notifier("wake").expect("notifier");
    notifier.notify(5).expect("notify");
    let mut ids = Vec::new();
    listener
        .wait(Duration::from_secs(1), |id| ids.push(id))
        .expect("wait");
    assert_eq!(ids, vec![5]);
    let mut none = Vec::new();
    listener
        .wait(Duration::from_millis(10), |id| none.push(id))
        .expect("wait");
    assert!(none.is_empty());
}

#[test]
fn bad_prefix_is_refused() {
    assert!(Bus::new("has space", "x", 0, 1).is_err());
    assert!(Bus::new("", "x", 0, 1).is_err());
}

#[test]
fn waitset_wakes_on_events_and_times_out_without_them() {
    let p = prefix("ws");
    let bus = Bus::new(&p, "x", 0, 1).expect("bus");
    let listener = bus.listener("tick").expect("listener");
    let notifier = bus.notifier("tick").expect("notifier");
    let set = WakeSet::new().expect("waitset");
    let wake = set.attach(&listener).expect("attach");
    notifier.notify(2).expect("notify");
    notifier.notify(3).expect("notify");
    let mut ids = Vec::new();
    let n = wake
        .wait(Duration::from_secs(1), |id| ids.push(id))
        .expect("wait");
    ids.sort();
    assert_eq!((n, ids), (2, vec![2, 3]));
    let t = std::time::Instant::now();
    let n = wake.wait(Duration::from_millis(30), |_| {}).expect("wait");
    assert_eq!(n, 0, "events were consumed, nothing new arrived");
    assert!(
        t.elapsed() >= Duration::from_millis(25),
        "returned before the timeout"
    );
}

#[test]
fn every_publish_rings_the_topics_wake_event() {
    let p = prefix("wake");
    let bus = Bus::new(&p, "x", 0, 1).expect("bus");
    let listener = bus.listener("imu.wake").expect("listener");
    let mut publisher = bus.publisher::<ImuSample>().expect("pub");
    let set = WakeSet::new().expect("waitset");
    let wake = set.attach(&listener).expect("attach");
    publisher
        .publish(ImuSample::default(), 1, 1)
        .expect("publish");
    let n = wake.wait(Duration::from_secs(1), |_| {}).expect("wait");
    assert_eq!(n, 1);
}
