//! `sea sweep dob-bandwidth`: the DOb bandwidth trade-off (tracking, noise,
//! bandwidth, delay margin) over a range of g, with a suggested g and its rule.

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, Subcommand};

use super::args::{ConfigArgs, UsageError};
use crate::lab::sweep::{csv, row, suggest, u_noise_nm, RULE};
use crate::sim::plots::{colors, line_chart, Series};

/// `sea sweep`.
#[derive(Debug, Args)]
pub struct SweepArgs {
    /// What to sweep.
    #[command(subcommand)]
    pub which: SweepKind,
}

/// The sweeps.
#[derive(Debug, Subcommand)]
pub enum SweepKind {
    /// The DOb bandwidth g of the DF+DOb controller.
    DobBandwidth {
        /// Smallest g, rad/s.
        #[arg(long, value_name = "G", default_value_t = 100.0, allow_hyphen_values = true)]
        from: f64,
        /// Largest g, rad/s.
        #[arg(long, value_name = "G", default_value_t = 2000.0, allow_hyphen_values = true)]
        to: f64,
        /// Values of g, log-spaced.
        #[arg(long, value_name = "N", default_value_t = 9)]
        points: usize,
        /// Config file and overrides (the plant and sensing the sweep runs on).
        #[command(flatten)]
        config: ConfigArgs,
        /// Output directory.
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
    },
}

/// Sweep, write sweep.csv and sweep.png, print the table and the suggestion.
pub fn run(args: &SweepArgs) -> anyhow::Result<()> {
    let SweepKind::DobBandwidth { from, to, points, config, out } = &args.which;
    let base = config.load(&[])?;
    let max = base.observer.max_bandwidth_rad_s(base.timing.sample_period_s);
    if !(from.is_finite() && *from > 0.0 && to.is_finite() && to >= from && *to <= max) {
        return Err(UsageError(format!("--from {from} --to {to}: need 0 < from <= to <= {max} rad/s")).into());
    }
    if !(1..=50).contains(points) {
        return Err(UsageError(format!("--points {points}: must be 1..=50")).into());
    }
    let gs = crate::lab::bode::frequencies(*from, *to, *points);
    let mut rows = Vec::with_capacity(gs.len());
    for g in gs {
        rows.push(row(&base, (g * 10.0).round() / 10.0)?);
    }
    let reference_noise_nm = u_noise_nm(&base, base.observer.bandwidth_rad_s)?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    std::fs::write(out.join("sweep.csv"), csv(&rows))?;
    let mnm = |f: fn(&crate::lab::sweep::SweepRow) -> f64| -> Vec<(f64, f64)> {
        rows.iter().map(|r| (r.g_rad_s.log10(), f(r) * 1e3)).collect()
    };
    line_chart(
        &out.join("sweep.png"),
        "DOb bandwidth sweep (5 Hz sine)",
        "log10 g (rad/s)",
        "mN m",
        &[
            Series { label: "RMS error, nominal", points: mnm(|r| r.rms_nominal_nm), color: colors::A },
            Series {
                label: "RMS error, friction + inertia",
                points: mnm(|r| r.rms_friction_inertia_nm),
                color: colors::B,
            },
            Series { label: "RMS sensed error, combined", points: mnm(|r| r.rms_combined_sensed_nm), color: colors::C },
            Series { label: "u noise (RMS)", points: mnm(|r| r.u_noise_nm), color: colors::REFERENCE },
        ],
    )?;
    println!("g rad/s | RMS nominal | friction+inertia | combined (sensed) | u noise (mN m) | bandwidth Hz | delay margin cycles");
    for r in &rows {
        println!(
            "{:7.1} | {:11.4} | {:16.4} | {:17.4} | {:14.4} | {:>12} | {:>6}",
            r.g_rad_s,
            r.rms_nominal_nm * 1e3,
            r.rms_friction_inertia_nm * 1e3,
            r.rms_combined_sensed_nm * 1e3,
            r.u_noise_nm * 1e3,
            r.bandwidth_hz.map_or("> 200".into(), |b| format!("{b:.1}")),
            r.delay_margin_cycles.map_or("> 40".into(), |d| d.to_string())
        );
    }
    match suggest(&rows, reference_noise_nm) {
        Some(g) => println!("suggested g = {g} rad/s: {RULE} (configured g = {})", base.observer.bandwidth_rad_s),
        None => println!("no g of the sweep meets the rule: {RULE}"),
    }
    println!("-> {}", out.display());
    Ok(())
}
