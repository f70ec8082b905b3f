//! Roles, `[[variant]]`s, scheduled swaps, `[swap]` and fail-over: what the supervisor needs to
//! replace a controller process while the vehicle flies. [`SWAPPABLE_ROLES`] is the one table of
//! the roles that can be swapped.

use std::collections::BTreeSet;

use serde::Deserialize;

use aerograsp_bus::Topic;
use aerograsp_samples::{AttitudeSetpoint, RotorCommand};

use crate::check::{self, require, NAME_HINT};
use crate::{Ensemble, FieldError, OnMiss, ServiceKind};

/// A role that can be swapped while flying and kept with a hot standby: the service that fills
/// it and the topic its output goes to (what a swap's trial outputs are judged on).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SwappableRole {
    /// The role's name in the shipped ensemble files (`role = "attitude"`). A file may call the
    /// role otherwise: the process's `service` picks the row.
    pub role: &'static str,
    /// The service that fills the role; it publishes a handover sample and tracks the active
    /// generation's.
    pub service: ServiceKind,
    /// The aerograsp_bus topic the service publishes its output on: one of
    /// `aerograsp_bus::CONTROLLER_OUTPUTS`, which the supervisor watches during a swap's trial.
    pub output_topic: &'static str,
}

/// Every swappable role, one row each: a new swappable role is a new row here (and its service;
/// a new output type also goes into `aerograsp_bus::topics`' `controller_outputs!`). The
/// supervisor's trial watches and the config checks are built from this table.
pub const SWAPPABLE_ROLES: &[SwappableRole] = &[
    SwappableRole {
        role: "attitude",
        service: ServiceKind::AttitudeCtl,
        output_topic: <RotorCommand as Topic>::NAME,
    },
    SwappableRole {
        role: "position",
        service: ServiceKind::PositionCtl,
        output_topic: <AttitudeSetpoint as Topic>::NAME,
    },
];

/// What losing a process of a kind does to the flight, and so what the supervisor does when
/// it dies and cannot come back.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Criticality {
    /// The run cannot go on without it: its death ends the run, named (plant-sim: the
    /// vehicle itself).
    Critical,
    /// No control without it: a hot standby takes over or it restarts while the plant's
    /// actuator fail-safe holds; if it cannot come back, the fail-safe lands the vehicle and
    /// the run goes on (the role is down).
    Essential,
    /// The vehicle flies on without it, degraded: the controllers ramp AF out (wind-observer),
    /// the arm holds its joints (arm-ctl); it is restarted, and if it cannot come back the run
    /// goes on degraded.
    Degradable,
}

impl Criticality {
    pub fn as_str(&self) -> &'static str {
        match self {
            Criticality::Critical => "critical",
            Criticality::Essential => "essential",
            Criticality::Degradable => "degradable",
        }
    }
}

impl ServiceKind {
    /// What losing a process of this kind means (an exhaustive match: a new kind must say).
    pub fn criticality(self) -> Criticality {
        match self {
            ServiceKind::PlantSim => Criticality::Critical,
            // The bridge carries the vehicle's sensors and setpoints: without it the autopilot
            // sees its setpoints stop and flies its own fail-safe.
            ServiceKind::StateEstimator
            | ServiceKind::PositionCtl
            | ServiceKind::AttitudeCtl
            | ServiceKind::MavlinkBridge => Criticality::Essential,
            // Without motion capture the estimator dead-reckons on the IMU and its gates refuse
            // what it cannot trust: the flight degrades, it does not end.
            ServiceKind::WindObserver | ServiceKind::ArmCtl | ServiceKind::MocapUdp => {
                Criticality::Degradable
            }
        }
    }

    /// Whether a process of this kind may keep a hot standby without a swappable role: the
    /// state estimator, whose estimate every controller reads (a restart would leave the
    /// vehicle to the fail-safe while a new filter converges). A standby runs the same filter
    /// on the same samples; consumers take only the generation in control.
    pub fn standby_without_role(self) -> bool {
        matches!(self, ServiceKind::StateEstimator)
    }
}

