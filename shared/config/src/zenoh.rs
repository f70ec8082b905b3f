//! `[zenoh]`: the ground link. With this section the supervisor starts `aerograsp zenoh-bridge`
//! beside the ensemble (an observer, off the real-time path), which publishes the chosen topics
//! on `aerograsp/<prefix>/<topic>` in JSON and answers `status` and token-checked `swap`
//! queries, so a ground station on another machine can watch and steer the flight.

use std::collections::BTreeMap;

use aerograsp_bus::Topic;
use aerograsp_samples::*;
use serde::Deserialize;

use crate::check::{self, require};
use crate::FieldError;

/// What the bridge publishes that is not a bus topic: the supervisor's status (with per-topic
/// rates) every `status_period_s`, each new swap and fail-over record, the run's summary at
/// the end.
pub const ZENOH_EVENT_TOPICS: &[&str] = &["status", "swaps", "failovers", "summary"];

/// The bus topics the bridge can stream (the flight's samples; not the supervisor's own).
pub fn zenoh_sample_topics() -> [&'static str; 11] {
    [
        ImuSample::NAME,
        MocapPose::NAME,
        JointState::NAME,
        GroundTruth::NAME,
        VehicleState::NAME,
        AttitudeSetpoint::NAME,
        RotorCommand::NAME,
        JointCommand::NAME,
        TargetPose::NAME,
        ArmStatus::NAME,
        DisturbanceEstimate::NAME,
    ]
}

/// The rate a streamed bus topic gets when `rate_hz` does not name it, Hz.
pub const ZENOH_DEFAULT_RATE_HZ: f64 = 50.0;
/// No topic is streamed faster (a JSON sample per ms is already a few hundred kB/s).
pub const ZENOH_MAX_RATE_HZ: f64 = 1000.0;

/// `[zenoh]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ZenohConfig {
    /// Where the bridge listens (a Zenoh endpoint, `tcp/HOST:PORT`): ground stations connect
    /// here (`aerograsp status --zenoh tcp/VEHICLE:7447`).
    pub endpoint: String,
    /// Zenoh routers or peers the bridge connects to as well (e.g. `tcp/192.168.1.10:7447`).
    pub connect: Vec<String>,
    /// What is published: any of `status`, `swaps`, `failovers`, `summary` and the flight's bus
    /// topics (`vehicle_state`, `imu`, `attitude_setpoint`, ...).
    pub topics: Vec<String>,
    /// Per bus topic, the most samples a second published (the newest at each slot; the rest
    /// are skipped, counted); a topic not named here gets 50 Hz.
    pub rate_hz: BTreeMap<String, f64>,
    /// How often the status is published, s.
    pub status_period_s: f64,
    /// Whether `swap` queries are answered at all (`false`: refused, whatever the token).
    pub allow_swap: bool,
    /// A file holding the swap token (hex, at least 32 digits), so a ground station can know
    /// it before the run; empty: the run's own control token (RUN_DIR/control.token).
    pub token_file: String,
}

impl Default for ZenohConfig {
    fn default() -> Self {
        Self {
            endpoint: "tcp/127.0.0.1:7447".into(),
            connect: Vec::new(),
            topics: ["status", "vehicle_state", "swaps", "failovers", "summary"]
                .map(String::from)
                .to_vec(),
            // Empty: every listed topic gets ZENOH_DEFAULT_RATE_HZ (a default entry here would
            // be refused for a file that does not list vehicle_state).
            rate_hz: BTreeMap::new(),
            status_period_s: 0.5,
            allow_swap: true,
            token_file: String::new(),
        }
    }
}

/// Whether `e` is an endpoint the bridge can use: `tcp/HOST:PORT` (only TCP is built in).
pub fn zenoh_endpoint_ok(e: &str) -> Result<(), String> {
    let Some(rest) = e.strip_prefix("tcp/") else {
        return Err(format!(
            "{e:?} is not tcp/HOST:PORT (only TCP is built in: no udp/, quic/, tls/ or ws/)"
        ));
    };
    let (host, port) = rest
        .rsplit_once(':')
        .ok_or_else(|| format!("{e:?} has no :PORT"))?;
    if host.is_empty() {
        return Err(format!("{e:?} has no host"));
    }
    port.parse::<u16>()
        .map_err(|_| format!("{e:?}: {port:?} is not a port"))?;
    Ok(())
}

