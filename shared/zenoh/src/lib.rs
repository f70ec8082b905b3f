//! The ground link over Zenoh: what `aerograsp zenoh-bridge` publishes and answers, and the
//! client side that `aerograsp status|top|swap --zenoh ENDPOINT` use from another machine.
//!
//! Keys (`PREFIX` is the ensemble's iceoryx2 prefix):
//! - `aerograsp/PREFIX/<topic>`: each published topic in JSON: the bus topics as the sample
//!   (the same fields as a recording's messages) plus `publisher_pid` and `bridge_put_ns`,
//!   `status` as `aerograsp status --json` prints it plus `topic_rates`, each new swap or
//!   fail-over record on `swaps` / `failovers`, the run's summary on `summary` at the end;
//! - `aerograsp/PREFIX/control/status` (queryable): the newest status;
//! - `aerograsp/PREFIX/control/swap` (queryable): payload `{"role","to","token"}`, answered
//!   with the supervisor's swap record or `{"result":"refused","reason":...}`.
//!
//! Everything is JSON text (`application/json`): a ground station needs no schema of ours.

use std::time::Duration;

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use zenoh::Wait;

/// The root of every key.
pub const ROOT: &str = "aerograsp";

/// `aerograsp/PREFIX/TOPIC`.
pub fn topic_key(prefix: &str, topic: &str) -> String {
    format!("{ROOT}/{prefix}/{topic}")
}

/// `aerograsp/PREFIX/control/WHAT` (`status`, `swap`).
pub fn control_key(prefix: &str, what: &str) -> String {
    format!("{ROOT}/{prefix}/control/{what}")
}

/// The prefix a key of ours names (`aerograsp/PREFIX/...`).
pub fn prefix_of(key: &str) -> Option<&str> {
    let rest = key.strip_prefix(ROOT)?.strip_prefix('/')?;
    rest.split('/').next().filter(|p| !p.is_empty())
}

/// A Zenoh configuration with nothing implicit: no multicast or gossip scouting (a flight stack
/// does not announce itself to whatever shares its network, nor dial peers others tell it of,
/// and tests running side by side must never meet); peers are only those named.
fn base_config(mode: &str) -> Result<zenoh::Config> {
    let mut c = zenoh::Config::default();
    let set = |c: &mut zenoh::Config, k: &str, v: &str| {
        c.insert_json5(k, v)
            .map_err(|e| anyhow::anyhow!("zenoh config {k} = {v}: {e}"))
    };
    set(&mut c, "mode", &format!("{mode:?}"))?;
    set(&mut c, "scouting/multicast/enabled", "false")?;
    set(&mut c, "scouting/gossip/enabled", "false")?;
    Ok(c)
}

fn json_list(items: &[String]) -> String {
    serde_json::to_string(items).unwrap_or_else(|_| "[]".into())
}

/// The bridge's session: a peer listening on `endpoint`, also connecting to `connect`.
pub fn open_listening(endpoint: &str, connect: &[String]) -> Result<zenoh::Session> {
    let mut c = base_config("peer")?;
    c.insert_json5("listen/endpoints", &json_list(&[endpoint.to_string()]))
        .map_err(|e| anyhow::anyhow!("zenoh listen endpoint {endpoint}: {e}"))?;
    if !connect.is_empty() {
        c.insert_json5("connect/endpoints", &json_list(connect))
            .map_err(|e| anyhow::anyhow!("zenoh connect endpoints: {e}"))?;
    }
    zenoh::open(c)
        .wait()
        .map_err(|e| anyhow::anyhow!("{e}"))
        .with_context(|| format!("opening a Zenoh session listening on {endpoint}"))
}

/// A ground station's session: a client of the bridge (or of a router) at `endpoint`.
pub fn open_client(endpoint: &str) -> Result<zenoh::Session> {
    let mut c = base_config("client")?;
    c.insert_json5("connect/endpoints", &json_list(&[endpoint.to_string()]))
        .map_err(|e| anyhow::anyhow!("zenoh connect endpoint {endpoint}: {e}"))?;
    zenoh::open(c)
        .wait()
        .map_err(|e| anyhow::anyhow!("{e}"))
        .with_context(|| {
            format!(
                "connecting to {endpoint} over Zenoh (is an ensemble with [zenoh] running there?)"
            )
        })
}

