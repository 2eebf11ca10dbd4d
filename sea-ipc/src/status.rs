//! Per-process status: cycles, misses, a latency histogram and how late the
//! process woke against its deadlines, published about ten times a second on
//! the status topic, and at once after a stall (a wake-up more than a period
//! late), so the supervisor can tell a stalled process from a dead one.

use sea_core::msg::{Role, StatusMsg};

use crate::clock::{now_ns, process_cpu_ns};
use crate::histogram::Histogram;
use crate::services::{IpcError, Sender, Stack};

/// Publishing interval, ns.
const INTERVAL_NS: u64 = 100_000_000;

/// Counts and latencies of one process.
pub struct StatusReporter {
    role: Role,
    sender: Sender<StatusMsg>,
    histogram: Histogram,
    cycles: u64,
    misses: u64,
    next_ns: u64,
    period_ns: u64,
    worst_late_ns: u64,
    stalls: u64,
    in_stall: bool,
}

impl StatusReporter {
    /// A reporter for `role` on `stack`, whose cycle period is `period_ns`.
    pub fn new(stack: &Stack, role: Role, period_ns: u64) -> Result<Self, IpcError> {
        Ok(Self {
            role,
            sender: stack.sender()?,
            histogram: Histogram::default(),
            cycles: 0,
            misses: 0,
            next_ns: 0,
            period_ns,
            worst_late_ns: 0,
            stalls: 0,
            in_stall: false,
        })
    }

    /// The process woke `late_ns` after its deadline. More than a period
    /// late is a stall: its first late cycle is reported at the next
    /// [`Self::maybe_publish`] (the cycles it then catches up on are not
    /// stalls of their own).
    pub fn late(&mut self, late_ns: u64) {
        self.worst_late_ns = self.worst_late_ns.max(late_ns);
        let stalled = late_ns > self.period_ns;
        if stalled && !self.in_stall {
            self.stalls += 1;
            self.next_ns = 0;
        }
        self.in_stall = stalled;
    }

    /// One cycle handled with this stage latency, ns.
    pub fn cycle(&mut self, latency_ns: u64) {
        self.cycles += 1;
        self.histogram.record(latency_ns);
    }

    /// One cycle run without a latency to record (drive-io in the safe state,
    /// or its command missed): the cycle count, and so the rate, goes on.
    pub fn cycle_unmeasured(&mut self) {
        self.cycles += 1;
    }

    /// One miss (late or missing input).
    pub fn miss(&mut self) {
        self.misses += 1;
    }

    /// The status now.
    pub fn message(&self) -> StatusMsg {
        StatusMsg {
            role: self.role as u32,
            pid: std::process::id(),
            t_ns: now_ns(),
            cycles: self.cycles,
            misses: self.misses,
            latency_ns: self.histogram.summary(),
            cpu_ns: process_cpu_ns(),
            worst_late_ns: self.worst_late_ns,
            stalls: self.stalls,
        }
    }

    /// Publish now: call once every port is open, so the launcher knows the
    /// process is ready for the clock to start.
    pub fn ready(&mut self) -> Result<(), IpcError> {
        self.maybe_publish(now_ns(), true)
    }

    /// Publish if the interval has passed (or `force`).
    pub fn maybe_publish(&mut self, now: u64, force: bool) -> Result<(), IpcError> {
        if force || now >= self.next_ns {
            self.next_ns = now + INTERVAL_NS;
            self.sender.send(self.message())?;
            self.worst_late_ns = 0;
        }
        Ok(())
    }
}

/// How late a process takes its input `seq` (published at `t_ns`) at `now_ns`
/// against a deadline `allowance_ns` after the input became available,
/// given the input it took before (`previous`: seq and publish instant).
/// Inputs the queue dropped meanwhile (a long stall) were available from
/// one period after the previous one, so the lateness counts from there; an
/// input that simply came late (its producer stalled) is not late.
pub fn input_lateness(
    previous: Option<(u64, u64)>,
    seq: u64,
    t_ns: u64,
    now_ns: u64,
    period_ns: u64,
    allowance_ns: u64,
) -> u64 {
    let available = match previous {
        Some((p, pt)) if seq > p + 1 => pt + period_ns,
        _ => t_ns,
    };
    now_ns.saturating_sub(available + allowance_ns)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lateness_counts_from_when_the_input_was_there() {
        const T: u64 = 500_000;
        // Taken 20 us after it was published: 20 us late for a process that answers at once.
        assert_eq!(input_lateness(Some((9, 0)), 10, T, T + 20_000, T, 0), 20_000);
        // The producer stalled 5 ms: the input came late, the process is not.
        assert_eq!(input_lateness(Some((9, 0)), 10, 10 * T, 10 * T + 20_000, T, 0), 20_000);
        // The process stalled 300 ms and its queue dropped what came meanwhile.
        assert_eq!(input_lateness(Some((9, 0)), 600, 250 * T, 600 * T, T, 0), 599 * T);
        // A deadline a period after the input: not late within it.
        assert_eq!(input_lateness(Some((9, 0)), 10, T, T + 400_000, T, T), 0);
    }
}
