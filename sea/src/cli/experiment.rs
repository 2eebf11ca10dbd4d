//! `sea experiment`: the experiment sets (CONTROL.md section 5) and their report.

use std::path::PathBuf;

use clap::{Args, Subcommand};

use super::args::ConfigArgs;

/// `sea experiment`.
#[derive(Debug, Args)]
pub struct ExperimentArgs {
    /// Which experiment set.
    #[command(subcommand)]
    pub which: ExperimentKind,
}

/// The experiment sets.
#[derive(Debug, Subcommand)]
pub enum ExperimentKind {
    /// Every experiment of CONTROL.md section 5: regulation, tracking, robustness, baselines.
    Paper {
        /// Output directory (report.md, results.json, figures).
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
        /// Config file and overrides (the base every case starts from).
        #[command(flatten)]
        config: ConfigArgs,
    },
}

/// Run the experiment set.
pub fn run(args: &ExperimentArgs) -> anyhow::Result<()> {
    let ExperimentKind::Paper { out, config } = &args.which;
    let base = config.load(&[])?;
    let results = crate::experiment::paper(&base, out)?;
    println!("{} runs -> {}", results.runs.len(), out.join("report.md").display());
    Ok(())
}
