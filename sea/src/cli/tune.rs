//! `sea tune`: grid-search the baselines' gains.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use super::args::{ConfigArgs, UsageError};

/// `sea tune`.
#[derive(Debug, Args)]
pub struct TuneArgs {
    /// Baseline to tune: pid, cascade, vdob or all.
    #[arg(long, default_value = "all", value_name = "NAME")]
    pub controller: String,
    /// Points per axis of the coarse grid.
    #[arg(long, default_value_t = 7, value_parser = clap::value_parser!(u32).range(3..=20))]
    pub points: u32,
    /// Write the gains to this file (normally config/baselines.toml) instead of printing them.
    #[arg(long, value_name = "FILE")]
    pub write: Option<PathBuf>,
    /// Config file and overrides (the plant the baselines are tuned on).
    #[command(flatten)]
    pub config: ConfigArgs,
}

/// Tune and print or write the gains.
pub fn run(args: &TuneArgs) -> anyhow::Result<()> {
    use sea_core::config::ControllerKind;
    let kinds: Vec<ControllerKind> = match args.controller.as_str() {
        "all" => vec![ControllerKind::Pid, ControllerKind::Cascade, ControllerKind::Vdob],
        "pid" => vec![ControllerKind::Pid],
        "cascade" => vec![ControllerKind::Cascade],
        "vdob" => vec![ControllerKind::Vdob],
        other => return Err(UsageError(format!("--controller {other}: expected pid, cascade, vdob or all")).into()),
    };
    let base = args.config.load(&[])?;
    let mut tuned = Vec::new();
    for kind in kinds {
        let start = std::time::Instant::now();
        let t = crate::lab::tune::tune(&base, kind, args.points as usize)?;
        eprintln!(
            "{}: objective {:.4} after {} candidates in {:.1} s",
            kind.name(),
            t.objective,
            t.evaluated,
            start.elapsed().as_secs_f64()
        );
        tuned.push(t);
    }
    let text = crate::lab::tune::baselines_toml(&base, &tuned);
    match &args.write {
        Some(path) => std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))?,
        None => print!("{text}"),
    }
    Ok(())
}
