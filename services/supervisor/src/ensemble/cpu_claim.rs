//! Which CPU a lockstep ensemble takes when its file names none: the one the fewest other
//! lockstep ensembles on this machine run on. Several run at once (the test suite, `chaos`,
//! `sweep`), and all on the first CPU would leave the others idle. Each run holds an exclusive
//! `flock` on one slot file `cpuN.K` under `$TMPDIR/aerograsp-cpu-claims/` for its lifetime; the
//! kernel drops it when the process ends, however it ends, so a crashed run never keeps a CPU.
//! Slots are tried level by level (every CPU's slot 0, then every CPU's slot 1, ...), so the
//! first free one is on a least-shared CPU.

use std::fs::File;
use std::os::fd::AsRawFd;
use std::path::PathBuf;

/// Slots per CPU: more lockstep ensembles than this on one CPU share the last level's choice.
const SLOTS_PER_CPU: usize = 64;

/// A CPU held for this run (released when dropped or when the process ends).
#[derive(Debug)]
pub struct CpuClaim {
    pub cpu: usize,
    /// How many other runs held this CPU when it was claimed.
    pub sharing: usize,
    _slot: File,
}

fn claims_dir() -> PathBuf {
    std::env::temp_dir().join("aerograsp-cpu-claims")
}

/// Claim the least-shared CPU of `cpus`; None if the claims directory cannot be used (the
/// caller then takes the first CPU: a slower run, not a wrong one).
pub fn claim(cpus: &[usize]) -> Option<CpuClaim> {
    claim_in(&claims_dir(), cpus)
}

fn claim_in(dir: &std::path::Path, cpus: &[usize]) -> Option<CpuClaim> {
    if cpus.is_empty() {
        return None;
    }
    if std::fs::create_dir_all(dir).is_ok() {
        // Shared by every user's runs, like /tmp itself.
        use std::os::unix::fs::PermissionsExt;
        let _ = std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o1777));
    }
    for level in 0..SLOTS_PER_CPU {
        for &cpu in cpus {
            let path = dir.join(format!("cpu{cpu}.{level}"));
            let Ok(file) = std::fs::OpenOptions::new()
                .create(true)
                .truncate(false)
                .read(true)
                .write(true)
                .open(&path)
            else {
                continue;
            };
            // SAFETY: flock on a file descriptor we own.
            if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } == 0 {
                return Some(CpuClaim {
                    cpu,
                    sharing: level,
                    _slot: file,
                });
            }
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn claims_spread_over_the_cpus_and_a_released_one_is_taken_again() {
        let dir =
            std::env::temp_dir().join(format!("aerograsp-claims-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let a = claim_in(&dir, &[2, 5]).unwrap();
        let b = claim_in(&dir, &[2, 5]).unwrap();
        let c = claim_in(&dir, &[2, 5]).unwrap();
        assert_eq!((a.cpu, a.sharing), (2, 0));
        assert_eq!((b.cpu, b.sharing), (5, 0));
        assert_eq!((c.cpu, c.sharing), (2, 1));
        drop(b);
        let d = claim_in(&dir, &[2, 5]).unwrap();
        assert_eq!((d.cpu, d.sharing), (5, 0));
        assert!(claim_in(&dir, &[]).is_none());
        drop((a, c, d));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
