//! Each child's output: `RUN_DIR/logs/NAME.gGEN.log` (stdout and stderr, appended), and on the
//! supervisor's terminal each new line prefixed with `[NAME gGEN]`.
//!
//! The child writes to the file itself, not to a pipe: a pipe whose reader (the supervisor)
//! died or fell behind would block a child's write or fail it (and a failed write to stderr
//! panics in Rust), so a supervisor in trouble could take a flying controller down with it. A
//! file never blocks on the supervisor; a thread of the supervisor tails the files for the
//! terminal, off the monitor's pass.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{IsTerminal, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::thread::JoinHandle;
use std::time::Duration;

use super::stop_signal::StopSignal;

/// The logs folder of a run.
pub fn logs_dir(run_dir: &Path) -> PathBuf {
    run_dir.join("logs")
}

/// The log file of generation `generation` of process `name`, opened for appending (folder
/// created if need be).
pub fn open_log(run_dir: &Path, name: &str, generation: u32) -> std::io::Result<File> {
    let dir = logs_dir(run_dir);
    std::fs::create_dir_all(&dir)?;
    std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(dir.join(format!("{name}.g{generation}.log")))
}

/// How often the tail looks for new lines.
const TAIL_PERIOD: Duration = Duration::from_millis(50);
/// Longest text without a newline held back as a partial line (a `\r` progress bar); more is
/// shown as it is.
const MAX_PARTIAL: usize = 64 * 1024;

/// The thread that copies new lines of every log file to stderr, prefixed.
pub struct LogTail {
    stop: StopSignal,
    thread: Option<JoinHandle<()>>,
}

/// Where the tail is in each file and the line it has not finished yet.
#[derive(Default)]
struct Tail {
    files: BTreeMap<PathBuf, (u64, Vec<u8>)>,
}

impl Tail {
    /// Every complete new line of every `*.log` in `dir`, as (prefix, line), files in name
    /// order. With `from_end` a file seen for the first time is taken from its end (what an
    /// adopting supervisor's predecessor already showed).
    /// With `last`, a partial line left at a file's end is shown too (a child killed
    /// mid-line, a wrapper that printed no final newline).
    fn poll(&mut self, dir: &Path, from_end: bool, last: bool) -> Vec<(String, String)> {
        let mut out = Vec::new();
        let Ok(entries) = std::fs::read_dir(dir) else {
            return out;
        };
        let mut paths: Vec<PathBuf> = entries
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x == "log"))
            .collect();
        paths.sort();
        for path in paths {
            let Ok(mut f) = File::open(&path) else {
                continue;
            };
            let len = f.metadata().map(|m| m.len()).unwrap_or(0);
            let (offset, partial) = self
                .files
                .entry(path.clone())
                .or_insert_with(|| (if from_end { len } else { 0 }, Vec::new()));
            let (prefix, own) = prefix_of(&path);
            if len > *offset && f.seek(SeekFrom::Start(*offset)).is_ok() {
                let mut buf = Vec::new();
                if f.take(len - *offset).read_to_end(&mut buf).is_ok() {
                    *offset += buf.len() as u64;
                    partial.extend_from_slice(&buf);
                }
            }
            while let Some(end) = partial.iter().position(|&b| b == b'\n') {
                let line: Vec<u8> = partial.drain(..=end).collect();
                out.push((prefix.clone(), text_of(&line[..line.len() - 1], &own)));
            }
            if !partial.is_empty() && (last || partial.len() > MAX_PARTIAL) {
                out.push((prefix.clone(), text_of(partial, &own)));
                partial.clear();
            }
        }
        out
    }
}

/// `[plant-sim g1]` for `plant-sim.g1.log`, and the `[plant-sim] ` a child's own lines start
/// with (dropped: the prefix says it, with the generation).
fn prefix_of(path: &Path) -> (String, String) {
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    match stem.rsplit_once(".g") {
        Some((name, generation)) => (format!("[{name} g{generation}]"), format!("[{name}] ")),
        None => (format!("[{stem}]"), format!("[{stem}] ")),
    }
}

fn text_of(line: &[u8], own: &str) -> String {
    let text = String::from_utf8_lossy(line);
    text.strip_prefix(own).unwrap_or(&text).to_string()
}

impl LogTail {
    /// Tail `RUN_DIR/logs` until dropped (then once more: nothing written before is left out).
    pub fn start(run_dir: &Path, from_end: bool) -> Self {
        let dir = logs_dir(run_dir);
        let stop = StopSignal::new();
        let thread = {
            let stop = stop.clone();
            std::thread::Builder::new()
                .name("log-tail".into())
                .spawn(move || {
                    aerograsp_runtime::realtime::set_sched_other();
                    // On a terminal the live status line is redrawn in place: clear it first,
                    // the next pass draws it again under the children's lines.
                    let clear = if std::io::stderr().is_terminal() {
                        "\r\x1b[K"
                    } else {
                        ""
                    };
                    let mut tail = Tail::default();
                    let mut first = true;
                    loop {
                        let last = stop.is_stopped();
                        let lines = tail.poll(&dir, from_end && first, last);
                        first = false;
                        if !lines.is_empty() {
                            let mut err = std::io::stderr().lock();
                            let _ = write!(err, "{clear}");
                            for (prefix, line) in lines {
                                let _ = writeln!(err, "{prefix} {line}");
                            }
                        }
                        if last {
                            return;
                        }
                        // Woken early by the stop: the last pass runs at once.
                        stop.wait(TAIL_PERIOD);
                    }
                })
                .ok()
        };
        Self { stop, thread }
    }
}

impl Drop for LogTail {
    fn drop(&mut self) {
        self.stop.stop();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn new_complete_lines_come_once_each_with_their_process_and_generation() {
        let run = std::env::temp_dir().join(format!("aerograsp-logs-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&run);
        let mut a = open_log(&run, "plant-sim", 1).unwrap();
        let mut b = open_log(&run, "attitude-ctl", 2).unwrap();
        write!(a, "one\ntw").unwrap();
        writeln!(b, "[attitude-ctl] swap").unwrap();
        let mut tail = Tail::default();
        let dir = logs_dir(&run);
        assert_eq!(
            tail.poll(&dir, false, false),
            vec![
                ("[attitude-ctl g2]".to_string(), "swap".to_string()),
                ("[plant-sim g1]".to_string(), "one".to_string()),
            ]
        );
        // The half line waits for its end; nothing is repeated.
        writeln!(a, "o").unwrap();
        assert_eq!(
            tail.poll(&dir, false, false),
            vec![("[plant-sim g1]".to_string(), "two".to_string())]
        );
        assert!(tail.poll(&dir, false, false).is_empty());
        // The last look shows a line the child never ended.
        write!(a, "killed mid-li").unwrap();
        assert!(tail.poll(&dir, false, false).is_empty());
        assert_eq!(
            tail.poll(&dir, false, true),
            vec![("[plant-sim g1]".to_string(), "killed mid-li".to_string())]
        );
        // From the end: what was there before is not shown again.
        let mut late = Tail::default();
        assert!(late.poll(&dir, true, false).is_empty());
        writeln!(b, "after").unwrap();
        assert_eq!(late.poll(&dir, false, false).len(), 1);
        let _ = std::fs::remove_dir_all(&run);
    }
}
