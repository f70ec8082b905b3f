//! Motion capture over UDP: aerograsp's small pose datagram (README "Motion capture over UDP"
//! documents it byte by byte; tests/python/send_mocap.py is a second implementation of it),
//! and a receive that asks the kernel when each datagram arrived, so a pose's sample time is
//! its arrival minus the latency the motion-capture system reports, not the time a polling
//! loop got round to it.
//!
//! The datagram, 80 bytes, little-endian:
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 4 | magic `AGMC` |
//! | 4 | 2 | version, 1 |
//! | 6 | 2 | body id |
//! | 8 | 8 | sequence, strictly increasing per sender |
//! | 16 | 4 | latency, µs: from the capture to this datagram's sending, as the system measured it |
//! | 20 | 4 | reserved, 0 |
//! | 24 | 24 | position of the body's reference point, m, NED: 3 × f64 |
//! | 48 | 32 | attitude body → NED, unit quaternion w, x, y, z: 4 × f64 |

use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::os::fd::AsRawFd;

pub const MAGIC: [u8; 4] = *b"AGMC";
pub const VERSION: u16 = 1;
pub const DATAGRAM_LEN: usize = 80;

/// One pose as sent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseDatagram {
    pub body_id: u16,
    pub sequence: u64,
    pub latency_us: u32,
    pub position_m: [f64; 3],
    pub attitude_wxyz: [f64; 4],
}

/// Why a datagram was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WireError {
    /// Not 80 bytes.
    Length,
    /// Not `AGMC`.
    Magic,
    /// A version this build does not read.
    Version,
    /// A position or attitude not finite, or an attitude not a unit quaternion (±1 %).
    Values,
}

impl WireError {
    pub fn as_str(self) -> &'static str {
        match self {
            WireError::Length => "length",
            WireError::Magic => "magic",
            WireError::Version => "version",
            WireError::Values => "values",
        }
    }
}

impl PoseDatagram {
    pub fn encode(&self) -> [u8; DATAGRAM_LEN] {
        let mut b = [0u8; DATAGRAM_LEN];
        b[0..4].copy_from_slice(&MAGIC);
        b[4..6].copy_from_slice(&VERSION.to_le_bytes());
        b[6..8].copy_from_slice(&self.body_id.to_le_bytes());
        b[8..16].copy_from_slice(&self.sequence.to_le_bytes());
        b[16..20].copy_from_slice(&self.latency_us.to_le_bytes());
        for (i, v) in self
            .position_m
            .iter()
            .chain(self.attitude_wxyz.iter())
            .enumerate()
        {
            b[24 + 8 * i..32 + 8 * i].copy_from_slice(&v.to_le_bytes());
        }
        b
    }

    pub fn decode(b: &[u8]) -> Result<Self, WireError> {
        if b.len() != DATAGRAM_LEN {
            return Err(WireError::Length);
        }
        if b[0..4] != MAGIC {
            return Err(WireError::Magic);
        }
        if u16::from_le_bytes([b[4], b[5]]) != VERSION {
            return Err(WireError::Version);
        }
        let f = |i: usize| f64::from_le_bytes(b[24 + 8 * i..32 + 8 * i].try_into().unwrap());
        let position_m = [f(0), f(1), f(2)];
        let attitude_wxyz = [f(3), f(4), f(5), f(6)];
        let norm = attitude_wxyz.iter().map(|v| v * v).sum::<f64>().sqrt();
        if !position_m
            .iter()
            .chain(attitude_wxyz.iter())
            .all(|v| v.is_finite())
            || (norm - 1.0).abs() > 0.01
        {
            return Err(WireError::Values);
        }
        Ok(Self {
            body_id: u16::from_le_bytes([b[6], b[7]]),
            sequence: u64::from_le_bytes(b[8..16].try_into().unwrap()),
            latency_us: u32::from_le_bytes(b[16..20].try_into().unwrap()),
            position_m,
            attitude_wxyz,
        })
    }
}

