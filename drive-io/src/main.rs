//! drive-io: the cycle owner (simulated plant or EtherCAT drive, per `drive.backend`).

use clap::Parser;
use sea_core::msg::Role;

/// drive-io process of the SEA stack.
#[derive(Debug, Parser)]
#[command(name = "drive-io", version, about)]
struct Cli {
    #[command(flatten)]
    common: sea_ipc::process::ProcessArgs,
    /// Stop after this many cycles (0 = until SIGINT/SIGTERM).
    #[arg(long, default_value_t = 0)]
    cycles: u64,
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    cli.common
        .main(Role::DriveIo, |setup| drive_io::process::run(setup, &cli.common.prefix, cli.common.clock, cli.cycles))
}
