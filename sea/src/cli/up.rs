//! `sea up`: the whole stack (each role re-executes this binary as its own
//! process), with the dashboard, recorder and restart policy.

use std::path::PathBuf;

use sea_core::msg::Role;

use super::args::{BackendArgs, ConfigArgs, UsageError};
use clap::Args;

/// `sea up`.
#[derive(Debug, Args)]
pub struct UpArgs {
    /// Stack prefix (several stacks with different prefixes never meet).
    #[arg(long, default_value = "default")]
    pub prefix: String,
    /// Cycle clock: realtime (wall clock) or lockstep (deterministic).
    #[arg(long, value_parser = super::args::clock_parser(), default_value = "realtime")]
    pub clock: sea_ipc::process::ClockMode,
    /// No dashboard and no status line (scripted runs).
    #[arg(long)]
    pub headless: bool,
    /// A status line per second instead of the dashboard.
    #[arg(long)]
    pub no_tui: bool,
    /// Stop after this many seconds of cycles (default: until Ctrl-C).
    #[arg(long, value_name = "S", allow_hyphen_values = true)]
    pub duration: Option<f64>,
    /// Record every message to this file.
    #[arg(long, value_name = "FILE")]
    pub record: Option<PathBuf>,
    /// Do not ask for SCHED_FIFO priorities and locked memory.
    #[arg(long)]
    pub no_rt: bool,
    /// Skip the one-second preflight (`sea doctor`) a realtime stack runs before it starts.
    #[arg(long)]
    pub skip_doctor: bool,
    /// Restart this process when it dies (repeatable; `all` for every one).
    #[arg(long, value_enum, value_name = "PROCESS")]
    pub restart: Vec<RestartPolicy>,
    /// drive-io's backend and interface.
    #[command(flatten)]
    pub backend: BackendArgs,
    /// Config file and overrides (passed to every process).
    #[command(flatten)]
    pub config: ConfigArgs,
}

impl UpArgs {
    /// The config overrides the flags stand for, after `--set`'s own.
    pub fn sets(&self) -> Vec<String> {
        let mut sets = self.config.sets.clone();
        sets.extend(self.backend.sets());
        sets
    }
}

/// A process `sea up --restart` may name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum RestartPolicy {
    /// The cycle owner.
    DriveIo,
    /// The disturbance observer.
    Observer,
    /// The force controller.
    Controller,
    /// The safety supervisor.
    Supervisor,
    /// Every process.
    All,
}

impl RestartPolicy {
    /// The roles it names.
    pub fn roles(self) -> Vec<Role> {
        match self {
            Self::DriveIo => vec![Role::DriveIo],
            Self::Observer => vec![Role::Observer],
            Self::Controller => vec![Role::Controller],
            Self::Supervisor => vec![Role::Supervisor],
            Self::All => crate::stack::ROLES.to_vec(),
        }
    }
}

/// Run the stack until its duration ends or Ctrl-C.
pub fn run(args: &UpArgs) -> anyhow::Result<()> {
    let sets = args.sets();
    let robot = ConfigArgs { config: args.config.config.clone(), sets: sets.clone() }.load_robot(&[])?;
    if let Some(d) = args.duration {
        if !(d.is_finite() && d > 0.0) {
            return Err(UsageError(format!("--duration {d}: must be a finite number of seconds > 0")).into());
        }
    }
    let stop = sea_ipc::stop::StopFlag::install()?;
    let opts = crate::stack::UpOptions {
        prefix: args.prefix.clone(),
        clock: args.clock,
        headless: args.headless,
        no_tui: args.no_tui,
        duration_s: args.duration,
        record: args.record.clone(),
        config_file: args.config.config.clone(),
        sets,
        realtime_setup: !args.no_rt,
        exe: crate::stack::this_exe()?,
        restart: args.restart.iter().flat_map(|r| r.roles()).collect(),
        skip_doctor: args.skip_doctor,
    };
    let outcome = crate::stack::up_robot(&opts, &robot, &stop)?;
    // The terminal may be gone (SIGHUP): what cannot be written is dropped, never a panic.
    use std::io::Write;
    for (role, code) in &outcome.exits {
        if *code != Some(0) {
            let _ = writeln!(std::io::stderr(), "{} exited with {:?}", role.name(), code);
        }
    }
    if let Some(path) = &args.record {
        let _ = writeln!(std::io::stdout(), "{} frames -> {}", outcome.frames, path.display());
    }
    if outcome.clean() {
        Ok(())
    } else {
        anyhow::bail!("a process of the stack did not exit cleanly")
    }
}
