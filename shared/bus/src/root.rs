//! Where an ensemble keeps iceoryx2's files: a root directory of its own, owner-only.
//!
//! iceoryx2 keeps its static service configs, node records and event sockets under a root path
//! (default `/tmp/iceoryx2/`, shared by every user of the machine, 0750) and its shared memory
//! in `/dev/shm`, every name starting with a configurable prefix. Each ensemble here gets
//! - the root `BASE/TAG/`, mode 0700, under `BASE` = `$AEROGRASP_IOX2_ROOT` or
//!   `/dev/shm/aerograsp-UID/` (`/tmp/aerograsp-iox2-UID/` where there is no /dev/shm), also
//!   0700 (both checked: a directory someone else owns, or that others may enter, is refused,
//!   never used);
//! - the shared-memory prefix `aerograsp_TAG_`, so one ensemble's files can be counted and
//!   removed apart from every other's;
//! - its own copy of iceoryx2's global management segment (a node counter), which iceoryx2
//!   creates 0666: the first node of the ensemble narrows it to 0600 at once.
//!
//! `TAG` is 12 hex digits of a hash of the prefix, not the prefix itself: an event is a Unix
//! socket in the root named with the shared-memory prefix, and a socket's path must fit in 107
//! bytes, which a 48-character prefix written twice would not. The prefix is read back from the
//! nodes' names (`PREFIX/PROCESS`).

use std::io;
use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};

use iceoryx2::prelude::{Config, FileName, Path as IoxPath, SemanticString};

/// Overrides the base directory of every ensemble's iceoryx2 root (default
/// `/dev/shm/aerograsp-UID`).
pub const ROOT_ENV: &str = "AEROGRASP_IOX2_ROOT";

/// Where POSIX shared memory lives on Linux.
pub const SHM_DIR: &str = "/dev/shm";

/// iceoryx2's global management segment ends so (after its version).
const GLOBAL_MGMT_SUFFIX: &str = ".global_mgmt";

fn euid() -> u32 {
    // SAFETY: geteuid takes nothing and cannot fail.
    unsafe { libc::geteuid() }
}

/// The directory that holds the iceoryx2 root of every ensemble of this user.
///
/// In memory (tmpfs) by default, never on a disk: iceoryx2 fsyncs each static service config
/// and node record it writes (over 200 per ensemble start), and on a disk another process keeps
/// busy one fsync took over 10 s (measured: a lockstep start-up timed out with plant-sim in
/// fsync). A controller restarted in flight must not wait on a disk.
pub fn base_dir() -> PathBuf {
    match std::env::var_os(ROOT_ENV) {
        Some(p) if !p.is_empty() => PathBuf::from(p),
        _ if Path::new(SHM_DIR).is_dir() => {
            PathBuf::from(format!("{SHM_DIR}/aerograsp-{}", euid()))
        }
        _ => PathBuf::from(format!("/tmp/aerograsp-iox2-{}", euid())),
    }
}

/// The 12 hex digits that name ensemble `prefix`'s files (FNV-1a, stable across builds).
pub fn tag(prefix: &str) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in prefix.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("{:012x}", h & 0xffff_ffff_ffff)
}

/// The iceoryx2 root of ensemble `prefix`.
pub fn ensemble_root(prefix: &str) -> PathBuf {
    base_dir().join(tag(prefix))
}

/// The name every file ensemble `prefix` has in /dev/shm (and every socket in its root) starts
/// with.
pub fn shm_prefix(prefix: &str) -> String {
    shm_prefix_of_tag(&tag(prefix))
}

fn shm_prefix_of_tag(tag: &str) -> String {
    format!("aerograsp_{tag}_")
}

/// Longest Unix socket path (`sun_path` holds 108 bytes with the terminating NUL).
const MAX_SOCKET_PATH: usize = 107;
/// What iceoryx2 appends to the prefix in an event socket's name: a number of up to 39 digits
/// and `.event`.
const EVENT_NAME_TAIL: usize = 39 + 6;

/// The iceoryx2 configuration of ensemble `prefix` (its root and shared-memory prefix), set in
/// code so that no process depends on (or warns about) a missing config file. `prefix` must have
/// passed [`crate::validate_prefix`].
pub fn config_for(prefix: &str) -> Config {
    config_of_root(&ensemble_root(prefix), &tag(prefix))
}

