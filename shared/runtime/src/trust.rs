//! Whose run state and table a child obeys. The supervisor's topics (`supervisor_command`,
//! `active_generations`) steer every process (one STOP stops them all, one table retires a
//! controller), so a child takes them only from its supervisor's process: the pid the
//! supervisor passed at spawn (`--supervisor-pid`), compared with the pid iceoryx2 stamps on
//! each sample (see `aerograsp_bus::Origin`).
//!
//! A supervisor that adopts the ensemble (`up --adopt`) is a new process. It is followed only
//! once the trusted one is gone (not alive, or a zombie) and `<run-dir>/supervisor.pid` names
//! it: the adopter writes that file before it publishes. Both checks read `/proc` and a file,
//! so they run at most once per [`SUCCESSION_CHECK_NS`], however many foreign samples arrive.

use std::path::{Path, PathBuf};

/// How often a sample from an untrusted process may trigger the succession check.
pub const SUCCESSION_CHECK_NS: u64 = 100_000_000;

/// The file a supervisor writes its pid to (as iceoryx2 records it) in the run dir.
pub const SUPERVISOR_PID_FILE: &str = "supervisor.pid";

/// What became of a sample from `origin`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Admission {
    /// From the supervisor in charge (or no supervisor is known: started by hand).
    Trusted,
    /// From a new supervisor that took over from `previous`, which is gone.
    Succeeded { previous: u32 },
    /// From any other process: refused and counted as a foreign publisher.
    Refused,
}

/// The pure rule, with the two facts it needs asked lazily: whether `trusted` is alive and
/// which pid the run dir's file names.
pub fn decide(
    trusted: Option<u32>,
    origin: u32,
    trusted_alive: impl FnOnce(u32) -> bool,
    named_successor: impl FnOnce() -> Option<u32>,
) -> Admission {
    let Some(t) = trusted else {
        return Admission::Trusted;
    };
    if origin == t {
        return Admission::Trusted;
    }
    if origin == 0 || trusted_alive(t) {
        return Admission::Refused;
    }
    match named_successor() {
        Some(s) if s == origin => Admission::Succeeded { previous: t },
        _ => Admission::Refused,
    }
}

#[derive(Debug)]
pub struct SupervisorTrust {
    trusted: Option<u32>,
    pid_file: PathBuf,
    /// No succession check before this (monotonic ns).
    next_check_ns: u64,
}

impl SupervisorTrust {
    pub fn new(trusted: Option<u32>, run_dir: &Path) -> Self {
        Self {
            trusted,
            pid_file: run_dir.join(SUPERVISOR_PID_FILE),
            next_check_ns: 0,
        }
    }

    pub fn trusted(&self) -> Option<u32> {
        self.trusted
    }

    /// Judge a sample of a supervisor topic from process `origin` at `now_ns` (monotonic).
    pub fn admit(&mut self, origin: u32, now_ns: u64) -> Admission {
        if self.trusted.is_none_or(|t| t == origin) {
            return Admission::Trusted;
        }
        if now_ns < self.next_check_ns {
            return Admission::Refused;
        }
        self.next_check_ns = now_ns + SUCCESSION_CHECK_NS;
        let verdict = decide(self.trusted, origin, process_alive, || {
            read_pid_file(&self.pid_file)
        });
        if let Admission::Succeeded { .. } = verdict {
            self.trusted = Some(origin);
        }
        verdict
    }
}

/// The state letter of a `/proc/PID/stat` line (`R`, `S`, `T`, `Z`, ...): it follows the
/// command name, which is in parentheses and may hold spaces.
pub fn proc_state(stat: &str) -> Option<&str> {
    stat.rsplit_once(')')
        .and_then(|(_, rest)| rest.split_whitespace().next())
}

/// Whether `pid` exists and is not a zombie.
pub fn process_alive(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .is_ok_and(|stat| proc_state(&stat).is_some_and(|s| s != "Z" && s != "X"))
}

