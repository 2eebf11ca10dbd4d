//! Real-time setup of a process: SCHED_FIFO priority, locked memory, CPU
//! affinity and 1 ns timer slack. Each step is applied where permitted and
//! reported clearly where not; none of them is required to run.
#![allow(unsafe_code)]

/// What to ask for.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RtRequest {
    /// SCHED_FIFO priority (1..=99); None = keep the default scheduler.
    pub fifo_priority: Option<i32>,
    /// Lock current and future memory (mlockall).
    pub lock_memory: bool,
    /// Pin to this CPU.
    pub cpu: Option<usize>,
}

/// What was applied; the strings say why a step was not.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RtReport {
    /// Lines "applied ..." or "not applied ...: reason".
    pub lines: Vec<String>,
}

fn errno_text() -> String {
    std::io::Error::last_os_error().to_string()
}

/// Ask the kernel to send this process SIGTERM when the process that
/// started it dies (a killed `sea up` must not leave its stack running,
/// spinning at real-time priority). True if set.
pub fn terminate_with_parent() -> bool {
    // SAFETY: prctl(PR_SET_PDEATHSIG) takes an integer signal number and touches no memory.
    unsafe { libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM as libc::c_ulong, 0, 0, 0) == 0 }
}

/// Whether this process may lock its memory: mlockall tried, then undone at once.
pub fn can_lock_memory() -> bool {
    // SAFETY: mlockall and munlockall take flags only and touch no memory of ours.
    unsafe {
        let ok = libc::mlockall(libc::MCL_CURRENT) == 0;
        if ok {
            libc::munlockall();
        }
        ok
    }
}

/// Apply `req` to the calling process (all threads created later inherit it).
pub fn apply(req: &RtRequest) -> RtReport {
    let mut lines = Vec::new();
    // SAFETY: prctl(PR_SET_TIMERSLACK) takes an integer argument and touches no memory.
    if unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong, 0, 0, 0) } == 0 {
        lines.push("applied timer slack 1 ns".to_string());
    } else {
        lines.push(format!("not applied timer slack: {}", errno_text()));
    }
    if req.lock_memory {
        // SAFETY: mlockall takes flags only.
        if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } == 0 {
            lines.push("applied mlockall".to_string());
        } else {
            lines.push(format!(
                "not applied mlockall: {} (needs CAP_IPC_LOCK or a higher RLIMIT_MEMLOCK)",
                errno_text()
            ));
        }
    }
    if let Some(cpu) = req.cpu {
        // SAFETY: the cpu_set_t is zeroed and filled with CPU_SET before use.
        let ok = unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(cpu, &mut set);
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0
        };
        lines.push(if ok {
            format!("applied affinity to CPU {cpu}")
        } else {
            format!("not applied affinity to CPU {cpu}: {}", errno_text())
        });
    }
    if let Some(prio) = req.fifo_priority {
        let param = libc::sched_param { sched_priority: prio.clamp(1, 99) };
        // SAFETY: `param` is a valid sched_param for the calling process (pid 0).
        let ok = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } == 0;
        lines.push(if ok {
            format!("applied SCHED_FIFO priority {}", param.sched_priority)
        } else {
            format!(
                "not applied SCHED_FIFO {}: {} (needs CAP_SYS_NICE or an rtprio limit)",
                param.sched_priority,
                errno_text()
            )
        });
    }
    RtReport { lines }
}

/// Name the calling process as `ps` and `top` show it (the kernel keeps
/// 15 bytes, e.g. `sea-drive-io`). True if set.
pub fn set_process_name(name: &str) -> bool {
    let mut buf = [0u8; 16];
    let n = name.len().min(15);
    buf[..n].copy_from_slice(&name.as_bytes()[..n]);
    // SAFETY: PR_SET_NAME reads a NUL-terminated string of at most 16 bytes; `buf` is 16 bytes, zero-padded.
    unsafe { libc::prctl(libc::PR_SET_NAME, buf.as_ptr() as libc::c_ulong, 0, 0, 0) == 0 }
}