/// Create (or check) `dir` as a directory of this user that nobody else may enter.
fn owner_only_dir(dir: &Path) -> io::Result<()> {
    match std::fs::DirBuilder::new().mode(0o700).create(dir) {
        Ok(()) => {}
        Err(e) if e.kind() == io::ErrorKind::AlreadyExists => {}
        Err(e) => return Err(io::Error::new(e.kind(), format!("{}: {e}", dir.display()))),
    }
    // lstat: a symlink planted in /tmp is refused, not followed.
    let meta = std::fs::symlink_metadata(dir)
        .map_err(|e| io::Error::new(e.kind(), format!("{}: {e}", dir.display())))?;
    let refuse = |why: String| {
        Err(io::Error::new(
            io::ErrorKind::PermissionDenied,
            format!(
                "{}: {why}; refusing to keep shared memory there",
                dir.display()
            ),
        ))
    };
    if !meta.file_type().is_dir() {
        return refuse("not a directory".into());
    }
    if meta.uid() != euid() {
        return refuse(format!("owned by uid {}, not {}", meta.uid(), euid()));
    }
    if meta.mode() & 0o077 != 0 {
        return refuse(format!(
            "mode {:04o}: others may enter (want 0700)",
            meta.mode() & 0o7777
        ));
    }
    Ok(())
}

/// Make ensemble `prefix`'s root ready for a node: the base and the root exist, belong to this
/// user and are 0700. The root's path must fit iceoryx2's limit.
pub fn prepare(prefix: &str) -> io::Result<PathBuf> {
    let base = base_dir();
    if !base.is_absolute() {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("{ROOT_ENV}={}: must be an absolute path", base.display()),
        ));
    }
    let root = ensemble_root(prefix);
    let socket_len = root.as_os_str().len() + 1 + shm_prefix(prefix).len() + EVENT_NAME_TAIL;
    if IoxPath::new(format!("{}/", root.display()).as_bytes()).is_err()
        || socket_len > MAX_SOCKET_PATH
    {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!(
                "{}: too long for iceoryx2's event sockets ({socket_len} of {MAX_SOCKET_PATH} bytes; shorten {ROOT_ENV})",
                root.display()
            ),
        ));
    }
    owner_only_dir(&base)?;
    owner_only_dir(&root)?;
    Ok(root)
}

/// The names of ensemble `prefix`'s files in /dev/shm.
pub fn ensemble_shm_files(prefix: &str) -> Vec<String> {
    let want = shm_prefix(prefix);
    std::fs::read_dir(SHM_DIR)
        .map(|d| {
            d.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with(&want))
                .collect()
        })
        .unwrap_or_default()
}

/// Narrow ensemble `prefix`'s global management segment to 0600 (iceoryx2 creates it 0666).
/// Returns how many segments were changed.
pub fn restrict_global_segment(prefix: &str) -> io::Result<usize> {
    let mut changed = 0;
    for name in ensemble_shm_files(prefix) {
        if !name.ends_with(GLOBAL_MGMT_SUFFIX) {
            continue;
        }
        let path = Path::new(SHM_DIR).join(&name);
        let mode = std::fs::symlink_metadata(&path)?.mode() & 0o777;
        if mode & 0o077 != 0 {
            std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600))?;
            changed += 1;
        }
    }
    Ok(changed)
}

/// What [`remove_ensemble_files`] removed.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct Removed {
    /// Files in /dev/shm (the global management segment, and anything a crash left).
    pub shm_files: usize,
    /// Whether the root directory was removed.
    pub root: bool,
}

/// Remove ensemble `prefix`'s root directory and its files in /dev/shm, once none of its nodes
/// is alive (otherwise nothing is touched and `Ok(None)` says so). The last thing a supervisor
/// does, so that an ended run leaves nothing behind.
pub fn remove_ensemble_files(prefix: &str) -> crate::Result<Option<Removed>> {
    if crate::ensemble_nodes(prefix)?
        .iter()
        .any(|(_, alive)| *alive)
    {
        return Ok(None);
    }
    let mut removed = Removed::default();
    for name in ensemble_shm_files(prefix) {
        if std::fs::remove_file(Path::new(SHM_DIR).join(&name)).is_ok() {
            removed.shm_files += 1;
        }
    }
    let root = ensemble_root(prefix);
    // Only a directory of ours: prepare()'s checks, without creating anything.
    if let Ok(meta) = std::fs::symlink_metadata(&root) {
        if meta.file_type().is_dir()
            && meta.uid() == euid()
            && std::fs::remove_dir_all(&root).is_ok()
        {
            removed.root = true;
        }
    }
    Ok(Some(removed))
}

