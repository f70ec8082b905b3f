//! One log line, one write. A child's stderr is its own log file (`RUN_DIR/logs/NAME.gGEN.log`,
//! which the supervisor copies to its terminal) or, where that file could not be made, the
//! supervisor's stderr; `eprintln!` may split a line into several writes, and on a shared
//! stderr lines of two processes then interleave mid-line (seen in CI: two children's
//! "supervisor lost" lines merged into one). A line formatted first and written with one
//! `write` reaches a file or a pipe (up to `PIPE_BUF` bytes) whole, so the supervisor's tail
//! never sees half of one.

use std::io::Write;

/// Write `args` and a newline to stderr in one write (errors ignored, as `eprintln!` would
/// panic on them and a log line is not worth a process).
pub fn write_line(args: std::fmt::Arguments) {
    let mut line = args.to_string();
    line.push('\n');
    let _ = std::io::stderr().lock().write_all(line.as_bytes());
}

/// `eprintln!` that never interleaves with other processes' lines: see [`write_line`].
#[macro_export]
macro_rules! log_line {
    ($($arg:tt)*) => {
        $crate::log::write_line(format_args!($($arg)*))
    };
}

/// Send this process's log (its `tracing` events and iceoryx2's) to stderr, one line per event
/// written at once, filtered by `RUST_LOG` (default `info`; e.g. `RUST_LOG=debug`,
/// `RUST_LOG=warn,iceoryx2=debug`). Each line: seconds since the process started, the level,
/// the message (a child's file is prefixed with its name and generation by the supervisor's
/// copy to the terminal). A `RUST_LOG` that does not parse is said once, and the default used.
/// Zenoh's own events default to `error`: its `info` and `warn` lines (session ids, a refused
/// connection) are said once by our own errors, not repeated by the library at every start.
pub fn init() {
    const DEFAULT_FILTER: &str = "info,zenoh=error";
    use tracing_subscriber::EnvFilter;
    let (filter, bad) = match std::env::var("RUST_LOG") {
        Ok(v) if !v.trim().is_empty() => match EnvFilter::try_new(&v) {
            Ok(f) => (f, None),
            Err(e) => (
                EnvFilter::new(DEFAULT_FILTER),
                Some(format!("RUST_LOG={v:?}: {e}")),
            ),
        },
        _ => (EnvFilter::new(DEFAULT_FILTER), None),
    };
    let installed = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(false)
        .with_target(false)
        .with_timer(tracing_subscriber::fmt::time::uptime())
        .try_init()
        .is_ok();
    if !installed {
        return;
    }
    if let Some(b) = bad {
        tracing::warn!("{b}; logging at info");
    }
    // iceoryx2 drops what is below its own level before handing it to `tracing`: let through
    // what the filter may want.
    use tracing::level_filters::LevelFilter;
    let verbosity = match LevelFilter::current() {
        LevelFilter::TRACE => 0,
        LevelFilter::DEBUG => 1,
        LevelFilter::INFO => 2,
        LevelFilter::WARN => 3,
        LevelFilter::ERROR => 4,
        _ => 5,
    };
    aerograsp_bus::set_iceoryx_log_level(verbosity);
}
