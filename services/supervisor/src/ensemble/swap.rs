//! Hot swap (DESIGN.md "Supervisor"): spawn the new generation first; it tracks the active
//! one's handover while its own output is ignored; once it has produced `swap.trial_cycles`
//! valid outputs the table flips at one cycle boundary (`effective_ns`), so every consumer
//! switches at the same instant; the old generation then leaves the members and exits by
//! itself. A new generation that exits, is not ready in time, or publishes invalid output is
//! killed and the old one never stops being in control.
//!
//! Scheduled swaps in lockstep are deterministic: the clock waits at the join tick until the
//! new generation is a member and at the flip tick until the swap is settled; the old
//! generation (and a standby being replaced) leaves at the flip, and a replacement standby is
//! announced to join at the flip tick.

use aerograsp_config::Mode;
use aerograsp_protocol::{ControlReply, FlightEffect, SwapRecord, SwapResult};
use aerograsp_samples::Reject;

use super::events::{CallId, Event};
use super::members::{Children, Part, SpawnError};
use super::supervisor::Supervisor;

/// Why a swap could not begin.
#[derive(Debug, thiserror::Error)]
pub enum SwapError {
    #[error("no role {role:?} in this ensemble (roles: {roles})")]
    NoRole { role: String, roles: String },
    #[error("no variant {variant:?} of role {role:?} (variants: {variants})")]
    NoVariant {
        role: String,
        variant: String,
        variants: String,
    },
    #[error("a swap of role {role:?} is already in progress")]
    InProgress { role: String },
    #[error("role {role:?} has no process in control to swap from")]
    NoneInControl { role: String },
    #[error(transparent)]
    Spawn(#[from] SpawnError),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum SwapPhase {
    Starting,
    Committed,
}

/// One swap in progress.
#[derive(Debug)]
pub(crate) struct SwapOp {
    pub role: String,
    pub slot: usize,
    pub from: u32,
    pub to: u32,
    pub from_variant: Option<String>,
    pub to_variant: String,
    /// Ensemble clock of the request.
    pub requested_ns: u64,
    pub requested_wall_ns: u64,
    pub call: Option<CallId>,
    /// Index into the scenario's swaps (lockstep: the clock waits for it).
    pub scheduled: Option<usize>,
    pub joined: bool,
    pub phase: SwapPhase,
    pub valid_outputs: u32,
    pub invalid: Option<String>,
    pub effective_ns: u64,
    pub ready_ms: Option<f64>,
}

impl SwapOp {
    pub fn on_trial(&self) -> bool {
        self.phase == SwapPhase::Starting
    }

    pub fn judge(&mut self, verdict: Result<(), Reject>) {
        match verdict {
            Ok(()) => self.valid_outputs += 1,
            Err(r) => {
                if self.invalid.is_none() {
                    self.invalid = Some(format!("published an invalid output ({r:?})"));
                }
            }
        }
    }
}

impl<C: Children> Supervisor<C> {
    /// A swap asked for on the control channel: started, or refused with a reply.
    pub fn request_swap(&mut self, role: &str, variant: &str, call: Option<CallId>, wall_ns: u64) {
        if let Err(e) = self.start_swap(role, variant, call, None, wall_ns) {
            let reason = e.to_string();
            self.event(Event::SwapRefused {
                reason: reason.clone(),
            });
            if let Some(call) = call {
                let reply = ControlReply::Refused(aerograsp_protocol::Refusal::new(
                    reason,
                    Some(role),
                    Some(variant),
                ));
                self.event(Event::Reply { call, reply });
            }
        }
    }

