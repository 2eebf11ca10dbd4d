//! What every role's process (`sea node ROLE`, `sea tui`) does before its
//! loop: load and validate the config, set up logging, real time and the
//! stop flag. The flags that ask for it are the `sea` executable's (clap);
//! here they arrive as plain [`ProcessOptions`].

use std::path::PathBuf;

use anyhow::Context;
use sea_core::config::Robot;
use sea_core::msg::Role;
use sea_core::Config;

use crate::rt::{apply, RtRequest};
use crate::stop::StopFlag;

/// How the cycle is clocked.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClockMode {
    /// Wall clock: drive-io samples on absolute deadlines.
    Realtime,
    /// drive-io advances only when the cycle's command has arrived (deterministic).
    Lockstep,
}

impl ClockMode {
    /// Every mode, in the order the help lists them.
    pub const ALL: [ClockMode; 2] = [ClockMode::Realtime, ClockMode::Lockstep];

    /// The name on the command line (`--clock NAME`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Realtime => "realtime",
            Self::Lockstep => "lockstep",
        }
    }
}

impl std::fmt::Display for ClockMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A name that is no [`ClockMode`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("`{0}` is no clock mode (realtime or lockstep)")]
pub struct UnknownClockMode(pub String);

impl std::str::FromStr for ClockMode {
    type Err = UnknownClockMode;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL.into_iter().find(|m| m.name() == s).ok_or_else(|| UnknownClockMode(s.to_string()))
    }
}

/// What a process of the stack is set up with (the flags every role takes).
#[derive(Debug, Clone, Default)]
pub struct ProcessOptions {
    /// A TOML file whose keys override the built-in defaults.
    pub config: Option<PathBuf>,
    /// `KEY=VALUE` overrides, applied in order.
    pub sets: Vec<String>,
    /// SCHED_FIFO priority, memory locking, CPU.
    pub rt: RtRequest,
    /// Write logs to this file instead of stderr.
    pub log: Option<PathBuf>,
}

/// The set-up process: config, stop flag.
#[derive(Debug)]
pub struct Setup {
    /// The validated config of the first axis (the robot's `timing` and
    /// `stack` are the same in every axis).
    pub config: Config,
    /// Every axis (one for a config without `[[axis]]`).
    pub robot: Robot,
    /// Set by SIGINT, SIGTERM or SIGHUP.
    pub stop: StopFlag,
}

impl ProcessOptions {
    /// Load the config, init tracing, apply the real-time requests, install the stop flag.
    pub fn setup(&self, role: Role) -> anyhow::Result<Setup> {
        let text = match &self.config {
            Some(p) => {
                Some(std::fs::read_to_string(p).with_context(|| format!("cannot read config file {}", p.display()))?)
            }
            None => None,
        };
        let robot = Robot::load(text.as_deref(), &self.sets).context("invalid configuration")?;
        let config = robot.axes[0].config.clone();
        match &self.log {
            Some(path) => crate::log::init_file(path),
            None => crate::log::init_stderr(),
        }?;
        // `sea-drive-io`, ... in `ps` and `top` (every role runs the one `sea` executable).
        crate::rt::set_process_name(&format!("sea-{}", role.name()));
        let rt = apply(&self.rt);
        for line in rt.lines {
            if line.starts_with("not") {
                tracing::warn!(process = role.name(), "{line}");
            } else {
                tracing::info!(process = role.name(), "{line}");
            }
        }
        let stop = StopFlag::install().context("installing the SIGINT/SIGTERM/SIGHUP handler")?;
        // Stop with the launcher; one that died before this line left us to init.
        if !crate::rt::terminate_with_parent() {
            tracing::warn!(process = role.name(), "the process will not stop with its parent");
        }
        if std::os::unix::process::parent_id() == 1 {
            stop.request();
        }
        Ok(Setup { config, robot, stop })
    }
}