impl ZenohConfig {
    /// The bus topics streamed, each with its rate, Hz.
    pub fn streams(&self) -> Vec<(String, f64)> {
        let samples = zenoh_sample_topics();
        self.topics
            .iter()
            .filter(|t| samples.contains(&t.as_str()))
            .map(|t| {
                let hz = self
                    .rate_hz
                    .get(t)
                    .copied()
                    .unwrap_or(ZENOH_DEFAULT_RATE_HZ);
                (t.clone(), hz)
            })
            .collect()
    }

    /// Whether `topic` (an event topic: status, swaps, ...) is published.
    pub fn publishes(&self, topic: &str) -> bool {
        self.topics.iter().any(|t| t == topic)
    }

    /// Whether the bridge is reachable from this machine only: it listens on loopback and
    /// connects to nothing.
    pub fn loopback_only(&self) -> bool {
        let host = self
            .endpoint
            .strip_prefix("tcp/")
            .and_then(|r| r.rsplit_once(':'))
            .map(|(h, _)| h.trim_start_matches('[').trim_end_matches(']'));
        let loopback = match host {
            Some("localhost") => true,
            Some(h) => h
                .parse::<std::net::IpAddr>()
                .is_ok_and(|ip| ip.is_loopback()),
            None => false,
        };
        loopback && self.connect.is_empty()
    }

    /// The section's rules (also applied to `zenoh-bridge --endpoint`).
    pub fn validate(&self) -> Result<(), FieldError> {
        zenoh_endpoint_ok(&self.endpoint).map_err(|m| FieldError::new("zenoh.endpoint", m))?;
        for (i, c) in self.connect.iter().enumerate() {
            zenoh_endpoint_ok(c).map_err(|m| FieldError::new(format!("zenoh.connect[{i}]"), m))?;
        }
        let samples = zenoh_sample_topics();
        for (i, t) in self.topics.iter().enumerate() {
            require(
                ZENOH_EVENT_TOPICS.contains(&t.as_str()) || samples.contains(&t.as_str()),
                &format!("zenoh.topics[{i}]"),
                || {
                    format!(
                        "{t:?} is not a topic the bridge publishes (one of {} or {})",
                        ZENOH_EVENT_TOPICS.join(", "),
                        samples.join(", ")
                    )
                },
            )?;
            require(
                !self.topics[..i].contains(t),
                &format!("zenoh.topics[{i}]"),
                || format!("{t:?} is listed twice"),
            )?;
        }
        for (t, hz) in &self.rate_hz {
            let field = format!("zenoh.rate_hz.{t}");
            require(samples.contains(&t.as_str()), &field, || {
                format!("{t:?} is not a bus topic the bridge streams")
            })?;
            require(self.topics.contains(t), &field, || {
                format!("{t:?} is not in zenoh.topics: a rate for a topic that is not published")
            })?;
            check::positive_at_most(&field, *hz, ZENOH_MAX_RATE_HZ, " Hz")?;
        }
        // Over plain TCP the token is readable by anyone on the path: the run's control token
        // (which also stops the run, on this machine) must never travel beyond loopback.
        require(
            !self.allow_swap || !self.token_file.trim().is_empty() || self.loopback_only(),
            "zenoh.token_file",
            || {
                format!(
                    "swaps are allowed on {} (not loopback) with the run's own control token: set \
                     token_file to a token of the ground's own, or allow_swap = false",
                    self.endpoint
                )
            },
        )?;
        // The poller is one control client: the control channel answers 10 requests a second
        // of each (README "The control channel"), so faster polls would be refused.
        require(
            (0.2..=60.0).contains(&self.status_period_s),
            "zenoh.status_period_s",
            || format!("must be in [0.2, 60] s, got {}", self.status_period_s),
        )
    }
}