    /// Start a swap of `role` to `variant`.
    pub(crate) fn start_swap(
        &mut self,
        role: &str,
        variant: &str,
        call: Option<CallId>,
        scheduled: Option<usize>,
        wall_ns: u64,
    ) -> Result<(), SwapError> {
        let Some((slot, _)) = self.ens.role(role) else {
            let roles: Vec<String> = self
                .ens
                .processes
                .iter()
                .filter_map(|p| p.role.clone())
                .collect();
            return Err(SwapError::NoRole {
                role: role.into(),
                roles: roles.join(", "),
            });
        };
        if self.ens.variant(role, variant).is_none() {
            let names: Vec<&str> = self
                .ens
                .variants_of(role)
                .map(|v| v.name.as_str())
                .collect();
            return Err(SwapError::NoVariant {
                role: role.into(),
                variant: variant.into(),
                variants: names.join(", "),
            });
        }
        if self.swaps.iter().any(|o| o.slot == slot) {
            return Err(SwapError::InProgress { role: role.into() });
        }
        let Some(active) = self.active_of(slot) else {
            return Err(SwapError::NoneInControl { role: role.into() });
        };
        let from = active.generation;
        let from_variant = active.variant.clone();
        let to = self.take_generation(slot);
        self.spawn(slot, to, Some(variant.to_string()), Part::Incoming, wall_ns)?;
        let requested_ns = match (self.mode, scheduled) {
            (Mode::Lockstep, Some(k)) => self.schedule_ticks[k].0,
            _ => self.clock_ns(wall_ns),
        };
        self.event(Event::SwapStarted {
            role: role.into(),
            variant: variant.into(),
            from,
            to,
        });
        self.swaps.push(SwapOp {
            role: role.to_string(),
            slot,
            from,
            to,
            from_variant,
            to_variant: variant.to_string(),
            requested_ns,
            requested_wall_ns: wall_ns,
            call,
            scheduled,
            joined: self.mode == Mode::Realtime,
            phase: SwapPhase::Starting,
            valid_outputs: 0,
            invalid: None,
            effective_ns: 0,
            ready_ms: None,
        });
        Ok(())
    }

    /// The scenario's swaps: lockstep starts the next one as soon as the previous settled (the
    /// clock waits at its ticks); real time starts each one second before its time.
    pub(crate) fn start_scheduled_swaps(&mut self, wall_ns: u64) {
        let Some(s) = self.ens.scenario.swaps.get(self.next_scheduled).cloned() else {
            return;
        };
        let k = self.next_scheduled;
        let due = match self.mode {
            Mode::Lockstep => !self.swaps.iter().any(|o| o.scheduled.is_some()),
            Mode::Realtime => {
                self.epoch_ns > 0
                    && self.mission_s(wall_ns) >= s.at_s - 1.0
                    && !self.swaps.iter().any(|o| o.role == s.role)
            }
        };
        if !due {
            return;
        }
        self.next_scheduled += 1;
        if let Err(e) = self.start_swap(&s.role, &s.to, None, Some(k), wall_ns) {
            let reason = format!("scheduled swap {k} at {} s not started: {e}", s.at_s);
            let record = SwapRecord {
                role: s.role.clone(),
                process: None,
                from_generation: None,
                to_generation: None,
                from_variant: None,
                to_variant: s.to.clone(),
                result: SwapResult::Aborted,
                reason: Some(e.to_string()),
                scheduled: true,
                requested_s: s.at_s,
                committed_s: None,
                handover_ms: None,
                ready_ms: None,
                trial_outputs: 0,
                effect: FlightEffect::default(),
            };
            self.swap_records.push(record);
            self.event(Event::Warning(reason));
            self.degraded = true;
            if self.mode == Mode::Lockstep {
                self.table.swap_settled(k as u32);
            }
        }
    }

    pub(crate) fn advance_swaps(&mut self, wall_ns: u64) {
        let mut k = 0;
        while k < self.swaps.len() {
            let before = self.swaps.len();
            self.advance_swap(k, wall_ns);
            if self.swaps.len() == before {
                k += 1;
            }
        }
    }

