//! `sea bench pipeline`: the real stack in realtime mode, measured from its
//! own record: per-hop and end-to-end latency, deadline misses, period
//! jitter and CPU use per process.

use std::collections::BTreeMap;

use sea_core::msg::{CommandMsg, EstimateMsg, StateMsg};
use sea_core::Config;
use sea_ipc::histogram::Histogram;
use sea_ipc::process::ClockMode;
use sea_ipc::stop::StopFlag;
use serde::Serialize;

use crate::export::{last_statuses, role_name};
use crate::record::read;
use crate::up::{up, UpOptions};

/// Result of one pipeline run (times in µs).
#[derive(Debug, Clone, Serialize)]
pub struct Pipeline {
    /// Cycle rate, Hz.
    pub rate_hz: f64,
    /// Complete cycles in the record.
    pub cycles: u64,
    /// drive-io deadline misses.
    pub misses: u64,
    /// Misses per cycle.
    pub miss_rate: f64,
    /// State published → command published, median.
    pub e2e_p50_us: f64,
    /// 99th percentile.
    pub e2e_p99_us: f64,
    /// 99.9th percentile.
    pub e2e_p999_us: f64,
    /// Maximum.
    pub e2e_max_us: f64,
    /// State → estimate, [p50, p99, p99.9, max].
    pub observer_hop_us: [f64; 4],
    /// Estimate → command, [p50, p99, p99.9, max].
    pub controller_hop_us: [f64; 4],
    /// |period - nominal| of drive-io's sample instants, [p50, p99, p99.9, max].
    pub jitter_us: [f64; 4],
    /// CPU per process, percent of one core.
    pub cpu_percent: BTreeMap<String, f64>,
    /// Sum over the processes, percent of one core.
    pub cpu_percent_total: f64,
    /// RMS force error of the run, N m.
    pub rms_error_nm: f64,
}

fn us(h: &Histogram) -> [f64; 4] {
    h.summary().map(|v| v as f64 / 1e3)
}

/// Run the stack at `rate_hz` for `duration_s` and measure it.
pub fn pipeline(
    base: &Config,
    sets: &[String],
    rate_hz: f64,
    duration_s: f64,
    realtime_setup: bool,
) -> anyhow::Result<Pipeline> {
    let mut sets = sets.to_vec();
    sets.push(format!("timing.sample_period_s={:e}", 1.0 / rate_hz));
    let config = base.with_sets(&sets)?;
    let dir = tempfile_dir()?;
    let record = dir.join("pipeline.rec");
    // The processes get exactly this config.
    let config_file = dir.join("config.toml");
    std::fs::write(&config_file, config.to_toml())?;
    let opts = UpOptions {
        prefix: format!("bench{}", std::process::id()),
        clock: ClockMode::Realtime,
        headless: true,
        no_tui: true,
        duration_s: Some(duration_s),
        record: Some(record.clone()),
        config_file: Some(config_file),
        sets: Vec::new(),
        realtime_setup,
        bin_dir: None,
        restart: Vec::new(),
    };
    let outcome = up(&opts, &config, &StopFlag::manual())?;
    if !outcome.clean() {
        anyhow::bail!("the stack did not exit cleanly: {:?}", outcome.exits);
    }
    let rec = read(&record)?;
    let _ = std::fs::remove_dir_all(&dir);
    let crate::export::Cycles { states, estimates, commands, .. } = crate::export::cycles(&rec);
    let (mut e2e, mut obs, mut ctl, mut jitter) =
        (Histogram::default(), Histogram::default(), Histogram::default(), Histogram::default());
    let period_ns = 1e9 / rate_hz;
    let mut cycles = 0;
    for (k, s) in states.iter().skip(1) {
        let (Some(e), Some(c)): (Option<&EstimateMsg>, Option<&CommandMsg>) = (estimates.get(k), commands.get(k))
        else {
            continue;
        };
        cycles += 1;
        e2e.record(c.t_ns.saturating_sub(s.t_ns));
        obs.record(e.t_ns.saturating_sub(s.t_ns));
        ctl.record(c.t_ns.saturating_sub(e.t_ns));
        if let Some(prev) = states.get(&(k - 1)) {
            let p: &StateMsg = prev;
            jitter.record(((s.t_ns - p.t_ns) as f64 - period_ns).abs() as u64);
        }
    }
    let statuses = last_statuses(&rec);
    let wall_ns = states.len() as f64 * period_ns;
    let mut cpu_percent = BTreeMap::new();
    let mut misses = 0;
    for s in &statuses {
        cpu_percent.insert(role_name(s.role).to_string(), 100.0 * s.cpu_ns as f64 / wall_ns);
        if role_name(s.role) == "drive-io" {
            misses = s.misses;
        }
    }
    let exported = crate::export::export(&rec)?;
    let rms = {
        let n = exported.samples.len().max(1) as f64;
        (exported.samples.iter().map(|s| (s.f_des_nm - s.f_spring_nm).powi(2)).sum::<f64>() / n).sqrt()
    };
    let [p50, p99, p999, max] = us(&e2e);
    Ok(Pipeline {
        rate_hz,
        cycles,
        misses,
        miss_rate: misses as f64 / (cycles.max(1)) as f64,
        e2e_p50_us: p50,
        e2e_p99_us: p99,
        e2e_p999_us: p999,
        e2e_max_us: max,
        observer_hop_us: us(&obs),
        controller_hop_us: us(&ctl),
        jitter_us: us(&jitter),
        cpu_percent_total: cpu_percent.values().sum(),
        cpu_percent,
        rms_error_nm: rms,
    })
}

fn tempfile_dir() -> std::io::Result<std::path::PathBuf> {
    let dir = std::env::temp_dir().join(format!("sea-pipeline-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    Ok(dir)
}
