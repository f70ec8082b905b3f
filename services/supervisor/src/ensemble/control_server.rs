//! The supervisor's end of the control channel (`<prefix>/control`, iceoryx2
//! request-response): `status` is answered at once, `swap` when the swap commits, aborts or is
//! refused (an [`Event::Reply`] of the supervisor's pass), `stop` at once (the run then ends as
//! on Ctrl-C).
//!
//! Every request must carry the run's token (`RUN_DIR/control.token`, mode 0600: only the run's
//! owner can read it), and each client is rate-limited, so a process that floods the channel
//! is answered "refused" cheaply and never keeps a legitimate `status` or `swap` waiting (each
//! client has at most 2 requests in flight, so a pass serves every client in turn).

use std::collections::BTreeMap;
use std::io::Write;
use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};

use aerograsp_bus::{Bus, ControlCall, ControlServer};
use aerograsp_protocol::{
    Ack, ControlReply, Refusal, CONTROL_OBSERVE, CONTROL_STATUS, CONTROL_STOP, CONTROL_SWAP,
    CONTROL_TOKEN_LEN,
};
use anyhow::{Context, Result};

use super::events::CallId;
use super::members::Children;
use super::supervisor::Supervisor;

/// The token file inside the run directory.
pub const TOKEN_FILE: &str = "control.token";
/// Beside the default run directory of a prefix when the run keeps its files elsewhere
/// (`--run-dir`): the path of that directory, so the CLI finds the token by prefix alone.
pub const RUN_DIR_POINTER: &str = "run_dir";

/// Requests a client may send in a burst, and per second after it.
const CLIENT_BURST: f64 = 20.0;
const CLIENT_PER_S: f64 = 10.0;
/// Requests served per pass at most (the rest wait for the next pass, milliseconds later).
const PER_PASS: usize = 32;

/// A fresh random token, written to `RUN_DIR/control.token` readable by the owner only.
pub fn create_token(run_dir: &Path) -> Result<[u8; CONTROL_TOKEN_LEN]> {
    let token: [u8; CONTROL_TOKEN_LEN] = rand::random();
    let path = run_dir.join(TOKEN_FILE);
    let _ = std::fs::remove_file(&path);
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .open(&path)
        .with_context(|| format!("creating {}", path.display()))?;
    // The mode of create_new is filtered by the umask; make sure it is 0600 whatever it was.
    f.set_permissions(std::fs::Permissions::from_mode(0o600))?;
    f.write_all(hex(&token).as_bytes())?;
    Ok(token)
}

/// The token of the run whose files are in `run_dir`.
pub fn read_token(run_dir: &Path) -> Result<[u8; CONTROL_TOKEN_LEN], String> {
    let path = run_dir.join(TOKEN_FILE);
    let text = std::fs::read_to_string(&path).map_err(|e| {
        format!(
            "cannot read the control token {}: {e} (only the run's owner can; pass --run-dir if the run keeps its files elsewhere)",
            path.display()
        )
    })?;
    unhex(text.trim()).ok_or_else(|| format!("{}: not a control token", path.display()))
}

/// Where the run of `prefix` keeps its files: the default run directory, or the one its
/// pointer file names.
pub fn locate_run_dir(prefix: &str) -> PathBuf {
    let default = super::run::default_run_dir(prefix);
    match std::fs::read_to_string(default.join(RUN_DIR_POINTER)) {
        Ok(p) if !default.join(TOKEN_FILE).exists() => PathBuf::from(p.trim()),
        _ => default,
    }
}