/// A `swap` query's payload.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SwapQuery {
    pub role: String,
    pub to: String,
    /// The swap token, hex.
    pub token: String,
    /// How long the bridge waits for the swap to commit or abort, s (default 30).
    #[serde(default)]
    pub timeout_s: Option<f64>,
}

/// Hex text (two digits a byte, either case, surrounding white space ignored) as bytes.
pub fn unhex(text: &str) -> Option<Vec<u8>> {
    let t = text.trim();
    if t.is_empty() || !t.len().is_multiple_of(2) {
        return None;
    }
    (0..t.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(t.get(i..i + 2)?, 16).ok())
        .collect()
}

pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// The fewest token bytes the bridge accepts: 128 bits, as the control token's.
pub const MIN_TOKEN_BYTES: usize = 16;

/// The secret a `swap` query must carry.
#[derive(Clone)]
pub struct SwapToken(Vec<u8>);

impl std::fmt::Debug for SwapToken {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "SwapToken({} bytes)", self.0.len())
    }
}

impl SwapToken {
    pub fn new(bytes: Vec<u8>) -> Result<Self> {
        if bytes.len() < MIN_TOKEN_BYTES {
            bail!(
                "a swap token has at least {MIN_TOKEN_BYTES} bytes ({} hex digits), got {}",
                2 * MIN_TOKEN_BYTES,
                bytes.len()
            );
        }
        Ok(Self(bytes))
    }

    /// Read a token file: hex text.
    pub fn load(path: &std::path::Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("reading the swap token {}", path.display()))?;
        let bytes = unhex(&text).with_context(|| format!("{}: not hex text", path.display()))?;
        Self::new(bytes).with_context(|| path.display().to_string())
    }

    /// Whether `offered` (hex) is this token; the comparison takes the same time wherever the
    /// first wrong digit is, so timing tells a guesser nothing.
    pub fn matches(&self, offered: &str) -> bool {
        let Some(o) = unhex(offered) else {
            return false;
        };
        if o.len() != self.0.len() {
            return false;
        }
        o.iter().zip(&self.0).fold(0u8, |acc, (a, b)| acc | (a ^ b)) == 0
    }
}

/// Why the bridge refused a query without asking the supervisor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SwapRefusal {
    Disabled,
    Unreadable,
    BadToken,
    Busy,
}

impl SwapRefusal {
    pub fn reason(self) -> &'static str {
        match self {
            Self::Disabled => "swaps over Zenoh are off (zenoh.allow_swap = false)",
            Self::Unreadable => {
                "the payload is not {\"role\":...,\"to\":...,\"token\":...[,\"timeout_s\":...]}"
            }
            Self::BadToken => "bad token",
            Self::Busy => "a swap asked over Zenoh is still in progress",
        }
    }

    pub fn json(self) -> String {
        serde_json::json!({"result": "refused", "reason": self.reason()}).to_string()
    }
}

/// Judge a `swap` query's payload before anything reaches the supervisor.
pub fn check_swap(
    payload: Option<&[u8]>,
    token: &SwapToken,
    allowed: bool,
    busy: bool,
) -> Result<SwapQuery, SwapRefusal> {
    if !allowed {
        return Err(SwapRefusal::Disabled);
    }
    let q: SwapQuery = payload
        .and_then(|p| serde_json::from_slice(p).ok())
        .ok_or(SwapRefusal::Unreadable)?;
    if !token.matches(&q.token) {
        return Err(SwapRefusal::BadToken);
    }
    if busy {
        return Err(SwapRefusal::Busy);
    }
    Ok(q)
}

/// One published sample per slot of `1/rate` of sample time: the first sample of each slot
/// goes out, the others are skipped (counted). On sample time, not arrival: the stream's rate
/// is the same in lockstep and real time. One per publisher (two generations during a swap
/// each keep their own grid).
#[derive(Debug, Clone)]
pub struct Downsampler {
    period_ns: u64,
    last_slot: Option<u64>,
    pub published: u64,
    pub skipped: u64,
}