    fn advance_swap(&mut self, k: usize, wall_ns: u64) {
        let now = self.clock_ns(wall_ns);
        let timeout_ns = (self.ens.swap.ready_timeout_s * 1e9) as u64;
        let op = &self.swaps[k];
        let (slot, to, from) = (op.slot, op.to, op.from);
        let member_ready = self
            .member_index(slot, to)
            .is_some_and(|i| self.members[i].ready && self.members[i].alive());
        let waited_ns = wall_ns.saturating_sub(op.requested_wall_ns);
        let not_ready = || {
            format!(
                "the new process was not ready within {} s",
                self.ens.swap.ready_timeout_s
            )
        };
        match op.phase {
            SwapPhase::Starting => {
                if let Some(why) = op.invalid.clone() {
                    return self.abort_swap(k, &why, wall_ns);
                }
                if member_ready && op.ready_ms.is_none() {
                    self.swaps[k].ready_ms = Some(waited_ns as f64 * 1e-6);
                }
                let op = &self.swaps[k];
                match (self.mode, op.scheduled) {
                    (Mode::Lockstep, Some(idx)) => {
                        let (join_ns, flip_ns) = self.schedule_ticks[idx];
                        let plant = self.plant_clock_ns();
                        if !op.joined {
                            if waited_ns > timeout_ns && !member_ready {
                                let why = not_ready();
                                return self.abort_swap(k, &why, wall_ns);
                            }
                            // Join only while the clock waits at the join tick: deterministic.
                            if member_ready && plant >= join_ns {
                                self.swaps[k].joined = true;
                                if let Some(i) = self.member_index(slot, to) {
                                    self.members[i].in_table = true;
                                }
                                self.add_table_member(slot, to);
                                self.table.swap_joined(idx as u32);
                            }
                        } else if plant >= flip_ns {
                            // The clock waits at the flip tick: every trial output is in.
                            if let Some(why) = op.invalid.clone() {
                                return self.abort_swap(k, &why, wall_ns);
                            }
                            if op.valid_outputs < self.ens.swap.trial_cycles {
                                let why = format!(
                                    "only {} valid outputs (of {} required) before the flip",
                                    op.valid_outputs, self.ens.swap.trial_cycles
                                );
                                return self.abort_swap(k, &why, wall_ns);
                            }
                            self.commit(k, flip_ns, wall_ns);
                            self.table.swap_settled(idx as u32);
                        }
                    }
                    _ => {
                        if waited_ns > timeout_ns {
                            let why = if member_ready {
                                format!(
                                    "only {} valid outputs (of {}) within {} s",
                                    op.valid_outputs,
                                    self.ens.swap.trial_cycles,
                                    self.ens.swap.ready_timeout_s
                                )
                            } else {
                                not_ready()
                            };
                            return self.abort_swap(k, &why, wall_ns);
                        }
                        let at_ok = match op.scheduled {
                            Some(idx) => {
                                self.mission_s(now) >= self.ens.scenario.swaps[idx].at_s - 0.01
                            }
                            None => true,
                        };
                        if member_ready && op.valid_outputs >= self.ens.swap.trial_cycles && at_ok {
                            // The flip lands a margin ahead, so every consumer has read it.
                            let margin = (self.ens.swap.commit_margin_ms * 1e6) as u64;
                            self.commit(k, now + margin, wall_ns);
                        }
                    }
                }
            }
            SwapPhase::Committed => {
                let retire_ns = op.effective_ns + (self.ens.swap.retire_after_ms * 1e6) as u64;
                if now >= retire_ns {
                    self.retire(slot, from, wall_ns);
                    self.swaps.remove(k);
                }
            }
        }
    }

