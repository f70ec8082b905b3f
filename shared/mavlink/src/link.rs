//! A MAVLink 2 link over UDP: non-blocking, one frame reader allocated once, and (`udpin`) every
//! peer that has sent something in the last [`PEER_EXPIRY_NS`] gets what is sent.

use std::io::{self, Read};
use std::net::{SocketAddr, UdpSocket};

use mavlink::dialects::common::MavMessage;
use mavlink::error::MessageReadError;
use mavlink::{MavHeader, MavlinkReader};

/// How many peers a `udpin` link serves at once (a bridge, a ground station, a CLI).
pub const MAX_PEERS: usize = 8;
/// A `udpin` peer silent for this long is no longer sent to.
pub const PEER_EXPIRY_NS: u64 = 5_000_000_000;
/// Largest MAVLink 2 frame.
const MAX_FRAME: usize = 280;

/// Where the link sends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// Bound to a known port: answer whoever sends to it.
    Listen,
    /// Send to this address from an ephemeral port.
    SendTo(SocketAddr),
}

/// What went over a link.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkCounters {
    pub received: u64,
    /// Frames that failed their CRC or did not parse (skipped, never acted on).
    pub malformed: u64,
    pub sent: u64,
    pub send_errors: u64,
}

/// The datagrams of a socket as a byte stream for [`MavlinkReader`], remembering who sent the
/// one being read.
struct Datagrams {
    socket: UdpSocket,
    buf: [u8; 2048],
    len: usize,
    pos: usize,
    from: Option<SocketAddr>,
}

impl Read for Datagrams {
    fn read(&mut self, out: &mut [u8]) -> io::Result<usize> {
        if self.pos == self.len {
            let (n, from) = self.socket.recv_from(&mut self.buf)?;
            self.len = n;
            self.pos = 0;
            self.from = Some(from);
        }
        let n = (self.len - self.pos).min(out.len());
        out[..n].copy_from_slice(&self.buf[self.pos..self.pos + n]);
        self.pos += n;
        Ok(n)
    }
}

pub struct Link {
    socket: UdpSocket,
    direction: Direction,
    reader: MavlinkReader<Datagrams>,
    header: MavHeader,
    peers: [(Option<SocketAddr>, u64); MAX_PEERS],
    out: [u8; MAX_FRAME],
    pub counters: LinkCounters,
}

impl Link {
    /// `udpin` binds `addr`; `udpout` binds an ephemeral port and sends to `addr`.
    pub fn open(
        direction: Direction,
        bind: SocketAddr,
        system_id: u8,
        component_id: u8,
    ) -> io::Result<Self> {
        let socket = UdpSocket::bind(bind)?;
        socket.set_nonblocking(true)?;
        let source = Datagrams {
            socket: socket.try_clone()?,
            buf: [0; 2048],
            len: 0,
            pos: 0,
            from: None,
        };
        Ok(Self {
            socket,
            direction,
            reader: MavlinkReader::with_capacity(4096, source),
            header: MavHeader {
                system_id: system_id as u32,
                component_id,
                sequence: 0,
            },
            peers: [(None, 0); MAX_PEERS],
            out: [0; MAX_FRAME],
            counters: LinkCounters::default(),
        })
    }

    /// A link from a `[mavlink]`-style URL.
    pub fn from_url(url: &str, system_id: u8, component_id: u8) -> Result<Self, String> {
        let (direction, bind) = match url.split_once(':') {
            Some(("udpin", _)) => {
                let addr = resolve(url)?;
                (Direction::Listen, addr)
            }
            Some(("udpout" | "udp", _)) => {
                let addr = resolve(url)?;
                let any: SocketAddr = if addr.is_ipv4() {
                    "0.0.0.0:0".parse().unwrap()
                } else {
                    "[::]:0".parse().unwrap()
                };
                (Direction::SendTo(addr), any)
            }
            _ => {
                return Err(format!(
                    "{url:?}: expected udpin:HOST:PORT or udpout:HOST:PORT"
                ))
            }
        };
        Self::open(direction, bind, system_id, component_id)
            .map_err(|e| format!("{url:?}: cannot open the UDP socket: {e}"))
    }

    pub fn local_addr(&self) -> io::Result<SocketAddr> {
        self.socket.local_addr()
    }

    /// The next message waiting, with its sender's header and address; `None` when nothing is
    /// (never blocks). Malformed frames are skipped and counted.
    pub fn recv(&mut self, now_ns: u64) -> Option<(MavHeader, MavMessage, SocketAddr)> {
        loop {
            match self.reader.read_any_message::<MavMessage>() {
                Ok((h, m)) => {
                    self.counters.received += 1;
                    let from = self.reader.get_ref().from?;
                    self.heard(from, now_ns);
                    return Some((h, m, from));
                }
                Err(MessageReadError::Io(e)) => {
                    if e.kind() != io::ErrorKind::WouldBlock {
                        self.counters.malformed += 1;
                    }
                    return None;
                }
                Err(_) => self.counters.malformed += 1,
            }
        }
    }

    fn heard(&mut self, from: SocketAddr, now_ns: u64) {
        if self.direction != Direction::Listen {
            return;
        }
        if let Some(p) = self.peers.iter_mut().find(|p| p.0 == Some(from)) {
            p.1 = now_ns;
            return;
        }
        // A free slot or the stalest one.
        let slot = self
            .peers
            .iter_mut()
            .min_by_key(|p| if p.0.is_none() { 0 } else { p.1.max(1) })
            .expect("MAX_PEERS > 0");
        *slot = (Some(from), now_ns);
    }