/// Ask the kernel to stamp each datagram's arrival (SO_TIMESTAMPNS, CLOCK_REALTIME).
pub fn enable_arrival_stamps(socket: &UdpSocket) -> io::Result<()> {
    let on: libc::c_int = 1;
    // SAFETY: setsockopt on a socket we own, with a c_int option value.
    let rc = unsafe {
        libc::setsockopt(
            socket.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_TIMESTAMPNS,
            &on as *const libc::c_int as *const libc::c_void,
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        )
    };
    if rc == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

fn clock_ns(clock: libc::clockid_t) -> i128 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes into the valid timespec we pass.
    unsafe { libc::clock_gettime(clock, &mut ts) };
    ts.tv_sec as i128 * 1_000_000_000 + ts.tv_nsec as i128
}

/// One datagram (non-blocking: `WouldBlock` when none), its length and sender, and when it
/// arrived on CLOCK_MONOTONIC: the kernel's stamp, moved from CLOCK_REALTIME by the two clocks'
/// difference read now, or the time of this call when the kernel gave none.
pub fn recv_stamped(
    socket: &UdpSocket,
    buf: &mut [u8],
) -> io::Result<(usize, Option<SocketAddr>, u64, bool)> {
    let mut iov = libc::iovec {
        iov_base: buf.as_mut_ptr() as *mut libc::c_void,
        iov_len: buf.len(),
    };
    // Room for one timespec control message, 8-byte aligned.
    let mut control = [0u64; 8];
    // SAFETY: a zeroed sockaddr_storage is a valid (empty) address.
    let mut from: libc::sockaddr_storage = unsafe { std::mem::zeroed() };
    // SAFETY: a zeroed msghdr is valid; every pointer is set below to memory that outlives the
    // call.
    let mut msg: libc::msghdr = unsafe { std::mem::zeroed() };
    msg.msg_name = &mut from as *mut libc::sockaddr_storage as *mut libc::c_void;
    msg.msg_namelen = std::mem::size_of::<libc::sockaddr_storage>() as libc::socklen_t;
    msg.msg_iov = &mut iov;
    msg.msg_iovlen = 1;
    msg.msg_control = control.as_mut_ptr() as *mut libc::c_void;
    msg.msg_controllen = std::mem::size_of_val(&control) as _;
    // SAFETY: recvmsg into the buffers described by `msg`, all valid for the call.
    let n = unsafe { libc::recvmsg(socket.as_raw_fd(), &mut msg, libc::MSG_DONTWAIT) };
    // errno before anything else can change it.
    let error = (n < 0).then(io::Error::last_os_error);
    let mono = clock_ns(libc::CLOCK_MONOTONIC);
    let real = clock_ns(libc::CLOCK_REALTIME);
    if let Some(e) = error {
        return Err(e);
    }
    let mut arrival = None;
    // A truncated control message carries no usable stamp (the read's time is used).
    let control_whole = msg.msg_flags & libc::MSG_CTRUNC == 0;
    // SAFETY: walking the control messages the kernel wrote into `control`, with its macros.
    unsafe {
        let mut c = libc::CMSG_FIRSTHDR(&msg);
        while !c.is_null() {
            let whole = (*c).cmsg_len as usize
                >= libc::CMSG_LEN(std::mem::size_of::<libc::timespec>() as u32) as usize;
            if control_whole
                && whole
                && (*c).cmsg_level == libc::SOL_SOCKET
                && (*c).cmsg_type == libc::SCM_TIMESTAMPNS
            {
                let ts = std::ptr::read_unaligned(libc::CMSG_DATA(c) as *const libc::timespec);
                let stamp = ts.tv_sec as i128 * 1_000_000_000 + ts.tv_nsec as i128;
                // Never after the read: should CLOCK_REALTIME step back between the arrival
                // and now, the pose would look fresher by at most its time in the queue.
                arrival = Some((stamp - (real - mono)).clamp(0, mono));
            }
            c = libc::CMSG_NXTHDR(&msg, c);
        }
    }
    let sender = sockaddr_to_std(&from);
    Ok((
        n as usize,
        sender,
        arrival.unwrap_or(mono) as u64,
        arrival.is_some(),
    ))
}

