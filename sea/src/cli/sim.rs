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
}

/// Run it and write the outputs.
pub fn run(args: &SimArgs) -> anyhow::Result<()> {
    let robot = args.run.load_robot()?;
    if !robot.declared {
        let config = &robot.axes[0].config;
        let run = crate::sim::run::run(config)?;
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
