//! `[zenoh]`: the ground link child (`aerograsp zenoh-bridge --supervised`, cli/zenoh_bridge.rs),
//! started once the control channel is up and before the processes, so a ground station sees
//! the run from its first status. It runs as the recorder does, off the chain's CPUs under
//! SCHED_OTHER, in a process group of its own.
//!
//! Safety: the bridge is never a member. Its death is reported (once) and the flight goes on;
//! at the end it is asked to let go of the ensemble's ports before their clean-up, then to
//! publish the summary. Only a bridge that cannot start stops the run, on the ground: a file
//! that asks for a ground link does not fly without one.

use std::io::{BufRead, BufReader, Write};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{channel, Receiver, RecvTimeoutError};
use std::time::Duration;

use aerograsp_config::PlacementPlan;
use aerograsp_runtime::realtime::CpuMask;
use anyhow::{bail, Context, Result};

/// How long the bridge may take to listen, and to answer each command at the end.
const ANSWER_TIMEOUT: Duration = Duration::from_secs(15);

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
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit());
        // Where the recorder goes: off the control chain's CPUs.
        let mask = CpuMask::of(&super::recording::recorder_cpus(plan));
        // SAFETY: setpgid, sched_setaffinity and setpriority are async-signal-safe. Its own
        // process group: a Ctrl-C in the terminal reaches the supervisor, which ends the
        // bridge in order (summary last). Nice 10: the census's own level, below every loop.
        unsafe {
            cmd.pre_exec(move || {
                libc::setpgid(0, 0);
                if let Some(m) = &mask {
                    let _ = m.apply();
                }
                libc::setpriority(libc::PRIO_PROCESS, 0, 10);
                Ok(())
            });
        }
        let mut child = cmd
            .spawn()
            .with_context(|| format!("starting the Zenoh bridge ({})", exe.display()))?;
        let stdin = child.stdin.take().context("the bridge's stdin")?;
        let stdout = child.stdout.take().context("the bridge's stdout")?;
        let (tx, lines) = channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                let Ok(l) = line else { return };
                if tx.send(l).is_err() {
                    return;
                }
            }
        });
        let mut me = Self {
            child,
            stdin: Some(stdin),
            lines,
            reaped: false,
            death_reported: false,
        };
        let first = me.answer("ready")?;
        if first != "ready" {
            bail!("the Zenoh bridge said {first:?} instead of ready");
        }
        Ok(me)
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

    fn answer(&mut self, what: &str) -> Result<String> {
        match self.lines.recv_timeout(ANSWER_TIMEOUT) {
            Ok(l) => Ok(l),
            Err(RecvTimeoutError::Timeout) => bail!(
                "the Zenoh bridge did not answer ({what}) within {} s",
                ANSWER_TIMEOUT.as_secs()
            ),
            Err(RecvTimeoutError::Disconnected) => {
                let status = self.child.wait().ok();
                self.reaped = true;
                bail!("the Zenoh bridge ended before it answered ({what}): {status:?}")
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

    /// Let go of the ensemble's ports (before their clean-up); the Zenoh session stays.
    pub fn release(&mut self) -> Result<()> {
        if self.reaped {
            bail!("the Zenoh bridge had already ended");
        }
        self.send("release")?;
        let line = self.answer("release")?;
        if line != "released" {
            bail!("the Zenoh bridge said {line:?} instead of released");
        }
        Ok(())
    }

    /// Publish `summary` to the ground; the bridge's report (the summary's `zenoh`).
    pub fn finish(
        mut self,
        summary: &serde_json::Value,
        run_dir: &Path,
    ) -> Result<serde_json::Value> {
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
        let status = self.child.wait()?;
        self.reaped = true;
        let _ = std::fs::remove_file(&path);
        if !status.success() {
            bail!("the Zenoh bridge exited with {status}");
        }
        Ok(report)
    }
}

impl Drop for GroundLink {
    fn drop(&mut self) {
        if self.reaped {
            return;
        }
        // EOF on its stdin: it lets go of everything and exits. Killed only if it hangs.
        self.stdin = None;
        let deadline = std::time::Instant::now() + ANSWER_TIMEOUT;
        loop {
            match self.child.try_wait() {
                Ok(Some(_)) | Err(_) => return,
                Ok(None) if std::time::Instant::now() >= deadline => {
                    let _ = self.child.kill();
                    let _ = self.child.wait();
                    return;
                }
                Ok(None) => std::thread::sleep(Duration::from_millis(10)),
            }
        }
    }
}
