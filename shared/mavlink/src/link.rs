//! A MAVLink link over UDP: non-blocking, each datagram decoded on its own (a malformed one
//! cannot swallow the next, and every frame is attributed to the datagram's sender), no heap
//! allocation after it is opened, and (`udpin`) sending to the peers it has been told to serve.

use std::io;
use std::net::{SocketAddr, UdpSocket};

use mavlink::dialects::common::MavMessage;
use mavlink::{MavHeader, MavlinkVersion, Message};

/// How many peers a `udpin` link serves at once (a bridge, a ground station, a CLI).
pub const MAX_PEERS: usize = 8;
/// A `udpin` peer silent for this long is no longer sent to.
pub const PEER_EXPIRY_NS: u64 = 5_000_000_000;
/// Largest MAVLink 2 frame.
const MAX_FRAME: usize = 280;
/// Largest datagram read whole (a longer one is refused as malformed).
const MAX_DATAGRAM: usize = 2048;
/// Frames decoded per `recv` drain at most, so a flood cannot hold a cycle.
pub const MAX_FRAMES_PER_DRAIN: usize = 256;

/// Where the link sends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// Bound to a known port: answer the peers admitted ([`Link::admit`]).
    Listen,
    /// Send to this address from an ephemeral port.
    SendTo(SocketAddr),
}

/// What went over a link.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkCounters {
    pub received: u64,
    /// Frames or datagram tails that failed their CRC, did not frame, or did not parse
    /// (unknown message): skipped, never acted on.
    pub malformed: u64,
    pub sent: u64,
    pub send_errors: u64,
    /// Peers not admitted because every slot held a live one.
    pub peers_refused: u64,
}

/// One decoded frame.
pub struct Frame {
    pub header: MavHeader,
    pub message: MavMessage,
    pub from: SocketAddr,
}