/// The roots under the base directory (of ensembles running or not), by tag.
pub fn ensemble_roots() -> Vec<PathBuf> {
    let mut found: Vec<PathBuf> = std::fs::read_dir(base_dir())
        .map(|d| {
            d.flatten()
                .filter(|e| e.file_type().map(|t| t.is_dir()).unwrap_or(false))
                .filter(|e| {
                    let n = e.file_name();
                    let n = n.to_string_lossy();
                    n.len() == 12 && n.bytes().all(|b| b.is_ascii_hexdigit())
                })
                .map(|e| e.path())
                .collect()
        })
        .unwrap_or_default();
    found.sort();
    found
}

/// The iceoryx2 configuration of the root `root` of the ensemble tagged `tag`: what
/// [`config_for`] gives, and what lists a root's nodes before its prefix is known (one of
/// [`ensemble_roots`]).
pub fn config_of_root(root: &Path, tag: &str) -> Config {
    let mut config = Config::default();
    // Enough room for old + new controller generations and the supervisor on every service.
    config.defaults.publish_subscribe.max_nodes = 32;
    config.defaults.event.max_nodes = 32;
    // Both only fail for a path or name iceoryx2 cannot hold: then its defaults stay and the
    // first node creation names the problem (prepare() refuses such a root first).
    if let Ok(path) = IoxPath::new(format!("{}/", root.display()).as_bytes()) {
        config.global.set_root_path(&path);
    }
    if let Ok(name) = FileName::new(shm_prefix_of_tag(tag).as_bytes()) {
        config.global.prefix = name;
    }
    config
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_config_puts_an_ensemble_in_its_own_root_and_shm_namespace() {
        let c = config_for("ens-1");
        let root = ensemble_root("ens-1");
        assert_eq!(
            c.global.root_path().as_str(),
            format!("{}/", root.display())
        );
        assert_eq!(
            c.global.prefix.as_str(),
            format!("aerograsp_{}_", tag("ens-1"))
        );
        // Fixed length: "a" never claims "a_b"'s files.
        assert_eq!(tag("a").len(), 12);
        assert!(!shm_prefix("a_b").starts_with(&shm_prefix("a")));
        assert_ne!(tag("ens-1"), tag("ens-2"));
        // FNV-1a of "a" (a published test vector), cut to 48 bits: stable across builds.
        assert_eq!(
            tag("a"),
            format!("{:012x}", 0xaf63dc4c8601ec8cu64 & 0xffff_ffff_ffff)
        );
        // The longest prefix still fits the default base's socket paths.
        let long = "x".repeat(48);
        let socket =
            ensemble_root(&long).as_os_str().len() + 1 + shm_prefix(&long).len() + EVENT_NAME_TAIL;
        if std::env::var_os(ROOT_ENV).is_none() {
            assert!(socket <= MAX_SOCKET_PATH, "{socket}");
        }
    }

    #[test]
    fn a_directory_others_may_enter_or_that_is_a_symlink_is_refused() {
        let dir = std::env::temp_dir().join(format!("aerograsp-root-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        owner_only_dir(&dir).expect("created 0700");
        assert_eq!(std::fs::metadata(&dir).unwrap().mode() & 0o777, 0o700);
        owner_only_dir(&dir).expect("an existing 0700 directory of ours is fine");
        std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o755)).unwrap();
        let e = owner_only_dir(&dir).expect_err("0755 refused");
        assert!(e.to_string().contains("mode 0755"), "{e}");
        std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700)).unwrap();
        let link = dir.with_extension("link");
        let _ = std::fs::remove_file(&link);
        std::os::unix::fs::symlink(&dir, &link).unwrap();
        let e = owner_only_dir(&link).expect_err("a symlink refused");
        assert!(e.to_string().contains("not a directory"), "{e}");
        std::fs::remove_file(&link).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
