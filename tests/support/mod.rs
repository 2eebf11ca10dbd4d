//! What the cross-process tests share. These tests are integration tests of
//! the `sea` package (see sea/Cargo.toml), so Cargo builds the `sea`
//! executable before them and names it in `CARGO_BIN_EXE_sea`: nothing here
//! builds anything.

use std::path::PathBuf;
use std::sync::{Mutex, MutexGuard};

/// The `sea` executable Cargo built for these tests; every role of the stack runs it.
pub fn sea_exe() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_sea"))
}

/// Stacks in one test binary run one at a time: each one is timing-sensitive
/// on two CPUs. Hold the guard for the test's duration.
#[allow(dead_code)]
pub fn serial() -> MutexGuard<'static, ()> {
    static SERIAL: Mutex<()> = Mutex::new(());
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}
