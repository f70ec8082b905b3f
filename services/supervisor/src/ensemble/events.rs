//! What the supervisor decided or saw, returned by each pass instead of printed there: the run
//! loop prints each as one line (and answers control calls).

use aerograsp_protocol::{ControlReply, FailoverRecord, SwapRecord};

/// A pending control-channel call, answered by an [`Event::Reply`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct CallId(pub u64);

#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// A swap's new generation is starting beside the one in control.
    SwapStarted {
        role: String,
        variant: String,
        from: u32,
        to: u32,
    },
    SwapCommitted(Box<SwapRecord>),
    SwapAborted(Box<SwapRecord>),
    /// A swap asked for could not begin.
    SwapRefused {
        reason: String,
    },
    FailedOver(Box<FailoverRecord>),
    StandbyExited {
        what: String,
    },
    Restarted {
        name: String,
        generation: u32,
        part: &'static str,
    },
    /// A restarted process is ready and listed: the slot is whole again.
    Rejoined {
        name: String,
        generation: u32,
        part: &'static str,
        /// Lockstep: the tick it joined the clock at.
        at_s: Option<f64>,
    },
    /// `max_restarts` within `restart_window_s` reached.
    RestartsExhausted {
        name: String,
        max_restarts: u32,
        window_s: f64,
        /// Nobody else is alive in its slot: restarted anyway, after this many seconds (the
        /// longest back-off).
        anyway_after_s: Option<f64>,
    },
    /// An active process died with no standby; it is being restarted meanwhile.
    RestartingWithoutStandby {
        what: String,
    },
    /// An active process died with no standby and no restart: its role is down.
    RoleDown {
        what: String,
        role: String,
    },
    /// The deadline policy killed an active process.
    DeadlineKill {
        why: String,
    },
    /// A watchdog found a process hung, silent or publishing invalid outputs: it is killed
    /// (after the fail-over when a healthy standby took over).
    WatchdogKill {
        why: String,
    },
    /// A process that is not critical is lost (or could not be restarted): the run goes on
    /// without it, degraded.
    Degraded(Box<aerograsp_protocol::DegradationRecord>),
    /// A planned fault (`--kill-at`) was carried out.
    InjectedFault {
        name: String,
        generation: u32,
        pid: u32,
        at_s: f64,
        action: super::recovery::FaultAction,
    },
    /// A retired process did not exit in time and was killed.
    Lingered {
        name: String,
        generation: u32,
    },
    /// A process did not stop within the shutdown timeout and was killed.
    DidNotStop {
        name: String,
        generation: u32,
    },
    /// A process that is not of the ensemble was found attached to its services (census.rs).
    Intruder(Box<super::census::IntruderRecord>),
    /// A process died and nothing can stand in for it: the run ends.
    Fatal(String),
    Warning(String),
    /// Answer to a control call.
    Reply {
        call: CallId,
        reply: ControlReply,
    },
}

impl Event {
    /// The mission time the event itself names, where it is not the moment it was seen (a
    /// planned fault's tick, a lockstep restart's join tick): what the journal records.
    pub fn mission_s(&self) -> Option<f64> {
        match self {
            Event::InjectedFault { at_s, .. } => Some(*at_s),
            Event::Rejoined { at_s, .. } => *at_s,
            _ => None,
        }
    }
}

impl std::fmt::Display for Event {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Event::SwapStarted { role, variant, from, to } => write!(
                f,
                "swap of role {role:?}: generation {to} ({variant}) starting beside generation {from}"
            ),
            Event::SwapCommitted(r) => write!(
                f,
                "swap of role {:?} committed: generation {} ({}) in control from t = {:.3} s",
                r.role,
                r.to_generation.unwrap_or(0),
                r.to_variant,
                r.committed_s.unwrap_or(f64::NAN)
            ),
            Event::SwapAborted(r) => write!(
                f,
                "swap of role {:?} to {:?} ABORTED: {}; generation {} stays in control",
                r.role,
                r.to_variant,
                r.reason.as_deref().unwrap_or("?"),
                r.from_generation.map(|g| g.to_string()).unwrap_or("-".into())
            ),
            Event::SwapRefused { reason } => write!(f, "swap request refused: {reason}"),
            Event::FailedOver(r) if r.role.is_empty() => write!(
                f,
                "{}; standby generation {} took over",
                r.cause, r.to_generation
            ),
            Event::FailedOver(r) => write!(
                f,
                "{}; standby generation {} took over role {:?}",
                r.cause, r.to_generation, r.role
            ),
            Event::StandbyExited { what } => write!(f, "standby {what}"),
            Event::Restarted { name, generation, part } => {
                write!(f, "restarted {name} as generation {generation} ({part})")
            }
            Event::Rejoined { name, generation, part, .. } => {
                write!(f, "{name} generation {generation} is ready and listed again ({part})")
            }
            Event::RestartsExhausted {
                name,
                max_restarts,
                window_s,
                anyway_after_s: None,
            } => write!(
                f,
                "{name} restarted {max_restarts} times within {window_s} s: not restarting it again (the one in control flies on)"
            ),
            Event::RestartsExhausted {
                name,
                max_restarts,
                window_s,
                anyway_after_s: Some(after),
            } => write!(
                f,
                "{name} restarted {max_restarts} times within {window_s} s, but nothing else holds its slot: restarting it anyway in {after} s (restart_delay_max_s)"
            ),
            Event::RestartingWithoutStandby { what } => write!(
                f,
                "{what}; no standby: restarting it (the plant's fail-safe holds meanwhile)"
            ),
            Event::RoleDown { what, role } => write!(
                f,
                "{what}; no standby and no restart: the role {role:?} is down, the plant's actuator fail-safe is in control"
            ),
            Event::DeadlineKill { why } => write!(f, "{why}: failing over"),
            Event::WatchdogKill { why } => write!(f, "watchdog: {why}; killing it"),
            Event::Degraded(d) => write!(
                f,
                "{} ({}) {}: {}; the run goes on degraded",
                d.process, d.criticality, d.reason, d.effect
            ),
            Event::InjectedFault { name, generation, pid, at_s, action } => {
                use super::recovery::FaultAction;
                let what = match action {
                    FaultAction::Kill => "--kill-at: SIGKILL".to_string(),
                    FaultAction::Term => "--fault-at: SIGTERM".to_string(),
                    FaultAction::Hang { ms } => format!("--fault-at: SIGSTOP for {ms} ms"),
                };
                write!(f, "{what} to {name} (generation {generation}, pid {pid}) at t = {at_s:.3} s")
            }
            Event::Lingered { name, generation } => write!(
                f,
                "{name} (generation {generation}) did not exit after being retired; killing it"
            ),
            Event::DidNotStop { name, generation } => write!(
                f,
                "{name} (generation {generation}) did not stop within the shutdown timeout; killed it"
            ),
            Event::Intruder(r) => {
                let shown: Vec<&str> = r.services.iter().take(3).map(String::as_str).collect();
                write!(
                    f,
                    "a process not of the ensemble is attached to {} of its services ({}{}): pid {} `{}` {}",
                    r.services.len(),
                    shown.join(", "),
                    if r.services.len() > 3 { ", ..." } else { "" },
                    r.pid,
                    r.command,
                    match &r.spared {
                        None => "killed, its ports freed".to_string(),
                        Some(why) => format!("left running ({why})"),
                    }
                )
            }
            Event::Fatal(what) => write!(f, "{what}; stopping the ensemble"),
            Event::Warning(w) => write!(f, "warning: {w}"),
            Event::Reply { call, .. } => write!(f, "reply to control call {}", call.0),
        }
    }
}
