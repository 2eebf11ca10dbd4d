//! `sea tui`: the live dashboard of a running stack, in this process (close
//! and reopen it while the loop runs). Logs go to a file, never to the screen.

use std::path::PathBuf;

use clap::Args;
use sea_core::msg::Role;
use sea_ipc::process::ProcessOptions;

use super::args::ConfigArgs;

/// `sea tui`.
#[derive(Debug, Args)]
pub struct TuiArgs {
    /// Stack prefix.
    #[arg(long, default_value = "default")]
    pub prefix: String,
    /// Write the dashboard's log here (default: `sea-tui-PREFIX.log` in the temp dir).
    #[arg(long, value_name = "FILE")]
    pub log: Option<PathBuf>,
    /// The config the stack runs (for the limits the dashboard checks typed values against).
    #[command(flatten)]
    pub config: ConfigArgs,
}

/// Refuse a bad config with one line before the terminal is taken over, then run the dashboard.
pub fn run(args: &TuiArgs) -> anyhow::Result<()> {
    args.config.load_robot(&[])?;
    let log = args.log.clone().unwrap_or_else(|| std::env::temp_dir().join(format!("sea-tui-{}.log", args.prefix)));
    let options = ProcessOptions {
        config: args.config.config.clone(),
        sets: args.config.sets.clone(),
        rt: Default::default(),
        log: Some(log),
    };
    let setup = options.setup(Role::Tui)?;
    match tui::run::run(&args.prefix, &setup.robot, &setup.stop)? {
        tui::run::Exit::Quit => Ok(()),
        // Under `sea up`, this exit code asks the launcher to stop the stack.
        tui::run::Exit::StopStack => std::process::exit(STOP_STACK_EXIT_CODE),
    }
}

/// The dashboard's exit code for Ctrl-C (as a shell reports SIGINT): `sea up` then stops every process.
pub const STOP_STACK_EXIT_CODE: i32 = 130;
