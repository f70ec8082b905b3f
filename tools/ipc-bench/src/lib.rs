//! `ipc_bench` as a library: the raw iceoryx2 chain baseline ([`chain`]), which the supervisor
//! runs to compare the ensemble's hop latencies with those of empty cycles over raw iceoryx2,
//! and the raw lockstep baton ring ([`baton`]), the floor under a lockstep tick's hand-offs.

pub mod baton;
pub mod chain;
pub mod iox_util;
