//! `sea node ROLE`: one role of the stack in this process. `sea up` starts
//! every role this way (it re-executes its own binary), so each role is its
//! own process, named `sea-ROLE` in `ps` and `top`.

use std::path::PathBuf;

use clap::{Args, Subcommand};
use sea_core::msg::Role;
use sea_ipc::process::{ClockMode, ProcessOptions, Setup};
use sea_ipc::rt::RtRequest;

use super::args::clock_parser;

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
    #[arg(long, value_parser = clock_parser(), default_value = "realtime")]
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

impl ProcessArgs {
    /// What the process is set up with.
    pub fn options(&self) -> ProcessOptions {
        ProcessOptions {
            config: self.config.clone(),
            sets: self.sets.clone(),
            rt: RtRequest {
                fifo_priority: (self.rt_priority > 0).then_some(self.rt_priority),
                lock_memory: self.lock_memory,
                cpu: self.cpu,
            },
            log: self.log.clone(),
        }
    }

    /// Load the config, init tracing, apply the real-time requests, install the stop flag.
    pub fn setup(&self, role: Role) -> anyhow::Result<Setup> {
        self.options().setup(role)
    }
}

/// `sea node`.
#[derive(Debug, Args)]
pub struct NodeArgs {
    /// Which role.
    #[command(subcommand)]
    pub role: NodeRole,
}

/// The roles a node runs.
#[derive(Debug, Subcommand)]
pub enum NodeRole {
    /// The cycle owner: the simulated plant or an EtherCAT drive (`drive.backend`).
    DriveIo {
        /// Flags every role takes.
        #[command(flatten)]
        common: ProcessArgs,
        /// Stop after this many cycles (0 = until SIGINT, SIGTERM or SIGHUP).
        #[arg(long, default_value_t = 0)]
        cycles: u64,
    },
    /// The second-order disturbance observer.
    Observer {
        /// Flags every role takes.
        #[command(flatten)]
        common: ProcessArgs,
    },
    /// The force controller.
    Controller {
        /// Flags every role takes.
        #[command(flatten)]
        common: ProcessArgs,
    },
    /// The safety supervisor.
    Supervisor {
        /// Flags every role takes.
        #[command(flatten)]
        common: ProcessArgs,
    },
}

impl NodeRole {
    /// The role it runs.
    pub fn role(&self) -> Role {
        match self {
            Self::DriveIo { .. } => Role::DriveIo,
            Self::Observer { .. } => Role::Observer,
            Self::Controller { .. } => Role::Controller,
            Self::Supervisor { .. } => Role::Supervisor,
        }
    }

    fn common(&self) -> &ProcessArgs {
        match self {
            Self::DriveIo { common, .. }
            | Self::Observer { common }
            | Self::Controller { common }
            | Self::Supervisor { common } => common,
        }
    }
}

/// Set the process up (config, logging, real time, stop flag) and run the role's loop.
pub fn run(args: &NodeArgs) -> anyhow::Result<()> {
    let common = args.role.common();
    let setup = common.setup(args.role.role())?;
    let (prefix, clock) = (common.prefix.as_str(), common.clock);
    match &args.role {
        NodeRole::DriveIo { cycles, .. } => drive_io::process::run(&setup, prefix, clock, *cycles),
        NodeRole::Observer { .. } => observer::process::run(&setup, prefix, clock),
        NodeRole::Controller { .. } => controller::process::run(&setup, prefix, clock),
        NodeRole::Supervisor { .. } => supervisor::process::run(&setup, prefix, clock),
    }
}