/// Leave a pointer to `run_dir` at the prefix's default run directory (when they differ).
pub fn point_to(prefix: &str, run_dir: &Path) {
    let default = super::run::default_run_dir(prefix);
    let Ok(abs) = std::fs::canonicalize(run_dir) else {
        return;
    };
    if std::fs::canonicalize(&default).ok().as_deref() == Some(abs.as_path()) {
        return;
    }
    if std::fs::create_dir_all(&default).is_ok() {
        let _ = std::fs::remove_file(default.join(TOKEN_FILE));
        let _ = std::fs::write(
            default.join(RUN_DIR_POINTER),
            abs.to_string_lossy().as_bytes(),
        );
    }
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn unhex(s: &str) -> Option<[u8; CONTROL_TOKEN_LEN]> {
    if s.len() != 2 * CONTROL_TOKEN_LEN {
        return None;
    }
    let mut out = [0u8; CONTROL_TOKEN_LEN];
    for (i, o) in out.iter_mut().enumerate() {
        *o = u8::from_str_radix(s.get(2 * i..2 * i + 2)?, 16).ok()?;
    }
    Some(out)
}

/// Whether two tokens are equal, in time independent of where they differ.
fn same_token(a: &[u8; CONTROL_TOKEN_LEN], b: &[u8; CONTROL_TOKEN_LEN]) -> bool {
    a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// A token bucket: `burst` requests at once, `per_s` per second after.
#[derive(Debug, Clone, Copy)]
struct Bucket {
    level: f64,
    at_ns: u64,
}

impl Bucket {
    fn full(now_ns: u64) -> Self {
        Self {
            level: CLIENT_BURST,
            at_ns: now_ns,
        }
    }

    fn take(&mut self, now_ns: u64) -> bool {
        let dt = now_ns.saturating_sub(self.at_ns) as f64 * 1e-9;
        self.level = (self.level + dt * CLIENT_PER_S).min(CLIENT_BURST);
        self.at_ns = now_ns;
        if self.level >= 1.0 {
            self.level -= 1.0;
            true
        } else {
            false
        }
    }
}

/// Requests the control channel refused, by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ControlRefusals {
    pub bad_token: u64,
    pub rate_limited: u64,
}

/// What the channel decides about one request before acting on it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Admission {
    Admit,
    BadToken,
    RateLimited,
}

/// The admission rules, apart from the iceoryx2 ports (unit tested).
#[derive(Debug)]
struct Gate {
    token: [u8; CONTROL_TOKEN_LEN],
    clients: BTreeMap<u128, Bucket>,
    refusals: ControlRefusals,
}

impl Gate {
    fn new(token: [u8; CONTROL_TOKEN_LEN]) -> Self {
        Self {
            token,
            clients: BTreeMap::new(),
            refusals: ControlRefusals::default(),
        }
    }

    fn admit(&mut self, client: u128, token: &[u8; CONTROL_TOKEN_LEN], now_ns: u64) -> Admission {
        // The rate limit comes first: a flood of bad tokens costs as little as a flood of good.
        let bucket = self
            .clients
            .entry(client)
            .or_insert_with(|| Bucket::full(now_ns));
        if !bucket.take(now_ns) {
            self.refusals.rate_limited += 1;
            return Admission::RateLimited;
        }
        if !same_token(&self.token, token) {
            self.refusals.bad_token += 1;
            return Admission::BadToken;
        }
        Admission::Admit
    }
}

pub struct ControlPort {
    server: ControlServer,
    pending: BTreeMap<CallId, ControlCall>,
    next_call: u64,
    gate: Gate,
    stop_requested: bool,
}

impl ControlPort {
    pub fn new(bus: &Bus, token: [u8; CONTROL_TOKEN_LEN]) -> Result<Self> {
        Ok(Self {
            server: ControlServer::new(bus).context("opening the control channel")?,
            pending: BTreeMap::new(),
            next_call: 1,
            gate: Gate::new(token),
            stop_requested: false,
        })
    }

    /// A `stop` request arrived.
    pub fn stop_requested(&self) -> bool {
        self.stop_requested
    }

    pub fn refusals(&self) -> ControlRefusals {
        self.gate.refusals
    }

    fn refuse(&self, call: &ControlCall, reason: &str) {
        let reply = ControlReply::Refused(Refusal::new(reason, None, None));
        let _ = self.server.reply(call, &reply.to_json());
    }

