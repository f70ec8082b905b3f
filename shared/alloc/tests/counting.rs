//! The counting allocator counts what a thread allocates inside a cycle, the transport's apart,
//! and nothing outside.

use aerograsp_alloc::{
    counting, cycle_allocations, transport_allocations, CountingAllocator, InCycle, InTransport,
};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

// One test function: the counts are process-wide, and the harness runs tests on parallel
// threads.
#[test]
fn allocations_inside_a_cycle_are_counted_the_transports_apart_and_none_outside() {
    assert!(counting(), "the counting allocator is installed here");
    assert_eq!(
        cycle_allocations(),
        0,
        "the probe takes its own allocation back out"
    );
    assert_eq!(transport_allocations(), 0);

    // Outside a cycle: not counted, not even inside a transport call.
    let mut reserved: Vec<u64> = Vec::with_capacity(64);
    std::hint::black_box(Box::new(1u64));
    {
        let _t = InTransport::enter();
        std::hint::black_box(Box::new(1u64));
    }
    assert_eq!((cycle_allocations(), transport_allocations()), (0, 0));

    // Inside: a Box, a growing Vec (an allocation, then a realloc) and a String count as ours;
    // what happens inside a transport call counts as the transport's, and ours again after.
    {
        let _cycle = InCycle::enter();
        std::hint::black_box(Box::new(2u64));
        let mut grown: Vec<u8> = Vec::new();
        grown.push(1);
        grown.extend_from_slice(&[0; 100]);
        std::hint::black_box(format!("{}", grown.len()));
        {
            let _t = InTransport::enter();
            std::hint::black_box(Box::new(3u64));
            std::hint::black_box(Box::new(4u64));
        }
        std::hint::black_box(Box::new(5u64));
    }
    let ours = cycle_allocations();
    assert!(ours >= 5, "counted {ours}");
    assert_eq!(transport_allocations(), 2);

    // Work within reserved capacity and on the stack allocates nothing.
    {
        let _cycle = InCycle::enter();
        for i in 0..64 {
            reserved.push(i);
        }
        std::hint::black_box(nalgebra::Matrix3::<f64>::identity() * 2.0);
    }
    assert_eq!(cycle_allocations(), ours, "a lean cycle allocates nothing");

    // Another thread's allocations are its own: not in a cycle unless it says so.
    std::thread::spawn(|| std::hint::black_box(Box::new(6u64)))
        .join()
        .unwrap();
    assert_eq!(cycle_allocations(), ours);
    assert_eq!(transport_allocations(), 2);
}
