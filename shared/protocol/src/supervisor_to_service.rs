//! Supervisor → services: the run state (wait, go, stop) and the active-generation table every
//! consumer obeys, with the lockstep clock's joins and holds.

use aerograsp_samples::{has_header, SampleHeader};
use iceoryx2::prelude::ZeroCopySend;

/// Supervisor → ensemble: run state. `history_size(1)` so late joiners see it at once.
#[repr(C)]
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    ZeroCopySend,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[type_name("aerograsp::SupervisorCommand")]
pub struct SupervisorCommand {
    pub header: SampleHeader,
    /// 1: every process is ready, start (lockstep plant starts ticking). 2: stop.
    pub run_state: u32,
    pub _pad: u32,
}

pub const RUN_STATE_WAIT: u32 = 0;
pub const RUN_STATE_GO: u32 = 1;
pub const RUN_STATE_STOP: u32 = 2;

/// Size of the active-generation table: one slot per `[[process]]` entry (its index).
pub const MAX_SLOTS: usize = 16;
/// Live generations of one slot the lockstep clock master wakes (active, standby, incoming).
pub const MAX_MEMBERS: usize = 4;
/// Lockstep joins the table announces at once (restarts, replacement standbys).
pub const MAX_JOINS: usize = 8;
/// Planned faults of one lockstep run (`up --kill-at`).
pub const MAX_HOLDS: usize = 8;
/// Processes of one slot whose identity the table carries at once: its live members and those
/// started but not listed yet or stopped but not yet reaped.
pub const MAX_IDENTITIES: usize = 6;

/// Supervisor → ensemble: which generation of each process slot consumers accept, and who is
/// alive. `history_size(1)`: a process started during a swap reads it at once.
///
/// A flip is atomic at one cycle boundary: every consumer accepts `previous[s]` before
/// `effective_ns[s]` and `active[s]` from then on, whenever it happened to read this sample.
#[repr(C)]
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    ZeroCopySend,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[type_name("aerograsp::ActiveGenerations")]
pub struct ActiveGenerations {
    pub header: SampleHeader,
    /// Bumped on every change.
    pub revision: u64,
    pub active: [u32; MAX_SLOTS],
    pub previous: [u32; MAX_SLOTS],
    /// Ensemble clock (CLOCK_MONOTONIC in real time, sim time in lockstep) of the flip.
    pub effective_ns: [u64; MAX_SLOTS],
    /// Live generations per slot, 0 = empty; in file order within a tick they are woken in
    /// this order (lockstep).
    #[serde(with = "per_slot::members")]
    #[schemars(with = "[per_slot::SlotMembers; MAX_SLOTS]")]
    pub members: [[u32; MAX_MEMBERS]; MAX_SLOTS],
    /// Lockstep: scheduled swaps whose new process has joined (or was aborted), and those
    /// settled (committed or aborted). The clock master waits on these at the swap's ticks.
    pub swaps_joined: u32,
    pub swaps_settled: u32,
    /// Lockstep: generations started during the run and the sim tick each joins the clock at.
    pub joins: [LockstepJoin; MAX_JOINS],
    /// Lockstep: planned faults (`up --kill-at`): the clock waits at `holds_ns[k]` (k <
    /// `hold_count`, ascending) until `holds_released > k`, so the fault lands at that tick.
    pub holds_ns: [u64; MAX_HOLDS],
    pub hold_count: u32,
    pub holds_released: u32,
    /// Who each generation is: the process id iceoryx2 stamps on its samples. A consumer uses
    /// a sample only if its publisher is the process listed for the producer and generation
    /// its header claims; an empty entry has generation 0.
    #[serde(with = "per_slot::identities")]
    #[schemars(with = "[per_slot::SlotIdentities; MAX_SLOTS]")]
    pub identities: [[Identity; MAX_IDENTITIES]; MAX_SLOTS],
}