impl SwappableRole {
    /// The row of `service`: `None` if it cannot fill a swappable role.
    pub fn of_service(service: ServiceKind) -> Option<&'static SwappableRole> {
        SWAPPABLE_ROLES.iter().find(|r| r.service == service)
    }

    /// The row whose conventional name is `role`.
    pub fn named(role: &str) -> Option<&'static SwappableRole> {
        SWAPPABLE_ROLES.iter().find(|r| r.role == role)
    }
}

/// One interchangeable implementation of a role: a binary (built-in service or another
/// executable), its arguments, a gains file and AF on/off.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VariantConfig {
    /// Unique within its role; what `aerograsp swap ROLE --to NAME` names.
    pub name: String,
    /// The role (a `[[process]]`'s `role`) this variant can fill.
    pub role: String,
    /// One line for `aerograsp status`.
    #[serde(default)]
    pub description: String,
    /// Another executable run instead of the role's built-in service (it is given the same
    /// arguments as a built-in one: `--config … --process … --generation … --variant …`).
    #[serde(default)]
    pub command: Vec<String>,
    /// Gains file (relative to the ensemble file); default: the ensemble's.
    #[serde(default)]
    pub gains_file: Option<String>,
    /// Acceleration feedback on or off; default: the ensemble's `control.af`.
    #[serde(default)]
    pub af: Option<bool>,
    /// Fault injection, for testing the swap's abort and fail-over paths: never set on a
    /// vehicle.
    #[serde(default)]
    pub fault: Option<Fault>,
    /// Mission time from which the fault acts, s (default: from the start).
    #[serde(default)]
    pub fault_at_s: f64,
    /// Resolved gains file, loaded and checked with the ensemble.
    #[serde(skip)]
    pub gains: Option<aerograsp_hinf::GainsFile>,
}

/// Deliberate faults a variant can carry (the swap must refuse such a controller).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Fault {
    /// Every output sample carries NaN.
    NanOutput,
    /// Every cycle takes 1.5 periods (a controller that misses its deadlines).
    Overrun,
}

impl VariantConfig {
    /// The fault acting at mission time `t_s`, if any.
    pub fn fault_at(&self, t_s: f64) -> Option<Fault> {
        self.fault.filter(|_| t_s >= self.fault_at_s)
    }
}

/// A swap at a fixed mission time (reproducible in lockstep).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScheduledSwap {
    /// Mission time of the flip, s.
    pub at_s: f64,
    pub role: String,
    /// Variant name.
    pub to: String,
}

/// How swaps are run (`[swap]`).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SwapConfig {
    /// The new process must be ready (and have produced `trial_cycles` valid outputs) within
    /// this, or the swap is aborted and the old one keeps control.
    pub ready_timeout_s: f64,
    /// Valid outputs the new process must publish (while the old one is still in control)
    /// before the flip is committed.
    pub trial_cycles: u32,
    /// Real time: the flip takes effect this long after the commit is published, on the
    /// role's cycle grid, so that every consumer has read it before the boundary.
    pub commit_margin_ms: f64,
    /// The old process keeps running (ignored) this long after the flip, then is stopped.
    pub retire_after_ms: f64,
    /// Lockstep: the new process joins (tracks the old one's state) this long before `at_s`.
    pub lead_s: f64,
}

impl Default for SwapConfig {
    fn default() -> Self {
        Self {
            ready_timeout_s: 5.0,
            trial_cycles: 10,
            commit_margin_ms: 6.0,
            retire_after_ms: 200.0,
            lead_s: 0.1,
        }
    }
}

impl SwapConfig {
    fn validate(&self) -> Result<(), FieldError> {
        let max_ms = 1e3 * check::MAX_TIMEOUT_S;
        check::positive_at_most(
            "swap.ready_timeout_s",
            self.ready_timeout_s,
            check::MAX_TIMEOUT_S,
            " s",
        )?;
        check::positive_at_most(
            "swap.commit_margin_ms",
            self.commit_margin_ms,
            1000.0,
            " ms",
        )?;
        check::non_negative_at_most("swap.retire_after_ms", self.retire_after_ms, max_ms, " ms")?;
        check::positive_at_most("swap.lead_s", self.lead_s, 60.0, " s")?;
        require(self.trial_cycles != 0, "swap.trial_cycles", || {
            "must be at least 1".into()
        })
    }
}

