//! What every role's process (`sea node ROLE`, `sea tui`) does before its loop: parse the common
//! flags, load and validate the config, set up logging, real time and the
//! stop flag.

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, ValueEnum};
use sea_core::config::Robot;
use sea_core::msg::Role;
use sea_core::Config;
use tracing_subscriber::filter::{LevelFilter, Targets};
use tracing_subscriber::layer::SubscriberExt;
use tracing_subscriber::util::SubscriberInitExt;

use crate::rt::{apply, RtRequest};
use crate::stop::StopFlag;

/// How the cycle is clocked.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ClockMode {
    /// Wall clock: drive-io samples on absolute deadlines.
    Realtime,
    /// drive-io advances only when the cycle's command has arrived (deterministic).
    Lockstep,
}

/// Flags every process of the stack takes.
#[derive(Debug, Clone, Args)]
pub struct ProcessArgs {
    /// Stack prefix: processes with the same prefix form one stack.
    #[arg(long, default_value = "default")]
    pub prefix: String,
    /// A TOML file whose keys override the built-in defaults.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Override one key, e.g. `--set observer.bandwidth_rad_s=300` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Cycle clock.
    #[arg(long, value_enum, default_value = "realtime")]
    pub clock: ClockMode,
    /// SCHED_FIFO priority (1-99) for this process; 0 = keep the default scheduler.
    #[arg(long, default_value_t = 0)]
    pub rt_priority: i32,
    /// Pin this process to one CPU.
    #[arg(long)]
    pub cpu: Option<usize>,
    /// Lock memory (mlockall).
    #[arg(long)]
    pub lock_memory: bool,
    /// Write logs to this file instead of stderr.
    #[arg(long, value_name = "FILE")]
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

impl ProcessArgs {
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
        init_tracing(self.log.as_ref())?;
        crate::iox_log::route_to_tracing();
        // `sea-drive-io`, ... in `ps` and `top` (every role runs the one `sea` executable).
        crate::rt::set_process_name(&format!("sea-{}", role.name()));
        let rt = apply(&RtRequest {
            fifo_priority: (self.rt_priority > 0).then_some(self.rt_priority),
            lock_memory: self.lock_memory,
            cpu: self.cpu,
        });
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

/// The log filter: `SEA_LOG` if it is set and parses, otherwise `default`.
/// Either is a default level and levels per target, comma separated
/// (`warn,drive_io=debug,ethercrab=off`); the target filter of
/// `tracing-subscriber`, without the regex engine behind its `EnvFilter`.
pub fn log_filter(default: &str) -> Targets {
    std::env::var("SEA_LOG")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| default.parse().unwrap_or_else(|_| Targets::new().with_default(LevelFilter::WARN)))
}

fn init_tracing(log: Option<&PathBuf>) -> anyhow::Result<()> {
    // ethercrab logs every late reply to a frame whose exchange already timed
    // out; drive-io counts those cycles itself, so that target is quiet by default.
    let filter = log_filter("warn,ethercrab::pdu_loop::frame_element=off");
    let registry = tracing_subscriber::registry().with(filter);
    let result = match log {
        Some(path) => {
            let file = std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(path)
                .with_context(|| format!("opening log file {}", path.display()))?;
            let layer = tracing_subscriber::fmt::layer().with_ansi(false).with_writer(std::sync::Mutex::new(file));
            registry.with(layer).try_init()
        }
        None => registry.with(tracing_subscriber::fmt::layer().with_writer(std::io::stderr)).try_init(),
    };
    result.map_err(|e| anyhow::anyhow!("tracing: {e}"))
}
