//! `sea sim`: one closed loop in process; trace.csv, summary.json and
//! figures. With `[[axis]]` in the config, every axis in the same cycles,
//! each into its own directory `OUT/<axis>/`.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use super::args::LoopArgs;
use crate::sim::run::Run;

/// `sea sim`.
#[derive(Debug, Args)]
pub struct SimArgs {
    /// Loop settings.
    #[command(flatten)]
    pub run: LoopArgs,
    /// Output directory.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Stream the references of this CSV file to the controller as an
    /// application would (`t_s,mode,f_nm,q_rad,qd_rad_s,k_nm_per_rad,d_nms_per_rad,valid_s`; one axis).
    #[arg(long, value_name = "FILE")]
    pub references: Option<PathBuf>,
}

/// Run it and write the outputs.
pub fn run(args: &SimArgs) -> anyhow::Result<()> {
    let robot = args.run.load_robot()?;
    let references = match &args.references {
        Some(path) => {
            let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
            crate::sim::references::parse(&text).with_context(|| format!("reading {}", path.display()))?
        }
        None => Vec::new(),
    };
    if robot.declared && !references.is_empty() {
        return Err(super::args::UsageError(
            "--references streams to one axis; the config declares a robot ([[axis]])".into(),
        )
        .into());
    }
    if !robot.declared {
        let config = &robot.axes[0].config;
        let run = crate::sim::run::run_streamed(config, &references)?;
        crate::sim::run::write_run(&args.out, config, &run)
            .with_context(|| format!("writing {}", args.out.display()))?;
        report("", &run, &args.out);
        return Ok(());
    }
    for ((name, run), axis) in crate::sim::robot::run_robot(&robot)?.iter().zip(&robot.axes) {
        let dir = args.out.join(name);
        crate::sim::run::write_run(&dir, &axis.config, run).with_context(|| format!("writing {}", dir.display()))?;
        report(&format!("{name}: "), run, &dir);
    }
    Ok(())
}

/// The one-line result of a run (and its trip, if any).
fn report(prefix: &str, run: &Run, dir: &std::path::Path) {
    let m = &run.summary.metrics;
    if let Some(t) = &run.summary.trip {
        println!("{prefix}supervisor tripped at t = {:.4} s: {} (safe state from then on)", t.t_s, t.reason);
    }
    if run.summary.references > 0 {
        let first = run.summary.first_refusal.as_deref().map(|r| format!(" (first: {r})")).unwrap_or_default();
        println!(
            "{prefix}references: {} streamed, {} refused{first}",
            run.summary.references, run.summary.references_refused
        );
    }
    println!(
        "{prefix}{} / {}: rms error {:.4} mN m, max error {:.4} mN m, u noise {:.4} mN m -> {}",
        run.summary.controller,
        run.summary.scenario,
        m.rms_error_nm * 1e3,
        m.max_error_nm * 1e3,
        m.u_noise_rms_nm * 1e3,
        dir.display()
    );
}
