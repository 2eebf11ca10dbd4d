//! observer: the second-order disturbance observer process.

use clap::Parser;
use sea_core::msg::Role;

/// Observer process of the SEA stack.
#[derive(Debug, Parser)]
#[command(name = "observer", version, about)]
struct Cli {
    #[command(flatten)]
    common: sea_ipc::process::ProcessArgs,
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    cli.common.main(Role::Observer, |setup| observer::process::run(setup, &cli.common.prefix, cli.common.clock))
}