    /// Flip `slot` to the swap's new generation at `effective_ns`.
    fn commit(&mut self, k: usize, effective_ns: u64, wall_ns: u64) {
        let (slot, from, to) = (self.swaps[k].slot, self.swaps[k].from, self.swaps[k].to);
        self.table.flip(slot, from, to, effective_ns);
        if let Some(i) = self.member_index(slot, to) {
            self.members[i].part = Part::Active;
        }
        if let Some(i) = self.member_index(slot, from) {
            // Still running until retired, but no longer in control.
            self.members[i].part = Part::Retiring;
        }
        let variant = self.swaps[k].to_variant.clone();
        self.slots[slot].variant = Some(variant.clone());
        let requested_s = self.mission_s(self.swaps[k].requested_ns);
        let committed_s = self.mission_s(effective_ns);
        let op = &mut self.swaps[k];
        op.phase = SwapPhase::Committed;
        op.effective_ns = effective_ns;
        let record = SwapRecord {
            role: op.role.clone(),
            process: Some(self.ens.processes[slot].name.clone()),
            from_generation: Some(from),
            to_generation: Some(to),
            from_variant: op.from_variant.clone(),
            to_variant: op.to_variant.clone(),
            result: SwapResult::Committed,
            reason: None,
            scheduled: op.scheduled.is_some(),
            requested_s,
            committed_s: Some(committed_s),
            handover_ms: Some(effective_ns.saturating_sub(op.requested_ns) as f64 * 1e-6),
            ready_ms: op.ready_ms,
            trial_outputs: op.valid_outputs,
            effect: FlightEffect::default(),
        };
        let (call, scheduled) = (op.call.take(), op.scheduled);
        if let Some(call) = call {
            let reply = ControlReply::Swap(Box::new(record.clone()));
            self.event(Event::Reply { call, reply });
        }
        self.swap_records.push(record.clone());
        self.event(Event::SwapCommitted(Box::new(record)));
        let lockstep_scheduled = self.mode == Mode::Lockstep && scheduled.is_some();
        if lockstep_scheduled {
            // The clock waits at the flip: the old generation leaves here, deterministically.
            self.retire(slot, from, wall_ns);
            self.swaps.remove(k);
        }
        // A standby of the old variant is replaced by one of the new (unless it is a fixed
        // fallback controller).
        if self.ens.processes[slot].standby && self.ens.processes[slot].standby_variant.is_none() {
            let old_standbys: Vec<u32> = self
                .members
                .iter()
                .filter(|m| m.slot == slot && m.part == Part::Standby && m.alive())
                .map(|m| m.generation)
                .collect();
            for g in old_standbys {
                self.retire(slot, g, wall_ns);
            }
            let g = self.take_generation(slot);
            match self.spawn(slot, g, Some(variant), Part::Standby, wall_ns) {
                Ok(()) if lockstep_scheduled => {
                    if let Err(e) = self.table.announce_join(slot, g, effective_ns) {
                        self.event(Event::Warning(e.to_string()));
                    }
                }
                Ok(()) => {}
                Err(e) => {
                    self.degraded = true;
                    self.event(Event::Warning(format!("{e}; the role has no standby now")));
                }
            }
        }
    }

    /// Tell generation `generation` of `slot` to go: it leaves the members and exits by itself.
    pub(crate) fn retire(&mut self, slot: usize, generation: u32, wall_ns: u64) {
        if let Some(i) = self.member_index(slot, generation) {
            let m = &mut self.members[i];
            if m.alive() {
                m.part = Part::Retiring;
                m.stop_sent_ns = Some(wall_ns);
            }
        }
        self.table.remove_member(slot, generation);
    }

    pub(crate) fn abort_swap(&mut self, k: usize, why: &str, wall_ns: u64) {
        let op = self.swaps.remove(k);
        if let Some(i) = self.member_index(op.slot, op.to) {
            if self.members[i].alive() {
                self.children.kill(op.slot, op.to);
            }
            let m = &mut self.members[i];
            if m.part != Part::Exited {
                m.part = Part::Retiring;
            }
        }
        self.table.remove_member(op.slot, op.to);
        if let (Mode::Lockstep, Some(idx)) = (self.mode, op.scheduled) {
            self.table.swap_settled(idx as u32);
        }
        self.degraded |= op.scheduled.is_some();
        let record = SwapRecord {
            role: op.role.clone(),
            process: Some(self.ens.processes[op.slot].name.clone()),
            from_generation: Some(op.from),
            to_generation: Some(op.to),
            from_variant: op.from_variant.clone(),
            to_variant: op.to_variant.clone(),
            result: SwapResult::Aborted,
            reason: Some(why.to_string()),
            scheduled: op.scheduled.is_some(),
            requested_s: self.mission_s(op.requested_ns),
            committed_s: None,
            handover_ms: None,
            ready_ms: op.ready_ms,
            trial_outputs: op.valid_outputs,
            effect: FlightEffect::default(),
        };
        let _ = wall_ns;
        if let Some(call) = op.call {
            let reply = ControlReply::Swap(Box::new(record.clone()));
            self.event(Event::Reply { call, reply });
        }
        self.swap_records.push(record.clone());
        self.event(Event::SwapAborted(Box::new(record)));
    }
}