/// The JSON form of the table's per-slot rows (recordings, replay): one object per slot, not an
/// array of arrays, because the JSON Schema readers of Foxglove-type viewers take arrays of
/// numbers or of objects only (Lichtblick refused the whole `/active_generations` channel,
/// "Unsupported type \"array\" for array item"). The shared-memory layout is unchanged.
pub mod per_slot {
    use super::{Identity, MAX_IDENTITIES, MAX_MEMBERS, MAX_SLOTS};
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    /// A per-slot table field `[[T; N]; MAX_SLOTS]` written as one `Row` object per slot,
    /// `{inner: [T; N]}`: the row type, and the `serde(with)` module of the field.
    macro_rules! rows_as_objects {
        ($(#[$doc:meta])* $module:ident, $row:ident, $inner:ident: [$t:ty; $n:expr]) => {
            $(#[$doc])*
            #[derive(Serialize, Deserialize, schemars::JsonSchema)]
            pub struct $row {
                pub $inner: [$t; $n],
            }

            pub mod $module {
                use super::*;

                pub fn serialize<S: Serializer>(
                    rows: &[[$t; $n]; MAX_SLOTS],
                    s: S,
                ) -> Result<S::Ok, S::Error> {
                    rows.map(|$inner| $row { $inner }).serialize(s)
                }

                pub fn deserialize<'de, D: Deserializer<'de>>(
                    d: D,
                ) -> Result<[[$t; $n]; MAX_SLOTS], D::Error> {
                    Ok(<[$row; MAX_SLOTS]>::deserialize(d)?.map(|row| row.$inner))
                }
            }
        };
    }

    rows_as_objects!(
        /// One slot's live generations, `members[slot].generations[k]`.
        members, SlotMembers, generations: [u32; MAX_MEMBERS]
    );
    rows_as_objects!(
        /// One slot's identities, `identities[slot].identities[k]`.
        identities, SlotIdentities, identities: [Identity; MAX_IDENTITIES]
    );
}

/// Generation `generation` of a slot runs as process `pid` (as iceoryx2 records it).
#[repr(C)]
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    Eq,
    ZeroCopySend,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[type_name("aerograsp::Identity")]
pub struct Identity {
    pub generation: u32,
    pub pid: u32,
}

/// Lockstep: generation `generation` of `slot` joins the clock at sim time `join_ns` — never
/// earlier, never later, however fast its process started. The clock master waits at that tick
/// until the generation is a member and does not wake it before. An empty entry has
/// generation 0.
#[repr(C)]
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    Eq,
    ZeroCopySend,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[type_name("aerograsp::LockstepJoin")]
pub struct LockstepJoin {
    pub slot: u32,
    pub generation: u32,
    pub join_ns: u64,
}

impl ActiveGenerations {
    /// The generation of `slot` consumers accept at `now_ns`.
    pub fn accepted(&self, slot: usize, now_ns: u64) -> u32 {
        if slot >= MAX_SLOTS {
            return 0;
        }
        if now_ns >= self.effective_ns[slot] {
            self.active[slot]
        } else {
            self.previous[slot]
        }
    }

    /// Whether a sample with this header is to be used at `now_ns`.
    pub fn accepts(&self, header: &SampleHeader, now_ns: u64) -> bool {
        self.accepted(header.producer as usize, now_ns) == header.generation
    }

    /// The process id generation `generation` of `slot` runs as, if the table lists it.
    pub fn pid_of(&self, slot: usize, generation: u32) -> Option<u32> {
        if slot >= MAX_SLOTS || generation == 0 {
            return None;
        }
        self.identities[slot]
            .iter()
            .find(|i| i.generation == generation)
            .map(|i| i.pid)
    }

    /// Whether a sample with header `h` comes from the process the table lists for the
    /// producer and generation it claims (an unlisted claim is nobody's).
    pub fn sent_by(&self, h: &SampleHeader, pid: u32) -> bool {
        self.pid_of(h.producer as usize, h.generation) == Some(pid)
    }

    /// List generation `generation` of `slot` as process `pid`. A full slot makes room by
    /// forgetting its oldest generation that is neither a member, in control, nor the one
    /// before the flip (a process long gone: identities outlive their process so that its last
    /// samples, read after it exited, are judged as before; when that is read depends on the
    /// wall clock, and lockstep runs must not). False when there is no such generation.
    pub fn set_identity(&mut self, slot: usize, generation: u32, pid: u32) -> bool {
        if slot >= MAX_SLOTS || generation == 0 {
            return false;
        }
        let (active, previous, members) =
            (self.active[slot], self.previous[slot], self.members[slot]);
        let ids = &mut self.identities[slot];
        let entry = ids
            .iter()
            .position(|i| i.generation == generation)
            .or_else(|| ids.iter().position(|i| i.generation == 0))
            .or_else(|| {
                ids.iter()
                    .enumerate()
                    .filter(|(_, i)| {
                        i.generation != active
                            && i.generation != previous
                            && !members.contains(&i.generation)
                    })
                    .min_by_key(|(_, i)| i.generation)
                    .map(|(k, _)| k)
            });
        match entry {
            Some(k) => {
                ids[k] = Identity { generation, pid };
                true
            }
            None => false,
        }
    }

    /// Forget the identity of a generation.
    pub fn clear_identity(&mut self, slot: usize, generation: u32) {
        if slot >= MAX_SLOTS {
            return;
        }
        for i in self.identities[slot].iter_mut() {
            if i.generation == generation {
                *i = Identity::default();
            }
        }
    }

    pub fn is_member(&self, slot: usize, generation: u32) -> bool {
        slot < MAX_SLOTS && generation != 0 && self.members[slot].contains(&generation)
    }

    /// The tick a generation announced as joining joins the lockstep clock at.
    pub fn join_of(&self, slot: usize, generation: u32) -> Option<u64> {
        self.joins
            .iter()
            .find(|j| j.generation != 0 && j.slot as usize == slot && j.generation == generation)
            .map(|j| j.join_ns)
    }

    /// A generation due to join at or before `now_ns` that is not a member yet: the clock
    /// waits for it.
    pub fn join_due(&self, now_ns: u64) -> Option<(usize, u32)> {
        self.joins
            .iter()
            .filter(|j| j.generation != 0 && j.join_ns <= now_ns)
            .map(|j| (j.slot as usize, j.generation))
            .find(|(slot, g)| !self.is_member(*slot, *g))
    }

    /// Whether the clock master wakes `generation` of `slot` at `now_ns`: a member, and not
    /// announced to join later.
    pub fn wakes(&self, slot: usize, generation: u32, now_ns: u64) -> bool {
        self.is_member(slot, generation)
            && self.join_of(slot, generation).is_none_or(|j| j <= now_ns)
    }

    /// The planned fault the clock waits for at `now_ns`, if any (its index).
    pub fn hold_at(&self, now_ns: u64) -> Option<u32> {
        let n = (self.hold_count as usize).min(MAX_HOLDS);
        (self.holds_released as usize..n)
            .find(|&k| self.holds_ns[k] == now_ns)
            .map(|k| k as u32)
    }

    /// Announce a lockstep join; false when the table has no room.
    pub fn announce_join(&mut self, slot: usize, generation: u32, join_ns: u64) -> bool {
        if self.join_of(slot, generation).is_some() {
            return true;
        }
        match self.joins.iter_mut().find(|j| j.generation == 0) {
            Some(free) => {
                *free = LockstepJoin {
                    slot: slot as u32,
                    generation,
                    join_ns,
                };
                true
            }
            None => false,
        }
    }

    /// Forget the join entries that `keep` refuses (generations gone, or joined long ago).
    pub fn retain_joins(&mut self, mut keep: impl FnMut(&LockstepJoin) -> bool) {
        for j in self.joins.iter_mut() {
            if j.generation != 0 && !keep(j) {
                *j = LockstepJoin::default();
            }
        }
    }
}

has_header!(SupervisorCommand, ActiveGenerations);
