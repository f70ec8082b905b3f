//! Output paths are found unwritable before anything starts, not after the flight: each is
//! created (or opened without truncating) and the probe removed again. The error is one line
//! naming the flag and the operating system's reason.

use std::fs::OpenOptions;
use std::path::Path;

/// A file the run will write (`--summary`): its directory exists and it can be written.
pub fn probe_file(flag: &str, path: &Path) -> Result<(), String> {
    let existed = path.exists();
    OpenOptions::new()
        .append(true)
        .create(true)
        .open(path)
        .map_err(|e| format!("{flag} {}: {e}", path.display()))?;
    if !existed {
        let _ = std::fs::remove_file(path);
    }
    Ok(())
}

/// A directory the run will write into (`--run-dir`, `--out`): created if missing, and a file
/// can be made in it.
pub fn probe_dir(flag: &str, dir: &Path) -> Result<(), String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{flag} {}: {e}", dir.display()))?;
    let probe = dir.join(format!(".aerograsp-probe-{}", std::process::id()));
    OpenOptions::new()
        .append(true)
        .create(true)
        .open(&probe)
        .map_err(|e| format!("{flag} {}: {e}", dir.display()))?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unwritable_paths_are_named_with_the_flag_and_writable_ones_left_as_found() {
        let dir = std::env::temp_dir().join(format!("aerograsp-paths-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        probe_dir("--run-dir", &dir.join("a/b")).expect("creatable");
        assert_eq!(std::fs::read_dir(dir.join("a/b")).unwrap().count(), 0);
        let f = dir.join("s.json");
        probe_file("--summary", &f).expect("writable");
        assert!(!f.exists(), "the probe is removed");
        std::fs::write(&f, "keep").unwrap();
        probe_file("--summary", &f).expect("writable");
        assert_eq!(std::fs::read_to_string(&f).unwrap(), "keep");
        let e = probe_file("--summary", &dir.join("no/such/dir/s.json")).unwrap_err();
        assert!(
            e.starts_with("--summary ") && e.contains("No such file"),
            "{e}"
        );
        // A file where a directory must be.
        let e = probe_dir("--out", &f.join("x")).unwrap_err();
        assert!(e.starts_with("--out "), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
