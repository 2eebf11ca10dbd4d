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

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let setup = cli.common.setup(Role::Observer)?;
    observer::process::run(&setup, &cli.common.prefix, cli.common.clock)
}
