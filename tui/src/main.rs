//! tui: the live dashboard of a running stack (its own process; close and
//! reopen it while the loop runs). Logs go to a file, never to the screen.

use clap::Parser;
use sea_core::msg::Role;

/// Dashboard of the SEA stack.
#[derive(Debug, Parser)]
#[command(name = "tui", version, about)]
struct Cli {
    #[command(flatten)]
    common: sea_ipc::process::ProcessArgs,
}

fn main() -> std::process::ExitCode {
    let mut cli = Cli::parse();
    if cli.common.log.is_none() {
        cli.common.log = Some(std::env::temp_dir().join(format!("sea-tui-{}.log", cli.common.prefix)));
    }
    cli.common.main(Role::Tui, |setup| tui::run::run(&cli.common.prefix, &setup.config, &setup.stop))
}
