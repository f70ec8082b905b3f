//! Real-time settings of a process: SCHED_FIFO, CPU affinity, mlockall — each applied when the
//! ensemble file asks, with a clear warning when the OS refuses.

use aerograsp_config::Sched;

/// Apply the settings; returns one warning line per setting the OS refused.
pub fn apply(sched: Sched, priority: i32, cpus: &[usize], lock_memory: bool) -> Vec<String> {
    apply_with(sched, priority, cpus, lock_memory, 0)
}

/// The supervisor's settings: as [`apply`], but SCHED_FIFO with SCHED_RESET_ON_FORK, so that the
/// children it spawns start as SCHED_OTHER (with its affinity) and take their own settings
/// rather than inheriting its priority.
pub fn apply_supervisor(
    sched: Sched,
    priority: i32,
    cpus: &[usize],
    lock_memory: bool,
) -> Vec<String> {
    apply_with(
        sched,
        priority,
        cpus,
        lock_memory,
        libc::SCHED_RESET_ON_FORK,
    )
}

fn apply_with(
    sched: Sched,
    priority: i32,
    cpus: &[usize],
    lock_memory: bool,
    policy_flags: libc::c_int,
) -> Vec<String> {
    let mut warnings = Vec::new();
    if let Some(Err(e)) = CpuMask::of(cpus).map(|m| m.apply()) {
        warnings.push(format!("CPU affinity {cpus:?} refused: {e}"));
    }
    if lock_memory {
        // SAFETY: mlockall takes flags only.
        if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
            warnings.push(format!(
                "mlockall refused: {} (page faults may add latency)",
                std::io::Error::last_os_error()
            ));
        }
    }
    if sched == Sched::Fifo {
        let param = libc::sched_param {
            sched_priority: priority,
        };
        // SAFETY: a valid sched_param for the calling process.
        if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO | policy_flags, &param) } != 0 {
            warnings.push(format!(
                "SCHED_FIFO priority {priority} refused: {} (running SCHED_OTHER; needs root or CAP_SYS_NICE / rtprio limit)",
                std::io::Error::last_os_error()
            ));
        }
    }
    warnings
}

/// Put the calling thread under SCHED_OTHER whatever policy it inherited: what a helper
/// off the real-time path (the recorder) runs at, so it can never delay a control loop.
pub fn set_sched_other() {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: sched_setscheduler on the calling thread (pid 0) with a valid param.
    unsafe {
        libc::sched_setscheduler(0, libc::SCHED_OTHER, &param);
    }
}

/// Background work beside the real-time path (the supervisor's census): the calling thread
/// under SCHED_OTHER at a nice above 0, so a SCHED_OTHER thread with a deadline of its own (the
/// recorder's drain, the supervisor's pass) is favoured over it, while under contention it
/// still gets its share (nice 10: about a tenth of a CPU beside a busy nice-0 task) and is
/// never starved. (The recorder's writer thread stays at nice 0: niced, a contended CPU would
/// fill its queue and hold the lockstep clock.)
pub fn set_background_thread() {
    set_sched_other();
    // SAFETY: setpriority on the calling thread's own id (Linux nices threads one by one).
    unsafe {
        libc::setpriority(
            libc::PRIO_PROCESS,
            libc::gettid() as libc::id_t,
            BACKGROUND_NICE,
        );
    }
}

/// The nice of background threads ([`set_background_thread`]).
pub const BACKGROUND_NICE: i32 = 10;

/// SCHED_BATCH for the calling process: what a lockstep chain runs under (a process it wakes
/// does not preempt the waker). Async-signal-safe: one system call, usable between fork and
/// exec.
pub fn set_sched_batch() -> std::io::Result<()> {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: a valid sched_param for the calling process.
    if unsafe { libc::sched_setscheduler(0, libc::SCHED_BATCH, &param) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(())
}

/// Ignore SIGHUP (a closed terminal, an ended ssh session, `nohup`): a flight ends when its
/// supervisor says so, not when a terminal goes away.
pub fn ignore_hangup() {
    // SAFETY: setting a signal's disposition to SIG_IGN.
    unsafe {
        libc::signal(libc::SIGHUP, libc::SIG_IGN);
    }
}

/// Ask the kernel to SIGTERM this process when its parent dies. Only for helpers that are
/// nothing without the supervisor (the profile's reference probes); flight processes outlive it.
pub fn die_with_parent() {
    // SAFETY: prctl with PR_SET_PDEATHSIG takes a signal number.
    unsafe {
        libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
    }
}

/// The CPUs this process may run on (its affinity mask), ascending; every online CPU if the
/// kernel will not say.
pub fn allowed_cpus() -> Vec<usize> {
    // SAFETY: cpu_set_t is plain data; sched_getaffinity writes at most its size.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) == 0 {
            return (0..libc::CPU_SETSIZE as usize)
                .filter(|&c| libc::CPU_ISSET(c, &set))
                .collect();
        }
    }
    let n = std::thread::available_parallelism().map_or(1, |n| n.get());
    (0..n).collect()
}