    /// Take the waiting requests (at most PER_PASS) to the supervisor.
    pub fn serve<C: Children>(&mut self, sup: &mut Supervisor<C>, wall_ns: u64) -> Result<()> {
        for _ in 0..PER_PASS {
            let Some(call) = self.server.receive()? else {
                break;
            };
            let req = *call.payload();
            let client = call.header().client_id().value();
            match self.gate.admit(client, &req.token, wall_ns) {
                Admission::Admit => {}
                Admission::BadToken => {
                    self.refuse(&call, "bad control token (see RUN_DIR/control.token)");
                    continue;
                }
                Admission::RateLimited => {
                    self.refuse(&call, "rate limited: too many requests from this client");
                    continue;
                }
            }
            match req.kind {
                CONTROL_STATUS => {
                    let reply = ControlReply::Status(Box::new(sup.status(wall_ns)));
                    let _ = self.server.reply(&call, &reply.to_json());
                }
                CONTROL_SWAP => {
                    let id = CallId(self.next_call);
                    self.next_call += 1;
                    self.pending.insert(id, call);
                    sup.request_swap(&req.role(), &req.variant(), Some(id), wall_ns);
                }
                CONTROL_STOP => {
                    self.stop_requested = true;
                    let reply = ControlReply::Stopping(Ack {
                        result: "stopping".into(),
                    });
                    let _ = self.server.reply(&call, &reply.to_json());
                }
                CONTROL_OBSERVE => match req.role().parse::<u32>() {
                    Ok(pid) if pid > 1 => {
                        sup.observers.insert(pid);
                        let reply = ControlReply::Stopping(Ack {
                            result: "observing".into(),
                        });
                        let _ = self.server.reply(&call, &reply.to_json());
                    }
                    _ => self.refuse(&call, "observe: the request carries no process id"),
                },
                other => self.refuse(&call, &format!("unknown request kind {other}")),
            }
        }
        Ok(())
    }

    /// Answer a pending call (a client that gave up is not an error).
    pub fn answer(&mut self, call: CallId, reply: &ControlReply) {
        if let Some(c) = self.pending.remove(&call) {
            let _ = self.server.reply(&c, &reply.to_json());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;

    #[test]
    fn only_the_runs_token_is_admitted() {
        let token = [7u8; CONTROL_TOKEN_LEN];
        let mut g = Gate::new(token);
        assert_eq!(g.admit(1, &token, 0), Admission::Admit);
        let mut forged = token;
        forged[15] ^= 1;
        assert_eq!(g.admit(1, &forged, 0), Admission::BadToken);
        assert_eq!(g.admit(2, &[0; CONTROL_TOKEN_LEN], 0), Admission::BadToken);
        assert_eq!(g.refusals.bad_token, 2);
    }

    #[test]
    fn a_flooding_client_is_limited_and_others_are_not() {
        let token = [1u8; CONTROL_TOKEN_LEN];
        let mut g = Gate::new(token);
        let admitted = (0..1000).filter(|_| g.admit(9, &token, S) == Admission::Admit);
        assert_eq!(admitted.count(), CLIENT_BURST as usize);
        assert_eq!(g.refusals.rate_limited, 1000 - CLIENT_BURST as u64);
        // Another client is served at once.
        assert_eq!(g.admit(10, &token, S), Admission::Admit);
        // The flooder gets CLIENT_PER_S a second back.
        let later = (0..100)
            .filter(|_| g.admit(9, &token, 2 * S) == Admission::Admit)
            .count();
        assert_eq!(later, CLIENT_PER_S as usize);
    }

    #[test]
    fn the_token_file_is_the_owners_only_and_reads_back() {
        let dir = std::env::temp_dir().join(format!("aerograsp-token-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let t = create_token(&dir).unwrap();
        let mode = std::fs::metadata(dir.join(TOKEN_FILE))
            .unwrap()
            .permissions()
            .mode();
        assert_eq!(mode & 0o777, 0o600);
        assert_eq!(read_token(&dir).unwrap(), t);
        assert_ne!(create_token(&dir).unwrap(), t, "a new run, a new token");
        std::fs::write(dir.join(TOKEN_FILE), "zz").unwrap();
        assert!(read_token(&dir).is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
