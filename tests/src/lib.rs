//! Cross-crate tests live in tests/tests/; this library holds what the
//! cross-process ones share.

use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard, OnceLock};

/// The process binaries next to the test's deps dir, built (or rebuilt when
/// stale) first: `cargo test --workspace` builds only the binaries of
/// packages with integration tests, and no test's bounded wait may include a build.
pub fn bin_dir() -> PathBuf {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let exe = std::env::current_exe().expect("test exe");
        let dir = exe.parent().and_then(Path::parent).expect("target dir").to_path_buf();
        sea::up::binaries_built(Some(&dir), true).expect("process binaries")
    })
    .clone()
}

/// Stacks in one test binary run one at a time: each one is timing-sensitive
/// on two CPUs. Hold the guard for the test's duration.
pub fn serial() -> MutexGuard<'static, ()> {
    static SERIAL: Mutex<()> = Mutex::new(());
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}
