//! mocap-udp: motion capture as a real sensor. Reads aerograsp's pose datagrams
//! (`aerograsp_mocap`, README "Motion capture over UDP") from `[mocap_udp] listen` and
//! publishes the vehicle's body (`body_id`) on `mocap_pose`, stamped when the pose was taken:
//! the datagram's arrival as the kernel stamped it, minus the latency the motion-capture system
//! reports, minus `extra_latency_ms`. Refused and counted, never published: malformed
//! datagrams (by reason), senders other than `from`, sequences that do not increase (a replay;
//! a restarted sender may start over once 1 s has passed since the last pose accepted), poses
//! older than `max_latency_ms` on arrival, and poses whose sample time is not after the last
//! one published (the sender's latency figure jittered by more than a frame). What queued
//! before the first cycle is discarded; at most [`MAX_DATAGRAMS_PER_CYCLE`] are read a cycle.

use aerograsp_bus::Publisher;
use aerograsp_config::MocapUdpConfig;
use aerograsp_mocap::{enable_arrival_stamps, recv_stamped, PoseDatagram, WireError};
use aerograsp_runtime::{Cycle, Service, ServiceArgs, ServiceContext};
use aerograsp_samples::*;
use anyhow::{anyhow, Context, Result};

pub fn run(args: ServiceArgs) -> Result<()> {
    let mut ctx = ServiceContext::start(args)?;
    let mut service = MocapUdp::start(&mut ctx)?;
    let result = ctx.run_loop(|ctx, cycle| service.step(ctx, cycle));
    service.write_report(&ctx)?;
    result
}

/// This long after the last pose accepted, a sender may start its sequence over.
const SEQUENCE_RESET_NS: u64 = 1_000_000_000;
/// Datagrams read per cycle at most: a flood cannot hold the cycle.
pub const MAX_DATAGRAMS_PER_CYCLE: usize = 64;

#[derive(Debug, Default, Clone, Copy)]
struct Counts {
    received: u64,
    published: u64,
    bad_length: u64,
    bad_magic: u64,
    bad_version: u64,
    bad_values: u64,
    other_body: u64,
    other_sender: u64,
    out_of_order: u64,
    discarded_at_start: u64,
    sequence_regress: u64,
    too_old: u64,
    /// Arrivals without a kernel stamp (stamped when read instead).
    unstamped: u64,
    /// Sum and maximum of (publish − sample time) of what was published, ns.
    age_sum_ns: u64,
    age_max_ns: u64,
}

impl Counts {
    /// Refused samples of the vehicle's own stream (another body or sender is not one: a
    /// motion-capture system streams every body it sees).
    fn refused(&self) -> u64 {
        self.bad_length
            + self.bad_magic
            + self.bad_version
            + self.bad_values
            + self.sequence_regress
            + self.too_old
            + self.out_of_order
    }
}

pub struct MocapUdp {
    cfg: MocapUdpConfig,
    socket: std::net::UdpSocket,
    out: Publisher<MocapPose>,
    extra_ns: u64,
    max_age_ns: u64,
    /// Newest sequence accepted and when; the newest sample time published.
    last: Option<(u64, u64)>,
    last_t_sample: u64,
    from: Option<(std::net::IpAddr, Option<u16>)>,
    started: bool,
    buf: [u8; 256],
    counts: Counts,
}

impl Service for MocapUdp {
    fn start(ctx: &mut ServiceContext) -> Result<Self> {
        let cfg = ctx
            .ensemble
            .mocap_udp
            .clone()
            .ok_or_else(|| anyhow!("mocap-udp needs a [mocap_udp] section"))?;
        let addr = cfg.listen_addr().map_err(|e| anyhow!("{e}"))?;
        let socket = std::net::UdpSocket::bind(addr)
            .with_context(|| format!("mocap_udp.listen: binding {addr}"))?;
        socket.set_nonblocking(true)?;
        enable_arrival_stamps(&socket).context("SO_TIMESTAMPNS")?;
        tracing::info!("mocap-udp: listening on {addr} for body {}", cfg.body_id);
        let from = cfg.from_addr().map_err(|e| anyhow!("{e}"))?;
        Ok(Self {
            last_t_sample: 0,
            from,
            started: false,
            extra_ns: (cfg.extra_latency_ms * 1e6) as u64,
            max_age_ns: (cfg.max_latency_ms * 1e6) as u64,
            cfg,
            socket,
            out: ctx.bus.publisher()?,
            last: None,
            buf: [0; 256],
            counts: Counts::default(),
        })
    }

