//! A termination flag set by SIGINT, SIGTERM or SIGHUP (signal-hook),
//! checked by every loop between cycles: every stop signal is an orderly
//! stop (SIGHUP: the terminal closed).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// Set when the process is asked to stop.
#[derive(Debug, Clone)]
pub struct StopFlag(Arc<AtomicBool>);

impl StopFlag {
    /// Register SIGINT, SIGTERM and SIGHUP handlers that set the flag.
    pub fn install() -> std::io::Result<Self> {
        let flag = Arc::new(AtomicBool::new(false));
        for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM, signal_hook::consts::SIGHUP] {
            signal_hook::flag::register(sig, Arc::clone(&flag))?;
        }
        Ok(Self(flag))
    }

    /// A flag no signal sets (for in-process use and tests).
    pub fn manual() -> Self {
        Self(Arc::new(AtomicBool::new(false)))
    }

    /// Ask the loops to stop.
    pub fn request(&self) {
        self.0.store(true, Ordering::Relaxed);
    }

    /// True once a stop was requested.
    pub fn requested(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }
}

/// A flag that SIGUSR1 sets: a cue from outside, at an instant of the
/// sender's choosing (the software drive's fault on request).
pub fn on_sigusr1() -> std::io::Result<Arc<AtomicBool>> {
    let flag = Arc::new(AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGUSR1, Arc::clone(&flag))?;
    Ok(flag)
}