fn sockaddr_to_std(s: &libc::sockaddr_storage) -> Option<SocketAddr> {
    match s.ss_family as libc::c_int {
        libc::AF_INET => {
            // SAFETY: the family says it is a sockaddr_in.
            let a = unsafe { &*(s as *const libc::sockaddr_storage as *const libc::sockaddr_in) };
            let ip = std::net::Ipv4Addr::from(u32::from_be(a.sin_addr.s_addr));
            Some(SocketAddr::from((ip, u16::from_be(a.sin_port))))
        }
        libc::AF_INET6 => {
            // SAFETY: the family says it is a sockaddr_in6.
            let a = unsafe { &*(s as *const libc::sockaddr_storage as *const libc::sockaddr_in6) };
            let ip = std::net::Ipv6Addr::from(a.sin6_addr.s6_addr);
            Some(SocketAddr::from((ip, u16::from_be(a.sin6_port))))
        }
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose() -> PoseDatagram {
        PoseDatagram {
            body_id: 3,
            sequence: 42,
            latency_us: 10_000,
            position_m: [1.0, -2.0, -1.5],
            attitude_wxyz: [0.5f64.sqrt(), 0.0, 0.0, 0.5f64.sqrt()],
        }
    }

    #[test]
    fn a_datagram_round_trips_and_has_its_documented_layout() {
        let b = pose().encode();
        assert_eq!(&b[0..4], b"AGMC");
        assert_eq!(u16::from_le_bytes([b[6], b[7]]), 3);
        assert_eq!(f64::from_le_bytes(b[40..48].try_into().unwrap()), -1.5);
        assert_eq!(PoseDatagram::decode(&b), Ok(pose()));
    }

    #[test]
    fn malformed_datagrams_are_refused_with_their_reason() {
        let good = pose().encode();
        assert_eq!(PoseDatagram::decode(&good[..79]), Err(WireError::Length));
        let mut b = good;
        b[0] = b'X';
        assert_eq!(PoseDatagram::decode(&b), Err(WireError::Magic));
        let mut b = good;
        b[4] = 2;
        assert_eq!(PoseDatagram::decode(&b), Err(WireError::Version));
        let mut p = pose();
        p.position_m[1] = f64::NAN;
        assert_eq!(PoseDatagram::decode(&p.encode()), Err(WireError::Values));
        let mut p = pose();
        p.attitude_wxyz = [2.0, 0.0, 0.0, 0.0];
        assert_eq!(PoseDatagram::decode(&p.encode()), Err(WireError::Values));
    }

    #[test]
    fn the_kernel_stamps_arrival_before_the_receive_and_on_the_monotonic_clock() {
        let rx = UdpSocket::bind("127.0.0.1:0").unwrap();
        enable_arrival_stamps(&rx).unwrap();
        let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
        // The kernel turns receive stamping on a moment after the first socket asks for it
        // (a deferred static key); until then a datagram is stamped when it is read. The
        // service opens its socket long before its first pose; here, wait for it.
        let mut buf = [0u8; 128];
        for _ in 0..50 {
            tx.send_to(&pose().encode(), rx.local_addr().unwrap())
                .unwrap();
            std::thread::sleep(std::time::Duration::from_millis(20));
            let (_, _, arrival, _) = recv_stamped(&rx, &mut buf).unwrap();
            if clock_ns(libc::CLOCK_MONOTONIC) as u64 - arrival >= 15_000_000 {
                break;
            }
        }
        let before = clock_ns(libc::CLOCK_MONOTONIC) as u64;
        tx.send_to(&pose().encode(), rx.local_addr().unwrap())
            .unwrap();
        std::thread::sleep(std::time::Duration::from_millis(30));
        let (n, from, arrival, stamped) = recv_stamped(&rx, &mut buf).unwrap();
        let after = clock_ns(libc::CLOCK_MONOTONIC) as u64;
        assert_eq!(n, DATAGRAM_LEN);
        assert_eq!(from, Some(tx.local_addr().unwrap()));
        assert!(stamped);
        // It arrived at once, 30 ms before we read it; the stamp says so (not the read's time).
        assert!(
            arrival >= before.saturating_sub(1_000_000),
            "{arrival} {before}"
        );
        assert!(
            after - arrival >= 25_000_000,
            "{} ms",
            (after - arrival) / 1_000_000
        );
        let e = recv_stamped(&rx, &mut buf).unwrap_err();
        assert_eq!(e.kind(), io::ErrorKind::WouldBlock);
    }
}
