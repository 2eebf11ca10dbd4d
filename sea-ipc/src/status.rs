//! Per-process status: cycles, misses and a latency histogram, published
//! about ten times a second on the status topic.

use sea_core::msg::{Role, StatusMsg};

use crate::clock::{now_ns, process_cpu_ns};
use crate::histogram::Histogram;
use crate::services::{IpcError, Sender, Stack, Topic};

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
}

impl StatusReporter {
    /// A reporter for `role` on `stack`.
    pub fn new(stack: &Stack, role: Role) -> Result<Self, IpcError> {
        Ok(Self {
            role,
            sender: stack.sender(Topic::Status)?,
            histogram: Histogram::default(),
            cycles: 0,
            misses: 0,
            next_ns: 0,
        })
    }

    /// One cycle handled with this stage latency, ns.
    pub fn cycle(&mut self, latency_ns: u64) {
        self.cycles += 1;
        self.histogram.record(latency_ns);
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
        }
        Ok(())
    }
}
