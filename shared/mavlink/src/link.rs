//! A MAVLink link over UDP or a serial line, non-blocking and with no heap allocation after it
//! is opened.
//!
//! UDP: each datagram is decoded on its own (a malformed one cannot swallow the next, and every
//! frame is attributed to the datagram's sender), and a `udpin` link sends to the peers it has
//! been told to serve.
//!
//! Serial (`serial:PATH:BAUD`): a raw 8N1 tty with no flow control. The line is a byte stream,
//! not datagrams: frames are cut from a fixed receive buffer, a frame whose rest has not arrived
//! yet waits at its tail, and after garbage or a bad CRC the decoder resynchronises on the next
//! frame start (0xFD, 0xFE) as the UDP path does within a datagram. The line has one peer.
//! A frame is not written while the tty's output queue holds more than [`MAX_LINE_BACKLOG_S`]
//! of the line's time (a line slower than the traffic would deliver every frame late), and a
//! line that hung up (a USB adapter unplugged) is reported by [`Link::failure`].
//!
//! Both: a well-framed frame of a message the common dialect does not know (another dialect's,
//! e.g. ardupilotmega's) is skipped whole and counted apart from malformed ones.

use std::ffi::CString;
use std::fmt;
use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};

use mavlink::dialects::common::MavMessage;
use mavlink::error::ParserError;
use mavlink::{MavHeader, MavlinkVersion, Message};

/// How many peers a `udpin` link serves at once (a bridge, a ground station, a CLI).
pub const MAX_PEERS: usize = 8;
/// A `udpin` peer silent for this long is no longer sent to.
pub const PEER_EXPIRY_NS: u64 = 5_000_000_000;
/// Largest MAVLink 2 frame.
const MAX_FRAME: usize = 280;
/// Largest datagram read whole (a longer one is refused as malformed). Also the serial
/// receive buffer: several frames, and always room after a partial frame (< `MAX_FRAME`).
const MAX_DATAGRAM: usize = 2048;
/// Frames decoded per `recv` drain at most, so a flood cannot hold a cycle.
pub const MAX_FRAMES_PER_DRAIN: usize = 256;
/// A serial frame is not written while the tty's output queue holds more than the line sends in
/// this long (at least one largest frame): a frame queued behind more would arrive stale.
pub const MAX_LINE_BACKLOG_S: f64 = 0.02;
/// What [`Link::failure`] says of a serial line that hung up.
const HUNG_UP: &str = "the serial line hung up";

/// The baud rates a serial link opens at: the standard termios ones from 9600 up (the same list
/// as aerograsp_config's `SERIAL_BAUDS`, which validates ensemble files).
const SERIAL_SPEEDS: [(u32, libc::speed_t); 14] = [
    (9600, libc::B9600),
    (19200, libc::B19200),
    (38400, libc::B38400),
    (57600, libc::B57600),
    (115200, libc::B115200),
    (230400, libc::B230400),
    (460800, libc::B460800),
    (500000, libc::B500000),
    (576000, libc::B576000),
    (921600, libc::B921600),
    (1000000, libc::B1000000),
    (1500000, libc::B1500000),
    (2000000, libc::B2000000),
    (3000000, libc::B3000000),
];

/// Where the link sends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// Bound to a known port: answer the peers admitted ([`Link::admit`]).
    Listen,
    /// Send to this address from an ephemeral port.
    SendTo(SocketAddr),
}

/// Who sent a frame: a UDP peer, or the other end of the serial line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Peer {
    Udp(SocketAddr),
    Serial,
}

impl From<SocketAddr> for Peer {
    fn from(a: SocketAddr) -> Self {
        Self::Udp(a)
    }
}

impl fmt::Display for Peer {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Udp(a) => a.fmt(f),
            Self::Serial => f.write_str("serial"),
        }
    }
}

/// What went over a link.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkCounters {
    pub received: u64,
    /// Frames or datagram tails that failed their CRC, did not frame, or did not parse:
    /// skipped, never acted on. On a serial line, a run of garbage counts once; what precedes
    /// the first good frame (a line joined mid-frame) is not counted. Also a read error other
    /// than a hang-up (which [`Link::failure`] reports instead).
    pub malformed: u64,
    /// Well-framed frames of a message this dialect does not know (e.g. ardupilotmega's):
    /// skipped whole, not acted on. Unverified (their CRC extra is not known), so taken only
    /// when the header looks right and a frame start or the datagram's end follows.
    pub unknown: u64,
    pub sent: u64,
    pub send_errors: u64,
    /// Serial: frames not written because the line had more than 20 ms
    /// ([`MAX_LINE_BACKLOG_S`]) of output queued: it is slower than the traffic. (Not counted
    /// when the tty does not report its queue, a pty among them: those frames are written.)
    pub line_backlog: u64,
    /// Peers not admitted because every slot held a live one.
    pub peers_refused: u64,
}

/// One decoded frame.
pub struct Frame {
    pub header: MavHeader,
    pub message: MavMessage,
    pub from: Peer,
}

// One per link, made at open and never moved after: the serial variant's fixed buffer is the
// point (no allocation), not a cost.
#[allow(clippy::large_enum_variant)]
enum Transport {
    Udp {
        socket: UdpSocket,
        direction: Direction,
    },
    Serial(SerialLine),
}

/// A tty opened raw, and what its byte stream needs beyond the link's buffers.
struct SerialLine {
    fd: OwnedFd,
    path: String,
    /// The rest of a frame a write took only part of (`pending[..pending_len]`), written
    /// before anything else.
    pending: [u8; MAX_FRAME],
    pending_len: usize,
    /// A good frame has been decoded since the line was opened or flushed: until then the
    /// stream may have been joined mid-frame, and what does not decode is not counted.
    synced: bool,
    /// Output queued in the tty beyond which a frame is dropped ([`backlog_limit`]), bytes.
    backlog_limit: usize,
    /// Set once the line hung up ([`HUNG_UP`]); it stays set.
    failure: Option<&'static str>,
    /// We put the tty in exclusive mode (TIOCEXCL) and take it out again on drop: the mode
    /// outlives our descriptor while any other is open on the tty.
    exclusive: bool,
}

impl Drop for SerialLine {
    fn drop(&mut self) {
        if self.exclusive {
            // SAFETY: TIOCNXCL on our own descriptor, no argument.
            unsafe { libc::ioctl(self.fd.as_raw_fd(), libc::TIOCNXCL) };
        }
    }
}

