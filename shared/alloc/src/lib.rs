//! How many heap allocations a service makes inside its cycles.
//!
//! A cycle must not allocate: `malloc` may take a lock or fault in a page, an unbounded wait on
//! the control path. [`CountingAllocator`] (the `aerograsp` binary's global allocator) counts
//! what a thread allocates while it is inside a cycle ([`InCycle`], opened by the run loops
//! around each cycle), in two figures:
//! - [`cycle_allocations`]: this project's code (laws, filters, the runtime, the bus wrapper);
//!   the target is zero;
//! - [`transport_allocations`]: made inside iceoryx2's own calls ([`InTransport`], opened by
//!   the bus around each one): iceoryx2 0.10 heap-allocates one reference-counted state per
//!   loaned sample (`Publisher::loan_uninit`), and a name and a connection record when a new
//!   publisher connects. Not ours to remove; counted so that it is seen.
//!
//! Outside cycles (start-up, the final stats) allocation is not counted. Cost: one
//! thread-local read per allocation, one relaxed atomic add per counted one.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};

const OUTSIDE: u8 = 0;
const CYCLE: u8 = 1;
const TRANSPORT: u8 = 2;

thread_local! {
    // Const-initialised with no destructor: reading it from inside the allocator cannot
    // itself allocate.
    static SCOPE: Cell<u8> = const { Cell::new(OUTSIDE) };
}

static CYCLE_ALLOCATIONS: AtomicU64 = AtomicU64::new(0);
static TRANSPORT_ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

/// The system allocator, counting the allocations made inside cycles.
pub struct CountingAllocator;

#[inline]
fn note() {
    match SCOPE.try_with(Cell::get).unwrap_or(OUTSIDE) {
        CYCLE => CYCLE_ALLOCATIONS.fetch_add(1, Ordering::Relaxed),
        TRANSPORT => TRANSPORT_ALLOCATIONS.fetch_add(1, Ordering::Relaxed),
        _ => 0,
    };
}

// SAFETY: every call goes unchanged to the system allocator; counting touches neither the
// layout nor the memory.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note();
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

/// While alive, this thread's allocations count as the cycle's.
pub struct InCycle {
    previous: u8,
}

impl InCycle {
    pub fn enter() -> Self {
        let previous = SCOPE.with(|s| s.replace(CYCLE));
        InCycle { previous }
    }
}

impl Drop for InCycle {
    fn drop(&mut self) {
        SCOPE.with(|s| s.set(self.previous));
    }
}

/// Around a call into the transport (iceoryx2): inside a cycle, what it allocates counts as
/// the transport's; outside a cycle nothing counts.
pub struct InTransport {
    previous: u8,
}

impl InTransport {
    #[inline]
    pub fn enter() -> Self {
        let previous = SCOPE.with(|s| {
            let p = s.get();
            if p == CYCLE {
                s.set(TRANSPORT);
            }
            p
        });
        InTransport { previous }
    }
}

impl Drop for InTransport {
    #[inline]
    fn drop(&mut self) {
        SCOPE.with(|s| s.set(self.previous));
    }
}

/// Allocations this project's code made inside cycles, every thread of this process.
pub fn cycle_allocations() -> u64 {
    CYCLE_ALLOCATIONS.load(Ordering::Relaxed)
}

/// Allocations iceoryx2 made inside cycles, every thread of this process.
pub fn transport_allocations() -> u64 {
    TRANSPORT_ALLOCATIONS.load(Ordering::Relaxed)
}

/// Whether this process's global allocator is [`CountingAllocator`] (else both counts stay 0
/// whatever happens, which must not be reported as "allocation-free"). Allocates once in a
/// scope of its own and takes that back out of the count: call it at start-up, outside cycles.
pub fn counting() -> bool {
    let before = cycle_allocations();
    {
        let _scope = InCycle::enter();
        std::hint::black_box(Box::new(0u64));
    }
    let after = cycle_allocations();
    CYCLE_ALLOCATIONS.fetch_sub(after - before, Ordering::Relaxed);
    after > before
}
