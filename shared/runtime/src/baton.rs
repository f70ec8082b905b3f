//! Lockstep hand-offs: the clock master wakes one follower and waits for its done through two
//! futex words per (slot, generation residue) in a small file of the run directory, mapped
//! shared by every process of the ensemble.
//!
//! Why not iceoryx2 events, as before: on this machine an iceoryx2 event and WaitSet round trip
//! costs 34 µs even with both processes on one CPU (`taskset -c 0 ipc-bench`: a Unix socket
//! 16 µs), four system calls a side (sendto, epoll_wait, recvfrom, fcntl), and a lockstep tick is
//! a chain of up to five such round trips. A futex hand-off is one wake and one wait. The data
//! still flows over iceoryx2; only "your turn" and "done" go through the file.
//!
//! Each word only ever grows (wrapping): the master adds one to `go[id]` and wakes it; the
//! follower runs its cycle and adds one to `done[id]`. A waiter compares with the value it last
//! saw, so a wake-up that comes early or twice is harmless, and a process that is retired
//! mid-cycle can only move its own id's word. The file is created 0600 (the ensemble's user
//! only) and emptied by the supervisor before every run.

use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

use aerograsp_protocol::MAX_SLOTS;
use anyhow::{Context, Result};

/// Generation residues per slot (`lockstep_done_id`).
const RESIDUES: usize = 16;
/// Ids (slot × residue).
pub const BATON_IDS: usize = RESIDUES * MAX_SLOTS;
const WORDS: usize = 2 * BATON_IDS;
const BYTES: usize = WORDS * 4;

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
        use std::os::unix::fs::OpenOptionsExt;
        let path = baton_path(run_dir);
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .mode(0o600)
            .open(&path)
            .with_context(|| format!("opening the lockstep baton file {}", path.display()))?;
        if file.metadata()?.len() < BYTES as u64 {
            file.set_len(BYTES as u64)
                .with_context(|| format!("sizing {}", path.display()))?;
        }
        // SAFETY: a shared read-write mapping of BYTES of a file at least that long; the
        // mapping outlives the descriptor (closed when `file` drops), as mmap allows.
        let base = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                BYTES,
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
        Ok(Self {
            base: base.cast::<AtomicU32>(),
        })
    }

    fn word(&self, index: usize) -> &AtomicU32 {
        assert!(index < WORDS);
        // SAFETY: within the mapping; u32 words are naturally aligned (page-aligned base).
        unsafe { &*self.base.add(index) }
    }

    pub fn go(&self, id: usize) -> &AtomicU32 {
        self.word(id % BATON_IDS)
    }

    pub fn done(&self, id: usize) -> &AtomicU32 {
        self.word(BATON_IDS + id % BATON_IDS)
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

fn futex_wake(word: &AtomicU32) {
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

fn futex_wait(word: &AtomicU32, seen: u32, timeout: Duration) {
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

    #[test]
    fn a_pass_is_seen_across_two_mappings_and_a_wait_times_out_without_one() {
        let dir = std::env::temp_dir().join(format!("aerograsp-baton-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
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
            Batons::pass(b.done(5));
            v
        });
        std::thread::sleep(Duration::from_millis(10));
        let before = a.done(5).load(Ordering::Acquire);
        Batons::pass(a.go(5));
        assert_eq!(waiter.join().unwrap(), seen.wrapping_add(1));
        assert_eq!(a.done(5).load(Ordering::Acquire), before.wrapping_add(1));
        // Other ids are untouched.
        assert_eq!(a.go(6).load(Ordering::Acquire), 0);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
