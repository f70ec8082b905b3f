//! `aerograsp stop`: end a running ensemble cleanly over its control channel, as Ctrl-C in its
//! terminal would (every process told to stop, the summary written).

use std::time::Duration;

use aerograsp_protocol::{ControlReply, ControlRequest, CONTROL_STOP};
use clap::Args;

use super::control_client::call;

#[derive(Args, Debug)]
#[command(
    after_help = "Exit codes: 0 the supervisor is stopping the run, 1 it could not be asked."
)]
pub struct StopArgs {
    /// The ensemble's iceoryx2 prefix; needed when several ensembles run.
    #[arg(long, visible_alias = "ensemble")]
    pub prefix: Option<String>,
    /// The run's directory, where its control token is (default: found from the prefix).
    #[arg(long)]
    pub run_dir: Option<std::path::PathBuf>,
}

pub fn stop(a: StopArgs) -> i32 {
    let req = ControlRequest::new(CONTROL_STOP, "", "").expect("empty names fit");
    match call(
        a.prefix.as_deref(),
        a.run_dir.as_deref(),
        req,
        Duration::from_secs(5),
    ) {
        Ok(ControlReply::Stopping(_)) => {
            eprintln!("aerograsp: the supervisor is stopping the run");
            0
        }
        Ok(ControlReply::Refused(r)) => {
            eprintln!("error: refused: {}", r.reason);
            1
        }
        Ok(other) => {
            eprintln!("error: unexpected reply {}", other.to_json());
            1
        }
        Err(e) => {
            eprintln!("error: {e}");
            1
        }
    }
}
