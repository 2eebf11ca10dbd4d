//! The machine the stack runs on, as measured: the CPU time the hypervisor
//! took (steal, from `/proc/stat`), the CPUs, the frequency governor, and
//! whether real-time scheduling and memory locking are allowed. Every
//! benchmark reports the steal of its own run beside its floor, and
//! [`doctor`] judges the machine against a config's budgets.

pub(crate) mod doctor;

use serde::Serialize;

/// The aggregate CPU times of `/proc/stat`'s `cpu` line, in clock ticks.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CpuTimes {
    /// Every field summed (user, nice, system, idle, iowait, irq, softirq, steal).
    pub total: u64,
    /// Time the hypervisor ran something else while a vCPU wanted to run.
    pub steal: u64,
}

impl CpuTimes {
    /// Now, from `/proc/stat` (None where it cannot be read, as off Linux).
    pub fn now() -> Option<Self> {
        Self::parse(&std::fs::read_to_string("/proc/stat").ok()?)
    }

    /// From the text of `/proc/stat`: the first line, `cpu  user nice system
    /// idle iowait irq softirq steal guest guest_nice` (guest time is already
    /// in user and nice, so it is not added again).
    pub fn parse(stat: &str) -> Option<Self> {
        let line = stat.lines().find(|l| l.starts_with("cpu "))?;
        let v: Vec<u64> = line.split_whitespace().skip(1).take(8).map(|f| f.parse().ok()).collect::<Option<_>>()?;
        (v.len() >= 4).then(|| Self { total: v.iter().sum(), steal: v.get(7).copied().unwrap_or(0) })
    }
}

/// The CPU steal over an interval: the share of the CPU time the hypervisor
/// took, %.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StealMeter {
    start: Option<CpuTimes>,
}

impl StealMeter {
    /// Start measuring now.
    pub fn start() -> Self {
        Self { start: CpuTimes::now() }
    }

    /// The steal since the start, % of all CPU time (None: not measurable here).
    pub fn percent(&self) -> Option<f64> {
        steal_percent(self.start?, CpuTimes::now()?)
    }
}

/// The steal between two readings, % (None: no time passed).
pub fn steal_percent(a: CpuTimes, b: CpuTimes) -> Option<f64> {
    let total = b.total.checked_sub(a.total)?;
    (total > 0).then(|| 100.0 * b.steal.saturating_sub(a.steal) as f64 / total as f64)
}

/// What the machine allows and has.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Capabilities {
    /// Online CPUs.
    pub cpus: usize,
    /// SCHED_FIFO allowed (tried on a thread of this process).
    pub rt_priority: bool,
    /// Memory locking allowed (mlockall tried and undone).
    pub memory_lock: bool,
    /// The frequency governor of each CPU where readable (`cpufreq`), else empty.
    pub governors: Vec<String>,
    /// The kernel is PREEMPT_RT (`/sys/kernel/realtime`).
    pub preempt_rt: bool,
}

/// Probe the machine (nothing stays changed).
pub fn capabilities() -> Capabilities {
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    // Tried on a thread of its own, which then ends.
    let rt_priority = std::thread::spawn(|| {
        let r = sea_ipc::rt::apply(&sea_ipc::rt::RtRequest { fifo_priority: Some(1), lock_memory: false, cpu: None });
        r.lines.iter().any(|l| l.starts_with("applied SCHED_FIFO"))
    })
    .join()
    .unwrap_or(false);
    let governors = (0..cpus)
        .filter_map(|c| {
            std::fs::read_to_string(format!("/sys/devices/system/cpu/cpu{c}/cpufreq/scaling_governor")).ok()
        })
        .map(|g| g.trim().to_string())
        .collect();
    let preempt_rt = std::fs::read_to_string("/sys/kernel/realtime").is_ok_and(|s| s.trim() == "1");
    Capabilities { cpus, rt_priority, memory_lock: sea_ipc::rt::can_lock_memory(), governors, preempt_rt }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steal_is_the_share_of_all_cpu_time_between_two_readings() {
        let a = CpuTimes::parse("cpu  100 0 50 800 10 0 0 40 0 0\ncpu0 1 2 3 4\n").unwrap();
        assert_eq!(a, CpuTimes { total: 1000, steal: 40 });
        let b = CpuTimes::parse("cpu  200 0 100 1500 10 0 0 190 7 0\n").unwrap();
        assert_eq!(b.total, 2000, "guest time is not added twice");
        assert!((steal_percent(a, b).unwrap() - 15.0).abs() < 1e-12);
        assert_eq!(steal_percent(a, a), None, "no time passed");
        assert_eq!(CpuTimes::parse("intr 1 2 3"), None);
    }

    #[test]
    fn this_machine_reads() {
        assert!(CpuTimes::now().is_some_and(|t| t.total > 0));
        assert!(capabilities().cpus >= 1);
    }
}
