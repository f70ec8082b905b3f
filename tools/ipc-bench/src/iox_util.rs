//! What the ping-pong benchmark (`iox.rs` in the binary) and the raw chain ([`crate::chain`])
//! share: iceoryx2 error text, the WaitSet, the blocking wait on one listener, the histograms.

use std::time::Duration;

use anyhow::{anyhow, Context, Result};
use hdrhistogram::Histogram;
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::*;

/// iceoryx2 errors are plain enums; keep their `Debug` text, which names the failure.
pub fn iox<E: core::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow!("{e:?}")
}

/// Latencies are recorded in nanoseconds, from 1 ns to 60 s, at 3 significant digits.
pub fn new_histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(1, 60_000_000_000, 3).expect("constant histogram bounds are valid")
}

/// A WaitSet that leaves signals to the process (its callers check their own stop flags).
pub fn waitset() -> Result<WaitSet<ipc::Service>> {
    WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(iox)
        .context("creating an iceoryx2 WaitSet")
}

/// Block in `ws` until `listener` has an event or `timeout` passes; consume its events so the
/// WaitSet does not spin. Returns whether an event woke it. A signal interrupting the wait
/// counts as "no event": the caller re-checks its subscriber and its patience. `what` names
/// the event service in errors.
pub fn wait_for_events(
    ws: &WaitSet<ipc::Service>,
    listener: &Listener<ipc::Service>,
    timeout: Duration,
    what: &str,
) -> Result<bool> {
    let mut woke = false;
    let mut failure = None;
    ws.wait_and_process_once_with_timeout(
        |_attachment| {
            woke = true;
            match listener.try_wait(|_event| {}) {
                Ok(_events) => CallbackProgression::Continue,
                Err(e) => {
                    failure = Some(iox(e));
                    CallbackProgression::Stop
                }
            }
        },
        timeout,
    )
    .map_err(iox)
    .with_context(|| format!("waiting for a wake-up on {what:?}"))?;
    if let Some(e) = failure {
        return Err(e).with_context(|| format!("consuming events on {what:?}"));
    }
    Ok(woke)
}
