//! The active-generation table consumers obey (which generation of each slot is in control,
//! who is a live member, the lockstep clock's joins and holds) and the rule that numbers new
//! generations. Changes mark it dirty; the run loop publishes it once per pass.

use aerograsp_config::Ensemble;
use aerograsp_protocol::{ActiveGenerations, MAX_HOLDS, MAX_IDENTITIES, MAX_MEMBERS};

/// Lockstep baton ids carry a generation modulo this (see
/// `aerograsp_runtime::service::lockstep_done_id`).
pub const GENERATION_RESIDUES: u32 = 16;

/// The next generation number at or after `candidate` whose residue modulo
/// [`GENERATION_RESIDUES`] no live generation of the slot (`live`) has, so that two live
/// generations never share a lockstep baton id.
pub fn next_generation(candidate: u32, live: &[u32]) -> u32 {
    let mut g = candidate.max(1);
    while live
        .iter()
        .any(|l| l % GENERATION_RESIDUES == g % GENERATION_RESIDUES)
    {
        g += 1;
    }
    g
}

/// Why the table refused a change.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TableError {
    #[error(
        "slot {slot} already has {MAX_MEMBERS} live generations; generation {generation} not added"
    )]
    SlotFull { slot: usize, generation: u32 },
    #[error("slot {slot} already lists {MAX_IDENTITIES} processes; generation {generation} not listed (its samples will be refused)")]
    IdentitiesFull { slot: usize, generation: u32 },
    #[error("the table has no room to announce generation {generation} of slot {slot} joining the lockstep clock")]
    JoinsFull { slot: usize, generation: u32 },
}

/// The table and whether it changed since it was last published.
#[derive(Debug, Clone)]
pub struct Table {
    gens: ActiveGenerations,
    dirty: bool,
}

impl Table {
    /// Generation 1 of every slot in control and a member, standbys (generation 2) members,
    /// and the lockstep holds of the planned faults (`holds_ns`, ascending).
    pub fn initial(ens: &Ensemble, holds_ns: &[u64]) -> Self {
        let mut gens = ActiveGenerations::default();
        for (i, p) in ens.processes.iter().enumerate() {
            gens.active[i] = 1;
            gens.previous[i] = 1;
            gens.members[i][0] = 1;
            if p.standby {
                gens.members[i][1] = 2;
            }
        }
        for (k, t) in holds_ns.iter().take(MAX_HOLDS).enumerate() {
            gens.holds_ns[k] = *t;
        }
        gens.hold_count = holds_ns.len().min(MAX_HOLDS) as u32;
        Self { gens, dirty: true }
    }

    /// A table taken over from a dead supervisor (`up --adopt`), to be republished as is.
    pub fn resumed(gens: ActiveGenerations) -> Self {
        // take_dirty bumps the revision: consumers see the same content under a new number,
        // which changes nothing they do (they act on changed generations only).
        Self { gens, dirty: true }
    }

    pub fn get(&self) -> &ActiveGenerations {
        &self.gens
    }

    /// The table to publish, if it changed (with its revision bumped).
    pub fn take_dirty(&mut self) -> Option<ActiveGenerations> {
        if !self.dirty {
            return None;
        }
        self.dirty = false;
        self.gens.revision += 1;
        Some(self.gens)
    }

    pub fn add_member(&mut self, slot: usize, generation: u32) -> Result<(), TableError> {
        let m = &mut self.gens.members[slot];
        if m.contains(&generation) {
            return Ok(());
        }
        let free = m
            .iter_mut()
            .find(|g| **g == 0)
            .ok_or(TableError::SlotFull { slot, generation })?;
        *free = generation;
        self.dirty = true;
        Ok(())
    }

    /// Generation `generation` of `slot` runs as process `pid` (as iceoryx2 records it).
    pub fn set_identity(
        &mut self,
        slot: usize,
        generation: u32,
        pid: u32,
    ) -> Result<(), TableError> {
        if self.gens.pid_of(slot, generation) == Some(pid) {
            return Ok(());
        }
        if !self.gens.set_identity(slot, generation, pid) {
            return Err(TableError::IdentitiesFull { slot, generation });
        }
        self.dirty = true;
        Ok(())
    }

