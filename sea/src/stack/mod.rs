//! The real stack as processes: the launcher (`sea up`, `launcher`),
//! headless recorded runs of it for the measuring commands
//! (`recorded_run`), fault injection against a running stack ([`faults`]),
//! the host's stalls in a recorded run ([`host_stall`]) and an operator
//! that keeps a scripted stack armed ([`armed`]).

pub mod armed;
pub mod faults;
pub mod host_stall;
pub(crate) mod launcher;
pub(crate) mod recorded_run;

pub use launcher::{remove_stack_files, UpOutcome};
pub(crate) use launcher::{this_exe, up, up_robot, UpOptions, ROLES};

/// The process name of a role number as status messages carry it
/// (`"unknown"` for a number that names no role).
pub(crate) fn role_name(role: u32) -> &'static str {
    sea_core::msg::Role::from_u32(role).map_or("unknown", sea_core::msg::Role::name)
}

/// Send `sig` to process `pid`: a role of a stack this process launched
/// (the launcher's children; a fault run's launcher is a thread of it).
#[allow(unsafe_code)]
pub(crate) fn signal(pid: u32, sig: libc::c_int) {
    // SAFETY: kill() only sends a signal; the callers pass a child they
    // started and have not reaped.
    unsafe {
        libc::kill(pid as libc::pid_t, sig);
    }
}
