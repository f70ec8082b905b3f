//! A null modem between two pseudo-terminals, like `socat pty pty`: what is written on one
//! slave comes out of the other, both ways, with no flow control (a byte the far side's queue
//! does not take is dropped and counted, as a UART without flow control drops it). The test
//! gives the two slaves' paths to the two ends of a serial link.

use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Instant;

/// One pty pair: its master (non-blocking, the modem's side), its slave held open (so the
/// master never sees a hang-up while the link's process restarts) and the slave's path.
pub struct Pty {
    master: OwnedFd,
    _slave: OwnedFd,
    pub path: String,
}

impl Pty {
    /// A pair whose slave is raw from the start: bytes that arrive before the link opens it
    /// are neither echoed nor translated.
    pub fn open() -> Self {
        // SAFETY: termios is plain data; cfmakeraw fills it in.
        let mut raw: libc::termios = unsafe { std::mem::zeroed() };
        // SAFETY: on a termios we own.
        unsafe { libc::cfmakeraw(&mut raw) };
        raw.c_cflag |= libc::CLOCAL | libc::CREAD;
        let (mut m, mut s) = (0, 0);
        // SAFETY: openpty fills two descriptors we then own; no name buffer.
        let r =
            unsafe { libc::openpty(&mut m, &mut s, std::ptr::null_mut(), &raw, std::ptr::null()) };
        assert_eq!(r, 0, "openpty: {}", std::io::Error::last_os_error());
        // SAFETY: both just opened and owned by nobody else.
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
            .expect("a UTF-8 pty name")
            .to_string();
        // SAFETY: fcntl on our own descriptor.
        unsafe {
            let fl = libc::fcntl(m, libc::F_GETFL);
            libc::fcntl(m, libc::F_SETFL, fl | libc::O_NONBLOCK);
        }
        Self {
            master,
            _slave: slave,
            path,
        }
    }
}

/// What went over one direction of the modem.
#[derive(Default)]
struct Flow {
    bytes: AtomicU64,
    dropped: AtomicU64,
    /// ns since the modem started of the first and the last byte carried.
    first_ns: AtomicU64,
    last_ns: AtomicU64,
}

/// One direction's figures.
#[derive(Debug, Clone, Copy)]
pub struct FlowReport {
    pub bytes: u64,
    pub dropped: u64,
    /// From the first byte to the last, s.
    pub span_s: f64,
}

impl FlowReport {
    pub fn bytes_per_s(&self) -> f64 {
        if self.span_s > 0.0 {
            self.bytes as f64 / self.span_s
        } else {
            0.0
        }
    }
}

/// Two pty pairs and a relay thread per direction between their masters. Stopped (threads
/// joined) by [`NullModem::stop`] or when dropped.
pub struct NullModem {
    pub a: Pty,
    pub b: Pty,
    stop: Arc<AtomicBool>,
    flows: [Arc<Flow>; 2],
    threads: Vec<JoinHandle<()>>,
}

impl NullModem {
    pub fn start() -> Self {
        let (a, b) = (Pty::open(), Pty::open());
        let stop = Arc::new(AtomicBool::new(false));
        let flows = [Arc::new(Flow::default()), Arc::new(Flow::default())];
        let t0 = Instant::now();
        let threads = [
            (a.master.as_raw_fd(), b.master.as_raw_fd(), flows[0].clone()),
            (b.master.as_raw_fd(), a.master.as_raw_fd(), flows[1].clone()),
        ]
        .into_iter()
        .map(|(from, to, flow)| {
            let stop = stop.clone();
            std::thread::spawn(move || relay(from, to, &flow, &stop, t0))
        })
        .collect();
        Self {
            a,
            b,
            stop,
            flows,
            threads,
        }
    }

    /// Stop relaying; (a → b, b → a).
    pub fn stop(mut self) -> (FlowReport, FlowReport) {
        self.join();
        let report = |f: &Flow| {
            let (first, last) = (
                f.first_ns.load(Ordering::Relaxed),
                f.last_ns.load(Ordering::Relaxed),
            );
            FlowReport {
                bytes: f.bytes.load(Ordering::Relaxed),
                dropped: f.dropped.load(Ordering::Relaxed),
                span_s: last.saturating_sub(first) as f64 * 1e-9,
            }
        };
        (report(&self.flows[0]), report(&self.flows[1]))
    }

    fn join(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

impl Drop for NullModem {
    fn drop(&mut self) {
        // The threads use the masters' descriptors: joined before the fields close them.
        self.join();
    }
}

/// Copy what `from` (a master) reads onto `to` (the other master) until `stop`.
fn relay(from: RawFd, to: RawFd, flow: &Flow, stop: &AtomicBool, t0: Instant) {
    let mut buf = [0u8; 4096];
    while !stop.load(Ordering::Relaxed) {
        let mut p = libc::pollfd {
            fd: from,
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: poll on one pollfd we own; 20 ms so that `stop` is seen.
        if unsafe { libc::poll(&mut p, 1, 20) } <= 0 {
            continue;
        }
        // SAFETY: read(2) into our own buffer.
        let n = unsafe { libc::read(from, buf.as_mut_ptr().cast(), buf.len()) };
        if n <= 0 {
            // A hang-up cannot happen (the slaves are held open); EAGAIN: nothing after all.
            std::thread::sleep(std::time::Duration::from_millis(1));
            continue;
        }
        let n = n as usize;
        let now = t0.elapsed().as_nanos() as u64;
        if flow.bytes.load(Ordering::Relaxed) == 0 {
            flow.first_ns.store(now, Ordering::Relaxed);
        }
        flow.last_ns.store(now, Ordering::Relaxed);
        flow.bytes.fetch_add(n as u64, Ordering::Relaxed);
        // SAFETY: write(2) from our own buffer; non-blocking, what is not taken is dropped.
        let w = unsafe { libc::write(to, buf.as_ptr().cast(), n) };
        let taken = w.max(0) as usize;
        if taken < n {
            flow.dropped
                .fetch_add((n - taken) as u64, Ordering::Relaxed);
        }
    }
}
