//! `sea bench tracking`: the same config and scenario in-process (the
//! harness) and on the realtime stack, and how much the processes cost in
//! control quality: the RMS force error of each (true spring torque against
//! F_des), their ratio, and every period the stack spent in the safe state,
//! with its cause.

use std::collections::BTreeMap;

use sea_core::msg::{COMMAND_FLAG_NO_ESTIMATE, STATE_FLAG_FALLBACK};
use sea_core::Config;
use serde::Serialize;

use crate::host::StealMeter;
use crate::sim::harness::simulate;

/// Result of one tracking comparison.
#[derive(Debug, Clone, Serialize)]
pub struct Tracking {
    /// Scenario name.
    pub scenario: String,
    /// Run length, s.
    pub duration_s: f64,
    /// RMS force error in-process, N m.
    pub in_process_rms_nm: f64,
    /// RMS force error on the realtime stack, N m.
    pub realtime_rms_nm: f64,
    /// `realtime_rms_nm / in_process_rms_nm` (None: refused, see `refused`).
    pub rms_ratio: Option<f64>,
    /// Why no ratio is given (None: the run is comparable): a trip, or more
    /// than 1 % of the cycles lost to the safe state or to misses.
    pub refused: Option<String>,
    /// The cycle the stack armed at: both RMS are taken from then on.
    pub armed_at: Option<u64>,
    /// CPU steal over the stack's run, %.
    pub steal_pct: Option<f64>,
    /// Cycles the stack ran.
    pub cycles: u64,
    /// Periods the stack spent in the safe state after start-up.
    pub safe_periods: u64,
    /// Their causes, with counts.
    pub safe_causes: BTreeMap<String, u64>,
    /// Periods before the first normal one (start-up).
    pub startup_periods: u64,
    /// Periods drive-io ran on the controller's horizon.
    pub horizon_periods: u64,
    /// drive-io deadline misses.
    pub misses: u64,
    /// The longest spell without a fresh command, cycles.
    pub longest_command_gap: u64,
    /// The longest spell between two heartbeats, ms (wall clock).
    pub longest_heartbeat_gap_ms: f64,
    /// Per process: how late it woke at worst, ms, and its stalls (wake-ups
    /// more than a period late), from its own reports.
    pub lateness: BTreeMap<String, (f64, u64)>,
    /// Commands without a complete estimate, per cycle.
    pub estimate_late_fraction: f64,
    /// The supervisor's trips (text), in order.
    pub trips: Vec<String>,
}

/// RMS of `f_spring - f_des` over the samples from `from_s` on, N m.
fn rms(samples: &[crate::sim::harness::Sample], from_s: f64) -> f64 {
    let kept: Vec<_> = samples.iter().filter(|s| s.t_s >= from_s).collect();
    let n = kept.len().max(1) as f64;
    (kept.iter().map(|s| (s.f_des_nm - s.f_spring_nm).powi(2)).sum::<f64>() / n).sqrt()
}

/// Compare `config` (its scenario) over `duration_s` in-process and on the stack.
pub fn tracking(config: &Config, duration_s: f64, realtime_setup: bool) -> anyhow::Result<Tracking> {
    let mut c = config.clone();
    c.scenario.duration_s = duration_s;
    let steal = StealMeter::start();
    let rec = crate::stack::recorded_run::run(&c, duration_s, realtime_setup, "track")?;
    let steal_pct = steal.percent();
    let exported = crate::record::export::export(&rec)?;
    let cycles = crate::record::export::cycles(&rec);
    // Torque from the arming on: both runs are compared from that cycle.
    let armed_at = cycles.safeties.values().find(|h| h.enable == 1).map(|h| h.seq);
    let from_s = armed_at.unwrap_or(0) as f64 * c.timing.sample_period_s;
    let in_process = rms(&simulate(&c)?, from_s);
    let realtime = rms(&exported.samples, from_s);
    let periods = &exported.periods;
    let trips = super::trips_of(&cycles);
    let mut longest_command_gap = 0;
    let mut gap = 0;
    for next in cycles.states.values() {
        gap = if next.flags & STATE_FLAG_FALLBACK != 0 { gap + 1 } else { 0 };
        longest_command_gap = longest_command_gap.max(gap);
    }
    let beats: Vec<u64> = rec
        .frames
        .iter()
        .filter_map(|f| match f {
            crate::record::Frame::Safety(h) => Some(h.t_ns),
            _ => None,
        })
        .collect();
    let longest_heartbeat_gap_ms = beats.windows(2).map(|w| w[1].saturating_sub(w[0])).max().unwrap_or(0) as f64 / 1e6;
    let mut lateness: BTreeMap<String, (f64, u64)> = BTreeMap::new();
    for f in &rec.frames {
        if let crate::record::Frame::Status(st) = f {
            let e = lateness.entry(crate::stack::role_name(st.role).to_string()).or_insert((0.0, 0));
            e.0 = e.0.max(st.worst_late_ns as f64 / 1e6);
            e.1 = e.1.max(st.stalls);
        }
    }
    let no_estimate = cycles.commands.values().filter(|c| c.flags & COMMAND_FLAG_NO_ESTIMATE != 0).count();
    let misses = crate::record::export::last_statuses(&rec)
        .iter()
        .find(|s| s.role == sea_core::msg::Role::DriveIo as u32)
        .map_or(0, |s| s.misses);
    let mut refused = super::refusal(&trips, periods.safe, misses, cycles.states.len() as u64);
    if armed_at.is_none() {
        refused = Some("the stack never armed".into());
    }
    Ok(Tracking {
        scenario: c.scenario.name.name().into(),
        duration_s,
        in_process_rms_nm: in_process,
        realtime_rms_nm: realtime,
        rms_ratio: refused.is_none().then_some(realtime / in_process),
        refused,
        armed_at,
        steal_pct,
        cycles: cycles.states.len() as u64,
        safe_periods: periods.safe,
        safe_causes: periods.safe_causes.clone(),
        startup_periods: periods.startup,
        horizon_periods: periods.horizon,
        misses,
        longest_command_gap,
        longest_heartbeat_gap_ms,
        lateness,
        estimate_late_fraction: no_estimate as f64 / cycles.commands.len().max(1) as f64,
        trips,
    })
}
