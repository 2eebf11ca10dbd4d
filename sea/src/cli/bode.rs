//! `sea bode`: the closed-loop force frequency response F/F_des per
//! controller and DOb bandwidth, in process or on the stack (`--stack`):
//! bode.csv, bode.png, summary.json.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use serde_json::json;

use super::args::{toml_value, ConfigArgs, UsageError};
use crate::lab::bode::{measure, BodeOptions, Runner};
use crate::sim::plots::{bode_chart, colors, Series};

/// `sea bode`.
#[derive(Debug, Args)]
pub struct BodeArgs {
    /// Controller (repeatable): dfdob, pid, cascade or vdob (default: `controller.kind`).
    #[arg(long = "controller", value_name = "NAME")]
    pub controllers: Vec<String>,
    /// DOb bandwidth g, rad/s (repeatable; default: `observer.bandwidth_rad_s`).
    #[arg(long = "dob-bandwidth", value_name = "G", allow_hyphen_values = true)]
    pub bandwidths: Vec<f64>,
    /// Lowest frequency, Hz.
    #[arg(long, value_name = "HZ", default_value_t = 0.5, allow_hyphen_values = true)]
    pub from: f64,
    /// Highest frequency, Hz.
    #[arg(long, value_name = "HZ", default_value_t = 200.0, allow_hyphen_values = true)]
    pub to: f64,
    /// Frequencies, log-spaced.
    #[arg(long, value_name = "N", default_value_t = 25)]
    pub points: usize,
    /// Sine amplitude about `scenario.offset_nm` (7 mN m by default), N m.
    #[arg(long, value_name = "NM", default_value_t = 0.001, allow_hyphen_values = true)]
    pub amplitude: f64,
    /// Run each sine on the process stack (a recorded `sea up`) instead of in process.
    #[arg(long)]
    pub stack: bool,
    /// With `--stack`: the cycle clock (realtime: the stack's latencies count; lockstep: deterministic).
    #[arg(long, value_parser = super::args::clock_parser(), default_value = "realtime", requires = "stack")]
    pub clock: sea_ipc::process::ClockMode,
    /// With `--stack`: no SCHED_FIFO priorities or locked memory.
    #[arg(long, requires = "stack")]
    pub no_rt: bool,
    /// Config file and overrides (plant, sensing, gains).
    #[command(flatten)]
    pub config: ConfigArgs,
    /// Output directory.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
}

/// Measure every controller x bandwidth, write the outputs, print one line per curve.
pub fn run(args: &BodeArgs) -> anyhow::Result<()> {
    let base = args.config.load(&[])?;
    let nyquist = sea_core::limits::nyquist_hz(base.timing.sample_period_s);
    if !(args.from.is_finite() && args.from > 0.0 && args.to.is_finite() && args.to > args.from && args.to < nyquist) {
        return Err(UsageError(format!(
            "--from {} --to {}: need 0 < from < to < {nyquist} Hz (Nyquist)",
            args.from, args.to
        ))
        .into());
    }
    if !(1..=200).contains(&args.points) {
        return Err(UsageError(format!("--points {}: must be 1..=200", args.points)).into());
    }
    if !(args.amplitude.is_finite() && args.amplitude > 0.0) {
        return Err(UsageError(format!("--amplitude {}: must be a finite torque > 0 N m", args.amplitude)).into());
    }
    let controllers = if args.controllers.is_empty() {
        vec![base.controller.kind.name().to_string()]
    } else {
        args.controllers.clone()
    };
    let bandwidths =
        if args.bandwidths.is_empty() { vec![base.observer.bandwidth_rad_s] } else { args.bandwidths.clone() };
    let runner =
        if args.stack { Runner::Stack { clock: args.clock, realtime_setup: !args.no_rt } } else { Runner::InProcess };
    let options =
        BodeOptions { from_hz: args.from, to_hz: args.to, points: args.points, amplitude_nm: args.amplitude, runner };
    let mut curves = Vec::new();
    for c in &controllers {
        for &g in &bandwidths {
            let config = args.config.load(&[
                format!("controller.kind={}", toml_value(c.as_str())),
                format!("observer.bandwidth_rad_s={}", toml_value(g)),
            ])?;
            curves.push(measure(&config, &options)?);
        }
    }
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    std::fs::write(args.out.join("bode.csv"), crate::lab::bode::csv(&curves))?;
    let summary = json!({
        "runner": if args.stack { format!("stack ({:?})", args.clock).to_lowercase() } else { "in-process".to_string() },
        "amplitude_nm": args.amplitude,
        "offset_nm": base.scenario.offset_nm,
        "from_hz": args.from,
        "to_hz": args.to,
        "curves": curves.iter().map(|c| json!({
            "controller": c.controller,
            "g_rad_s": c.g_rad_s,
            "bandwidth_hz": c.bandwidth_hz,
            "phase_lag_90_hz": c.phase_lag_90_hz,
        })).collect::<Vec<_>>(),
    });
    std::fs::write(args.out.join("summary.json"), serde_json::to_string_pretty(&summary)?)?;
    let palette = [colors::A, colors::B, colors::C, colors::REFERENCE];
    // g is the DF+DOb's; the baselines do not use it.
    let labels: Vec<String> = curves
        .iter()
        .map(|c| if c.controller == "dfdob" { format!("dfdob g = {}", c.g_rad_s) } else { c.controller.clone() })
        .collect();
    let series = |f: fn(&crate::lab::bode::BodePoint) -> f64| -> Vec<Series> {
        curves
            .iter()
            .zip(&labels)
            .enumerate()
            .map(|(i, (c, l))| Series {
                label: l,
                points: c.points.iter().map(|p| (p.freq_hz, f(p))).collect(),
                color: palette[i % palette.len()],
            })
            .collect()
    };
    let title = format!(
        "closed-loop force response F/F_des ({} mN m about {} mN m)",
        args.amplitude * 1e3,
        base.scenario.offset_nm * 1e3
    );
    bode_chart(&args.out.join("bode.png"), &title, &series(|p| p.mag_db), &series(|p| p.phase_deg))?;
    for (c, l) in curves.iter().zip(&labels) {
        let hz = |v: Option<f64>| v.map_or_else(|| format!("beyond {} Hz", args.to), |v| format!("{v:.1} Hz"));
        println!("{l}: -3 dB bandwidth {}, 90 deg phase lag at {}", hz(c.bandwidth_hz), hz(c.phase_lag_90_hz));
    }
    println!("-> {}", args.out.display());
    Ok(())
}
