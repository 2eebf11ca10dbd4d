//! `[stack]`: how the stages of the process stack wait for their inputs, and
//! the priority and CPU of each process `sea up` starts.

use serde::{Deserialize, Serialize};

use super::checks::check;
use crate::msg::Role;
use crate::ConfigError;

/// How observer and controller wait in realtime mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum WaitMode {
    /// Absolute-deadline sleep to just before the input is due, then poll.
    Poll,
    /// Block on the iceoryx2 event.
    Event,
}

/// Scheduling of the process stack.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StackConfig {
    /// How the controller waits for the state.
    pub controller_wait: WaitMode,
    /// The controller wakes this long before the state is due, µs.
    pub wake_lead_us: f64,
    /// It polls for at most this long after the state was due, µs.
    pub spin_us: f64,
    /// drive-io polls for the command this long before sleeping between looks, µs.
    pub drive_spin_us: f64,
    /// A prediction not in when its state is (the observer is late) is
    /// waited for until this long after the state's sample instant, µs.
    pub prediction_wait_us: f64,
    /// SCHED_FIFO priority per process (`sea up`, realtime), 1..=99.
    pub priority: RolePriorities,
    /// CPU per process (-1: any), for `sea up` in realtime.
    pub cpu: RoleCpus,
}

impl StackConfig {
    /// Check the `stack.*` keys: waits in 0..=1e6 µs, priorities in 1..=99,
    /// CPUs -1 or 0..=1023.
    pub fn validate(&self) -> Result<(), ConfigError> {
        // The processes clamp these to the period; here only their range is checked.
        for (key, v) in [
            ("stack.wake_lead_us", self.wake_lead_us),
            ("stack.spin_us", self.spin_us),
            ("stack.drive_spin_us", self.drive_spin_us),
            ("stack.prediction_wait_us", self.prediction_wait_us),
        ] {
            check(key, v, (0.0..=1e6).contains(&v), ">= 0 and <= 1e6 us")?;
        }
        let pr = &self.priority;
        for (key, v) in [
            ("stack.priority.drive_io", pr.drive_io),
            ("stack.priority.observer", pr.observer),
            ("stack.priority.controller", pr.controller),
            ("stack.priority.supervisor", pr.supervisor),
            ("stack.priority.launcher", pr.launcher),
        ] {
            check(key, f64::from(v), (1..=99).contains(&v), "an integer in 1..=99")?;
        }
        let cpu = &self.cpu;
        for (key, v) in [
            ("stack.cpu.drive_io", cpu.drive_io),
            ("stack.cpu.observer", cpu.observer),
            ("stack.cpu.controller", cpu.controller),
            ("stack.cpu.supervisor", cpu.supervisor),
        ] {
            check(key, f64::from(v), (-1..=1023).contains(&v), "-1 (any CPU) or a CPU number in 0..=1023")?;
        }
        Ok(())
    }
}

/// A SCHED_FIFO priority for each process `sea up` starts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RolePriorities {
    /// drive-io (the clock).
    pub drive_io: i32,
    /// The observer.
    pub observer: i32,
    /// The controller.
    pub controller: i32,
    /// The supervisor.
    pub supervisor: i32,
    /// `sea up` itself (the recorder).
    pub launcher: i32,
}

impl RolePriorities {
    /// The priority of `role`'s process (0 for the dashboard: the default scheduler).
    pub fn of(&self, role: Role) -> i32 {
        match role {
            Role::DriveIo => self.drive_io,
            Role::Observer => self.observer,
            Role::Controller => self.controller,
            Role::Supervisor => self.supervisor,
            Role::Tui => 0,
        }
    }
}

/// A CPU for each process `sea up` starts (-1: let the scheduler choose).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RoleCpus {
    /// drive-io.
    pub drive_io: i32,
    /// The observer.
    pub observer: i32,
    /// The controller.
    pub controller: i32,
    /// The supervisor.
    pub supervisor: i32,
}

impl RoleCpus {
    /// The CPU of `role`'s process, if pinned.
    pub fn of(&self, role: Role) -> Option<usize> {
        let cpu = match role {
            Role::DriveIo => self.drive_io,
            Role::Observer => self.observer,
            Role::Controller => self.controller,
            Role::Supervisor => self.supervisor,
            Role::Tui => -1,
        };
        usize::try_from(cpu).ok()
    }
}
