//! What the cross-process tests share. These tests are an integration test of
//! the `sea` package (see sea/Cargo.toml), so Cargo builds the `sea`
//! executable before them and names it in `CARGO_BIN_EXE_sea`: nothing here
//! builds anything.

use std::path::PathBuf;
use std::sync::{RwLock, RwLockReadGuard, RwLockWriteGuard};

/// The `sea` executable Cargo built for these tests; every role of the stack runs it.
pub fn sea_exe() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_sea"))
}

/// Who runs beside whom in this binary: a test that starts a stack holds
/// [`serial`] (exclusive), every other test holds [`shared`].
static CPU: RwLock<()> = RwLock::new(());

/// A test that starts a stack (realtime or lockstep) holds this for its
/// duration: it then runs alone in this binary, since a stack is
/// timing-sensitive on two CPUs and no other test may take them from it.
/// (Not reentrant: take it once per test, in the test or in its helper.)
pub fn serial() -> RwLockWriteGuard<'static, ()> {
    CPU.write().unwrap_or_else(|e| e.into_inner())
}

/// A test that starts no stack (in-process runs, refused starts) holds
/// this for its duration: such tests run beside each other, never beside a
/// stack. (The lock prefers writers: a waiting stack test is let in next.)
pub fn shared() -> RwLockReadGuard<'static, ()> {
    CPU.read().unwrap_or_else(|e| e.into_inner())
}

/// A Python 3 with `packages` (pip names) importable as `module`, in a venv
/// made once under Cargo's target tmp dir (`CARGO_TARGET_TMPDIR/NAME`):
/// the test installs what it needs itself.
pub fn python_with(name: &str, packages: &[&str], module: &str) -> PathBuf {
    use std::process::Command;
    let venv = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let python = venv.join("bin/python");
    let imports = |p: &std::path::Path| {
        Command::new(p).args(["-c", &format!("import {module}")]).output().is_ok_and(|o| o.status.success())
    };
    if !imports(&python) {
        let made = Command::new("python3").arg("-m").arg("venv").arg(&venv).output().expect("python3 -m venv");
        assert!(made.status.success(), "python3 -m venv: {}", String::from_utf8_lossy(&made.stderr));
        let pip = Command::new(venv.join("bin/pip")).args(["install", "--quiet"]).args(packages).output().expect("pip");
        assert!(pip.status.success(), "pip install {packages:?}: {}", String::from_utf8_lossy(&pip.stderr));
    }
    assert!(imports(&python), "{module} does not import in {}", venv.display());
    python
}

/// Assert that nothing of stack `prefix` is left: no shared-memory segment,
/// no iceoryx2 service or node file.
#[allow(dead_code)]
pub fn no_files_left(prefix: &str) {
    let p = format!("sea_{prefix}_");
    for dir in ["/dev/shm", "/tmp/iceoryx2/services", "/tmp/iceoryx2/nodes"] {
        if let Ok(entries) = std::fs::read_dir(dir) {
            for e in entries.flatten() {
                assert!(!e.file_name().to_string_lossy().starts_with(&p), "left behind: {}", e.path().display());
            }
        }
    }
}

/// How long a test waits for a stack to get somewhere.
pub const WITHIN: std::time::Duration = std::time::Duration::from_secs(60);

/// An operator on the stack `prefix`, named `name`, once the stack is up
/// (at most [`WITHIN`] after `t0`).
pub fn watch(prefix: &str, name: &str, t0: std::time::Instant) -> sea::operator::Operator {
    loop {
        match sea::operator::Operator::connect(prefix, &format!("{name}{}", std::process::id())) {
            Ok(op) => return op,
            Err(e) => assert!(t0.elapsed() < WITHIN, "the stack {prefix} did not come up: {e:#}"),
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
}