pub struct Link {
    socket: UdpSocket,
    direction: Direction,
    header: MavHeader,
    peers: [(Option<SocketAddr>, u64); MAX_PEERS],
    out: [u8; MAX_FRAME],
    datagram: [u8; MAX_DATAGRAM + 1],
    len: usize,
    pos: usize,
    from: Option<SocketAddr>,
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
        Ok(Self {
            socket,
            direction,
            header: MavHeader {
                system_id: system_id as u32,
                component_id,
                sequence: 0,
            },
            peers: [(None, 0); MAX_PEERS],
            out: [0; MAX_FRAME],
            datagram: [0; MAX_DATAGRAM + 1],
            len: 0,
            pos: 0,
            from: None,
            counters: LinkCounters::default(),
        })
    }

    /// A link from a `[mavlink]`-style URL.
    pub fn from_url(url: &str, system_id: u8, component_id: u8) -> Result<Self, String> {
        let (direction, bind) = match url.split_once(':') {
            Some(("udpin", _)) => (Direction::Listen, resolve(url)?),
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

    /// Throw away every datagram waiting (what queued before the first cycle); how many.
    pub fn discard_waiting(&mut self) -> u64 {
        let mut n = 0;
        while self.socket.recv_from(&mut self.datagram).is_ok() {
            n += 1;
        }
        self.len = 0;
        self.pos = 0;
        n
    }

    /// The next frame waiting; `None` when nothing is (never blocks). Malformed frames and
    /// datagram tails are skipped and counted.
    pub fn recv(&mut self) -> Option<Frame> {
        loop {
            if self.pos >= self.len {
                match self.socket.recv_from(&mut self.datagram) {
                    Ok((n, from)) if n <= MAX_DATAGRAM => {
                        self.len = n;
                        self.pos = 0;
                        self.from = Some(from);
                    }
                    // Longer than any MAVLink datagram we read whole: refused.
                    Ok(_) => {
                        self.counters.malformed += 1;
                        continue;
                    }
                    Err(e) => {
                        if e.kind() != io::ErrorKind::WouldBlock {
                            self.counters.malformed += 1;
                        }
                        return None;
                    }
                }
            }
            let from = self.from?;
            match decode_frame(&self.datagram[self.pos..self.len]) {
                Ok((header, message, used)) => {
                    self.pos += used;
                    self.counters.received += 1;
                    return Some(Frame {
                        header,
                        message,
                        from,
                    });
                }
                Err(()) => {
                    self.counters.malformed += 1;
                    // On to the next frame start in this datagram (a corrupt length byte must
                    // not make us skip a good frame after it; the CRC refuses a false start).
                    // (An empty datagram has no rest: nothing to index past.)
                    let rest = self.datagram.get(self.pos + 1..self.len).unwrap_or(&[]);
                    self.pos = rest
                        .iter()
                        .position(|&b| b == 0xFD || b == 0xFE)
                        .map_or(self.len, |i| self.pos + 1 + i);
                }
            }
        }
    }

    /// Serve `from` (a `udpin` link sends to the peers admitted in the last
    /// [`PEER_EXPIRY_NS`]); the caller admits only who it answers. A live peer is never
    /// displaced: with every slot live, a new one is refused and counted.
    pub fn admit(&mut self, from: SocketAddr, now_ns: u64) {
        if self.direction != Direction::Listen {
            return;
        }
        if let Some(p) = self.peers.iter_mut().find(|p| p.0 == Some(from)) {
            p.1 = now_ns;
            return;
        }
        match self
            .peers
            .iter_mut()
            .find(|p| p.0.is_none() || now_ns.saturating_sub(p.1) >= PEER_EXPIRY_NS)
        {
            Some(slot) => *slot = (Some(from), now_ns),
            None => self.counters.peers_refused += 1,
        }
    }

    /// How many peers are served now.
    pub fn peers(&self, now_ns: u64) -> usize {
        match self.direction {
            Direction::SendTo(_) => 1,
            Direction::Listen => self
                .peers
                .iter()
                .filter(|p| p.0.is_some() && now_ns.saturating_sub(p.1) < PEER_EXPIRY_NS)
                .count(),
        }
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

/// Decode the frame at the start of `b` (MAVLink 2, or 1): the header, the message and the
/// bytes it took; `Err` when `b` does not start with a whole frame that passes its CRC and
/// parses. Frames with an incompatibility flag are refused, signed ones among them: their
/// signatures are not verified here, and a signed frame taken unverified would only look
/// trusted.
fn decode_frame(b: &[u8]) -> Result<(MavHeader, MavMessage, usize), ()> {
    // (version, header length, payload length, system, component, sequence, message id)
    let (version, header_len, payload_len, system, component, sequence, id) =
        match *b.first().ok_or(())? {
            0xFD if b.len() >= 10 && b[2] == 0 => (
                MavlinkVersion::V2,
                10,
                b[1] as usize,
                b[5],
                b[6],
                b[4],
                u32::from_le_bytes([b[7], b[8], b[9], 0]),
            ),
            0xFE if b.len() >= 6 => (
                MavlinkVersion::V1,
                6,
                b[1] as usize,
                b[3],
                b[4],
                b[2],
                b[5] as u32,
            ),
            _ => return Err(()),
        };
    let crc_at = header_len + payload_len;
    let total = crc_at + 2;
    if b.len() < total {
        return Err(());
    }
    let expected = u16::from_le_bytes([b[crc_at], b[crc_at + 1]]);
    if mavlink::calculate_crc(&b[1..crc_at], MavMessage::extra_crc(id)) != expected {
        return Err(());
    }
    let message = MavMessage::parse(version, id, &b[header_len..crc_at]).map_err(|_| ())?;
    let header = MavHeader {
        system_id: system as u32,
        component_id: component,
        sequence,
    };
    Ok((header, message, total))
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

    fn heartbeat() -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA::default())
    }

    fn frame(system: u8) -> Vec<u8> {
        let mut out = [0u8; MAX_FRAME];
        let n = {
            let mut w: &mut [u8] = &mut out;
            let h = MavHeader {
                system_id: system as u32,
                component_id: 1,
                sequence: 7,
            };
            mavlink::write_v2_msg(&mut w, h, &heartbeat()).unwrap()
        };
        out[..n].to_vec()
    }

    fn drain(link: &mut Link) -> Vec<Frame> {
        let mut got = Vec::new();
        for _ in 0..100 {
            while let Some(f) = link.recv() {
                got.push(f);
            }
            std::thread::sleep(std::time::Duration::from_millis(2));
        }
        got
    }

    #[test]
    fn a_listening_link_answers_only_the_peers_it_admits() {
        let mut server = Link::from_url("udpin:127.0.0.1:0", 1, 1).unwrap();
        let port = server.local_addr().unwrap().port();
        let url = format!("udpout:127.0.0.1:{port}");
        let mut a = Link::from_url(&url, 2, 191).unwrap();
        let mut b = Link::from_url(&url, 3, 190).unwrap();
        // Nobody admitted yet: nothing goes out.
        server.send(&heartbeat(), 0);
        assert_eq!(server.counters.sent, 0);
        a.send(&heartbeat(), 0);
        b.send(&heartbeat(), 0);
        let got = drain(&mut server);
        let mut senders: Vec<u32> = got.iter().map(|f| f.header.system_id).collect();
        senders.sort();
        assert_eq!(senders, vec![2, 3]);
        // Only system 2 is answered.
        let from_a = got.iter().find(|f| f.header.system_id == 2).unwrap().from;
        server.admit(from_a, 1);
        assert_eq!(server.peers(1), 1);
        server.send(&heartbeat(), 2);
        assert_eq!(server.counters.sent, 1);
        assert_eq!(drain(&mut a).len(), 1);
        assert_eq!(drain(&mut b).len(), 0);
        // Silent peers expire.
        assert_eq!(server.peers(2 + PEER_EXPIRY_NS), 0);
    }

    #[test]
    fn a_malformed_datagram_is_counted_and_cannot_swallow_the_next() {
        let mut server = Link::from_url("udpin:127.0.0.1:0", 1, 1).unwrap();
        let to = server.local_addr().unwrap();
        let raw = UdpSocket::bind("127.0.0.1:0").unwrap();
        // A truncated frame (a header announcing 9 payload bytes, and nothing after it).
        raw.send_to(&[0xFD, 9, 0, 0, 0, 1, 1, 0, 0, 0, 1, 2, 3], to)
            .unwrap();
        // A frame with a flipped CRC byte, then a good one in the same datagram.
        let mut bad = frame(5);
        let n = bad.len();
        bad[n - 1] ^= 0xFF;
        bad.extend(frame(6));
        raw.send_to(&bad, to).unwrap();
        // An empty datagram, then a good frame from system 7.
        raw.send_to(&[], to).unwrap();
        raw.send_to(&frame(7), to).unwrap();
        let got = drain(&mut server);
        let systems: Vec<u32> = got.iter().map(|f| f.header.system_id).collect();
        assert_eq!(systems, vec![6, 7], "the good frames, each whole");
        assert_eq!(server.counters.received, 2);
        assert_eq!(
            server.counters.malformed, 3,
            "the truncated frame, the bad CRC and the empty datagram"
        );
        assert_eq!(got[0].header.sequence, 7);
    }

    #[test]
    fn a_signed_frame_is_refused_and_a_good_frame_behind_a_corrupt_one_is_found() {
        let mut server = Link::from_url("udpin:127.0.0.1:0", 1, 1).unwrap();
        let to = server.local_addr().unwrap();
        let raw = UdpSocket::bind("127.0.0.1:0").unwrap();
        // Signed: the flag set, the CRC recomputed over the header that carries it, 13 bytes
        // of signature after it. Its signature is not verified, so it is not taken.
        let mut signed = frame(8);
        signed[2] = 0x01;
        let crc_at = signed.len() - 2;
        let crc = mavlink::calculate_crc(&signed[1..crc_at], MavMessage::extra_crc(0));
        signed[crc_at..].copy_from_slice(&crc.to_le_bytes());
        signed.extend([0u8; 13]);
        raw.send_to(&signed, to).unwrap();
        // A frame whose length byte is corrupt, then a good one in the same datagram.
        let mut corrupt = frame(5);
        corrupt[1] = 3;
        corrupt.extend(frame(9));
        raw.send_to(&corrupt, to).unwrap();
        let systems: Vec<u32> = drain(&mut server)
            .iter()
            .map(|f| f.header.system_id)
            .collect();
        assert_eq!(systems, vec![9]);
        assert!(server.counters.malformed >= 2);
    }

    #[test]
    fn every_slot_live_refuses_a_new_peer_rather_than_dropping_one() {
        let mut server = Link::from_url("udpin:127.0.0.1:0", 1, 1).unwrap();
        for i in 0..MAX_PEERS as u16 {
            server.admit(SocketAddr::from(([127, 0, 0, 1], 1000 + i)), 10);
        }
        server.admit(SocketAddr::from(([127, 0, 0, 1], 2000)), 11);
        assert_eq!(server.counters.peers_refused, 1);
        assert_eq!(server.peers(11), MAX_PEERS);
        // Once one has expired, its slot is taken.
        server.admit(
            SocketAddr::from(([127, 0, 0, 1], 2000)),
            10 + PEER_EXPIRY_NS,
        );
        assert_eq!(server.counters.peers_refused, 1);
    }
}
