//! What the bus's integration tests share: an ensemble prefix per test that cleans up after
//! itself.

/// A test's ensemble prefix; dropping it removes the ensemble's iceoryx2 root and its files in
/// /dev/shm (declared before the buses, it is dropped after them).
pub struct Prefix(String);

impl Prefix {
    /// `<file>-<tag>-<pid>`: unique per test file, test and process.
    pub fn new(file: &str, tag: &str) -> Self {
        Self(format!("{file}-{tag}-{}", std::process::id()))
    }
}

impl std::ops::Deref for Prefix {
    type Target = str;
    fn deref(&self) -> &str {
        &self.0
    }
}

impl std::fmt::Display for Prefix {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl Drop for Prefix {
    fn drop(&mut self) {
        let _ = aerograsp_bus::root::remove_ensemble_files(&self.0);
    }
}
