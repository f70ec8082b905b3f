//! `[zenoh]`: the ground link child (`aerograsp zenoh-bridge --supervised`, cli/zenoh_bridge.rs),
//! started once the control channel is up and before the processes, so a ground station sees
//! the run from its first status. It runs as the recorder does, off the chain's CPUs under
//! SCHED_OTHER, in a process group of its own.
//!
//! Safety: the bridge is never a member. Its death is reported (once) and the flight goes on;
//! at the end it is asked to let go of the ensemble's ports before their clean-up, then to
//! publish the summary. Only a bridge that cannot start stops the run, on the ground: a file
//! that asks for a ground link does not fly without one.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::time::Duration;

use aerograsp_config::PlacementPlan;
use anyhow::{bail, Context, Result};

/// How long the bridge may take to listen (its two control sessions and Zenoh's), and to
/// answer each command at the end (the summary's blocking put included).
const ANSWER_TIMEOUT: Duration = Duration::from_secs(30);

pub struct GroundLink {
    child: Child,
    stdin: Option<ChildStdin>,
    lines: Receiver<String>,
    /// Its exit status was read.
    reaped: bool,
    /// Its early death was reported.
    pub death_reported: bool,
}

impl GroundLink {
    /// Start the bridge of `prefix` with the `[zenoh]` section of `config`; returns once it
    /// listens.
    pub fn start(
        exe: &Path,
        prefix: &str,
        run_dir: &Path,
        config: &Path,
        plan: &PlacementPlan,
    ) -> Result<Self> {
        let mut me = Self::spawn(exe, prefix, run_dir, config, plan, 0.0)?;
        let first = me.answer("ready")?;
        if first != "ready" {
            me.kill();
            bail!("the Zenoh bridge said {first:?} instead of ready");
        }
        Ok(me)
    }

    /// Start it without waiting for it to listen (a supervisor adopting a run in the air must
    /// not stop supervising for it); it keeps trying to listen for `listen_retry_s`.
    pub fn spawn(
        exe: &Path,
        prefix: &str,
        run_dir: &Path,
        config: &Path,
        plan: &PlacementPlan,
        listen_retry_s: f64,
    ) -> Result<Self> {
        let mut cmd = Command::new(exe);
        cmd.args([
            "zenoh-bridge",
            "--supervised",
            "--prefix",
            prefix,
            "--run-dir",
        ])
        .arg(run_dir)
        .arg("--config")
        .arg(config)
        .arg("--listen-retry-s")
        .arg(listen_retry_s.to_string());
        // Where the recorder goes, at nice 10 (the census's own level, below every loop).
        let (child, stdin, lines) =
            super::recording::spawn_line_child(cmd, plan, 10, "the Zenoh bridge")?;
        Ok(Self {
            child,
            stdin: Some(stdin),
            lines,
            reaped: false,
            death_reported: false,
        })
    }

    /// Kill it now and reap it (a bridge that did not do as asked must not outlive the
    /// ensemble's clean-up holding its ports).
    pub fn kill(&mut self) {
        if self.reaped {
            return;
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
        self.reaped = true;
    }

    /// Its exit status within `within`, else killed (never an unbounded wait).
    fn reap(&mut self, within: Duration) -> Option<std::process::ExitStatus> {
        let deadline = std::time::Instant::now() + within;
        loop {
            match self.child.try_wait() {
                Ok(Some(s)) => {
                    self.reaped = true;
                    return Some(s);
                }
                Ok(None) if std::time::Instant::now() < deadline => {
                    std::thread::sleep(Duration::from_millis(10))
                }
                _ => {
                    self.kill();
                    return None;
                }
            }
        }
    }

    /// Whether the bridge has ended (checked from the monitor loop: one waitpid).
    pub fn exited(&mut self) -> Option<std::process::ExitStatus> {
        if self.reaped {
            return None;
        }
        match self.child.try_wait() {
            Ok(Some(s)) => {
                self.reaped = true;
                Some(s)
            }
            _ => None,
        }
    }

    /// Its next line but `ready` (which a bridge started by `spawn` says whenever it gets to).
    fn answer(&mut self, what: &str) -> Result<String> {
        let deadline = std::time::Instant::now() + ANSWER_TIMEOUT;
        loop {
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(l) if l == "ready" && what != "ready" => continue,
                Ok(l) => return Ok(l),
                Err(RecvTimeoutError::Timeout) => bail!(
                    "the Zenoh bridge did not answer ({what}) within {} s",
                    ANSWER_TIMEOUT.as_secs()
                ),
                Err(RecvTimeoutError::Disconnected) => {
                    let status = self.reap(Duration::from_secs(2));
                    bail!("the Zenoh bridge ended before it answered ({what}): {status:?}")
                }
            }
        }
    }

    fn send(&mut self, line: &str) -> Result<()> {
        let stdin = self
            .stdin
            .as_mut()
            .context("the bridge's stdin is closed")?;
        writeln!(stdin, "{line}")?;
        stdin.flush()?;
        Ok(())
    }

    /// Let go of the ensemble's ports (before their clean-up); the Zenoh session stays. A
    /// bridge that does not is killed here, so the clean-up can reclaim what it held.
    pub fn release(&mut self) -> Result<()> {
        if self.reaped {
            bail!("the Zenoh bridge had already ended");
        }
        let done = self.send("release").and_then(|()| self.answer("release"));
        match done {
            Ok(line) if line == "released" => Ok(()),
            Ok(line) => {
                self.kill();
                bail!("the Zenoh bridge said {line:?} instead of released; killed")
            }
            Err(e) => {
                self.kill();
                Err(e.context("killed"))
            }
        }
    }

    /// Publish `summary` to the ground; the bridge's report (the summary's `zenoh`).
    pub fn finish(
        mut self,
        summary: &serde_json::Value,
        run_dir: &Path,
    ) -> Result<(serde_json::Value, Option<String>)> {
        if self.reaped {
            bail!("the Zenoh bridge had already ended");
        }
        let path: PathBuf = run_dir.join("zenoh-summary.json");
        std::fs::write(&path, serde_json::to_string_pretty(summary)? + "\n")?;
        self.send(&format!("summary {}", path.display()))?;
        let line = self.answer("summary")?;
        let json = line
            .strip_prefix("done ")
            .with_context(|| format!("the Zenoh bridge said {line:?} instead of done"))?;
        let report: serde_json::Value = serde_json::from_str(json)?;
        let _ = std::fs::remove_file(&path);
        // It closes its Zenoh session after saying done: 5 s for that, then it is killed. Its
        // report stands either way (what it says of its exit goes beside it).
        let exit = match self.reap(Duration::from_secs(5)) {
            Some(status) if status.success() => None,
            Some(status) => Some(format!("the Zenoh bridge exited with {status}")),
            None => Some("the Zenoh bridge did not exit after the summary; killed".to_string()),
        };
        Ok((report, exit))
    }
}

impl Drop for GroundLink {
    fn drop(&mut self) {
        if self.reaped {
            return;
        }
        // EOF on its stdin: it lets go of everything and exits. Killed if it has not within 5 s.
        self.stdin = None;
        self.reap(Duration::from_secs(5));
    }
}
