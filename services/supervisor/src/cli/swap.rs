//! `aerograsp swap ROLE --to VARIANT`: hot-swap a role's controller in a running ensemble,
//! without a bump; exit 0 when committed, 1 when aborted or refused (with the reason).

use std::time::Duration;

use aerograsp_protocol::{ControlReply, ControlRequest, SwapResult, CONTROL_SWAP};
use clap::Args;

use super::control_client::call;

#[derive(Args, Debug)]
#[command(
    after_help = "Exit codes: 0 committed, 1 aborted or refused (the old controller keeps \
control), 2 bad arguments."
)]
pub struct SwapArgs {
    /// The role to swap (an ensemble process's `role`, e.g. `attitude` or `position`).
    pub role: String,
    /// The variant to swap to (a `[[variant]]` of that role in the ensemble file).
    #[arg(long)]
    pub to: String,
    /// The ensemble's iceoryx2 prefix; needed when several ensembles run.
    #[arg(long, visible_alias = "ensemble")]
    pub prefix: Option<String>,
    /// The run's directory, where its control token is (default: found from the prefix).
    #[arg(long)]
    pub run_dir: Option<std::path::PathBuf>,
    /// How long to wait for the swap to commit or abort, s.
    #[arg(long, default_value_t = 30.0)]
    pub timeout: f64,
    /// Print the supervisor's swap record as JSON.
    #[arg(long)]
    pub json: bool,
    /// Ask over Zenoh instead, from any machine that reaches ENDPOINT (the vehicle's
    /// `[zenoh] endpoint`); needs --token-file.
    #[arg(long, value_name = "ENDPOINT", requires = "token_file")]
    pub zenoh: Option<String>,
    /// With --zenoh: the swap token (hex): the run's RUN_DIR/control.token, or the file that
    /// `[zenoh] token_file` names.
    #[arg(long, requires = "zenoh")]
    pub token_file: Option<std::path::PathBuf>,
}

/// A swap asked of the bridge at `endpoint`: the supervisor's reply as the bridge relays it.
fn swap_over_zenoh(a: &SwapArgs, endpoint: &str) -> Result<ControlReply, String> {
    let token_path = a.token_file.as_deref().expect("clap requires --token-file");
    let token = std::fs::read_to_string(token_path)
        .map_err(|e| format!("reading {}: {e}", token_path.display()))?;
    let session = super::status::ground_session(endpoint).map_err(|e| format!("{e:#}"))?;
    let prefix = match &a.prefix {
        Some(p) => p.clone(),
        None => {
            aerograsp_zenoh::status_of(&session, endpoint, None, Duration::from_secs(3))
                .map_err(|e| format!("{e:#}"))?
                .0
        }
    };
    let q = aerograsp_zenoh::SwapQuery {
        role: a.role.clone(),
        to: a.to.clone(),
        token: token.trim().to_string(),
        timeout_s: Some(a.timeout),
    };
    // The bridge's own wait plus the way there and back.
    let wait = Duration::from_secs_f64(a.timeout + 5.0);
    let v =
        aerograsp_zenoh::request_swap(&session, &prefix, &q, wait).map_err(|e| format!("{e:#}"))?;
    ControlReply::from_json(&v.to_string()).map_err(|e| format!("unreadable reply {v}: {e}"))
}

pub fn swap(a: SwapArgs) -> i32 {
    let Some(req) = ControlRequest::new(CONTROL_SWAP, &a.role, &a.to) else {
        eprintln!("error: role and variant names are at most 64 bytes");
        return 2;
    };
    // The bound every timeout of an ensemble file has.
    let max = aerograsp_config::MAX_TIMEOUT_S;
    if !(a.timeout > 0.0 && a.timeout <= max) {
        eprintln!(
            "error: --timeout must be in (0, {max}] s, got {}",
            a.timeout
        );
        return 2;
    }
    eprintln!("aerograsp: swapping role {:?} to {:?} ...", a.role, a.to);
    let reply = match match &a.zenoh {
        Some(endpoint) => swap_over_zenoh(&a, endpoint),
        None => call(
            a.prefix.as_deref(),
            a.run_dir.as_deref(),
            req,
            Duration::from_secs_f64(a.timeout),
        ),
    } {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e}");
            return 1;
        }
    };
    if a.json {
        match &reply {
            ControlReply::Swap(r) => {
                println!("{}", serde_json::to_string_pretty(r).unwrap_or_default())
            }
            other => println!("{}", other.to_json()),
        }
    }
    match reply {
        ControlReply::Swap(r) if r.result == SwapResult::Committed => {
            eprintln!(
                "aerograsp: committed: role {:?} is generation {} ({}) from t = {:.3} s; handover {:.1} ms",
                a.role,
                r.to_generation.unwrap_or(0),
                a.to,
                r.committed_s.unwrap_or(0.0),
                r.handover_ms.unwrap_or(0.0)
            );
            0
        }
        ControlReply::Swap(r) => {
            eprintln!(
                "error: swap aborted: {}; generation {} stays in control",
                r.reason.as_deref().unwrap_or("?"),
                r.from_generation
                    .map(|g| g.to_string())
                    .unwrap_or("-".into())
            );
            1
        }
        ControlReply::Refused(r) => {
            eprintln!("error: swap refused: {}", r.reason);
            1
        }
        other @ (ControlReply::Status(_) | ControlReply::Stopping(_)) => {
            eprintln!("error: unexpected reply {}", other.to_json());
            1
        }
    }
}
