//! `sea sim`: one closed loop in process; trace.csv, summary.json and figures.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use super::args::LoopArgs;

/// `sea sim`.
#[derive(Debug, Args)]
pub struct SimArgs {
    /// Loop settings.
    #[command(flatten)]
    pub run: LoopArgs,
    /// Output directory.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
}

/// Run it and write the outputs.
pub fn run(args: &SimArgs) -> anyhow::Result<()> {
    let config = args.run.load()?;
    let run = crate::run::run(&config)?;
    crate::run::write_run(&args.out, &config, &run).with_context(|| format!("writing {}", args.out.display()))?;
    let m = &run.summary.metrics;
    if let Some(t) = &run.summary.trip {
        println!("supervisor tripped at t = {:.4} s: {} (safe state from then on)", t.t_s, t.reason);
    }
    println!(
        "{} / {}: rms error {:.4} mN m, max error {:.4} mN m, u noise {:.4} mN m -> {}",
        run.summary.controller,
        run.summary.scenario,
        m.rms_error_nm * 1e3,
        m.max_error_nm * 1e3,
        m.u_noise_rms_nm * 1e3,
        args.out.display()
    );
    Ok(())
}
