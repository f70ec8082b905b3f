//! Lockstep hand-offs: the baton of a tick goes along a chain of processes through futex words
//! in a small file of the run directory, mapped shared by every process of the ensemble.
//!
//! Why not iceoryx2 events, as before: on this machine an iceoryx2 event and WaitSet round trip
//! costs 34 µs even with both processes on one CPU (`taskset -c 0 ipc-bench`: a Unix socket
//! 16 µs), four system calls a side (sendto, epoll_wait, recvfrom, fcntl). A futex hand-off is
//! one wake and one wait. The data still flows over iceoryx2; only "your turn" goes through the
//! file.
//!
//! Why a chain, not a star: the clock master used to wake each due process and wait for its
//! done before waking the next, two context switches per process and tick. Now it lays out the
//! tick's route (the ids due, in order) and wakes the first; each process, when its cycle is
//! done, wakes the next one itself, and the last wakes the master: one switch per process.
//!
//! Words: `go[id]` only ever grows (wrapping): whoever hands the baton to `id` adds one and
//! wakes it; a waiter compares with the value it last saw, so a wake-up that comes early or
//! twice is harmless. `cursor` counts hand-ons over the whole run: whoever hands the baton to
//! an id also gives it a ticket, the cursor's value while it holds it, and the id hands on by
//! moving the cursor from its ticket to the next value with a compare-exchange. So when the
//! master hands on for a process that died or was retired holding the baton, and that process
//! wakes up late, in that tick or any later one, its ticket is behind the cursor and its
//! hand-on is refused: no process is ever woken twice in a tick, none skipped. The file is created 0600 (the ensemble's user only)
//! and emptied by the supervisor before every run.

use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

use aerograsp_protocol::{MAX_MEMBERS, MAX_SLOTS};
use anyhow::{Context, Result};
use std::sync::atomic::AtomicU64;

/// Generation residues per slot (`lockstep_done_id`).
const RESIDUES: usize = 16;
/// Ids (slot × residue).
pub const BATON_IDS: usize = RESIDUES * MAX_SLOTS;
/// The longest route of a tick: every member of every slot.
pub const MAX_ROUTE: usize = MAX_SLOTS * MAX_MEMBERS;
// Word layout: go[BATON_IDS], ticket[BATON_IDS] (the cursor value at which each id was last
// handed the baton), then the tick's header, its route, and the hand-off stamp (a u64,
// 8-aligned).
const GO: usize = 0;
const TICKET: usize = BATON_IDS;
const CURSOR: usize = 2 * BATON_IDS;
const BASE: usize = CURSOR + 1;
const LEN: usize = CURSOR + 2;
const REVISION: usize = CURSOR + 3;
const ROUTE: usize = CURSOR + 4;
const HANDED_AT: usize = ROUTE + MAX_ROUTE;
const WORDS: usize = HANDED_AT + 2;
const BYTES: usize = WORDS * 4;
const _: () = assert!(
    HANDED_AT.is_multiple_of(2),
    "the u64 stamp must be 8-aligned"
);

/// The baton file of a run.
pub fn baton_path(run_dir: &Path) -> PathBuf {
    run_dir.join("lockstep.baton")
}

/// The mapped words.
pub struct Batons {
    base: *mut AtomicU32,
}

// The mapping is plain shared memory of atomics; the pointer is never handed out.
unsafe impl Send for Batons {}

impl Batons {
    /// Map the run's baton file, creating it if it is not there yet.
    pub fn open(run_dir: &Path) -> Result<Self> {
        let base = map_words(&baton_path(run_dir), BYTES, "the lockstep baton file")?;
        Ok(Self { base })
    }

    fn word(&self, index: usize) -> &AtomicU32 {
        assert!(index < WORDS);
        // SAFETY: within the mapping; u32 words are naturally aligned (page-aligned base).
        unsafe { &*self.base.add(index) }
    }

    /// The "your turn" word of `id`.
    pub fn go(&self, id: usize) -> &AtomicU32 {
        self.word(GO + id % BATON_IDS)
    }

    /// The hand-on counter the clock master waits on.
    pub fn cursor(&self) -> &AtomicU32 {
        self.word(CURSOR)
    }

    fn handed_at_word(&self) -> &AtomicU64 {
        // SAFETY: HANDED_AT is even and the base page-aligned, so the two words are one
        // 8-aligned u64 inside the mapping.
        unsafe { &*self.base.add(HANDED_AT).cast::<AtomicU64>() }
    }

    /// When (CLOCK_MONOTONIC ns) the baton was last handed on: a process woken by it reads
    /// this to know how long the hand-off took.
    pub fn handed_at(&self) -> u64 {
        self.handed_at_word().load(Ordering::Acquire)
    }

