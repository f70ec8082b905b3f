//! A tmux server of a test's own, to use a terminal program as a person does: start it, read
//! the screen with `capture-pane`, press keys with `send-keys` (tmux: tools/install-deps).

use std::process::Command;
use std::time::{Duration, Instant};

/// A tmux server of the test's own (`-L NAME`, no config file: never the developer's server,
/// its environment or shell), killed when the test ends, however it ends.
pub struct Tmux(String);

impl Tmux {
    fn tmux(&self) -> Command {
        let mut c = Command::new("tmux");
        c.args(["-L", &self.0, "-f", "/dev/null"]);
        c
    }

    pub fn start(name: &str, command: &str) -> Self {
        let t = Self(name.to_string());
        let out = t
            .tmux()
            // -u: UTF-8 whatever the locale (CI has none); a fixed size, as a person's window;
            // the command through sh, whatever the login shell.
            .args([
                "-u",
                "new-session",
                "-d",
                "-s",
                name,
                "-x",
                "160",
                "-y",
                "48",
            ])
            .args(["sh", "-c", command])
            .output()
            .expect("tmux (tools/install-deps installs it)");
        assert!(out.status.success(), "tmux: {out:?}");
        t
    }

    pub fn screen(&self) -> String {
        let out = self
            .tmux()
            .args(["capture-pane", "-p", "-t", &self.0])
            .output()
            .expect("capture-pane");
        String::from_utf8_lossy(&out.stdout).into_owned()
    }

    pub fn keys(&self, keys: &str) {
        let out = self
            .tmux()
            .args(["send-keys", "-t", &self.0, keys])
            .output()
            .expect("send-keys");
        assert!(out.status.success());
    }

    /// Wait up to `timeout` for a screen `ok` accepts; the last screen either way.
    pub fn wait_for(&self, timeout: Duration, ok: impl Fn(&str) -> bool) -> (bool, String) {
        let deadline = Instant::now() + timeout;
        loop {
            let s = self.screen();
            if ok(&s) {
                return (true, s);
            }
            if Instant::now() > deadline {
                return (false, s);
            }
            std::thread::sleep(Duration::from_millis(200));
        }
    }
}

impl Drop for Tmux {
    fn drop(&mut self) {
        let _ = self.tmux().arg("kill-server").output();
    }
}

/// The number before " Hz" in the row whose first cell is `first` (a process or a topic).
pub fn rate_in_row(screen: &str, first: &str) -> Option<f64> {
    let row = screen.lines().find(|l| {
        l.trim_start_matches(['│', ' '])
            .split_whitespace()
            .next()
            .is_some_and(|w| w == first)
    })?;
    let cells: Vec<&str> = row.split_whitespace().collect();
    let hz = cells.iter().position(|c| *c == "Hz")?;
    cells.get(hz.checked_sub(1)?)?.parse().ok()
}
