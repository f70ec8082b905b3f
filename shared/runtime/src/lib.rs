//! The runtime every service shares: arguments, ports to the supervisor, the clock (real time or
//! lockstep), real-time scheduling settings, per-cycle deadline counters, typed inputs that count
//! their own refusals, and the `Service` shape (start → step). A service writes only its `step`;
//! the same step runs under either clock.

pub mod af;
pub mod baton;
pub mod clock;
pub mod handover;
pub mod input;
pub mod liveness;
pub mod log;
pub mod probe;
pub mod realtime;
pub mod record_gate;
pub mod runner;
pub mod service;
pub mod stats;
pub mod trust;

pub use clock::{monotonic_ns, Cycle};
pub use handover::Handover;
pub use input::{Counting, Input, InputRule};
pub use runner::{run, Service};
pub use service::{Hop, LoopExit, ServiceArgs, ServiceContext};
pub use stats::{CycleStats, FinalStats};
