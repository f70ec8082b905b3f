//! One log line, one write. Every child writes to the supervisor's stderr; `eprintln!` may
//! split a line into several writes, and lines of two processes then interleave mid-line
//! (seen in CI: two children's "supervisor lost" lines merged into one). A line formatted first
//! and written with one `write` of at most `PIPE_BUF` bytes reaches a pipe whole.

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
