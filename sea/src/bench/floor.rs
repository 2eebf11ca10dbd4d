//! The platform's own floor for a cycle, measured the way cyclictest does:
//! bare threads that sleep to absolute deadlines (clock_nanosleep,
//! TIMER_ABSTIME) at the stack's rate, one per CPU the stack's critical
//! path uses, at its FIFO priorities, and record how late each wake-up is.
//! Nothing else runs meanwhile, so what they see (timer latency, stalls of a
//! vCPU) bounds what any process of the stack can do.

use sea_core::Config;
use sea_ipc::clock::{now_ns, sleep_until};
use sea_ipc::histogram::Histogram;
use serde::Serialize;

use crate::host::StealMeter;

/// One timer thread: where and at what priority it runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimerThread {
    /// CPU to pin to (None: any).
    pub cpu: Option<usize>,
    /// SCHED_FIFO priority (None: the default scheduler).
    pub priority: Option<i32>,
}

/// What the timers saw (lateness in µs).
#[derive(Debug, Clone, Serialize)]
pub struct Floor {
    /// Wake-ups per thread.
    pub cycles: u64,
    /// Threads (one per CPU of the critical path).
    pub threads: usize,
    /// Lateness over all wake-ups: p50, p99, p99.9, max.
    pub late_us: [f64; 4],
    /// Fraction of cycles in which some thread woke later than the deadline.
    pub late_fraction: f64,
    /// The deadline that counts as late, µs after the due instant.
    pub deadline_us: f64,
    /// Wake-ups more than one period late (stalls), per thread.
    pub stalls: Vec<u64>,
}

/// Run `threads` timers at `rate_hz` for `duration_s`; a wake-up later than
/// `deadline_fraction` of the period counts as late.
pub fn measure(rate_hz: f64, duration_s: f64, deadline_fraction: f64, threads: &[TimerThread]) -> Floor {
    let period_ns = sea_core::config::whole_ns(1.0 / rate_hz);
    let n = (duration_s * rate_hz).round().max(1.0) as usize;
    let t0 = now_ns() + 50_000_000;
    let handles: Vec<_> = threads
        .iter()
        .map(|t| {
            let t = *t;
            std::thread::spawn(move || {
                // Applies to this thread only (sched_setscheduler and sched_setaffinity of pid 0).
                sea_ipc::rt::apply(&sea_ipc::rt::RtRequest {
                    fifo_priority: t.priority,
                    lock_memory: false,
                    cpu: t.cpu,
                });
                // Touched before the clock starts: a first touch of a page is a
                // page fault, which on this VM (free pages handed back to the
                // host) can take milliseconds and is not the timer's lateness.
                let mut late = vec![u64::MAX; n];
                for (i, l) in late.iter_mut().enumerate() {
                    let due = t0 + i as u64 * period_ns;
                    sleep_until(due);
                    *l = now_ns().saturating_sub(due);
                }
                late
            })
        })
        .collect();
    let lates: Vec<Vec<u64>> = handles.into_iter().map(|h| h.join().unwrap_or_default()).collect();
    let deadline_ns = (deadline_fraction * period_ns as f64) as u64;
    let mut all = Histogram::default();
    for l in lates.iter().flatten() {
        all.record(*l);
    }
    let late_cycles = (0..n).filter(|i| lates.iter().any(|l| l.get(*i).is_some_and(|v| *v > deadline_ns))).count();
    Floor {
        cycles: n as u64,
        threads: threads.len(),
        late_us: all.summary().map(|v| v as f64 / 1e3),
        late_fraction: late_cycles as f64 / n as f64,
        deadline_us: deadline_ns as f64 / 1e3,
        stalls: lates.iter().map(|l| l.iter().filter(|v| **v > period_ns).count() as u64).collect(),
    }
}

/// The timers of the floor: one per CPU of drive-io and the controller, at their priorities.
pub fn floor_threads(config: &Config, realtime: bool) -> Vec<TimerThread> {
    let (p, c) = (&config.stack.priority, &config.stack.cpu);
    let cpu = |v: i32| usize::try_from(v).ok();
    let prio = |v: i32| realtime.then_some(v);
    let mut threads = vec![TimerThread { cpu: cpu(c.drive_io), priority: prio(p.drive_io) }];
    if c.controller != c.drive_io || c.controller < 0 {
        threads.push(TimerThread { cpu: cpu(c.controller), priority: prio(p.controller) });
    }
    threads
}

/// A floor and the CPU steal over the same time.
#[derive(Debug, Clone, Serialize)]
pub struct FloorRun {
    /// The bare timer floor.
    pub floor: Floor,
    /// CPU steal over it, % (None: not measurable here).
    pub steal_pct: Option<f64>,
}

/// The floor of `config`'s stack for `duration_s`: its rate, the timers of
/// [`floor_threads`] (at their FIFO priorities if `realtime`), a wake-up
/// later than `drive.deadline_fraction` counted late; and the steal meanwhile.
pub fn of_stack(config: &Config, duration_s: f64, realtime: bool) -> FloorRun {
    let rate_hz = 1.0 / config.timing.sample_period_s;
    let threads = floor_threads(config, realtime);
    let steal = StealMeter::start();
    let floor = measure(rate_hz, duration_s, config.drive.deadline_fraction, &threads);
    FloorRun { floor, steal_pct: steal.percent() }
}
