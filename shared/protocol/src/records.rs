//! What the supervisor records and replies: swap and fail-over records (in the run's summary and
//! in `status --json`), the plant's report of each transition, and the control channel's replies.
//! Field names are contracts other tools read: add to them, never rename them.

use serde::{Deserialize, Serialize};

/// How a swap ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SwapResult {
    Committed,
    Aborted,
}

/// What a change of the generation in control did to the flight, measured by the plant
/// (filled in at the end of the run; null until then or when the plant saw no change).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct FlightEffect {
    /// Actuator periods with no valid rotor command at the plant within [−0.5 s, +2 s].
    pub missed_actuator_cycles: Option<u64>,
    /// Within 2 s after, against the mean error over the 0.5 s before, m.
    pub max_position_deviation_m: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_command_gap_ms: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hover_error_before_m: Option<f64>,
    /// Mission time the plant first used the new generation's output, s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seen_by_plant_s: Option<f64>,
    /// Whether the whole measuring window was flown.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub window_complete: Option<bool>,
}

impl FlightEffect {
    pub fn from_report(t: &TransitionReport) -> Self {
        Self {
            missed_actuator_cycles: Some(t.missed_actuator_cycles),
            max_position_deviation_m: Some(t.max_position_deviation_m),
            max_command_gap_ms: Some(t.max_command_gap_ms),
            hover_error_before_m: Some(t.hover_error_before_m),
            seen_by_plant_s: Some(t.effective_s),
            window_complete: Some(t.complete),
        }
    }
}

/// One hot swap of a role's controller (`"swaps"` of the summary and of `status --json`, and the
/// reply to `aerograsp swap`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SwapRecord {
    pub role: String,
    /// The `[[process]]` swapped; None when the swap could not even start.
    pub process: Option<String>,
    pub from_generation: Option<u32>,
    pub to_generation: Option<u32>,
    pub from_variant: Option<String>,
    pub to_variant: String,
    pub result: SwapResult,
    /// Why an aborted swap was aborted.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// Scheduled in the scenario (`scenario.swaps`) rather than asked for from the CLI.
    pub scheduled: bool,
    pub requested_s: f64,
    pub committed_s: Option<f64>,
    pub handover_ms: Option<f64>,
    /// Wall time from the request until the new process was ready, ms (a wall-clock
    /// measurement: not deterministic in lockstep).
    pub ready_ms: Option<f64>,
    /// Valid outputs the new process published on trial.
    pub trial_outputs: u32,
    #[serde(flatten)]
    pub effect: FlightEffect,
}

/// One fail-over of a role to its standby (`"failovers"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FailoverRecord {
    pub role: String,
    pub process: String,
    pub from_generation: u32,
    pub to_generation: u32,
    pub cause: String,
    pub requested_s: f64,
    pub committed_s: f64,
    pub handover_ms: f64,
    #[serde(flatten)]
    pub effect: FlightEffect,
}

/// A process lost, or not brought back, with the run going on without it (`"degradations"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DegradationRecord {
    pub process: String,
    /// Its kind's criticality (`essential`, `degradable`).
    pub criticality: String,
    /// What happened (`exited (killed by signal 9)`, `restart failed: ...`).
    pub reason: String,
    /// What the ensemble does without it.
    pub effect: String,
    /// Mission time, s.
    pub at_s: f64,
    /// Whether a restart is under way (false: it stays down).
    pub restarting: bool,
}

/// One change of the generation in control of a process slot, as the plant saw it
/// (plant-sim's `evaluation.json` `"transitions"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TransitionReport {
    pub slot: u32,
    pub from_generation: u32,
    pub to_generation: u32,
    /// Mission time the new generation's output took effect, s.
    pub effective_s: f64,
    /// Actuator periods with no valid command at the plant in [effective − 0.5 s,
    /// effective + 2 s].
    pub missed_actuator_cycles: u64,
    /// Longest time between two valid actuator commands in that window, ms.
    pub max_command_gap_ms: f64,
    /// max |e(t) − ē_before| over [effective, effective + 2 s], m.
    pub max_position_deviation_m: f64,
    /// |ē_before|, m.
    pub hover_error_before_m: f64,
    /// Whether the whole window was flown (false when the run ended before).
    pub complete: bool,
}

