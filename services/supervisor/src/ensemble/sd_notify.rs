//! systemd's notification protocol (sd_notify(3)), for `Type=notify` units
//! (deploy/systemd/aerograsp.service): `READY=1` once every process is ready, `WATCHDOG=1`
//! from the monitoring pass at half `WatchdogSec`, `STOPPING=1` when the ensemble is being
//! stopped. Outside systemd (`NOTIFY_SOCKET` unset) every call does nothing.

use std::os::unix::net::{SocketAddr, UnixDatagram};
use std::time::{Duration, Instant};

pub struct Notifier {
    socket: UnixDatagram,
    to: SocketAddr,
    /// Half of `WatchdogSec`, when systemd asked for pings (for this process).
    ping_every: Option<Duration>,
    next_ping: Instant,
}

impl Notifier {
    /// From the environment systemd gives a `Type=notify` service; `None` outside one.
    pub fn from_env() -> Option<Self> {
        let path = std::env::var_os("NOTIFY_SOCKET")?;
        let path = path.to_str()?;
        let to = if let Some(name) = path.strip_prefix('@') {
            use std::os::linux::net::SocketAddrExt;
            SocketAddr::from_abstract_name(name.as_bytes()).ok()?
        } else {
            SocketAddr::from_pathname(path).ok()?
        };
        // WATCHDOG_PID, when set, names the process the watchdog is for.
        let for_us = std::env::var("WATCHDOG_PID")
            .ok()
            .is_none_or(|p| p.parse::<u32>().ok() == Some(std::process::id()));
        let ping_every = std::env::var("WATCHDOG_USEC")
            .ok()
            .and_then(|u| u.parse::<u64>().ok())
            .filter(|&u| u > 0 && for_us)
            .map(|u| Duration::from_micros(u / 2));
        Self::to(to, ping_every)
    }

    /// A notifier sending to `to` (tests: a socket of their own).
    pub fn to(to: SocketAddr, ping_every: Option<Duration>) -> Option<Self> {
        Some(Self {
            socket: UnixDatagram::unbound().ok()?,
            to,
            ping_every,
            next_ping: Instant::now(),
        })
    }

    /// Send one notification (newline-separated `KEY=value` lines). A failure is reported
    /// once by the caller's log, never fatal: systemd's bookkeeping must not stop a flight.
    pub fn send(&self, state: &str) -> std::io::Result<()> {
        self.socket
            .send_to_addr(state.as_bytes(), &self.to)
            .map(|_| ())
    }

    /// `WATCHDOG=1` when due.
    pub fn ping(&mut self) {
        let Some(every) = self.ping_every else {
            return;
        };
        let now = Instant::now();
        if now >= self.next_ping {
            self.next_ping = now + every;
            let _ = self.send("WATCHDOG=1");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn notifications_reach_the_socket_and_pings_come_at_their_interval() {
        let dir = std::env::temp_dir().join(format!("sd-notify-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("notify");
        let _ = std::fs::remove_file(&path);
        let server = UnixDatagram::bind(&path).unwrap();
        server
            .set_read_timeout(Some(Duration::from_secs(1)))
            .unwrap();
        let to = SocketAddr::from_pathname(&path).unwrap();
        let mut n = Notifier::to(to, Some(Duration::from_secs(3600))).unwrap();
        n.send("READY=1\nSTATUS=4 processes ready").unwrap();
        let mut buf = [0u8; 256];
        let len = server.recv(&mut buf).unwrap();
        assert_eq!(&buf[..len], b"READY=1\nSTATUS=4 processes ready");
        n.ping();
        n.ping(); // not due again for an hour
        let len = server.recv(&mut buf).unwrap();
        assert_eq!(&buf[..len], b"WATCHDOG=1");
        server.set_nonblocking(true).unwrap();
        assert!(server.recv(&mut buf).is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