    /// The table revision the clock master read for the current tick: a follower re-reads the
    /// table only when it differs from its own.
    pub fn revision(&self) -> u32 {
        self.word(REVISION).load(Ordering::Acquire)
    }

    /// Clock master: lay out a tick's `route` (ids, in the order they run), say which table
    /// `revision` it was planned from, and hand the baton to the first. Returns the tick's
    /// base: the tick is over when `cursor() == base + route.len()`. `route` must not be empty.
    pub fn start_tick(&self, route: &[u32], revision: u32, now_ns: u64) -> u32 {
        assert!(!route.is_empty() && route.len() <= MAX_ROUTE);
        for (p, id) in route.iter().enumerate() {
            self.word(ROUTE + p).store(*id, Ordering::Relaxed);
        }
        self.word(LEN).store(route.len() as u32, Ordering::Relaxed);
        self.word(REVISION).store(revision, Ordering::Relaxed);
        let base = self.cursor().load(Ordering::Acquire);
        // Whoever is woken from here on (the go's release, acquired by the woken) sees the
        // route, the length and the base.
        self.word(BASE).store(base, Ordering::Relaxed);
        self.hand_to(route[0], base, now_ns);
        base
    }

    /// The ticket `id` was last handed the baton with: read it once woken, hand on with it.
    pub fn ticket(&self, id: usize) -> u32 {
        self.word(TICKET + id % BATON_IDS).load(Ordering::Relaxed)
    }

    /// A follower's cycle is done: hand the baton on, to the next id of the tick's route or
    /// back to the master after the last, with the `ticket` it was woken with. False, and
    /// nothing moves, if the baton is no longer where that ticket says (the master gave up on
    /// this process and handed on for it: a retired or dying process that woke too late).
    pub fn hand_on(&self, ticket: u32, now_ns: u64) -> bool {
        self.hand_on_at(ticket, now_ns)
    }

    /// Clock master: hand on from `position` of the tick that started at `base`, for a process
    /// that holds the baton and is no longer a member, saying that the rest of the tick runs on
    /// table `revision` (the one that dropped it). False if it handed on meanwhile.
    ///
    /// The table changed while the tick waited, at a wall-time instant: the followers still to
    /// run must all read it, not only those whose idle timeout happened to fall between the
    /// change and the hand-on (a hung estimator's last states were used by position-ctl or
    /// not, 31 or 34 actuator cycles missed in two campaigns of one seed).
    pub fn take_over(&self, base: u32, position: u32, revision: u32, now_ns: u64) -> bool {
        // Released by the hand-on's compare-exchange, acquired by whoever it wakes.
        self.word(REVISION).store(revision, Ordering::Relaxed);
        self.hand_on_at(base.wrapping_add(position), now_ns)
    }

    fn hand_on_at(&self, at: u32, now_ns: u64) -> bool {
        // Read the tick's layout before the compare-exchange: once it succeeds and the tick is
        // over, the master may lay out the next one. If it succeeds, the cursor was at `at`, so
        // the tick holding `at` was still running and these are its words (a later tick's
        // start needs the cursor past `at`).
        let base = self.word(BASE).load(Ordering::Relaxed);
        let len = self.word(LEN).load(Ordering::Relaxed);
        let next = at.wrapping_sub(base).wrapping_add(1);
        let next_id = (next < len && (next as usize) < MAX_ROUTE)
            .then(|| self.word(ROUTE + next as usize).load(Ordering::Relaxed));
        // Only one hand-on per ticket: the one that moves the cursor past it.
        if self
            .cursor()
            .compare_exchange(at, at.wrapping_add(1), Ordering::AcqRel, Ordering::Acquire)
            .is_err()
        {
            return false;
        }
        match next_id {
            Some(id) => self.hand_to(id, at.wrapping_add(1), now_ns),
            None => futex_wake(self.cursor()),
        }
        true
    }

    fn hand_to(&self, id: u32, ticket: u32, now_ns: u64) {
        self.word(TICKET + id as usize % BATON_IDS)
            .store(ticket, Ordering::Relaxed);
        self.handed_at_word().store(now_ns, Ordering::Relaxed);
        Self::pass(self.go(id as usize));
    }

    /// Add one to `word` and wake its waiter.
    pub fn pass(word: &AtomicU32) {
        word.fetch_add(1, Ordering::Release);
        futex_wake(word);
    }

    /// Wait up to `timeout` for `word` to differ from `seen`; its value then. A signal or an
    /// early wake-up returns the value unchanged: the caller loops.
    pub fn wait(word: &AtomicU32, seen: u32, timeout: Duration) -> u32 {
        let now = word.load(Ordering::Acquire);
        if now != seen {
            return now;
        }
        futex_wait(word, seen, timeout);
        word.load(Ordering::Acquire)
    }
}

