//! What one service cycle pays the transport, warm, in one process: a publish (loan, write,
//! send, and the `.wake` notify every publish rings), with and without a listener on that wake;
//! a receive that finds the queue empty (every input of every cycle ends on one) and one that
//! takes a sample. Against a cycle's exec time (`aerograsp profile`'s `exec_us`, the lockstep
//! summary's `exec_us_per_cycle`) this is the transport's share; the rest is the service's.
//! `cargo bench -p aerograsp-bus`.

use aerograsp_bus::{Bus, Listener, Publisher, Subscriber, Topic};
use aerograsp_samples::VehicleState;
use divan::black_box;

fn main() {
    divan::main();
}

/// One prefix per bench, its iceoryx2 files removed when the bench is done (declared before the
/// buses, it is dropped after them).
struct Ensemble {
    prefix: String,
}

impl Ensemble {
    fn new(tag: &str) -> Self {
        Self {
            prefix: format!("bench-transport-{tag}-{}", std::process::id()),
        }
    }
}

impl Drop for Ensemble {
    fn drop(&mut self) {
        let _ = aerograsp_bus::root::remove_ensemble_files(&self.prefix);
    }
}

/// A producer's and a consumer's bus with one publisher and one subscriber of `VehicleState`
/// (the estimator's output).
fn pair(e: &Ensemble) -> (Bus, Bus, Publisher<VehicleState>, Subscriber<VehicleState>) {
    let producer = Bus::new(&e.prefix, "producer", 1, 1).expect("producer bus");
    let consumer = Bus::new(&e.prefix, "consumer", 2, 1).expect("consumer bus");
    let publisher = producer.publisher::<VehicleState>().expect("publisher");
    let subscriber = consumer.subscriber::<VehicleState>().expect("subscriber");
    (producer, consumer, publisher, subscriber)
}

/// Publish the next state sample, stamped `t`.
fn publish_next(publisher: &mut Publisher<VehicleState>, t: &mut u64) {
    *t += 1;
    publisher
        .publish(black_box(VehicleState::default()), *t, *t)
        .expect("publish");
}

#[divan::bench]
fn publish_no_listener(bencher: divan::Bencher) {
    let e = Ensemble::new("pub");
    let (_p, _c, mut publisher, mut subscriber) = pair(&e);
    let mut t = 0u64;
    bencher.bench_local(|| {
        publish_next(&mut publisher, &mut t);
    });
    // The queue overflowed safely (the oldest recycled); nothing is kept.
    subscriber.drain(|_| {}).expect("drain");
}

#[divan::bench]
fn publish_with_a_listener_and_take_its_event(bencher: divan::Bencher) {
    let e = Ensemble::new("wake");
    let (_p, consumer, mut publisher, mut subscriber) = pair(&e);
    let listener: Listener = consumer
        .listener(&format!("{}.wake", VehicleState::NAME))
        .expect("listener");
    let mut t = 0u64;
    bencher.bench_local(|| {
        publish_next(&mut publisher, &mut t);
        listener.try_wait(|_| {}).expect("events");
    });
    subscriber.drain(|_| {}).expect("drain");
}

#[divan::bench]
fn receive_empty(bencher: divan::Bencher) {
    let e = Ensemble::new("empty");
    let (_p, _c, _publisher, mut subscriber) = pair(&e);
    bencher.bench_local(|| black_box(subscriber.drain(|_| {}).expect("drain")));
}

#[divan::bench]
fn publish_then_receive_it(bencher: divan::Bencher) {
    let e = Ensemble::new("one");
    let (_p, _c, mut publisher, mut subscriber) = pair(&e);
    let mut t = 0u64;
    bencher.bench_local(|| {
        publish_next(&mut publisher, &mut t);
        black_box(subscriber.drain(|_| {}).expect("drain"))
    });
}