    /// Remove a member, keeping the others in their order (the lockstep wake order).
    pub fn remove_member(&mut self, slot: usize, generation: u32) {
        let m = &mut self.gens.members[slot];
        if !m.contains(&generation) {
            return;
        }
        let kept: Vec<u32> = m
            .iter()
            .copied()
            .filter(|g| *g != 0 && *g != generation)
            .collect();
        *m = [0; MAX_MEMBERS];
        m[..kept.len()].copy_from_slice(&kept);
        self.gens
            .retain_joins(|j| !(j.slot as usize == slot && j.generation == generation));
        self.dirty = true;
    }

    /// `to` in control of `slot` from `effective_ns` on (ensemble clock), `from` before.
    pub fn flip(&mut self, slot: usize, from: u32, to: u32, effective_ns: u64) {
        self.gens.active[slot] = to;
        self.gens.previous[slot] = from;
        self.gens.effective_ns[slot] = effective_ns;
        self.dirty = true;
    }

    /// `to` in control of `slot` at once (a fail-over, a restart with nobody in control).
    pub fn take_over(&mut self, slot: usize, to: u32) {
        self.flip(slot, to, to, 0);
    }

    /// Lockstep: generation `generation` of `slot` joins the clock at `join_ns`.
    pub fn announce_join(
        &mut self,
        slot: usize,
        generation: u32,
        join_ns: u64,
    ) -> Result<(), TableError> {
        if !self.gens.announce_join(slot, generation, join_ns) {
            return Err(TableError::JoinsFull { slot, generation });
        }
        self.dirty = true;
        Ok(())
    }

    /// Lockstep: forget joins of generations that have joined before `clock_ns` or are gone.
    pub fn expire_joins(&mut self, clock_ns: u64, alive: impl Fn(usize, u32) -> bool) {
        let before = self.gens.joins;
        let members = self.gens.members;
        self.gens.retain_joins(|j| {
            let (slot, g) = (j.slot as usize, j.generation);
            alive(slot, g) && !(members[slot].contains(&g) && clock_ns > j.join_ns)
        });
        if before != self.gens.joins {
            self.dirty = true;
        }
    }

    /// Lockstep: the clock may pass planned fault `k`.
    pub fn release_hold(&mut self, k: u32) {
        self.gens.holds_released = self.gens.holds_released.max(k + 1);
        self.dirty = true;
    }

    /// Lockstep: scheduled swap `k`'s new process has joined (or the swap is over).
    pub fn swap_joined(&mut self, k: u32) {
        self.gens.swaps_joined = self.gens.swaps_joined.max(k + 1);
        self.dirty = true;
    }

    /// Lockstep: scheduled swap `k` is settled (committed or aborted).
    pub fn swap_settled(&mut self, k: u32) {
        self.swap_joined(k);
        self.gens.swaps_settled = self.gens.swaps_settled.max(k + 1);
        self.dirty = true;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_new_generation_never_shares_its_residue_with_a_live_one() {
        assert_eq!(next_generation(3, &[1, 2]), 3);
        // 17 ≡ 1 (mod 16) and 18 ≡ 2: both taken by the live generations 1 and 2.
        assert_eq!(next_generation(17, &[1, 2]), 19);
        assert_eq!(next_generation(16, &[32]), 17);
        assert_eq!(next_generation(5, &[]), 5);
    }

    #[test]
    fn members_keep_their_order_when_one_leaves() {
        let ens = crate::ensemble::testing::default_ensemble();
        let mut t = Table::initial(&ens, &[]);
        let slot = ens.role("attitude").unwrap().0;
        t.add_member(slot, 5).unwrap();
        t.remove_member(slot, 1);
        assert_eq!(t.get().members[slot], [2, 5, 0, 0]);
        t.add_member(slot, 7).unwrap();
        t.add_member(slot, 8).unwrap();
        assert_eq!(
            t.add_member(slot, 9),
            Err(TableError::SlotFull {
                slot,
                generation: 9
            })
        );
        assert!(t.take_dirty().is_some());
        assert!(t.take_dirty().is_none());
    }
}