impl Downsampler {
    pub fn new(rate_hz: f64) -> Self {
        Self {
            period_ns: (1e9 / rate_hz).round().max(1.0) as u64,
            last_slot: None,
            published: 0,
            skipped: 0,
        }
    }

    /// Whether the sample stamped `t_ns` is published.
    pub fn offer(&mut self, t_ns: u64) -> bool {
        let slot = t_ns / self.period_ns;
        // A stamp that goes back (a restarted publisher in a new generation, a new epoch)
        // starts the grid again rather than silencing the stream until time catches up.
        let take = match self.last_slot {
            None => true,
            Some(last) => slot != last,
        };
        if take {
            self.last_slot = Some(slot);
            self.published += 1;
        } else {
            self.skipped += 1;
        }
        take
    }
}

/// The status of the one ensemble (of `prefix`, or the only one) whose bridge answers on
/// `session` within `timeout`: its prefix and status JSON, or why there is not exactly one.
pub fn status_of(
    session: &zenoh::Session,
    endpoint: &str,
    prefix: Option<&str>,
    timeout: Duration,
) -> Result<(String, serde_json::Value)> {
    one_status(query_status(session, prefix, timeout)?, endpoint, prefix)
}

/// What one `status` query brought back: per prefix the status JSON.
fn query_status(
    session: &zenoh::Session,
    prefix: Option<&str>,
    timeout: Duration,
) -> Result<Vec<(String, serde_json::Value)>> {
    let key = control_key(prefix.unwrap_or("*"), "status");
    let replies = session
        .get(&key)
        .target(zenoh::query::QueryTarget::All)
        .timeout(timeout)
        .wait()
        .map_err(|e| anyhow::anyhow!("querying {key}: {e}"))?;
    let mut out = Vec::new();
    while let Ok(reply) = replies.recv() {
        match reply.result() {
            Ok(sample) => {
                let key = sample.key_expr().as_str().to_string();
                let text = sample.payload().try_to_string().unwrap_or_default();
                let value: serde_json::Value = serde_json::from_str(&text)
                    .with_context(|| format!("the reply on {key} is not JSON"))?;
                let p = prefix_of(&key).unwrap_or("?").to_string();
                out.push((p, value));
            }
            Err(e) => {
                let text = e.payload().try_to_string().unwrap_or_default().into_owned();
                bail!("the bridge answered {key} with an error: {text}");
            }
        }
    }
    out.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(out)
}

