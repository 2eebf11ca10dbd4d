//! `sea node ROLE`: one role of the stack in this process. `sea up` starts
//! every role this way (it re-executes its own binary), so each role is its
//! own process, named `sea-ROLE` in `ps` and `top`.

use clap::{Args, Subcommand};
use sea_core::msg::Role;
use sea_ipc::process::ProcessArgs;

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
