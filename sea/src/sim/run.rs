//! `sea sim`: one closed-loop run written to a directory
//! (`trace.csv`, `summary.json`, PNG figures).

use std::fs::{self, File};
use std::io::BufWriter;
use std::path::Path;

use anyhow::Context;
use sea_core::Config;
use serde::Serialize;

use crate::sim::harness::{Harness, Sample};
use crate::sim::metrics::{summarize, Summary};
use crate::sim::plots::{colors, decimate, line_chart, Series};
use crate::sim::trace::write_csv;

/// What `summary.json` holds: the run's identity and its metrics.
#[derive(Debug, Clone, Serialize)]
pub struct RunSummary {
    /// Controller name.
    pub controller: String,
    /// Scenario name.
    pub scenario: String,
    /// DOb bandwidth, rad/s.
    pub dob_bandwidth_rad_s: f64,
    /// Closed-loop poles, rad/s.
    pub poles_rad_s: [f64; 4],
    /// Simulated time, s.
    pub duration_s: f64,
    /// The supervisor trip, if the run tripped (then the rest ran in the safe state).
    pub trip: Option<TripSummary>,
    /// References streamed to the controller (`sea sim --references`).
    pub references: u64,
    /// Of those, refused (never applied).
    pub references_refused: u64,
    /// The first refusal's reason.
    pub first_refusal: Option<String>,
    /// Metrics.
    #[serde(flatten)]
    pub metrics: Summary,
}

/// When and why the supervisor tripped.
#[derive(Debug, Clone, Serialize)]
pub struct TripSummary {
    /// Time of the trip, s.
    pub t_s: f64,
    /// Reason code (see `supervisor::Trip::code`).
    pub code: u16,
    /// Reason in words.
    pub reason: String,
}

/// A finished run: its samples and summary.
#[derive(Debug, Clone)]
pub struct Run {
    /// Every control sample.
    pub trace: Vec<Sample>,
    /// Identity and metrics.
    pub summary: RunSummary,
}

/// Run `config` in process.
pub fn run(config: &Config) -> anyhow::Result<Run> {
    run_streamed(config, &[])
}

/// Run `config` in process with an application's `references` streamed to
/// the controller (each from the cycle it is due); refused ones are counted
/// in the summary.
pub fn run_streamed(config: &Config, references: &[sea_core::msg::ReferenceMsg]) -> anyhow::Result<Run> {
    let mut h = Harness::new(config).context("assembling the closed loop")?;
    h.stream_references(references);
    let trace = h.run();
    let mut run = summarised(config, &h, trace);
    let (refused, first) = h.refusals();
    run.summary.references = references.len() as u64;
    run.summary.references_refused = refused;
    run.summary.first_refusal = first.map(str::to_string);
    Ok(run)
}

/// A run's trace with its summary (`h` ran it on `config`).
pub fn summarised(config: &Config, h: &Harness, trace: Vec<Sample>) -> Run {
    let metrics = summarize(&trace, h.scenario(), config.timing.sample_period_s, config.nominal.k_nm_per_rad);
    let summary = RunSummary {
        controller: config.controller.kind.name().into(),
        scenario: config.scenario.name.name().into(),
        dob_bandwidth_rad_s: config.observer.bandwidth_rad_s,
        poles_rad_s: config.controller.poles_rad_s,
        duration_s: h.duration_s(),
        trip: h.trip().map(|(t_s, trip)| TripSummary { t_s, code: trip.code(), reason: trip.to_string() }),
        references: 0,
        references_refused: 0,
        first_refusal: None,
        metrics,
    };
    Run { trace, summary }
}

/// Write trace.csv, summary.json, config.toml and the figures of `run` into `dir`.
pub fn write_run(dir: &Path, config: &Config, run: &Run) -> anyhow::Result<()> {
    fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let csv = dir.join("trace.csv");
    write_csv(BufWriter::new(File::create(&csv).with_context(|| format!("creating {}", csv.display()))?), &run.trace)
        .with_context(|| format!("writing {}", csv.display()))?;
    let json = serde_json::to_string_pretty(&run.summary)?;
    fs::write(dir.join("summary.json"), json + "\n").context("writing summary.json")?;
    fs::write(dir.join("config.toml"), config.to_toml()).context("writing config.toml")?;
    let label = format!("{} / {}", run.summary.controller, run.summary.scenario);
    plot_run(dir, &label, &run.trace)
}

/// `points(trace, f)`: (t, f(sample)) pairs, decimated for plotting.
pub fn points(trace: &[Sample], f: impl Fn(&Sample) -> f64) -> Vec<(f64, f64)> {
    decimate(trace.iter().map(|s| (s.t_s, f(s))).collect(), 6000)
}

fn plot_run(dir: &Path, label: &str, trace: &[Sample]) -> anyhow::Result<()> {
    let mnm = |v: f64| v * 1e3;
    line_chart(
        &dir.join("force.png"),
        &format!("Spring torque, {label}"),
        "t [s]",
        "torque [mN m]",
        &[
            Series { label: "F_des", points: points(trace, |s| mnm(s.f_des_nm)), color: colors::REFERENCE },
            Series { label: "F_spring", points: points(trace, |s| mnm(s.f_spring_nm)), color: colors::A },
        ],
    )?;
    line_chart(
        &dir.join("control.png"),
        &format!("Control torque, {label}"),
        "t [s]",
        "u [mN m]",
        &[Series { label: "u", points: points(trace, |s| mnm(s.u_nm)), color: colors::A }],
    )?;
    line_chart(
        &dir.join("disturbance.png"),
        &format!("Disturbance estimates, {label}"),
        "t [s]",
        "torque [mN m]",
        &[
            Series {
                label: "contact torque (true)",
                points: points(trace, |s| mnm(s.f_ext_nm)),
                color: colors::REFERENCE,
            },
            Series { label: "d2^", points: points(trace, |s| mnm(s.d2_hat_nm)), color: colors::B },
            Series { label: "d1^", points: points(trace, |s| mnm(s.d1_hat_nm)), color: colors::C },
        ],
    )?;
    line_chart(
        &dir.join("flat.png"),
        &format!("Flat output, {label}"),
        "t [s]",
        "angle [rad]",
        &[
            Series { label: "y", points: points(trace, |s| s.y_rad), color: colors::A },
            Series { label: "q2", points: points(trace, |s| s.q2_rad), color: colors::REFERENCE },
        ],
    )
}