/// The one ensemble's status `query_status` found, or why there is not exactly one.
fn one_status(
    found: Vec<(String, serde_json::Value)>,
    endpoint: &str,
    prefix: Option<&str>,
) -> Result<(String, serde_json::Value)> {
    match found.len() {
        0 => bail!(
            "no ensemble answered over Zenoh at {endpoint}{}",
            prefix
                .map(|p| format!(" under prefix {p:?}"))
                .unwrap_or_default()
        ),
        1 => Ok(found.into_iter().next().expect("one")),
        n => bail!(
            "{n} ensembles answered at {endpoint} ({}); pick one with --prefix NAME",
            found
                .iter()
                .map(|(p, _)| p.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// Ask for a swap over Zenoh; the reply's JSON (the swap record or a refusal).
pub fn request_swap(
    session: &zenoh::Session,
    prefix: &str,
    q: &SwapQuery,
    timeout: Duration,
) -> Result<serde_json::Value> {
    let key = control_key(prefix, "swap");
    let replies = session
        .get(&key)
        .payload(serde_json::to_vec(q)?)
        .timeout(timeout)
        .wait()
        .map_err(|e| anyhow::anyhow!("querying {key}: {e}"))?;
    match replies.recv() {
        Ok(reply) => {
            let (ok, text) = match reply.result() {
                Ok(s) => (
                    true,
                    s.payload().try_to_string().unwrap_or_default().into_owned(),
                ),
                Err(e) => (
                    false,
                    e.payload().try_to_string().unwrap_or_default().into_owned(),
                ),
            };
            let v: serde_json::Value = serde_json::from_str(&text)
                .with_context(|| format!("the swap reply is not JSON: {text:?}"))?;
            if !ok && v.get("result").is_none() {
                bail!("the bridge answered with an error: {text}");
            }
            Ok(v)
        }
        Err(_) => bail!(
            "no answer on {key} within {:.0} s (no bridge of that prefix, or the swap took longer)",
            timeout.as_secs_f64()
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_carry_the_prefix_and_give_it_back() {
        assert_eq!(
            topic_key("p1", "vehicle_state"),
            "aerograsp/p1/vehicle_state"
        );
        assert_eq!(control_key("p1", "swap"), "aerograsp/p1/control/swap");
        assert_eq!(prefix_of("aerograsp/p1/control/status"), Some("p1"));
        assert_eq!(prefix_of("other/p1/x"), None);
        assert_eq!(prefix_of("aerograsp//x"), None);
    }

    #[test]
    fn the_downsampler_takes_the_first_sample_of_each_slot() {
        // 500 Hz in, 50 Hz out: one in ten, on sample time.
        let mut d = Downsampler::new(50.0);
        let taken: Vec<u64> = (0..100u64)
            .map(|i| i * 2_000_000)
            .filter(|t| d.offer(*t))
            .collect();
        assert_eq!(taken.len(), 10);
        assert_eq!(taken[1] - taken[0], 20_000_000);
        assert_eq!((d.published, d.skipped), (10, 90));
        // Slower than the rate: every sample goes out.
        let mut d = Downsampler::new(50.0);
        assert!((0..10u64).all(|i| d.offer(i * 100_000_000)));
        // Time going back restarts the grid instead of silencing the stream.
        let mut d = Downsampler::new(50.0);
        assert!(d.offer(10_000_000_000));
        assert!(d.offer(1_000_000));
        assert!(!d.offer(1_500_000));
    }

    #[test]
    fn tokens_match_exactly_and_refuse_short_or_malformed_ones() {
        let t = SwapToken::new((0u8..16).collect()).unwrap();
        let good = hex(&(0u8..16).collect::<Vec<_>>());
        assert!(t.matches(&good));
        assert!(t.matches(&good.to_uppercase()));
        let mut wrong = good.clone();
        wrong.replace_range(31..32, "e");
        assert!(!t.matches(&wrong));
        assert!(!t.matches(&good[..30]));
        assert!(!t.matches("zz"));
        assert!(!t.matches(""));
        assert!(SwapToken::new(vec![1; 15]).is_err());
        assert_eq!(unhex(" 0a0B \n"), Some(vec![10, 11]));
        assert_eq!(unhex("abc"), None);
    }

    #[test]
    fn swap_queries_are_judged_before_the_supervisor_hears_them() {
        let t = SwapToken::new(vec![7; 16]).unwrap();
        let ok = serde_json::json!({"role": "attitude", "to": "pid", "token": hex(&[7; 16])})
            .to_string();
        let bad = serde_json::json!({"role": "attitude", "to": "pid", "token": hex(&[8; 16])})
            .to_string();
        let q = check_swap(Some(ok.as_bytes()), &t, true, false).unwrap();
        assert_eq!((q.role.as_str(), q.to.as_str()), ("attitude", "pid"));
        assert_eq!(
            check_swap(Some(bad.as_bytes()), &t, true, false).unwrap_err(),
            SwapRefusal::BadToken
        );
        assert_eq!(
            check_swap(Some(ok.as_bytes()), &t, false, false).unwrap_err(),
            SwapRefusal::Disabled
        );
        assert_eq!(
            check_swap(Some(ok.as_bytes()), &t, true, true).unwrap_err(),
            SwapRefusal::Busy
        );
        // A bad token is refused as such even while a swap runs: no oracle for the busy state.
        assert_eq!(
            check_swap(Some(bad.as_bytes()), &t, true, true).unwrap_err(),
            SwapRefusal::BadToken
        );
        for junk in [
            None,
            Some(&b"{}"[..]),
            Some(b"not json"),
            Some(br#"{"role":"a","to":"b","token":"00","x":1}"#),
        ] {
            assert_eq!(
                check_swap(junk, &t, true, false).unwrap_err(),
                SwapRefusal::Unreadable
            );
        }
        let refusal: serde_json::Value =
            serde_json::from_str(&SwapRefusal::BadToken.json()).unwrap();
        assert_eq!(refusal["result"], "refused");
    }
}
