//! `sea doctor`: a preflight of this machine against the config (what it
//! allows, its timer floor and CPU steal, a verdict per budget, the host
//! profile it supports). See [`crate::host::doctor`].

use clap::Args;

use super::args::{ConfigArgs, UsageError};

/// `sea doctor`.
#[derive(Debug, Args)]
pub struct DoctorArgs {
    /// How long the timer floor runs, s.
    #[arg(long, value_name = "S", default_value_t = 10.0, allow_hyphen_values = true)]
    pub duration: f64,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
    /// Timers at the default scheduler, as `sea up --no-rt` runs the stack.
    #[arg(long)]
    pub no_rt: bool,
    /// The config whose budgets are judged.
    #[command(flatten)]
    pub config: ConfigArgs,
}

/// The longest floor run `sea doctor` takes, s.
const DURATION_MAX_S: f64 = 3600.0;

/// Run the preflight and print it.
pub fn run(args: &DoctorArgs) -> anyhow::Result<()> {
    let d = args.duration;
    if !(d.is_finite() && d > 0.0 && d <= DURATION_MAX_S) {
        return Err(UsageError(format!("--duration {d}: must be > 0 and <= {DURATION_MAX_S} s")).into());
    }
    let config = args.config.load_robot(&[])?.axes.remove(0).config;
    let report = crate::host::doctor::run(&config, d, !args.no_rt);
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        for line in report.lines() {
            println!("{line}");
        }
    }
    Ok(())
}