    fn step(&mut self, ctx: &mut ServiceContext, _cycle: &Cycle) -> Result<()> {
        if !self.started {
            // Queued while the ensemble started: their age is known, but they are a burst of
            // the past, not motion capture.
            self.started = true;
            while recv_stamped(&self.socket, &mut self.buf).is_ok() {
                self.counts.discarded_at_start += 1;
            }
        }
        for _ in 0..MAX_DATAGRAMS_PER_CYCLE {
            let (n, sender, arrival, stamped) = match recv_stamped(&self.socket, &mut self.buf) {
                Ok(r) => r,
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                Err(e) => return Err(anyhow!("mocap_udp: receive: {e}")),
            };
            self.counts.received += 1;
            if let Some((ip, port)) = self.from {
                let ok = sender.is_some_and(|a| a.ip() == ip && port.is_none_or(|p| a.port() == p));
                if !ok {
                    self.counts.other_sender += 1;
                    continue;
                }
            }
            if !stamped {
                self.counts.unstamped += 1;
            }
            let pose = match PoseDatagram::decode(&self.buf[..n.min(self.buf.len())]) {
                Ok(p) => p,
                Err(e) => {
                    match e {
                        WireError::Length => self.counts.bad_length += 1,
                        WireError::Magic => self.counts.bad_magic += 1,
                        WireError::Version => self.counts.bad_version += 1,
                        WireError::Values => self.counts.bad_values += 1,
                    }
                    continue;
                }
            };
            if pose.body_id != self.cfg.body_id {
                self.counts.other_body += 1;
                continue;
            }
            if let Some((seq, at)) = self.last {
                if pose.sequence <= seq && arrival.saturating_sub(at) < SEQUENCE_RESET_NS {
                    self.counts.sequence_regress += 1;
                    continue;
                }
            }
            let latency = pose.latency_us as u64 * 1000 + self.extra_ns;
            if latency > self.max_age_ns || latency > arrival {
                self.counts.too_old += 1;
                continue;
            }
            let t_sample = arrival - latency;
            if t_sample <= self.last_t_sample {
                self.counts.out_of_order += 1;
                continue;
            }
            self.last = Some((pose.sequence, arrival));
            self.last_t_sample = t_sample;
            let sample = MocapPose {
                position_m: pose.position_m,
                attitude_wxyz: pose.attitude_wxyz,
                ..Default::default()
            };
            let now = ctx.now_ns();
            self.out.publish(sample, t_sample, now)?;
            self.counts.published += 1;
            let age = now.saturating_sub(t_sample);
            self.counts.age_sum_ns += age;
            self.counts.age_max_ns = self.counts.age_max_ns.max(age);
        }
        ctx.set_law_rejects(self.counts.refused());
        Ok(())
    }
}

impl MocapUdp {
    fn write_report(&self, ctx: &ServiceContext) -> Result<()> {
        let c = &self.counts;
        let report = serde_json::json!({
            "listen": self.cfg.listen,
            "body_id": self.cfg.body_id,
            "received": c.received,
            "published": c.published,
            "refused": {
                "length": c.bad_length,
                "magic": c.bad_magic,
                "version": c.bad_version,
                "values": c.bad_values,
                "other_body": c.other_body,
                "other_sender": c.other_sender,
                "out_of_order": c.out_of_order,
                "sequence_regress": c.sequence_regress,
                "too_old": c.too_old,
            },
            "unstamped": c.unstamped,
            "discarded_at_start": c.discarded_at_start,
            "age_at_publish_ms": {
                "mean": if c.published > 0 { c.age_sum_ns as f64 * 1e-6 / c.published as f64 } else { 0.0 },
                "max": c.age_max_ns as f64 * 1e-6,
            },
        });
        ctx.write_report("mocap-udp", &report)
    }
}