/// Live processes (zombies excepted) with `arg` as one of their arguments, this one excepted:
/// every process of an ensemble has its prefix on its command line.
pub fn processes_with_arg(arg: &str) -> Vec<u32> {
    let me = std::process::id();
    let Ok(dir) = std::fs::read_dir("/proc") else {
        return Vec::new();
    };
    dir.flatten()
        .filter_map(|e| e.file_name().to_string_lossy().parse::<u32>().ok())
        .filter(|pid| *pid != me && process_alive(*pid))
        .filter(|pid| {
            std::fs::read(format!("/proc/{pid}/cmdline"))
                .is_ok_and(|c| c.split(|b| *b == 0).any(|a| a == arg.as_bytes()))
        })
        .collect()
}

/// The pid a supervisor wrote to `path`, if it holds one.
pub fn read_pid_file(path: &Path) -> Option<u32> {
    std::fs::read_to_string(path).ok()?.trim().parse().ok()
}

/// Write `pid` to `<run_dir>/supervisor.pid` atomically (a reader never sees half a number).
pub fn write_pid_file(run_dir: &Path, pid: u32) -> std::io::Result<()> {
    let tmp = run_dir.join(format!("{SUPERVISOR_PID_FILE}.tmp"));
    std::fs::write(&tmp, format!("{pid}\n"))?;
    std::fs::rename(&tmp, run_dir.join(SUPERVISOR_PID_FILE))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_trusted_supervisor_is_followed_while_it_lives() {
        let never = |_: u32| -> bool { panic!("not asked") };
        assert_eq!(
            decide(Some(7), 7, never, || panic!("not asked")),
            Admission::Trusted
        );
        assert_eq!(
            decide(None, 99, never, || panic!("not asked")),
            Admission::Trusted
        );
        // Alive: another process is refused, whatever the file says.
        assert_eq!(
            decide(Some(7), 99, |_| true, || Some(99)),
            Admission::Refused
        );
    }

    #[test]
    fn a_successor_is_followed_only_when_the_trusted_one_is_gone_and_the_file_names_it() {
        assert_eq!(
            decide(Some(7), 99, |_| false, || Some(99)),
            Admission::Succeeded { previous: 7 }
        );
        assert_eq!(
            decide(Some(7), 98, |_| false, || Some(99)),
            Admission::Refused
        );
        assert_eq!(decide(Some(7), 99, |_| false, || None), Admission::Refused);
        // A sample with no pid in its node id is nobody.
        assert_eq!(
            decide(Some(7), 0, |_| false, || Some(0)),
            Admission::Refused
        );
    }

    #[test]
    fn the_succession_check_is_rate_limited_and_a_successor_becomes_the_trusted_one() {
        let dir = std::env::temp_dir().join(format!("aerograsp-trust-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        // A pid that is certainly not alive: beyond pid_max.
        let gone = u32::MAX - 1;
        let mut t = SupervisorTrust::new(Some(gone), &dir);
        let me = std::process::id();
        // No file yet: refused, and the next check waits.
        assert_eq!(t.admit(me, 1_000), Admission::Refused);
        write_pid_file(&dir, me).unwrap();
        assert_eq!(t.admit(me, 2_000), Admission::Refused);
        assert_eq!(
            t.admit(me, 1_000 + SUCCESSION_CHECK_NS),
            Admission::Succeeded { previous: gone }
        );
        assert_eq!(t.trusted(), Some(me));
        assert_eq!(t.admit(me, 0), Admission::Trusted);
        // The new supervisor is alive (this test): nobody else takes over.
        write_pid_file(&dir, 4242).unwrap();
        assert_eq!(t.admit(4242, 10 * SUCCESSION_CHECK_NS), Admission::Refused);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn this_process_is_alive_and_a_pid_beyond_pid_max_is_not() {
        assert!(process_alive(std::process::id()));
        assert!(!process_alive(u32::MAX - 1));
    }
}
