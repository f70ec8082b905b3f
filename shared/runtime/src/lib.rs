//! The runtime every service shares: arguments, ports to the supervisor, the clock (real time or
//! lockstep), real-time scheduling settings, and per-cycle deadline counters. A service writes
//! only its `step`; the same step runs under either clock.

pub mod clock;
pub mod handover;
pub mod probe;
pub mod realtime;
pub mod service;
pub mod stats;

pub use clock::{monotonic_ns, Cycle};
pub use handover::Handover;
pub use service::{Hop, LoopExit, ServiceArgs, ServiceContext};
pub use stats::{CycleStats, FinalStats};
