//! Command-line interface of `sea` (clap): one module per subcommand, each
//! holding its args and its handler. Every role of the stack is a
//! subcommand too (`sea node ROLE`, `sea tui`), so one executable is the
//! whole stack. Bad input of any kind — a flag, a config file, a `--set` —
//! ends with one line on stderr and exit code 2; any other failure with one
//! line and exit code 1 ([`main`] is the one error → exit-code path).

pub mod args;
pub mod bench;
pub mod bode;
pub mod doctor;
pub mod ethercat_device;
pub mod experiment;
pub mod export;
pub mod gains;
pub mod identify;
pub mod node;
pub mod operator;
pub mod replay;
pub mod sim;
pub mod sweep;
pub mod tui;
pub mod tune;
pub mod up;

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use sea_core::ConfigError;

pub use args::{ConfigArgs, LoopArgs, UsageError};

/// Robust force control of series elastic actuators.
#[derive(Debug, Parser)]
#[command(name = "sea", version, about, long_about = None)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The `sea` subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Print the state-feedback gain K for a pole set.
    Gains(gains::GainsArgs),
    /// Run one closed loop in process and write trace.csv, summary.json and figures.
    Sim(sim::SimArgs),
    /// Tune the baselines by grid search (see README) and print or write their gains.
    Tune(tune::TuneArgs),
    /// Run a set of experiments and write a report.
    Experiment(experiment::ExperimentArgs),
    /// Closed-loop force frequency response F/F_des (Bode plot, -3 dB bandwidth) per controller and DOb bandwidth.
    Bode(bode::BodeArgs),
    /// Identify the actuator's two-mass model (m1, b1, k, m2, b2) from a torque excitation on the stack.
    Identify(identify::IdentifyArgs),
    /// Sweep a tuning parameter and plot what it costs and buys (`sea sweep dob-bandwidth`).
    Sweep(sweep::SweepArgs),
    /// Benchmarks (timing; results belong in the README, never in tests).
    Bench(bench::BenchArgs),
    /// Start the whole stack (supervisor, observer, controller, drive-io; each its own process).
    Up(up::UpArgs),
    /// Check this machine against the config: RT allowed, timer floor, CPU steal, a verdict per budget.
    Doctor(doctor::DoctorArgs),
    /// Convert a record to trace.csv (the columns of `sea sim`).
    Export(export::ExportArgs),
    /// Re-run the observer's and controller's stages on a record's inputs and compare with what they published.
    Replay(replay::ReplayArgs),
    /// Trip the supervisor of a running stack (latched until `sea reset`).
    Estop(operator::OperatorArgs),
    /// Ask the supervisor of a running stack to clear its trip (refused while a condition holds).
    Reset(operator::OperatorArgs),
    /// Send a parameter request to a running stack (DOb bandwidth, poles) and print the answers.
    Param(operator::ParamArgs),
    /// Open the dashboard on a running stack (close and reopen it at will).
    Tui(tui::TuiArgs),
    /// Run the software EtherCAT drive (CiA 402, simulated plant) on a network interface (root or CAP_NET_RAW).
    EthercatDevice(ethercat_device::EthercatDeviceArgs),
    /// Run one role of the stack in this process (`sea up` starts every role this way).
    Node(node::NodeArgs),
}

/// Whether an error is the user's input (exit 2) rather than a failure (exit 1).
fn is_usage(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.is::<UsageError>()
            || c.is::<ConfigError>()
            || c.is::<sea_core::ModelError>()
            || c.is::<crate::lab::identify_run::Refused>()
            || c.is::<crate::sim::references::ReferenceCsvError>()
    })
}

/// Parse, run, and map every outcome to an exit code.
pub fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            use clap::error::ErrorKind;
            if matches!(
                e.kind(),
                ErrorKind::DisplayHelp
                    | ErrorKind::DisplayVersion
                    | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand
            ) {
                let _ = e.print();
                return ExitCode::SUCCESS;
            }
            // One line: clap's first paragraph names the problem (usage and hints follow).
            let text = e.render().to_string();
            let first: Vec<&str> = text.lines().take_while(|l| !l.trim().is_empty()).map(str::trim).collect();
            eprintln!("{}", if first.is_empty() { "error: invalid arguments".to_string() } else { first.join(" ") });
            return ExitCode::from(2);
        }
    };
    // A role sets up its own logging (to a file under the dashboard).
    let who = match &cli.command {
        Command::Node(n) => format!("{}: error", n.role.role().name()),
        Command::Tui(_) => "tui: error".to_string(),
        _ => {
            // Only fails if a subscriber is set already: then that one logs.
            let _ = sea_ipc::log::init_stderr();
            "error".to_string()
        }
    };
    let result = match &cli.command {
        Command::Gains(a) => gains::run(a),
        Command::Sim(a) => sim::run(a),
        Command::Tune(a) => tune::run(a),
        Command::Experiment(a) => experiment::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Bode(a) => bode::run(a),
        Command::Sweep(a) => sweep::run(a),
        Command::Identify(a) => identify::run(a),
        Command::Up(a) => up::run(a),
        Command::Doctor(a) => doctor::run(a),
        Command::Export(a) => export::run(a),
        Command::Replay(a) => replay::run(a),
        Command::Estop(a) => operator::run(a, sea_core::msg::OperatorAction::EStop),
        Command::Reset(a) => operator::run(a, sea_core::msg::OperatorAction::Reset),
        Command::Param(a) => operator::param(a),
        Command::Tui(a) => tui::run(a),
        Command::EthercatDevice(a) => ethercat_device::run(a),
        Command::Node(a) => node::run(a),
    };
    exit_code(&who, result)
}

/// The one error → exit-code path: 0; or one line `WHO: CHAIN` on stderr and
/// 2 for the user's input, 1 for any other failure.
pub fn exit_code(who: &str, result: anyhow::Result<()>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let msg = e.chain().map(|c| c.to_string()).collect::<Vec<_>>().join(": ");
            eprintln!("{who}: {}", msg.replace('\n', " "));
            ExitCode::from(if is_usage(&e) { 2 } else { 1 })
        }
    }
}
