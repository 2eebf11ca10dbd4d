//! `sea experiment`: the experiment sets (docs/design/control.md section 5) and their report.

use std::path::PathBuf;

use anyhow::Context;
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
    /// Every experiment of docs/design/control.md section 5: regulation, tracking, robustness, baselines.
    Paper {
        /// Output directory (report.md, results.json, figures).
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
        /// Config file and overrides (the base every case starts from).
        #[command(flatten)]
        config: ConfigArgs,
    },
    /// The control-quality scorecard: DF+DOb at the config against every tuned baseline on the
    /// nominal, friction + inertia and combined plants (5 Hz sine and steps), with the goals.
    Quality {
        /// Output directory (quality.md, quality.json).
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
        /// Config file and overrides (DF+DOb's g and observer settings, the baselines' gains).
        #[command(flatten)]
        config: ConfigArgs,
    },
}

/// Run the experiment set.
pub fn run(args: &ExperimentArgs) -> anyhow::Result<()> {
    match &args.which {
        ExperimentKind::Paper { out, config } => {
            let base = config.load(&[])?;
            let results = crate::lab::experiment::paper(&base, out)?;
            println!("{} runs -> {}", results.runs.len(), out.join("report.md").display());
        }
        ExperimentKind::Quality { out, config } => {
            let base = config.load(&[])?;
            let card = crate::lab::quality::scorecard(&base)?;
            std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
            let md = crate::lab::quality::markdown(&card);
            std::fs::write(out.join("quality.md"), &md)?;
            std::fs::write(out.join("quality.json"), serde_json::to_string_pretty(&card)?)?;
            print!("{md}");
            println!("-> {}", out.join("quality.md").display());
        }
    }
    Ok(())
}
