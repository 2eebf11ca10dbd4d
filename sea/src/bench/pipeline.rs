//! `sea bench pipeline`: first the platform's floor (bare SCHED_FIFO
//! absolute-deadline timers at the stack's rate, priorities and CPUs, for
//! the same duration, nothing else running), then the real stack in
//! realtime mode, measured from its own record: end-to-end latency of the
//! critical path (state → command), how far ahead the observer's
//! predictions are, drive-io's own wake-up lateness, deadline misses,
//! commands without a complete estimate, periods in the safe state and CPU
//! per process; the stack's figures beside the floor's and as ratios to it.

use std::collections::BTreeMap;

use sea_core::msg::COMMAND_FLAG_NO_ESTIMATE;
use sea_core::Config;
use sea_ipc::histogram::Histogram;
use sea_ipc::process::ClockMode;
use serde::Serialize;

use crate::bench::floor::{of_stack, Floor};
use crate::record::export::last_statuses;
use crate::stack::role_name;

/// Result of one pipeline run (times in µs).
#[derive(Debug, Clone, Serialize)]
pub struct Pipeline {
    /// Cycle rate, Hz.
    pub rate_hz: f64,
    /// Axes of the stack.
    pub axes: usize,
    /// Complete cycles in the record.
    pub cycles: u64,
    /// drive-io deadline misses (no command by the deadline, or a period slept through).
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
    /// State k → the observer's prediction of k+1 published, [p50, p99, p99.9, max]
    /// (off the path: it has until state k+1).
    pub observer_hop_us: [f64; 4],
    /// drive-io's wake-up lateness against its schedule, [p50, p99, p99.9, max].
    pub drive_late_us: [f64; 4],
    /// Commands computed without a complete estimate, per cycle.
    pub estimate_late_fraction: f64,
    /// Periods drive-io spent in the safe state after start-up.
    pub safe_periods: u64,
    /// Their causes, with counts.
    pub safe_causes: BTreeMap<String, u64>,
    /// Periods drive-io ran on the controller's horizon.
    pub horizon_periods: u64,
    /// CPU per process, percent of one core.
    pub cpu_percent: BTreeMap<String, f64>,
    /// Sum over the processes, percent of one core.
    pub cpu_percent_total: f64,
    /// RMS force error of the run, N m.
    pub rms_error_nm: f64,
    /// The floor measured just before, on the same CPUs and priorities.
    pub floor: Floor,
    /// Floor lateness p99, µs.
    pub floor_p99_us: f64,
    /// Floor lateness p99.9, µs.
    pub floor_p999_us: f64,
    /// Floor: fraction of cycles in which a timer woke later than the command deadline.
    pub floor_late_fraction: f64,
    /// CPU steal over the floor's run, %.
    pub floor_steal_pct: Option<f64>,
    /// CPU steal over the stack's run, %.
    pub steal_pct: Option<f64>,
    /// The supervisor's trips, in order.
    pub trips: Vec<String>,
    /// Why the ratios below are not given (None: the run is comparable).
    pub refused: Option<String>,
    /// `e2e_p99_us / floor_p99_us` (None: refused).
    pub e2e_p99_to_floor: Option<f64>,
    /// `e2e_p999_us / floor_p999_us` (None: refused).
    pub e2e_p999_to_floor: Option<f64>,
    /// `miss_rate / floor_late_fraction` (None: refused).
    pub misses_to_floor: Option<f64>,
}

fn us(h: &Histogram) -> [f64; 4] {
    h.summary().map(|v| v as f64 / 1e3)
}