/// One process (one generation of one slot) in `status --json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProcessStatus {
    pub name: String,
    pub role: Option<String>,
    pub generation: u32,
    pub pid: u32,
    pub active: bool,
    /// active, standby, incoming, retiring.
    pub state: String,
    pub variant: Option<String>,
    pub ready: bool,
    pub rate_hz: f64,
    pub budget_us: f64,
    pub cycles: u64,
    pub deadline_misses: u64,
    pub overruns: u64,
    pub slips: u64,
    pub rejected_samples: u64,
    /// The input refusals by reason (`foreign_publisher`, `future_timestamp`,
    /// `sequence_regress`, `not_finite`, `out_of_range`, `stale`, `never_written`).
    #[serde(default)]
    pub rejects: std::collections::BTreeMap<String, u64>,
    pub max_wake_latency_us: f64,
    pub max_exec_us: f64,
    pub restarts: usize,
    pub uptime_s: f64,
    /// The last whole second of cycles (from the newest heartbeat): cycles per second
    /// measured, p99 wake-up latency and execution time (at most 12.5 % high; wake-up 0 in
    /// lockstep). 0 before the process's first second.
    #[serde(default)]
    pub measured_rate_hz: f64,
    #[serde(default)]
    pub wake_p99_us: f64,
    #[serde(default)]
    pub exec_p99_us: f64,
}

/// One role in `status --json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RoleStatus {
    pub process: String,
    /// The variant in control ("default" without one), None when nobody is.
    pub active: Option<String>,
    pub active_generation: Option<u32>,
    pub variants: Vec<String>,
    pub standby: Vec<u32>,
    pub swap_in_progress: bool,
    pub down: bool,
    pub restarts: usize,
}

/// `aerograsp status --json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StatusReport {
    pub ensemble: String,
    pub prefix: String,
    pub mode: String,
    pub mission_time_s: f64,
    pub processes: Vec<ProcessStatus>,
    pub roles: std::collections::BTreeMap<String, RoleStatus>,
    pub swaps: Vec<SwapRecord>,
    pub failovers: Vec<FailoverRecord>,
}

/// The supervisor's reply on the control channel (JSON text).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum ControlReply {
    Status(Box<StatusReport>),
    Swap(Box<SwapRecord>),
    Refused(Refusal),
    /// `{"result":"stopping"}`: the run is ending (a stop request); also any other plain
    /// acknowledgement (`{"result":"observing"}`), see [`ControlReply::ack`].
    Stopping(Ack),
}

/// A request accepted with nothing more to say.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Ack {
    pub result: String,
}

/// A request the supervisor would not act on (`{"result":"refused","reason":...}`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Refusal {
    /// Always "refused".
    pub result: String,
    pub reason: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub role: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub to_variant: Option<String>,
}

impl Refusal {
    pub fn new(reason: impl Into<String>, role: Option<&str>, to_variant: Option<&str>) -> Self {
        Self {
            result: "refused".into(),
            reason: reason.into(),
            role: role.map(str::to_string),
            to_variant: to_variant.map(str::to_string),
        }
    }
}

impl ControlReply {
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).unwrap_or_else(|e| {
            format!("{{\"result\":\"refused\",\"reason\":\"reply not serialisable: {e}\"}}")
        })
    }

    pub fn from_json(text: &str) -> Result<Self, serde_json::Error> {
        serde_json::from_str(text)
    }

    /// The result of a plain acknowledgement (`stopping`, `observing`), if this is one.
    pub fn ack(&self) -> Option<&str> {
        match self {
            ControlReply::Stopping(a) => Some(&a.result),
            _ => None,
        }
    }
}
