//! `[mocap_udp]` (the mocap-udp service: motion capture from a UDP pose stream) and
//! `[mocap_udp_sim]` (plant-sim sending its motion-capture poses that way, to test it).

use serde::Deserialize;

use crate::check::{self, require};
use crate::FieldError;

fn socket_addr(field: &str, s: &str) -> Result<std::net::SocketAddr, FieldError> {
    s.parse()
        .map_err(|e| FieldError::new(field, format!("{s:?} is not IP:PORT ({e})")))
}

/// `[mocap_udp]`: where the poses come from and how they are stamped.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MocapUdpConfig {
    /// Bind here (`0.0.0.0:5005` to hear a motion-capture host on the network).
    pub listen: String,
    /// The rigid body that is the vehicle; other bodies are counted, not used.
    pub body_id: u16,
    /// Added to each datagram's own latency: what the motion-capture system does not measure
    /// (its network hop, a relay).
    pub extra_latency_ms: f64,
    /// A pose older than this on arrival is refused (the estimator could not fuse it anyway).
    pub max_latency_ms: f64,
    /// Only this host (`IP`, or `IP:PORT`) is listened to; empty: any. With `listen` on a
    /// network, set it: anyone who can reach the port could otherwise inject a pose.
    pub from: String,
}

impl Default for MocapUdpConfig {
    fn default() -> Self {
        Self {
            listen: "127.0.0.1:5005".into(),
            body_id: 1,
            extra_latency_ms: 0.0,
            max_latency_ms: 100.0,
            from: String::new(),
        }
    }
}

impl MocapUdpConfig {
    pub fn listen_addr(&self) -> Result<std::net::SocketAddr, FieldError> {
        socket_addr("mocap_udp.listen", &self.listen)
    }

    /// The only sender listened to: (IP, port or any port); `None`: any.
    pub fn from_addr(&self) -> Result<Option<(std::net::IpAddr, Option<u16>)>, FieldError> {
        let f = self.from.trim();
        if f.is_empty() {
            return Ok(None);
        }
        if let Ok(a) = f.parse::<std::net::SocketAddr>() {
            return Ok(Some((a.ip(), Some(a.port()))));
        }
        f.parse::<std::net::IpAddr>()
            .map(|ip| Some((ip, None)))
            .map_err(|e| {
                FieldError::new(
                    "mocap_udp.from",
                    format!("{f:?} is not IP or IP:PORT ({e})"),
                )
            })
    }

    pub(crate) fn validate(&self) -> Result<(), FieldError> {
        self.listen_addr()?;
        self.from_addr()?;
        check::non_negative_at_most(
            "mocap_udp.extra_latency_ms",
            self.extra_latency_ms,
            100.0,
            " ms",
        )?;
        // The estimator fuses a pose at most 200 ms old: one it would refuse is refused here.
        check::positive_at_most(
            "mocap_udp.max_latency_ms",
            self.max_latency_ms,
            150.0,
            " ms",
        )?;
        require(
            self.extra_latency_ms < self.max_latency_ms,
            "mocap_udp.extra_latency_ms",
            || {
                format!(
                    "{} ms is not below max_latency_ms ({} ms): every pose would be refused",
                    self.extra_latency_ms, self.max_latency_ms
                )
            },
        )
    }
}

/// `[mocap_udp_sim]`: plant-sim sends its (delayed, noisy) motion-capture poses as datagrams
/// instead of publishing them, standing in for a motion-capture host.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MocapUdpSimConfig {
    pub send_to: String,
    pub body_id: u16,
}

impl Default for MocapUdpSimConfig {
    fn default() -> Self {
        Self {
            send_to: "127.0.0.1:5005".into(),
            body_id: 1,
        }
    }
}

impl MocapUdpSimConfig {
    pub fn send_addr(&self) -> Result<std::net::SocketAddr, FieldError> {
        socket_addr("mocap_udp_sim.send_to", &self.send_to)
    }

    pub(crate) fn validate(&self) -> Result<(), FieldError> {
        self.send_addr().map(|_| ())
    }
}

pub(crate) fn validate_pair(
    udp: Option<&MocapUdpConfig>,
    sim: Option<&MocapUdpSimConfig>,
    processes: usize,
) -> Result<(), FieldError> {
    if let Some(u) = udp {
        u.validate()?;
    }
    if let Some(s) = sim {
        s.validate()?;
    }
    require(processes <= 1, "process", || {
        "service \"mocap-udp\" appears more than once".into()
    })?;
    require(processes == 0 || udp.is_some(), "mocap_udp", || {
        "a mocap-udp process needs a [mocap_udp] section (where it listens)".into()
    })?;
    if let Some(s) = sim {
        // plant-sim then publishes no poses itself: somebody must receive them.
        require(processes == 1, "mocap_udp_sim", || {
            "plant-sim sending its poses over UDP needs a mocap-udp process to receive them".into()
        })?;
        let u = udp.expect("checked above");
        require(s.body_id == u.body_id, "mocap_udp_sim.body_id", || {
            format!(
                "{} here, {} in [mocap_udp]: every pose would be refused",
                s.body_id, u.body_id
            )
        })?;
        let (to, at) = (s.send_addr()?, u.listen_addr()?);
        require(to.port() == at.port(), "mocap_udp_sim.send_to", || {
            format!("{to} does not reach mocap-udp's {at}")
        })?;
    }
    Ok(())
}
