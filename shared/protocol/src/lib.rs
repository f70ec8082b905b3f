//! What the supervisor, the services and the CLI say to each other, named by direction:
//!
//! - [`supervisor_to_service`]: run state and the active-generation table (with the lockstep
//!   clock's joins and holds);
//! - [`service_to_supervisor`]: heartbeats (life-cycle state and deadline counters);
//! - [`cli_to_supervisor`]: control-channel requests;
//! - [`records`]: swap and fail-over records, the plant's transition report, status and the
//!   control channel's replies (serde).
//!
//! Sensor and actuator samples (what services say to each other) are in `aerograsp_samples`.

pub mod cli_to_supervisor;
pub mod records;
pub mod service_to_supervisor;
pub mod supervisor_to_service;

pub use cli_to_supervisor::*;
pub use records::*;
pub use service_to_supervisor::*;
pub use supervisor_to_service::*;

// Layouts are part of the inter-process contract: pin them.
const _: () = {
    use core::mem::{align_of, size_of};
    // header, state + pad, 9 counters and stamps, 7 reject reasons, 4 window figures.
    assert!(size_of::<Heartbeat>() == 32 + 8 + 8 * 9 + 8 * 7 + 8 * 4);
    assert!(size_of::<SupervisorCommand>() == 32 + 8);
    assert!(size_of::<LockstepJoin>() == 16);
    assert!(size_of::<Identity>() == 8);
    assert!(
        size_of::<ActiveGenerations>()
            == 32
                + 8
                + 64
                + 64
                + 128
                + 256
                + 8
                + 16 * MAX_JOINS
                + 8 * MAX_HOLDS
                + 8
                + 8 * MAX_IDENTITIES * MAX_SLOTS
    );
    assert!(align_of::<Heartbeat>() == 8);
};

#[cfg(test)]
mod tests;