/// At most this many `[[process]]` entries (the active-generation table's size).
pub const MAX_PROCESSES: usize = 16;

impl Ensemble {
    /// Roles, variants, scheduled swaps, `[swap]`, and each process's supervision settings.
    pub(crate) fn validate_roles(&self) -> Result<(), FieldError> {
        let n = self.processes.len();
        require(n <= MAX_PROCESSES, "process", || {
            format!("at most {MAX_PROCESSES} processes, got {n}")
        })?;
        let roles = self.validate_process_roles()?;
        self.validate_variants(&roles)?;
        self.validate_scheduled_swaps(&roles)?;
        self.swap.validate()?;
        self.validate_swap_lead()
    }

    /// Each process's supervision and role settings; the roles filled.
    fn validate_process_roles(&self) -> Result<BTreeSet<String>, FieldError> {
        let mut roles = BTreeSet::new();
        for (i, p) in self.processes.iter().enumerate() {
            let f = |k: &str| format!("process[{i}].{k}");
            p.supervision.validate(f)?;
            let fail_over = p.supervision.on_miss == OnMiss::FailOver;
            match &p.role {
                Some(r) => {
                    check::name(&f("role"), r, NAME_HINT)?;
                    require(roles.insert(r.clone()), &f("role"), || {
                        format!("role {r:?} is filled twice")
                    })?;
                    require(
                        SwappableRole::of_service(p.service).is_some(),
                        &f("role"),
                        || {
                            let services: Vec<&str> =
                                SWAPPABLE_ROLES.iter().map(|r| r.service.as_str()).collect();
                            format!(
                                "service {:?} cannot fill a swappable role (only {})",
                                p.service.as_str(),
                                services.join(", ")
                            )
                        },
                    )?;
                    for (key, v) in [
                        ("variant", &p.variant),
                        ("standby_variant", &p.standby_variant),
                    ] {
                        if let Some(v) = v {
                            require(self.variant(r, v).is_some(), &f(key), || {
                                format!("no [[variant]] {v:?} for role {r:?}")
                            })?;
                        }
                    }
                    require(
                        p.standby_variant.is_none() || p.standby,
                        &f("standby_variant"),
                        || "needs `standby = true`".into(),
                    )?;
                }
                None => {
                    require(
                        !p.standby || p.service.standby_without_role(),
                        &f("standby"),
                        || "a standby needs a role (or service = \"state-estimator\")".into(),
                    )?;
                    require(p.variant.is_none(), &f("variant"), || {
                        "a variant needs a role".into()
                    })?;
                    require(p.standby_variant.is_none(), &f("standby_variant"), || {
                        "a variant needs a role".into()
                    })?;
                    require(!fail_over, &f("on_miss"), || {
                        "fail-over needs a role with a standby".into()
                    })?;
                }
            }
            require(!fail_over || p.standby, &f("on_miss"), || {
                "fail-over needs `standby = true`".into()
            })?;
        }
        Ok(roles)
    }

    fn validate_variants(&self, roles: &BTreeSet<String>) -> Result<(), FieldError> {
        let has_observer = self
            .processes
            .iter()
            .any(|p| p.service == ServiceKind::WindObserver);
        let mut seen = BTreeSet::new();
        for (i, v) in self.variants.iter().enumerate() {
            let f = |k: &str| format!("variant[{i}].{k}");
            check::name(&f("name"), &v.name, NAME_HINT)?;
            require(roles.contains(&v.role), &f("role"), || {
                format!("no [[process]] fills role {:?}", v.role)
            })?;
            require(
                seen.insert((v.role.clone(), v.name.clone())),
                &f("name"),
                || format!("duplicate variant {:?} of role {:?}", v.name, v.role),
            )?;
            require(v.af != Some(true) || has_observer, &f("af"), || {
                "acceleration feedback needs a wind-observer process".into()
            })?;
            check::non_negative(&f("fault_at_s"), v.fault_at_s)?;
            require(
                !v.command.first().is_some_and(|c| c.is_empty()),
                &f("command"),
                || "empty program name".into(),
            )?;
        }
        Ok(())
    }

