//! controller: the DF + state-feedback force controller process.

use clap::Parser;
use sea_core::msg::Role;

/// Controller process of the SEA stack.
#[derive(Debug, Parser)]
#[command(name = "controller", version, about)]
struct Cli {
    #[command(flatten)]
    common: sea_ipc::process::ProcessArgs,
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    cli.common.main(Role::Controller, |setup| controller::process::run(setup, &cli.common.prefix, cli.common.clock))
}
