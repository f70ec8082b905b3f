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
    let reply = match call(
        a.prefix.as_deref(),
        a.run_dir.as_deref(),
        req,
        Duration::from_secs_f64(a.timeout),
    ) {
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