    /// How many peers are served now.
    pub fn peers(&self, now_ns: u64) -> usize {
        match self.direction {
            Direction::SendTo(_) => 1,
            Direction::Listen => self.live_peers(now_ns).count(),
        }
    }

    fn live_peers(&self, now_ns: u64) -> impl Iterator<Item = SocketAddr> + '_ {
        self.peers
            .iter()
            .filter(move |p| now_ns.saturating_sub(p.1) < PEER_EXPIRY_NS)
            .filter_map(|p| p.0)
    }

    /// Send `msg` (MAVLink 2) to the link's peer or peers.
    pub fn send(&mut self, msg: &MavMessage, now_ns: u64) {
        let len = {
            let mut w: &mut [u8] = &mut self.out;
            match mavlink::write_v2_msg(&mut w, self.header, msg) {
                Ok(n) => n,
                Err(_) => {
                    self.counters.send_errors += 1;
                    return;
                }
            }
        };
        self.header.sequence = self.header.sequence.wrapping_add(1);
        let frame = &self.out[..len];
        match self.direction {
            Direction::SendTo(to) => send_frame(&self.socket, &mut self.counters, frame, to),
            Direction::Listen => {
                for (peer, heard) in self.peers {
                    if let Some(to) = peer {
                        if now_ns.saturating_sub(heard) < PEER_EXPIRY_NS {
                            send_frame(&self.socket, &mut self.counters, frame, to);
                        }
                    }
                }
            }
        }
    }
}

fn send_frame(socket: &UdpSocket, counters: &mut LinkCounters, frame: &[u8], to: SocketAddr) {
    match socket.send_to(frame, to) {
        Ok(_) => counters.sent += 1,
        // A full socket buffer or a peer not listening (ECONNREFUSED on loopback): the frame is
        // lost, as UDP loses it; counted.
        Err(_) => counters.send_errors += 1,
    }
}

fn resolve(url: &str) -> Result<SocketAddr, String> {
    use std::net::ToSocketAddrs;
    let addr = url.split_once(':').map(|x| x.1).unwrap_or("");
    addr.to_socket_addrs()
        .map_err(|e| format!("{url:?}: {addr:?} is not HOST:PORT ({e})"))?
        .next()
        .ok_or_else(|| format!("{url:?}: {addr:?} resolves to no address"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::HEARTBEAT_DATA;
    use mavlink::Message as _;

    fn heartbeat() -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA::default())
    }

    #[test]
    fn a_listening_link_answers_every_peer_that_spoke_and_counts_what_went_over() {
        let mut server = Link::from_url("udpin:127.0.0.1:0", 1, 1).unwrap();
        let port = server.local_addr().unwrap().port();
        let url = format!("udpout:127.0.0.1:{port}");
        let mut a = Link::from_url(&url, 2, 191).unwrap();
        let mut b = Link::from_url(&url, 3, 190).unwrap();
        // Nobody heard yet: nothing goes out.
        server.send(&heartbeat(), 0);
        assert_eq!(server.counters.sent, 0);
        a.send(&heartbeat(), 0);
        b.send(&heartbeat(), 0);
        let mut senders = Vec::new();
        for _ in 0..200 {
            if let Some((h, m, _)) = server.recv(1) {
                assert_eq!(m.message_id(), 0);
                senders.push(h.system_id);
            }
            if senders.len() == 2 {
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        senders.sort();
        assert_eq!(senders, vec![2, 3]);
        assert_eq!(server.peers(1), 2);
        server.send(&heartbeat(), 2);
        assert_eq!(server.counters.sent, 2);
        for link in [&mut a, &mut b] {
            let mut got = None;
            for _ in 0..200 {
                got = link.recv(3);
                if got.is_some() {
                    break;
                }
                std::thread::sleep(std::time::Duration::from_millis(1));
            }
            let (h, _, _) = got.expect("the server's heartbeat");
            assert_eq!((h.system_id, h.component_id), (1, 1));
        }
        // Silent peers expire.
        assert_eq!(server.peers(2 + PEER_EXPIRY_NS), 0);
    }

    #[test]
    fn garbage_is_counted_and_skipped_never_parsed_as_a_message() {
        let mut server = Link::from_url("udpin:127.0.0.1:0", 1, 1).unwrap();
        let to = server.local_addr().unwrap();
        let raw = UdpSocket::bind("127.0.0.1:0").unwrap();
        raw.send_to(&[0xFD, 9, 0, 0, 0, 1, 1, 0, 0, 0, 1, 2, 3], to)
            .unwrap();
        // A frame with a flipped CRC byte.
        let mut frame = [0u8; MAX_FRAME];
        let n = {
            let mut w: &mut [u8] = &mut frame;
            mavlink::write_v2_msg(&mut w, MavHeader::default(), &heartbeat()).unwrap()
        };
        frame[n - 1] ^= 0xFF;
        raw.send_to(&frame[..n], to).unwrap();
        std::thread::sleep(std::time::Duration::from_millis(20));
        for _ in 0..5 {
            assert!(server.recv(0).is_none());
        }
        assert_eq!(server.counters.received, 0);
    }
}