impl Drop for Batons {
    fn drop(&mut self) {
        // SAFETY: the mapping made in `open`, unmapped once.
        unsafe {
            libc::munmap(self.base.cast(), BYTES);
        }
    }
}

/// Map `bytes` of the file at `path` shared read-write (created 0600 and sized if need be):
/// the futex words of a run that its processes share.
pub(crate) fn map_words(path: &Path, bytes: usize, what: &str) -> Result<*mut AtomicU32> {
    use std::os::unix::fs::OpenOptionsExt;
    let file = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .mode(0o600)
        .open(path)
        .with_context(|| format!("opening {what} {}", path.display()))?;
    if file.metadata()?.len() < bytes as u64 {
        file.set_len(bytes as u64)
            .with_context(|| format!("sizing {}", path.display()))?;
    }
    // SAFETY: a shared read-write mapping of `bytes` of a file at least that long; the
    // mapping outlives the descriptor (closed when `file` drops), as mmap allows.
    let base = unsafe {
        libc::mmap(
            std::ptr::null_mut(),
            bytes,
            libc::PROT_READ | libc::PROT_WRITE,
            libc::MAP_SHARED,
            file.as_raw_fd(),
            0,
        )
    };
    if base == libc::MAP_FAILED {
        return Err(std::io::Error::last_os_error())
            .with_context(|| format!("mapping {}", path.display()));
    }
    Ok(base.cast::<AtomicU32>())
}

pub(crate) fn futex_wake(word: &AtomicU32) {
    // SAFETY: FUTEX_WAKE on a valid, aligned u32 in shared memory (not FUTEX_PRIVATE: the
    // waiters are other processes).
    unsafe {
        libc::syscall(
            libc::SYS_futex,
            word.as_ptr(),
            libc::FUTEX_WAKE,
            i32::MAX,
            std::ptr::null::<libc::timespec>(),
        );
    }
}

/// Lockstep master: how long it sleeps on the tick's cursor before it looks again at the member
/// table (a follower that died or was retired holding the baton is handed on for after two
/// of these without progress, about 40 ms, once the table says it is gone) and at the stop. Longer than the kernel's tick (4 ms at
/// 250 Hz) on purpose: a timed wait arms a timer, and one due before the tick is the CPU's
/// next event, so arming and cancelling it reprograms the timer device, which in a VM is a
/// trap to the hypervisor each time, twice per busy tick (`ipc-bench --baton
/// --baton-master-poll-ms`).
pub const MEMBER_POLL: Duration = Duration::from_millis(20);