    fn validate_scheduled_swaps(&self, roles: &BTreeSet<String>) -> Result<(), FieldError> {
        let mut last = 0.0;
        for (i, s) in self.scenario.swaps.iter().enumerate() {
            let f = |k: &str| format!("scenario.swaps[{i}].{k}");
            check::positive(&f("at_s"), s.at_s)?;
            require(s.at_s > last, &f("at_s"), || {
                "swaps must be in increasing time order".into()
            })?;
            let lead_s = self.swap.lead_s;
            if i > 0 && s.at_s - last < 4.0 * lead_s {
                return Err(FieldError::new(
                    f("at_s"),
                    format!("less than 4 × swap.lead_s ({lead_s} s) after the previous swap"),
                ));
            }
            last = s.at_s;
            require(roles.contains(&s.role), &f("role"), || {
                format!("no [[process]] fills role {:?}", s.role)
            })?;
            require(self.variant(&s.role, &s.to).is_some(), &f("to"), || {
                format!("no [[variant]] {:?} for role {:?}", s.to, s.role)
            })?;
        }
        Ok(())
    }

    /// Lockstep: the trial runs between the join and the flip tick, `lead_s` long.
    fn validate_swap_lead(&self) -> Result<(), FieldError> {
        let w = &self.swap;
        for s in &self.scenario.swaps {
            if let Some((_, p)) = self.role(&s.role) {
                let rate_hz = p.timing.rate_hz;
                let cycles = (w.lead_s * rate_hz).floor() as u32;
                require(cycles >= w.trial_cycles, "swap.lead_s", || {
                    format!(
                        "{} s is only {cycles} cycles of role {:?} at {rate_hz} Hz; a trial needs swap.trial_cycles = {}",
                        w.lead_s, s.role, w.trial_cycles
                    )
                })?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::TRIGGER_TOPICS;

    #[test]
    fn only_the_plant_is_critical() {
        for kind in ServiceKind::ALL {
            assert_eq!(
                kind.criticality() == Criticality::Critical,
                kind == ServiceKind::PlantSim,
                "{kind:?}"
            );
        }
        assert_eq!(
            ServiceKind::WindObserver.criticality(),
            Criticality::Degradable
        );
        assert_eq!(ServiceKind::ArmCtl.criticality(), Criticality::Degradable);
    }

    #[test]
    fn the_role_table_has_one_row_per_role_and_service() {
        assert_eq!(
            SwappableRole::of_service(ServiceKind::AttitudeCtl).map(|r| (r.role, r.output_topic)),
            Some(("attitude", "rotor_command"))
        );
        assert_eq!(
            SwappableRole::named("position").map(|r| (r.service, r.output_topic)),
            Some((ServiceKind::PositionCtl, "attitude_setpoint"))
        );
        for kind in ServiceKind::ALL {
            let swappable = matches!(kind, ServiceKind::AttitudeCtl | ServiceKind::PositionCtl);
            assert_eq!(
                SwappableRole::of_service(kind).is_some(),
                swappable,
                "{kind:?}"
            );
        }
        for (i, row) in SWAPPABLE_ROLES.iter().enumerate() {
            assert!(aerograsp_bus::name_ok(row.role), "{row:?}");
            assert!(TRIGGER_TOPICS.contains(&row.output_topic), "{row:?}");
            assert!(
                aerograsp_bus::CONTROLLER_OUTPUTS.contains(&row.output_topic),
                "{row:?}: the supervisor could not watch its trial outputs"
            );
            for other in &SWAPPABLE_ROLES[i + 1..] {
                assert!(
                    other.role != row.role && other.service != row.service,
                    "{row:?}"
                );
                assert!(other.output_topic != row.output_topic, "{row:?}");
            }
        }
    }
}