/// A CPU mask ready to apply between `fork` and `exec` ([`CpuMask::apply`] only makes the
/// system call, which is async-signal-safe).
#[derive(Clone, Copy)]
pub struct CpuMask(libc::cpu_set_t);

impl CpuMask {
    /// The mask of `cpus`; None when empty (no restriction).
    pub fn of(cpus: &[usize]) -> Option<Self> {
        if cpus.is_empty() {
            return None;
        }
        // SAFETY: cpu_set_t is plain data; CPU_SET writes within it for indices < CPU_SETSIZE.
        unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            for &c in cpus {
                if c < libc::CPU_SETSIZE as usize {
                    libc::CPU_SET(c, &mut set);
                }
            }
            Some(Self(set))
        }
    }

    /// Restrict the calling process (and what it execs) to the mask.
    pub fn apply(&self) -> std::io::Result<()> {
        // SAFETY: a valid cpu_set_t of the size passed.
        if unsafe { libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &self.0) }
            == 0
        {
            Ok(())
        } else {
            Err(std::io::Error::last_os_error())
        }
    }
}

#[cfg(test)]
mod affinity_tests {
    use super::*;

    #[test]
    fn the_allowed_cpus_are_nonempty_and_a_mask_of_one_of_them_applies() {
        let cpus = allowed_cpus();
        assert!(!cpus.is_empty());
        assert!(CpuMask::of(&[]).is_none());
        // In a child thread's own process? Affinity is per thread on Linux: set it on this
        // test thread only and read it back.
        let first = cpus[0];
        std::thread::spawn(move || {
            CpuMask::of(&[first]).unwrap().apply().unwrap();
            assert_eq!(allowed_cpus(), vec![first]);
        })
        .join()
        .unwrap();
    }

    #[test]
    fn a_background_thread_is_niced_alone_and_under_sched_other() {
        let nice_of_this_thread = || {
            // SAFETY: getpriority on the calling thread's id.
            unsafe { libc::getpriority(libc::PRIO_PROCESS, libc::gettid() as libc::id_t) }
        };
        let before = nice_of_this_thread();
        let (policy, nice) = std::thread::spawn(move || {
            set_background_thread();
            // SAFETY: sched_getscheduler on the calling thread.
            (
                unsafe { libc::sched_getscheduler(0) },
                nice_of_this_thread(),
            )
        })
        .join()
        .unwrap();
        assert_eq!(policy, libc::SCHED_OTHER);
        // Root may lower a nice too; anyone else only raise it.
        assert!(
            nice == BACKGROUND_NICE || (before > BACKGROUND_NICE && nice == before),
            "nice {nice} (before {before})"
        );
        // The nice is the thread's own: the test's thread keeps its own.
        assert_eq!(nice_of_this_thread(), before);
    }
}

/// A held `/dev/cpu_dma_latency` request (PM QoS): while the file stays open the kernel keeps
/// every idle CPU in states it can leave within `requested_us`; closing the file (also the
/// holder's death, however it dies) drops the request, so no setting outlives the ensemble.
#[derive(Debug)]
pub struct CpuDmaLatency {
    _file: std::fs::File,
    /// What was asked for, µs (the kernel applies the least of every open request).
    pub requested_us: u32,
}

/// The PM QoS device.
pub const CPU_DMA_LATENCY: &str = "/dev/cpu_dma_latency";

/// Ask the kernel to hold idle CPUs within `us` µs of waking for as long as the returned
/// guard lives. Fails where the device is absent or not writable (not root).
pub fn hold_cpu_dma_latency(us: u32) -> std::io::Result<CpuDmaLatency> {
    hold_latency_at(std::path::Path::new(CPU_DMA_LATENCY), us)
}

/// [`hold_cpu_dma_latency`] on the device at `path` (a plain file in the tests).
fn hold_latency_at(path: &std::path::Path, us: u32) -> std::io::Result<CpuDmaLatency> {
    use std::io::Write;
    let value = i32::try_from(us).map_err(|_| std::io::Error::other("latency above i32::MAX"))?;
    let mut file = std::fs::OpenOptions::new().write(true).open(path)?;
    // The device takes a binary s32 (an ASCII hex form exists too; binary is the documented one).
    file.write_all(&value.to_ne_bytes())?;
    Ok(CpuDmaLatency {
        _file: file,
        requested_us: us,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn latency_request_is_written_as_a_binary_s32() {
        let dir = std::env::temp_dir().join(format!("aerograsp-dma-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("cpu_dma_latency");
        std::fs::write(&path, b"").unwrap();
        let held = hold_latency_at(&path, 7).unwrap();
        assert_eq!(held.requested_us, 7);
        assert_eq!(std::fs::read(&path).unwrap(), 7i32.to_ne_bytes());
        drop(held);
        let missing = hold_latency_at(&dir.join("absent"), 0).unwrap_err();
        assert_eq!(missing.kind(), std::io::ErrorKind::NotFound);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