pub(crate) fn futex_wait(word: &AtomicU32, seen: u32, timeout: Duration) {
    let ts = libc::timespec {
        tv_sec: timeout.as_secs() as libc::time_t,
        tv_nsec: timeout.subsec_nanos() as libc::c_long,
    };
    // SAFETY: FUTEX_WAIT with a relative timeout on a valid, aligned u32 in shared memory; it
    // returns at once if the word no longer holds `seen`.
    unsafe {
        libc::syscall(
            libc::SYS_futex,
            word.as_ptr(),
            libc::FUTEX_WAIT,
            seen,
            &ts as *const libc::timespec,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let dir =
            std::env::temp_dir().join(format!("aerograsp-baton-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn a_pass_is_seen_across_two_mappings_and_a_wait_times_out_without_one() {
        let dir = scratch("pass");
        let a = Batons::open(&dir).unwrap();
        let b = Batons::open(&dir).unwrap();
        let seen = b.go(5).load(Ordering::Acquire);
        let t0 = std::time::Instant::now();
        assert_eq!(Batons::wait(b.go(5), seen, Duration::from_millis(20)), seen);
        assert!(t0.elapsed() >= Duration::from_millis(15));
        let waiter = std::thread::spawn(move || {
            let mut v = seen;
            while v == seen {
                v = Batons::wait(b.go(5), seen, Duration::from_secs(2));
            }
            v
        });
        std::thread::sleep(Duration::from_millis(10));
        Batons::pass(a.go(5));
        assert_eq!(waiter.join().unwrap(), seen.wrapping_add(1));
        // Other ids are untouched.
        assert_eq!(a.go(6).load(Ordering::Acquire), 0);
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// Three followers, each in its own thread and mapping, run in route order, each exactly
    /// once per tick, and the last hands back to the master.
    #[test]
    fn a_tick_runs_its_route_in_order_each_once() {
        let dir = scratch("route");
        let master = Batons::open(&dir).unwrap();
        let order = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let ids = [7usize, 3, 40];
        let ticks = 50;
        let threads: Vec<_> = ids
            .iter()
            .map(|&id| {
                let (dir, order) = (dir.clone(), order.clone());
                let b = Batons::open(&dir).unwrap();
                let mut seen = b.go(id).load(Ordering::Acquire);
                std::thread::spawn(move || {
                    for _ in 0..ticks {
                        let mut v = seen;
                        while v == seen {
                            v = Batons::wait(b.go(id), seen, Duration::from_secs(5));
                        }
                        assert_eq!(v, seen.wrapping_add(1), "woken twice for one tick");
                        seen = v;
                        let ticket = b.ticket(id);
                        order.lock().unwrap().push(id);
                        assert!(b.hand_on(ticket, 1));
                        // A second hand-on for the same tick moves nothing.
                        assert!(!b.hand_on(ticket, 1));
                    }
                })
            })
            .collect();
        let route: Vec<u32> = ids.iter().map(|i| *i as u32).collect();
        for _ in 0..ticks {
            let base = master.start_tick(&route, 9, 1);
            let end = base.wrapping_add(route.len() as u32);
            loop {
                let v = master.cursor().load(Ordering::Acquire);
                if v == end {
                    break;
                }
                Batons::wait(master.cursor(), v, Duration::from_secs(5));
            }
        }
        for t in threads {
            t.join().unwrap();
        }
        let order = order.lock().unwrap();
        assert_eq!(order.len(), ids.len() * ticks);
        for chunk in order.chunks(ids.len()) {
            assert_eq!(chunk, ids);
        }
        assert_eq!(master.revision(), 9);
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// The master hands on for a process that holds the baton and will never finish; when that
    /// process wakes up late, in the same tick or a later one, its hand-on is refused.
    #[test]
    fn a_take_over_hands_on_once_and_a_late_hand_on_is_refused() {
        let dir = scratch("take-over");
        let b = Batons::open(&dir).unwrap();
        let base = b.start_tick(&[1, 2], 1, 0);
        let stale = b.ticket(1);
        // Id 1 holds the baton and stalls: the master hands on for it, to id 2.
        let go2 = b.go(2).load(Ordering::Acquire);
        assert!(b.take_over(base, 0, 7, 0));
        assert_eq!(
            b.revision(),
            7,
            "the rest of the tick runs on the new table"
        );
        assert_eq!(b.go(2).load(Ordering::Acquire), go2.wrapping_add(1));
        // Id 1 comes back in the same tick: refused, id 2 is not woken again.
        assert!(!b.hand_on(stale, 0));
        assert_eq!(b.go(2).load(Ordering::Acquire), go2.wrapping_add(1));
        assert!(b.hand_on(b.ticket(2), 0));
        assert_eq!(b.cursor().load(Ordering::Acquire), base.wrapping_add(2));
        // Next tick without id 1: its late hand-on is refused there too.
        let base = b.start_tick(&[2, 5], 2, 0);
        assert!(!b.hand_on(stale, 0));
        assert_eq!(b.cursor().load(Ordering::Acquire), base);
        assert!(b.hand_on(b.ticket(2), 0) && b.hand_on(b.ticket(5), 0));
        assert!(!b.take_over(base, 1, 2, 0), "already handed on");
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// A process retired mid-tick in a long route wakes up late at the end of a later, shorter
    /// tick, where its old position is where the cursor stands: refused (it once was accepted,
    /// which moved the cursor past the tick's end and stalled the master).
    #[test]
    fn a_late_hand_on_at_the_end_of_a_shorter_tick_is_refused() {
        let dir = scratch("shorter");
        let b = Batons::open(&dir).unwrap();
        let base = b.start_tick(&[1, 2, 3, 4], 1, 0);
        assert!(b.hand_on(b.ticket(1), 0) && b.hand_on(b.ticket(2), 0));
        let stale = b.ticket(3);
        assert_eq!(stale, base.wrapping_add(2));
        assert!(b.take_over(base, 2, 2, 0));
        assert!(b.hand_on(b.ticket(4), 0));
        // Tick T+1: [1, 2]; after both, the cursor stands at its end, two past its base — as
        // far as id 3's old position.
        let base = b.start_tick(&[1, 2], 2, 0);
        assert!(b.hand_on(b.ticket(1), 0) && b.hand_on(b.ticket(2), 0));
        let end = base.wrapping_add(2);
        assert_eq!(b.cursor().load(Ordering::Acquire), end);
        assert!(!b.hand_on(stale, 0));
        assert_eq!(b.cursor().load(Ordering::Acquire), end);
        // And at the start of the tick after: refused, the first of the route keeps its turn.
        let base = b.start_tick(&[1, 2, 4], 3, 0);
        assert!(!b.hand_on(stale, 0));
        assert_eq!(b.cursor().load(Ordering::Acquire), base);
        assert!(b.hand_on(b.ticket(1), 0));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