/// Run the floor, then the stack of `axes` copies of the config (one
/// plain axis for 1) at `rate_hz` for `duration_s`, and measure both. With
/// several axes a cycle's end to end runs from the sample to the last
/// axis's command, and the safe and horizon periods are summed over the axes.
pub fn pipeline(
    base: &Config,
    sets: &[String],
    rate_hz: f64,
    duration_s: f64,
    realtime_setup: bool,
    axes: usize,
) -> anyhow::Result<Pipeline> {
    // The same timing in seconds at the new rate; the user's overrides win.
    let mut all = base.at_rate(rate_hz);
    all.extend_from_slice(sets);
    let config = base.with_sets(&all)?;
    let floor_run = of_stack(&config, duration_s, realtime_setup);
    let (floor, floor_steal_pct) = (floor_run.floor, floor_run.steal_pct);
    let text = if axes > 1 { crate::stack::recorded_run::robot_toml(&config, axes) } else { config.to_toml() };
    let steal = crate::host::StealMeter::start();
    let records =
        crate::stack::recorded_run::run_text(&text, ClockMode::Realtime, duration_s, realtime_setup, "bench")?;
    let steal_pct = steal.percent();
    let exported: Vec<_> = records.iter().map(crate::record::export::export).collect::<Result<_, _>>()?;
    let indexed: Vec<_> = records.iter().map(crate::record::export::cycles).collect();
    let states = &indexed[0].states;
    let (mut e2e, mut obs, mut late) = (Histogram::default(), Histogram::default(), Histogram::default());
    let period_ns = 1e9 / rate_hz;
    let (mut cycles, mut no_estimate) = (0u64, 0u64);
    for (k, s) in states {
        late.record(s.t_ns.saturating_sub(s.due_ns));
        let predicted: Option<Vec<u64>> = indexed.iter().map(|c| c.predictions.get(&(k + 1)).map(|p| p.t_ns)).collect();
        if let Some(p) = predicted.and_then(|t| t.into_iter().max()) {
            obs.record(p.saturating_sub(s.t_ns));
        }
        let commands: Option<Vec<_>> = indexed.iter().map(|c| c.commands.get(k)).collect();
        let Some(commands) = commands else { continue };
        cycles += 1;
        no_estimate += u64::from(commands.iter().any(|c| c.flags & COMMAND_FLAG_NO_ESTIMATE != 0));
        let last = commands.iter().map(|c| c.t_ns).max().unwrap_or(s.t_ns);
        e2e.record(last.saturating_sub(s.t_ns));
    }
    let rec = &records[0];
    let statuses = last_statuses(rec);
    let wall_ns = states.len() as f64 * period_ns;
    let mut cpu_percent = BTreeMap::new();
    let mut misses = 0;
    for s in &statuses {
        cpu_percent.insert(role_name(s.role).to_string(), 100.0 * s.cpu_ns as f64 / wall_ns);
        if role_name(s.role) == "drive-io" {
            misses = s.misses;
        }
    }
    let rms = {
        let samples = exported.iter().flat_map(|e| &e.samples);
        let n = exported.iter().map(|e| e.samples.len()).sum::<usize>().max(1) as f64;
        (samples.map(|s| (s.f_des_nm - s.f_spring_nm).powi(2)).sum::<f64>() / n).sqrt()
    };
    let mut safe_causes = BTreeMap::new();
    for e in &exported {
        for (cause, n) in &e.periods.safe_causes {
            *safe_causes.entry(cause.clone()).or_insert(0) += n;
        }
    }
    let [p50, p99, p999, max] = us(&e2e);
    let miss_rate = misses as f64 / (cycles.max(1)) as f64;
    let trips: Vec<String> = indexed.iter().flat_map(super::trips_of).collect();
    let safe_periods = exported.iter().map(|e| e.periods.safe).sum();
    let refused = super::refusal(&trips, safe_periods, misses, cycles);
    let ratio = |a: f64, b: f64| refused.is_none().then(|| if b > 0.0 { a / b } else { f64::INFINITY });
    Ok(Pipeline {
        rate_hz,
        axes,
        cycles,
        misses,
        miss_rate,
        e2e_p50_us: p50,
        e2e_p99_us: p99,
        e2e_p999_us: p999,
        e2e_max_us: max,
        observer_hop_us: us(&obs),
        drive_late_us: us(&late),
        estimate_late_fraction: no_estimate as f64 / cycles.max(1) as f64,
        safe_periods,
        safe_causes,
        horizon_periods: exported.iter().map(|e| e.periods.horizon).sum(),
        cpu_percent_total: cpu_percent.values().sum(),
        cpu_percent,
        rms_error_nm: rms,
        floor_p99_us: floor.late_us[1],
        floor_p999_us: floor.late_us[2],
        floor_late_fraction: floor.late_fraction,
        e2e_p99_to_floor: ratio(p99, floor.late_us[1]),
        e2e_p999_to_floor: ratio(p999, floor.late_us[2]),
        misses_to_floor: ratio(miss_rate, floor.late_fraction),
        floor_steal_pct,
        steal_pct,
        trips,
        refused,
        floor,
    })
}
