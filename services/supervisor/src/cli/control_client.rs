//! The CLI's side of the supervisor's control channel (iceoryx2 request-response
//! `<prefix>/control`): find the ensemble, send a request, read the typed reply.

use std::path::Path;
use std::time::Duration;

use crate::ensemble::control_server::{locate_run_dir, read_token};

use aerograsp_bus::{Bus, ControlClient};
use aerograsp_protocol::{ControlReply, ControlRequest};

/// Find the ensemble to talk to: the one named, or the only one running.
pub fn pick_ensemble(named: Option<&str>) -> Result<String, String> {
    let running = aerograsp_bus::running_ensembles().map_err(|e| e.to_string())?;
    match named {
        Some(n) if running.iter().any(|r| r == n) => Ok(n.to_string()),
        Some(n) => Err(format!(
            "no running ensemble {n:?}{}",
            if running.is_empty() {
                String::new()
            } else {
                format!(" (running: {})", running.join(", "))
            }
        )),
        None => match running.len() {
            0 => Err("no ensemble is running (start one with `aerograsp up`)".into()),
            1 => Ok(running[0].clone()),
            _ => Err(format!(
                "{} ensembles are running ({}); pick one with --prefix NAME",
                running.len(),
                running.join(", ")
            )),
        },
    }
}

/// Send `req` to the supervisor of `ensemble` (or the only one running) with the run's token
/// from `run_dir` (default: where the run of that prefix keeps its files): a session of one
/// request.
pub fn call(
    ensemble: Option<&str>,
    run_dir: Option<&Path>,
    req: ControlRequest,
    timeout: Duration,
) -> Result<ControlReply, String> {
    Session::open(ensemble, run_dir)?.call(req, timeout)
}

/// Ask the supervisor of `prefix` to count this process as an observer of the run (a process
/// that holds the ensemble's ports without being one of its members: the recorder, `top`);
/// otherwise its census would evict it as an intruder.
pub fn observe(prefix: &str, run_dir: Option<&Path>) -> anyhow::Result<()> {
    Session::open(Some(prefix), run_dir)
        .map_err(anyhow::Error::msg)?
        .observe()
}

/// A standing connection to one ensemble's control channel (`top` asks twice a second: one
/// node for the whole session, not one per request).
pub struct Session {
    pub prefix: String,
    _bus: Bus,
    client: ControlClient,
    token: [u8; aerograsp_protocol::CONTROL_TOKEN_LEN],
}

impl Session {
    pub fn open(ensemble: Option<&str>, run_dir: Option<&Path>) -> Result<Self, String> {
        let prefix = pick_ensemble(ensemble)?;
        let dir = run_dir
            .map(Path::to_path_buf)
            .unwrap_or_else(|| locate_run_dir(&prefix));
        let token = read_token(&dir)?;
        let bus = Bus::new(&prefix, &format!("cli-{}", std::process::id()), u32::MAX, 0)
            .map_err(|e| e.to_string())?;
        let client = ControlClient::new(&bus).map_err(|e| e.to_string())?;
        Ok(Self {
            prefix,
            _bus: bus,
            client,
            token,
        })
    }

    /// [`observe`] over this session.
    pub fn observe(&self) -> anyhow::Result<()> {
        use aerograsp_protocol::CONTROL_OBSERVE;
        let pid = aerograsp_bus::iceoryx_pid(std::process::id()).to_string();
        let req = ControlRequest::new(CONTROL_OBSERVE, &pid, "").expect("a pid fits");
        match self.call(req, Duration::from_secs(5)) {
            Ok(reply) if reply.ack() == Some("observing") => Ok(()),
            Ok(ControlReply::Refused(r)) => anyhow::bail!("the supervisor refused: {}", r.reason),
            Ok(other) => anyhow::bail!("unexpected reply {}", other.to_json()),
            Err(e) => anyhow::bail!("{e}"),
        }
    }

    pub fn call(&self, req: ControlRequest, timeout: Duration) -> Result<ControlReply, String> {
        let req = req.with_token(self.token);
        let reply = self
            .client
            .call(req, timeout)
            .map_err(|e| e.to_string())?
            .ok_or_else(|| {
                format!(
                    "no answer from the supervisor of {:?} within {:.0} s",
                    self.prefix,
                    timeout.as_secs_f64()
                )
            })?;
        ControlReply::from_json(&reply).map_err(|e| format!("unreadable reply: {e}"))
    }
}
