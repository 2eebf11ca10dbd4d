//! supervisor: the safety process (limits, watchdogs, latched trips, heartbeat).

use clap::Parser;
use sea_core::msg::Role;

/// Safety supervisor of the SEA stack.
#[derive(Debug, Parser)]
#[command(name = "supervisor", version, about)]
struct Cli {
    #[command(flatten)]
    common: sea_ipc::process::ProcessArgs,
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    cli.common.main(Role::Supervisor, |setup| supervisor::process::run(setup, &cli.common.prefix, cli.common.clock))
}