pub struct Link {
    transport: Transport,
    header: MavHeader,
    peers: [(Option<SocketAddr>, u64); MAX_PEERS],
    out: [u8; MAX_FRAME],
    /// UDP: the datagram being decoded. Serial: the bytes read and not yet decoded.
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
        Ok(Self::with(
            Transport::Udp { socket, direction },
            system_id,
            component_id,
        ))
    }

    /// The tty at `path` (absolute), raw 8N1 at `baud` (one of the standard rates), no flow
    /// control, non-blocking. Refused if `path` is not a tty, or another process holds the
    /// line: two readers would split the byte stream between them. Two guards, as neither
    /// covers everything: an advisory `flock` (released when its holder ends), which stops
    /// every other process that takes it (another bridge, most serial tools), root's included;
    /// and the tty's exclusive mode (TIOCEXCL, until we close the line), which makes any
    /// further open(2) of the tty fail with EBUSY whether it locks or not, except root's.
    pub fn open_serial(path: &str, baud: u32, system_id: u8, component_id: u8) -> io::Result<Self> {
        let speed = SERIAL_SPEEDS
            .iter()
            .find(|(b, _)| *b == baud)
            .map(|(_, s)| *s)
            .ok_or_else(|| {
                io::Error::new(
                    io::ErrorKind::InvalidInput,
                    format!("{baud} is not a standard baud rate ({})", standard_bauds()),
                )
            })?;
        let c_path = CString::new(path)
            .map_err(|_| io::Error::new(io::ErrorKind::InvalidInput, "a NUL in the path"))?;
        // SAFETY: open(2) of a NUL-terminated path; the descriptor is owned at once.
        let raw = unsafe {
            libc::open(
                c_path.as_ptr(),
                libc::O_RDWR | libc::O_NOCTTY | libc::O_NONBLOCK | libc::O_CLOEXEC,
            )
        };
        if raw < 0 {
            let e = io::Error::last_os_error();
            return Err(if e.raw_os_error() == Some(libc::EBUSY) {
                io::Error::new(
                    io::ErrorKind::ResourceBusy,
                    format!("{path} is in use by another process (it holds the tty exclusively)"),
                )
            } else {
                e
            });
        }
        // SAFETY: `raw` is a descriptor just opened and owned by nobody else.
        let fd = unsafe { OwnedFd::from_raw_fd(raw) };
        let f = fd.as_raw_fd();
        // SAFETY: isatty on our own descriptor.
        if unsafe { libc::isatty(f) } != 1 {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!("{path} is not a tty (a serial link needs a serial device)"),
            ));
        }
        // SAFETY: flock on our own descriptor.
        if unsafe { libc::flock(f, libc::LOCK_EX | libc::LOCK_NB) } != 0 {
            let e = io::Error::last_os_error();
            return Err(if e.kind() == io::ErrorKind::WouldBlock {
                io::Error::new(
                    io::ErrorKind::ResourceBusy,
                    format!("{path} is in use by another process (it holds a lock on it)"),
                )
            } else {
                e
            });
        }
        let mut line = SerialLine {
            fd,
            path: path.to_string(),
            pending: [0; MAX_FRAME],
            pending_len: 0,
            synced: false,
            backlog_limit: backlog_limit(baud),
            failure: None,
            exclusive: false,
        };
        // Exclusive mode, unless someone (root, who opens past it) set it already: it is then
        // theirs to clear, not ours on drop. (TIOCGEXCL failing: taken as not set.)
        let mut was: libc::c_int = 0;
        // SAFETY: TIOCGEXCL writes one int; TIOCEXCL takes no argument; our own descriptor.
        unsafe {
            if libc::ioctl(f, libc::TIOCGEXCL, &mut was) != 0 {
                was = 0;
            }
            if libc::ioctl(f, libc::TIOCEXCL) != 0 {
                return Err(io::Error::last_os_error());
            }
        }
        line.exclusive = was == 0;
        // SAFETY: termios is plain data; tcgetattr fills it.
        let mut t: libc::termios = unsafe { std::mem::zeroed() };
        // SAFETY: termios calls on our own descriptor and a termios we own.
        unsafe {
            if libc::tcgetattr(f, &mut t) != 0 {
                return Err(io::Error::last_os_error());
            }
            libc::cfmakeraw(&mut t);
            // 8N1, no hardware or software flow control, the modem lines ignored, reading on.
            t.c_cflag &= !(libc::CSIZE | libc::PARENB | libc::CSTOPB | libc::CRTSCTS);
            t.c_cflag |= libc::CS8 | libc::CLOCAL | libc::CREAD;
            t.c_iflag &= !(libc::IXON | libc::IXOFF | libc::IXANY);
            // A read returns what is there at once. With VMIN = VTIME = 0 Linux returns 0 when
            // nothing is, O_NONBLOCK or not (not EAGAIN) -- as it does on a line that hung up,
            // which is why `recv_serial` asks poll(2) when a read brings nothing.
            t.c_cc[libc::VMIN] = 0;
            t.c_cc[libc::VTIME] = 0;
            if libc::cfsetispeed(&mut t, speed) != 0 || libc::cfsetospeed(&mut t, speed) != 0 {
                return Err(io::Error::last_os_error());
            }
            if libc::tcsetattr(f, libc::TCSANOW, &t) != 0 {
                return Err(io::Error::last_os_error());
            }
            // tcsetattr succeeds if any of the change took: check the speed did.
            let mut now: libc::termios = std::mem::zeroed();
            if libc::tcgetattr(f, &mut now) != 0 {
                return Err(io::Error::last_os_error());
            }
            if libc::cfgetospeed(&now) != speed || libc::cfgetispeed(&now) != speed {
                return Err(io::Error::new(
                    io::ErrorKind::Unsupported,
                    format!("{path} does not take {baud} baud"),
                ));
            }
        }
        Ok(Self::with(Transport::Serial(line), system_id, component_id))
    }

    fn with(transport: Transport, system_id: u8, component_id: u8) -> Self {
        Self {
            transport,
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
        }
    }

    /// A link from a `[mavlink]`-style URL: `udpin:HOST:PORT`, `udpout:HOST:PORT` or
    /// `serial:PATH:BAUD` (the baud after the last colon).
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
            Some(("serial", rest)) => {
                let (path, baud) = rest.rsplit_once(':').ok_or_else(|| {
                    format!("{url:?}: expected serial:PATH:BAUD, e.g. serial:/dev/ttyACM0:921600")
                })?;
                if !path.starts_with('/') {
                    return Err(format!(
                        "{url:?}: the serial device {path:?} must be an absolute path"
                    ));
                }
                let baud: u32 = baud.parse().map_err(|_| {
                    format!(
                        "{url:?}: the baud {baud:?} is not a number ({})",
                        standard_bauds()
                    )
                })?;
                return Self::open_serial(path, baud, system_id, component_id)
                    .map_err(|e| format!("{url:?}: cannot open the serial line: {e}"));
            }
            _ => {
                return Err(format!(
                    "{url:?}: expected udpin:HOST:PORT, udpout:HOST:PORT or serial:PATH:BAUD"
                ))
            }
        };
        Self::open(direction, bind, system_id, component_id)
            .map_err(|e| format!("{url:?}: cannot open the UDP socket: {e}"))
    }

    /// The UDP socket's address; an error for a serial line (it has none).
    pub fn local_addr(&self) -> io::Result<SocketAddr> {
        match &self.transport {
            Transport::Udp { socket, .. } => socket.local_addr(),
            Transport::Serial(line) => Err(io::Error::new(
                io::ErrorKind::Unsupported,
                format!("{}: a serial line has no socket address", line.path),
            )),
        }
    }

    /// Why the link can no longer work, once it cannot: `Some("the serial line hung up")` from
    /// the first `recv` or `send` that saw a serial line's hang-up (a read or write failing
    /// with EIO, or poll(2) reporting POLLHUP or POLLERR: a USB adapter unplugged, a pty's
    /// other end closed). It stays set; the line is not reopened here (the caller ends, and its
    /// supervisor restarts it, which reopens the line). Always `None` on UDP.
    pub fn failure(&self) -> Option<&'static str> {
        match &self.transport {
            Transport::Udp { .. } => None,
            Transport::Serial(line) => line.failure,
        }
    }

    /// Throw away everything waiting (what queued before the first cycle); how much: datagrams
    /// on UDP, bytes on a serial line (its input queue is flushed).
    pub fn discard_waiting(&mut self) -> u64 {
        let n = match &mut self.transport {
            Transport::Udp { socket, .. } => {
                let mut n = 0;
                while socket.recv_from(&mut self.datagram).is_ok() {
                    n += 1;
                }
                n
            }
            Transport::Serial(line) => {
                let f = line.fd.as_raw_fd();
                let mut queued: libc::c_int = 0;
                // SAFETY: TIOCINQ writes one int; tcflush on our own descriptor.
                unsafe {
                    if libc::ioctl(f, libc::TIOCINQ, &mut queued) != 0 {
                        queued = 0;
                    }
                    libc::tcflush(f, libc::TCIFLUSH);
                }
                // The stream now resumes mid-frame, as at open.
                line.synced = false;
                queued.max(0) as u64 + (self.len - self.pos) as u64
            }
        };
        self.len = 0;
        self.pos = 0;
        n
    }

    /// The next frame waiting; `None` when nothing is (never blocks). Malformed frames and
    /// datagram tails are skipped and counted.
    pub fn recv(&mut self) -> Option<Frame> {
        let socket = match &mut self.transport {
            Transport::Udp { socket, .. } => socket,
            Transport::Serial(_) => return self.recv_serial(),
        };
        loop {
            if self.pos >= self.len {
                match socket.recv_from(&mut self.datagram) {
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
            // The datagram's end bounds its last frame (`more`: false).
            match scan_frame(&self.datagram[self.pos..self.len], false) {
                Scan::Frame(header, message, used) => {
                    self.pos += used;
                    self.counters.received += 1;
                    return Some(Frame {
                        header,
                        message,
                        from: Peer::Udp(from),
                    });
                }
                Scan::Unknown(used) => {
                    self.pos += used;
                    self.counters.unknown += 1;
                }
                Scan::Incomplete | Scan::Bad => {
                    self.counters.malformed += 1;
                    // On to the next frame start in this datagram (a corrupt length byte must
                    // not make us skip a good frame after it; the CRC refuses a false start).
                    self.pos = next_start(&self.datagram, self.pos, self.len);
                }
            }
        }
    }

    /// [`Link::recv`] on a serial line: frames cut from the byte stream in `datagram[pos..len]`.
    fn recv_serial(&mut self) -> Option<Frame> {
        let Transport::Serial(line) = &mut self.transport else {
            unreachable!("a serial link");
        };
        // The rest of a frame a write took only part of goes out as soon as the line takes it.
        flush_pending(line);
        let f = line.fd.as_raw_fd();
        loop {
            if self.pos < self.len {
                match scan_frame(&self.datagram[self.pos..self.len], true) {
                    Scan::Frame(header, message, used) => {
                        self.pos += used;
                        line.synced = true;
                        self.counters.received += 1;
                        return Some(Frame {
                            header,
                            message,
                            from: Peer::Serial,
                        });
                    }
                    Scan::Unknown(used) => {
                        self.pos += used;
                        self.counters.unknown += 1;
                        continue;
                    }
                    // Its rest is still on the way: it waits at the tail.
                    Scan::Incomplete => {}
                    Scan::Bad => {
                        if line.synced {
                            self.counters.malformed += 1;
                        }
                        self.pos = next_start(&self.datagram, self.pos, self.len);
                        continue;
                    }
                }
            }
            // What is left (nothing, or the start of a frame, < MAX_FRAME) to the front, and
            // read after it.
            self.datagram.copy_within(self.pos..self.len, 0);
            self.len -= self.pos;
            self.pos = 0;
            let room = &mut self.datagram[self.len..MAX_DATAGRAM];
            // SAFETY: read(2) into the unused part of our own buffer, at most its length.
            let n = unsafe { libc::read(f, room.as_mut_ptr().cast(), room.len()) };
            if n > 0 {
                self.len += n as usize;
                continue;
            }
            let quiet = n == 0 || {
                let e = io::Error::last_os_error();
                if e.raw_os_error().is_some_and(hung_up) {
                    // EIO: the line hung up (a pty whose other end has closed, before the
                    // kernel hangs the slave's files up: from then on they read 0).
                    line.failure = Some(HUNG_UP);
                } else if !matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted
                ) {
                    self.counters.malformed += 1;
                }
                e.kind() == io::ErrorKind::WouldBlock
            };
            // Nothing there: 0 (VMIN = VTIME = 0, see `open_serial`), or EAGAIN should a
            // driver say so. A tty that hung up (a USB adapter unplugged: the kernel hangs its
            // open files up) reads 0 too, so ask poll(2), once a drain, at its end: one syscall
            // a cycle, none while frames are still coming.
            if quiet && line.failure.is_none() && polls_hung_up(f) {
                line.failure = Some(HUNG_UP);
            }
            return None;
        }
    }

    /// Serve `from` (a `udpin` link sends to the peers admitted in the last
    /// [`PEER_EXPIRY_NS`]); the caller admits only who it answers. A live peer is never
    /// displaced: with every slot live, a new one is refused and counted. A no-op on a
    /// `udpout` link and on a serial line (one peer, always served).
    pub fn admit(&mut self, from: impl Into<Peer>, now_ns: u64) {
        let Peer::Udp(from) = from.into() else {
            return;
        };
        if !matches!(
            self.transport,
            Transport::Udp {
                direction: Direction::Listen,
                ..
            }
        ) {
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
        match self.transport {
            Transport::Udp {
                direction: Direction::Listen,
                ..
            } => self
                .peers
                .iter()
                .filter(|p| p.0.is_some() && now_ns.saturating_sub(p.1) < PEER_EXPIRY_NS)
                .count(),
            Transport::Udp { .. } | Transport::Serial(_) => 1,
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
        match &mut self.transport {
            Transport::Udp {
                socket,
                direction: Direction::SendTo(to),
            } => send_frame(socket, &mut self.counters, frame, *to),
            Transport::Udp {
                socket,
                direction: Direction::Listen,
            } => {
                for (peer, heard) in self.peers {
                    if let Some(to) = peer {
                        if now_ns.saturating_sub(heard) < PEER_EXPIRY_NS {
                            send_frame(socket, &mut self.counters, frame, to);
                        }
                    }
                }
            }
            Transport::Serial(line) => write_frame(line, &mut self.counters, frame),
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

/// Write `frame` whole onto a serial line, or not at all.
///
/// The line is a byte stream, so a frame must never be followed by another one before all of
/// it is out: a receiver would read the next frame's first bytes as this one's rest, fail the
/// CRC and lose that frame too while it resynchronises. So the rest of a short write is kept
/// (`pending`, one frame at most, no allocation) and written before anything else; a frame
/// sent while a rest is still waiting is dropped and counted, as is one the line takes none
/// of (EAGAIN: the output queue is full): lost as UDP loses a datagram, with the stream still
/// well framed. Dropping the rest of a short write instead would leave a truncated frame on
/// the wire, costing the receiver that frame and the next.
///
/// Before any of that, the output backlog: a write succeeds while the tty's output queue has
/// room (kilobytes), so on a line slower than the traffic every frame would go out, counted
/// sent, and arrive a second late. With more than [`MAX_LINE_BACKLOG_S`] of the line's time
/// queued (TIOCOUTQ), the frame is dropped whole, before a byte of it is written, and counted
/// `line_backlog`; a rest pending is still written (it completes a frame already begun).
fn write_frame(line: &mut SerialLine, counters: &mut LinkCounters, frame: &[u8]) {
    let queued = output_queued(&line.fd);
    write_frame_queued(line, counters, frame, queued);
}

/// [`write_frame`] with the output queue's length read already (`None`: not known).
fn write_frame_queued(
    line: &mut SerialLine,
    counters: &mut LinkCounters,
    frame: &[u8],
    queued: Option<usize>,
) {
    if queued.is_some_and(|q| q > line.backlog_limit) {
        counters.line_backlog += 1;
        flush_pending(line);
        return;
    }
    if !flush_pending(line) {
        counters.send_errors += 1;
        return;
    }
    match write_some(&line.fd, &mut line.failure, frame) {
        Some(n) if n == frame.len() => counters.sent += 1,
        // Short: the frame's first bytes are on the wire; its rest goes first next time.
        Some(n) if n > 0 => {
            let rest = &frame[n..];
            line.pending[..rest.len()].copy_from_slice(rest);
            line.pending_len = rest.len();
            counters.sent += 1;
        }
        // Nothing taken: the frame is lost, whole, the stream intact.
        _ => counters.send_errors += 1,
    }
}

/// Bytes the tty holds to send (TIOCOUTQ: its queue and the driver's buffers, not the UART's
/// FIFO); `None` if it does not say. Then nothing is dropped for backlog: a frame is better
/// sent late than never on a line whose backlog is not known. (A pty answers 0, always.)
fn output_queued(fd: &OwnedFd) -> Option<usize> {
    let mut queued: libc::c_int = 0;
    // SAFETY: TIOCOUTQ writes one int into ours.
    let r = unsafe { libc::ioctl(fd.as_raw_fd(), libc::TIOCOUTQ, &mut queued) };
    (r == 0 && queued >= 0).then_some(queued as usize)
}

/// Output queued beyond which a frame is not written at `baud`: what 8N1 (10 bits a byte)
/// sends in [`MAX_LINE_BACKLOG_S`], at least one largest frame.
fn backlog_limit(baud: u32) -> usize {
    ((baud as f64 / 10.0 * MAX_LINE_BACKLOG_S) as usize).max(MAX_FRAME)
}

/// Write what is pending; whether nothing is left.
fn flush_pending(line: &mut SerialLine) -> bool {
    if line.pending_len == 0 {
        return true;
    }
    if let Some(n) = write_some(
        &line.fd,
        &mut line.failure,
        &line.pending[..line.pending_len],
    ) {
        line.pending.copy_within(n..line.pending_len, 0);
        line.pending_len -= n;
    }
    line.pending_len == 0
}

/// One non-blocking write(2): the bytes taken (`None`: an error, EAGAIN among them). A
/// hang-up (EIO) is noted in `failure`.
fn write_some(fd: &OwnedFd, failure: &mut Option<&'static str>, b: &[u8]) -> Option<usize> {
    // SAFETY: write(2) from a slice we own, at most its length.
    let n = unsafe { libc::write(fd.as_raw_fd(), b.as_ptr().cast(), b.len()) };
    if n < 0
        && io::Error::last_os_error()
            .raw_os_error()
            .is_some_and(hung_up)
    {
        *failure = Some(HUNG_UP);
    }
    (n >= 0).then_some(n as usize)
}

/// An errno that says the line is gone: EIO (what a tty answers once hung up, and a pty
/// whose other end closed), ENXIO or ENODEV (the device removed).
fn hung_up(errno: i32) -> bool {
    matches!(errno, libc::EIO | libc::ENXIO | libc::ENODEV)
}

/// Whether poll(2), not waiting, reports the tty hung up (POLLHUP) or in error (POLLERR).
fn polls_hung_up(f: libc::c_int) -> bool {
    let mut p = libc::pollfd {
        fd: f,
        events: libc::POLLIN,
        revents: 0,
    };
    // SAFETY: poll(2) of one pollfd we own, timeout 0.
    let r = unsafe { libc::poll(&mut p, 1, 0) };
    r > 0 && p.revents & (libc::POLLHUP | libc::POLLERR) != 0
}

/// The standard baud rates, for error messages.
fn standard_bauds() -> String {
    let list: Vec<String> = SERIAL_SPEEDS.iter().map(|(b, _)| b.to_string()).collect();
    format!("one of {}", list.join(", "))
}

/// The next frame start (0xFD, 0xFE) after `pos` in `b[..len]`, or `len`.
fn next_start(b: &[u8], pos: usize, len: usize) -> usize {
    // (An empty rest has nothing to index past.)
    b.get(pos + 1..len)
        .unwrap_or(&[])
        .iter()
        .position(|&b| b == 0xFD || b == 0xFE)
        .map_or(len, |i| pos + 1 + i)
}

/// What starts a byte stream, or the rest of a datagram.
// Returned by value for each frame: boxing the message would allocate per frame.
#[allow(clippy::large_enum_variant)]
enum Scan {
    /// A whole frame that passed its CRC and parsed, and the bytes it took.
    Frame(MavHeader, MavMessage, usize),
    /// A well-framed frame of a message this dialect does not know, and its bytes: skip them.
    Unknown(usize),
    /// The start of a frame whose announced length has not all arrived: wait for more. (A
    /// stream only: the rest of a datagram is all there is.)
    Incomplete,
    /// Not a frame start, a refused header, or a whole frame that failed its CRC or did not
    /// parse.
    Bad,
}

/// The frame at the start of `b`: decoded, an unknown message's, still arriving, or bad.
/// `more`: whether bytes may still come after `b` (a serial stream), or `b` is all there is
/// (the rest of a datagram: a frame cut short there is bad, and its end bounds a frame).
fn scan_frame(b: &[u8], more: bool) -> Scan {
    let short = || if more { Scan::Incomplete } else { Scan::Bad };
    let total = match (b.first(), b.get(1), b.get(2)) {
        (None, _, _) | (Some(0xFD | 0xFE), None, _) | (Some(0xFD), Some(_), None) => {
            return short()
        }
        // Incompatibility flags (a signed frame): refused, see decode_frame.
        (Some(0xFD), Some(_), Some(&flags)) if flags != 0 => return Scan::Bad,
        (Some(0xFD), Some(&len), Some(_)) => 10 + len as usize + 2,
        (Some(0xFE), Some(&len), _) => 6 + len as usize + 2,
        (Some(_), _, _) => return Scan::Bad,
    };
    if b.len() < total {
        return short();
    }
    match decode_frame(&b[..total]) {
        Ok((header, message, used)) => Scan::Frame(header, message, used),
        Err(Undecoded::Bad) => Scan::Bad,
        // An unknown message's frame cannot be verified (its CRC extra is not known), so a
        // false start (a 0xFD in a payload, in garbage) whose bytes happen to look like one
        // would have us skip the good frames its announced length covers. So it is taken only
        // when its header looks right (decode_frame) and what follows is a frame start or the
        // datagram's end; else it is bad and rescanned byte by byte, as before. On a stream, a
        // frame ending where the bytes read do waits for the next byte to tell.
        Err(Undecoded::Unknown) => match b.get(total) {
            Some(0xFD | 0xFE) => Scan::Unknown(total),
            Some(_) => Scan::Bad,
            None if more => Scan::Incomplete,
            None => Scan::Unknown(total),
        },
    }
}

/// Why [`decode_frame`] took no frame.
enum Undecoded {
    /// Not a whole frame that passes its CRC and parses.
    Bad,
    /// A whole frame of a message id this dialect does not know, with a header that looks
    /// right (not verified: without the id's CRC extra its CRC cannot be checked).
    Unknown,
}

/// Decode the whole frame `f` (MAVLink 2, or 1; exactly its bytes): the header, the message
/// and the bytes it took. Frames with an incompatibility flag are refused, signed ones among
/// them: their signatures are not verified here, and a signed frame taken unverified would
/// only look trusted.
fn decode_frame(f: &[u8]) -> Result<(MavHeader, MavMessage, usize), Undecoded> {
    // (version, header length, payload length, system, component, sequence, message id)
    let (version, header_len, payload_len, system, component, sequence, id) = match f.first() {
        Some(0xFD) if f.len() >= 10 && f[2] == 0 => (
            MavlinkVersion::V2,
            10,
            f[1] as usize,
            f[5],
            f[6],
            f[4],
            u32::from_le_bytes([f[7], f[8], f[9], 0]),
        ),
        Some(0xFE) if f.len() >= 6 => (
            MavlinkVersion::V1,
            6,
            f[1] as usize,
            f[3],
            f[4],
            f[2],
            f[5] as u32,
        ),
        _ => return Err(Undecoded::Bad),
    };
    let crc_at = header_len + payload_len;
    let total = crc_at + 2;
    if f.len() != total {
        return Err(Undecoded::Bad);
    }
    // Unknown, if its header looks right: a payload (MAVLink 2 never truncates the first
    // byte), and in MAVLink 2 no compatibility flag (none is defined) and an id below 2^16
    // (every dialect's are); the incompatibility flags were checked above.
    let unknown = || {
        let plausible =
            payload_len > 0 && (version == MavlinkVersion::V1 || (f[3] == 0 && f[9] == 0));
        if plausible && !knows(id) {
            Undecoded::Unknown
        } else {
            Undecoded::Bad
        }
    };
    let expected = u16::from_le_bytes([f[crc_at], f[crc_at + 1]]);
    let extra = MavMessage::extra_crc(id);
    if mavlink::calculate_crc(&f[1..crc_at], extra) != expected {
        // The CRC extra of an id the dialect does not know is 0 (and few known ones' are).
        return Err(if extra == 0 {
            unknown()
        } else {
            Undecoded::Bad
        });
    }
    let message = match MavMessage::parse(version, id, &f[header_len..crc_at]) {
        Ok(m) => m,
        Err(ParserError::UnknownMessage { .. }) => return Err(unknown()),
        Err(_) => return Err(Undecoded::Bad),
    };
    let header = MavHeader {
        system_id: system as u32,
        component_id: component,
        sequence,
    };
    Ok((header, message, total))
}

/// Whether the dialect knows message `id`.
fn knows(id: u32) -> bool {
    // No allocation, no message built for an unknown id: `parse` matches on the id first.
    !matches!(
        MavMessage::parse(MavlinkVersion::V2, id, &[]),
        Err(ParserError::UnknownMessage { .. })
    )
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

    /// A pty pair: the master (non-blocking, the test's end of the "line") and the slave's
    /// path (the Link's end). The slave stays open here too, so the master never sees a hang-up
    /// between Links.
    struct Pty {
        master: OwnedFd,
        _slave: OwnedFd,
        path: String,
    }

    fn pty() -> Pty {
        let (mut m, mut s) = (0, 0);
        // SAFETY: openpty fills two descriptors we then own; no name buffer, default termios.
        let r = unsafe {
            libc::openpty(
                &mut m,
                &mut s,
                std::ptr::null_mut(),
                std::ptr::null(),
                std::ptr::null(),
            )
        };
        assert_eq!(r, 0, "openpty: {}", io::Error::last_os_error());
        // SAFETY: both just opened, owned by nobody else.
        let (master, slave) = unsafe { (OwnedFd::from_raw_fd(m), OwnedFd::from_raw_fd(s)) };
        let mut name = [0 as libc::c_char; 128];
        // SAFETY: ptsname_r writes a NUL-terminated name of at most `name.len()` bytes.
        assert_eq!(
            unsafe { libc::ptsname_r(m, name.as_mut_ptr(), name.len()) },
            0
        );
        // SAFETY: NUL-terminated by ptsname_r.
        let path = unsafe { std::ffi::CStr::from_ptr(name.as_ptr()) }
            .to_str()
            .unwrap()
            .to_string();
        // SAFETY: fcntl on our own descriptor.
        unsafe {
            let fl = libc::fcntl(m, libc::F_GETFL);
            libc::fcntl(m, libc::F_SETFL, fl | libc::O_NONBLOCK);
        }
        Pty {
            master,
            _slave: slave,
            path,
        }
    }

    impl Pty {
        fn link(&self) -> Link {
            Link::from_url(&format!("serial:{}:921600", self.path), 1, 1).unwrap()
        }

        fn write(&self, b: &[u8]) {
            let n = unsafe { libc::write(self.master.as_raw_fd(), b.as_ptr().cast(), b.len()) };
            assert_eq!(n, b.len() as isize, "{}", io::Error::last_os_error());
        }

        /// What the Link wrote, read until 50 ms pass without a byte.
        fn read_all(&self) -> Vec<u8> {
            let mut got = Vec::new();
            let mut buf = [0u8; 4096];
            let mut idle = 0;
            while idle < 25 {
                // SAFETY: read(2) into our own buffer.
                let n = unsafe {
                    libc::read(self.master.as_raw_fd(), buf.as_mut_ptr().cast(), buf.len())
                };
                if n > 0 {
                    got.extend_from_slice(&buf[..n as usize]);
                    idle = 0;
                } else {
                    idle += 1;
                    std::thread::sleep(std::time::Duration::from_millis(2));
                }
            }
            got
        }
    }

    fn frame_of(system: u8, sequence: u8, msg: &MavMessage) -> Vec<u8> {
        let mut out = [0u8; MAX_FRAME];
        let n = {
            let mut w: &mut [u8] = &mut out;
            let h = MavHeader {
                system_id: system as u32,
                component_id: 1,
                sequence,
            };
            mavlink::write_v2_msg(&mut w, h, msg).unwrap()
        };
        out[..n].to_vec()
    }

    fn odometry_msg(k: u64) -> MavMessage {
        MavMessage::ODOMETRY(crate::odometry(
            k,
            [1.0, 2.0, -1.5],
            [1.0, 0.0, 0.0, 0.0],
            [0.1, 0.2, 0.3],
            [0.0; 3],
        ))
    }

    /// Every frame of a byte stream, in order, and how many bytes did not decode.
    fn frames_in(mut b: &[u8]) -> (Vec<(MavHeader, MavMessage)>, usize) {
        let (mut frames, mut bad) = (Vec::new(), 0);
        while !b.is_empty() {
            match scan_frame(b, false) {
                Scan::Frame(h, m, used) => {
                    frames.push((h, m));
                    b = &b[used..];
                }
                Scan::Unknown(_) | Scan::Incomplete | Scan::Bad => {
                    bad += 1;
                    b = &b[1..];
                }
            }
        }
        (frames, bad)
    }

    #[test]
    fn a_frame_split_across_two_writes_waits_for_its_rest() {
        let p = pty();
        let mut link = p.link();
        let f = frame_of(4, 1, &odometry_msg(7));
        assert!(f.len() > 200, "{}", f.len());
        p.write(&f[..100]);
        std::thread::sleep(std::time::Duration::from_millis(20));
        assert!(link.recv().is_none(), "only part of the frame is there");
        assert!(link.recv().is_none());
        p.write(&f[100..]);
        let got = drain(&mut link);
        assert_eq!(got.len(), 1);
        assert_eq!(got[0].header.system_id, 4);
        assert_eq!(got[0].from, Peer::Serial);
        assert!(matches!(got[0].message, MavMessage::ODOMETRY(ref m) if m.time_usec == 7));
        assert_eq!(
            link.counters.malformed, 0,
            "a frame still arriving is not malformed"
        );
        assert_eq!(link.counters.received, 1);
        // One byte at a time, too.
        let f = frame_of(5, 2, &heartbeat());
        for b in &f {
            assert!(link.recv().is_none());
            p.write(std::slice::from_ref(b));
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        let got = drain(&mut link);
        assert_eq!(got.len(), 1);
        assert_eq!(link.counters.malformed, 0);
    }

    #[test]
    fn garbage_and_corrupt_frames_are_skipped_and_counted_and_the_good_one_after_is_found() {
        let p = pty();
        let mut link = p.link();
        p.write(&frame(2));
        assert_eq!(drain(&mut link).len(), 1);
        let mut bytes = vec![0x00, 0x55, 0x13, 0xAA, 0x42];
        // A flipped CRC byte.
        let mut bad_crc = frame(3);
        *bad_crc.last_mut().unwrap() ^= 0xFF;
        bytes.extend(&bad_crc);
        // A length byte that takes two bytes of the next frame.
        let mut bad_len = frame(4);
        bad_len[1] += 2;
        bytes.extend(&bad_len);
        bytes.extend(frame(9));
        p.write(&bytes);
        let systems: Vec<u32> = drain(&mut link)
            .iter()
            .map(|f| f.header.system_id)
            .collect();
        assert_eq!(systems, vec![9]);
        assert_eq!(link.counters.malformed, 3, "{:?}", link.counters);
        assert_eq!(link.counters.received, 2);
    }

    #[test]
    fn a_line_joined_mid_frame_is_not_counted_malformed() {
        let p = pty();
        let mut link = p.link();
        let f = frame_of(3, 0, &odometry_msg(1));
        let mut bytes = f[150..].to_vec();
        bytes.extend(frame(6));
        p.write(&bytes);
        let got = drain(&mut link);
        assert_eq!(got.len(), 1);
        assert_eq!(got[0].header.system_id, 6);
        assert_eq!(link.counters.malformed, 0);
        // Flushed: the line is joined anew.
        p.write(&f[..50]);
        std::thread::sleep(std::time::Duration::from_millis(20));
        assert!(link.discard_waiting() >= 50);
        p.write(&f[50..]);
        p.write(&frame(7));
        let got = drain(&mut link);
        assert_eq!(got.len(), 1);
        assert_eq!(got[0].header.system_id, 7);
        assert_eq!(link.counters.malformed, 0);
    }

    #[test]
    fn several_frames_in_one_write_come_out_in_order() {
        let p = pty();
        let mut link = p.link();
        let mut bytes = Vec::new();
        for k in 0..12u8 {
            bytes.extend(if k % 3 == 0 {
                frame_of(10 + k, k, &odometry_msg(k as u64))
            } else {
                frame_of(10 + k, k, &heartbeat())
            });
        }
        // More than the receive buffer holds at once.
        assert!(bytes.len() > MAX_DATAGRAM / 2, "{}", bytes.len());
        for _ in 0..3 {
            p.write(&bytes);
        }
        let got: Vec<u32> = drain(&mut link)
            .iter()
            .map(|f| f.header.system_id)
            .collect();
        let want: Vec<u32> = (0..3).flat_map(|_| 10..22).collect();
        assert_eq!(got, want);
        assert_eq!(link.counters.malformed, 0);
    }

    #[test]
    fn what_a_serial_link_sends_arrives_as_whole_frames() {
        let p = pty();
        let mut link = p.link();
        assert_eq!(link.peers(0), 1);
        // Admitting is a no-op on a line.
        link.admit(Peer::Serial, 0);
        link.admit(SocketAddr::from(([127, 0, 0, 1], 9)), 0);
        assert_eq!(link.peers(0), 1);
        assert!(link.local_addr().is_err());
        for k in 0..20 {
            if k % 2 == 0 {
                link.send(&heartbeat(), 0);
            } else {
                link.send(&odometry_msg(k), 0);
            }
        }
        assert_eq!(link.counters.sent, 20);
        assert_eq!(link.counters.send_errors, 0);
        let (frames, bad) = frames_in(&p.read_all());
        assert_eq!(bad, 0);
        assert_eq!(frames.len(), 20);
        for (k, (h, m)) in frames.iter().enumerate() {
            assert_eq!(h.sequence as usize, k);
            assert_eq!(h.system_id, 1);
            assert_eq!(matches!(m, MavMessage::HEARTBEAT(_)), k % 2 == 0);
        }
    }

    #[test]
    fn a_line_that_takes_no_more_loses_whole_frames_and_stays_well_framed() {
        let p = pty();
        let mut link = p.link();
        // Nobody reads the master: the line's queues fill, writes come back short, then EAGAIN.
        // (A pty reports no output queue, TIOCOUTQ 0 however full it is, so the backlog check
        // never drops here: see the next test for it.)
        let mut k = 0;
        while link.counters.send_errors < 50 && k < 100_000 {
            link.send(&odometry_msg(k), 0);
            k += 1;
        }
        assert!(link.counters.send_errors >= 50, "{:?}", link.counters);
        let mut bytes = p.read_all();
        // The rest of a short write goes out first once the line takes it.
        link.recv();
        link.send(&heartbeat(), 0);
        bytes.extend(p.read_all());
        let (frames, bad) = frames_in(&bytes);
        assert_eq!(bad, 0, "a frame was cut");
        assert_eq!(
            frames.len() as u64,
            link.counters.sent,
            "{:?}",
            link.counters
        );
        assert!(matches!(frames.last().unwrap().1, MavMessage::HEARTBEAT(_)));
        assert_eq!(link.counters.line_backlog, 0, "a pty reports TIOCOUTQ 0");
        assert_eq!(link.counters.sent + link.counters.send_errors, k + 1);
    }

    #[test]
    fn a_line_with_more_than_20_ms_queued_drops_whole_frames_before_writing_a_byte() {
        // 20 ms of 8N1, at least one largest frame.
        assert_eq!(backlog_limit(9600), MAX_FRAME);
        assert_eq!(
            backlog_limit(57600),
            MAX_FRAME,
            "115 bytes: less than a frame"
        );
        assert_eq!(backlog_limit(921600), 1843);
        let p = pty();
        let mut link = p.link();
        let Transport::Serial(line) = &mut link.transport else {
            unreachable!("a serial link")
        };
        // A pty keeps no output queue to report: TIOCOUTQ answers 0 however much its master
        // has not read (the test before), so a pty's sends never count `line_backlog`. The
        // drop is driven here with the queue's length given, as a serial driver reports it.
        assert_eq!(output_queued(&line.fd), Some(0));
        let c = &mut link.counters;
        let hb = frame_of(1, 0, &heartbeat());
        write_frame_queued(line, c, &hb, Some(1844));
        assert_eq!((c.line_backlog, c.sent, c.send_errors), (1, 0, 0));
        assert!(p.read_all().is_empty(), "not a byte of it written");
        // At the limit, or with the queue not known (TIOCOUTQ failing): written.
        write_frame_queued(line, c, &hb, Some(1843));
        write_frame_queued(line, c, &hb, None);
        assert_eq!((c.line_backlog, c.sent), (1, 2));
        let (frames, bad) = frames_in(&p.read_all());
        assert_eq!((frames.len(), bad), (2, 0));
        // A short write leaves a rest pending; backlogged frames after it are dropped whole,
        // and the rest still goes out once the line takes it: the stream stays well framed.
        let (mut k, sent) = (0, c.sent);
        while line.pending_len == 0 && k < 100_000 {
            write_frame_queued(line, c, &frame_of(2, k as u8, &odometry_msg(k)), Some(0));
            k += 1;
        }
        assert!(line.pending_len > 0, "{c:?}");
        write_frame_queued(line, c, &hb, Some(usize::MAX));
        assert_eq!(c.line_backlog, 2);
        let mut bytes = p.read_all();
        write_frame_queued(line, c, &hb, Some(usize::MAX));
        assert_eq!(
            (c.line_backlog, line.pending_len),
            (3, 0),
            "the rest written"
        );
        write_frame_queued(line, c, &hb, Some(0));
        bytes.extend(p.read_all());
        let (frames, bad) = frames_in(&bytes);
        assert_eq!(bad, 0, "a frame was cut");
        assert_eq!(frames.len() as u64, c.sent - sent, "{c:?}");
        assert!(matches!(frames.last().unwrap().1, MavMessage::HEARTBEAT(_)));
    }

    #[test]
    fn a_line_that_hung_up_is_a_failure_and_a_quiet_one_is_not() {
        let udp = Link::from_url("udpin:127.0.0.1:0", 1, 1).unwrap();
        assert_eq!(udp.failure(), None);
        let open = |path: &str| Link::from_url(&format!("serial:{path}:921600"), 1, 1).unwrap();
        // Seen by recv: a pty's master closing hangs its slave up; the slave then reads 0, as
        // a quiet line does, and poll(2) tells them apart.
        let Pty {
            master,
            _slave,
            path,
        } = pty();
        let mut link = open(&path);
        assert!(link.recv().is_none());
        link.send(&heartbeat(), 0);
        assert_eq!(link.failure(), None, "quiet, not hung up");
        drop(master);
        assert!(link.recv().is_none());
        assert_eq!(link.failure(), Some("the serial line hung up"));
        assert_eq!(link.counters.malformed, 0);
        // Seen by send: the write fails with EIO (TIOCOUTQ fails first: nothing dropped for
        // backlog, the frame is tried).
        let Pty {
            master,
            _slave,
            path,
        } = pty();
        let mut link = open(&path);
        drop(master);
        link.send(&heartbeat(), 0);
        assert_eq!(link.failure(), Some("the serial line hung up"));
        assert_eq!(link.counters.send_errors, 1);
        assert_eq!(link.counters.line_backlog, 0);
    }

    /// A message the common dialect does not know (ardupilotmega's DEVICE_OP_READ, 11000) in a
    /// well-formed MAVLink 2 frame, its CRC arbitrary. Its payload starts with a false frame
    /// start announcing 48 bytes: rescanned from inside, it would swallow what follows.
    fn unknown_frame() -> Vec<u8> {
        let id = 11000u32;
        assert!(!knows(id));
        assert_eq!(MavMessage::extra_crc(id), 0);
        assert!(knows(0) && knows(331), "HEARTBEAT and ODOMETRY are known");
        let payload = [0xFD, 48, 0, 0, 7, 1, 0x55];
        let mut f = vec![0xFD, payload.len() as u8, 0, 0, 3, 2, 1];
        f.extend(&id.to_le_bytes()[..3]);
        f.extend(payload);
        f.extend([0x12, 0x34]);
        f
    }

    #[test]
    fn a_frame_of_an_unknown_message_is_skipped_whole_and_the_good_frame_after_it_is_found() {
        let unknown = unknown_frame();
        // UDP: an unknown frame then a good one, in one datagram.
        let mut server = Link::from_url("udpin:127.0.0.1:0", 1, 1).unwrap();
        let to = server.local_addr().unwrap();
        let raw = UdpSocket::bind("127.0.0.1:0").unwrap();
        let mut d = unknown.clone();
        d.extend(frame(9));
        raw.send_to(&d, to).unwrap();
        let systems: Vec<u32> = drain(&mut server)
            .iter()
            .map(|f| f.header.system_id)
            .collect();
        assert_eq!(systems, vec![9]);
        assert_eq!((server.counters.unknown, server.counters.malformed), (1, 0));
        // Last in its datagram: the datagram's end bounds it.
        let mut d = frame(4);
        d.extend(&unknown);
        raw.send_to(&d, to).unwrap();
        assert_eq!(drain(&mut server).len(), 1);
        assert_eq!((server.counters.unknown, server.counters.malformed), (2, 0));
        // Followed by neither a frame start nor the end (a corrupt header, perhaps): not
        // trusted, rescanned; the good frame behind it is still found.
        let mut d = unknown.clone();
        d.push(0x00);
        d.extend(frame(6));
        raw.send_to(&d, to).unwrap();
        let got = drain(&mut server);
        assert_eq!(got.len(), 1);
        assert_eq!(got[0].header.system_id, 6);
        assert_eq!(server.counters.unknown, 2);
        assert!(server.counters.malformed >= 1);

        // Serial: the same in one write, on a line just opened.
        let p = pty();
        let mut link = p.link();
        let mut bytes = unknown.clone();
        bytes.extend(frame(9));
        p.write(&bytes);
        let systems: Vec<u32> = drain(&mut link)
            .iter()
            .map(|f| f.header.system_id)
            .collect();
        assert_eq!(
            systems,
            vec![9],
            "not held back by the false start in its payload"
        );
        assert_eq!((link.counters.unknown, link.counters.malformed), (1, 0));
        // At the end of what has arrived, it waits for the next byte to show it bounded.
        p.write(&unknown);
        assert_eq!(drain(&mut link).len(), 0);
        assert_eq!(link.counters.unknown, 1);
        p.write(&frame(5));
        let got = drain(&mut link);
        assert_eq!(got.len(), 1);
        assert_eq!(got[0].header.system_id, 5);
        assert_eq!((link.counters.unknown, link.counters.malformed), (2, 0));
        assert_eq!(link.counters.received, 2);
    }

    #[test]
    fn a_link_holds_its_tty_exclusively_while_open() {
        let p = pty();
        let exclusive = || {
            let mut v: libc::c_int = -1;
            // SAFETY: TIOCGEXCL writes one int; the test's own descriptor on the tty.
            assert_eq!(
                unsafe { libc::ioctl(p._slave.as_raw_fd(), libc::TIOCGEXCL, &mut v) },
                0
            );
            v != 0
        };
        assert!(!exclusive());
        let held = p.link();
        assert!(exclusive());
        // Anyone but root gets EBUSY from open(2); root opens past it and meets the flock.
        let e = Link::from_url(&format!("serial:{}:57600", p.path), 1, 1)
            .err()
            .unwrap();
        assert!(e.contains("in use"), "{e}");
        drop(held);
        assert!(
            !exclusive(),
            "cleared on drop: the test's descriptor keeps the tty open"
        );
        // Set by another before the link opened (only root opens then): left to them.
        // SAFETY: TIOCEXCL on the test's own descriptor; geteuid has no preconditions.
        unsafe { libc::ioctl(p._slave.as_raw_fd(), libc::TIOCEXCL) };
        if unsafe { libc::geteuid() } == 0 {
            drop(p.link());
            assert!(exclusive());
        } else {
            let e = Link::from_url(&format!("serial:{}:57600", p.path), 1, 1)
                .err()
                .unwrap();
            assert!(e.contains("in use"), "{e}");
        }
    }

    #[test]
    fn only_a_tty_at_a_standard_baud_opens_and_one_process_holds_it() {
        let e = Link::from_url("serial:/dev/null:57600", 1, 1)
            .err()
            .unwrap();
        assert!(e.contains("not a tty"), "{e}");
        let file = std::env::temp_dir().join(format!("aerograsp-not-a-tty-{}", std::process::id()));
        std::fs::write(&file, b"x").unwrap();
        let e = Link::from_url(&format!("serial:{}:57600", file.display()), 1, 1)
            .err()
            .unwrap();
        assert!(e.contains("not a tty"), "{e}");
        let _ = std::fs::remove_file(&file);
        let e = Link::from_url("serial:/dev/no-such-tty:57600", 1, 1)
            .err()
            .unwrap();
        assert!(e.contains("No such file"), "{e}");
        let p = pty();
        let e = Link::from_url(&format!("serial:{}:12345", p.path), 1, 1)
            .err()
            .unwrap();
        assert!(e.contains("not a standard baud rate"), "{e}");
        let e = Link::from_url("serial:dev/ttyACM0:57600", 1, 1)
            .err()
            .unwrap();
        assert!(e.contains("absolute path"), "{e}");
        let e = Link::from_url("serial:/dev/ttyACM0", 1, 1).err().unwrap();
        assert!(e.contains("serial:PATH:BAUD"), "{e}");
        let held = p.link();
        let e = Link::from_url(&format!("serial:{}:57600", p.path), 1, 1)
            .err()
            .unwrap();
        assert!(e.contains("in use"), "{e}");
        drop(held);
        assert!(Link::from_url(&format!("serial:{}:57600", p.path), 1, 1).is_ok());
    }
}
