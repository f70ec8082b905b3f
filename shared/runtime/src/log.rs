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
