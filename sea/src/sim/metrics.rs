//! Tracking metrics of a run (what `summary.json` and the report hold).

use sea_core::filter::HighPass3;
use sea_core::scenario::Scenario;
use serde::Serialize;

use crate::sim::harness::Sample;

pub use sea_core::filter::U_NOISE_CUTOFF_HZ;
/// Settling band: the larger of this fraction of the step and [`SETTLE_FLOOR_NM`].
pub const SETTLE_FRACTION: f64 = 0.05;
/// Absolute floor of the settling band, N m (about two encoder counts of deflection).
pub const SETTLE_FLOOR_NM: f64 = 2.5e-5;

/// Settling of one step of a step scenario.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct StepMetrics {
    /// Step instant, s.
    pub t_s: f64,
    /// Target level, N m.
    pub level_nm: f64,
    /// Time from the step until the force stays inside the band, s (None: never within the hold).
    pub settling_time_s: Option<f64>,
    /// Mean |error| over the last 20 % of the hold, N m.
    pub steady_state_error_nm: f64,
}

/// Summary of a run.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Summary {
    /// Samples taken into account (t >= metrics start).
    pub samples: usize,
    /// Start of the metrics window, s.
    pub metrics_start_s: f64,
    /// RMS of F_des - F_spring (true spring torque), N m.
    pub rms_error_nm: f64,
    /// RMS of F_des - k_nominal (q1 - q2): the error in the force the
    /// controller can know (equal to `rms_error_nm` unless k is mismatched,
    /// which no controller can correct: it is a force-sensor calibration error), N m.
    pub rms_error_sensed_nm: f64,
    /// Largest |F_des - F_spring|, N m.
    pub max_error_nm: f64,
    /// RMS of F_des (for relative figures), N m.
    pub rms_reference_nm: f64,
    /// RMS of the high-pass part of u (third-order high-pass at 100 Hz), N m.
    pub u_noise_rms_nm: f64,
    /// RMS of u, N m.
    pub u_rms_nm: f64,
    /// Largest |u|, N m.
    pub u_max_abs_nm: f64,
    /// Fraction of samples at the controller's output limit.
    pub saturated_fraction: f64,
    /// max(y) - min(y) over the window, rad.
    pub flat_output_range_rad: f64,
    /// Mean steady-state error over the steps, N m (steps only).
    pub steady_state_error_nm: Option<f64>,
    /// Mean settling time of the steps that settled, s (steps only).
    pub settling_time_mean_s: Option<f64>,
    /// Longest settling time; None if any step never settled (steps only).
    pub settling_time_max_s: Option<f64>,
    /// Per-step details (steps only).
    pub steps: Vec<StepMetrics>,
    /// Every sample finite and the force error bounded.
    pub stable: bool,
}

fn rms(values: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v * v, n + 1));
    if n == 0 {
        0.0
    } else {
        (sum / n as f64).sqrt()
    }
}

/// Compute the summary of `trace` for the scenario it ran, at sample period `period_s`.
pub fn summarize(trace: &[Sample], scenario: &Scenario, period_s: f64, k_nominal_nm_per_rad: f64) -> Summary {
    let start = scenario.metrics_start_s();
    let window: Vec<&Sample> = trace.iter().filter(|s| s.t_s >= start - 1e-12).collect();
    let err = |s: &Sample| s.f_des_nm - s.f_spring_nm;
    let hp = high_pass(trace.iter().map(|s| s.u_nm), period_s);
    let hp_window = trace.iter().zip(&hp).filter(|(s, _)| s.t_s >= start - 1e-12).map(|(_, h)| *h);
    let (ymin, ymax) =
        window.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), s| (a.min(s.y_rad), b.max(s.y_rad)));
    let max_error_nm = window.iter().map(|s| err(s).abs()).fold(0.0, f64::max);
    let finite = trace.iter().all(|s| s.f_spring_nm.is_finite() && s.u_nm.is_finite() && s.q2_rad.is_finite());
    let f_scale = window.iter().map(|s| s.f_des_nm.abs()).fold(1e-3, f64::max);
    let steps = step_metrics(trace, scenario);
    let settled: Vec<f64> = steps.iter().filter_map(|s| s.settling_time_s).collect();
    let is_steps = !steps.is_empty();
    Summary {
        samples: window.len(),
        metrics_start_s: start,
        rms_error_nm: rms(window.iter().map(|s| err(s))),
        rms_error_sensed_nm: rms(window.iter().map(|s| s.f_des_nm - k_nominal_nm_per_rad * (s.q1_rad - s.q2_rad))),
        max_error_nm,
        rms_reference_nm: rms(window.iter().map(|s| s.f_des_nm)),
        u_noise_rms_nm: rms(hp_window),
        u_rms_nm: rms(window.iter().map(|s| s.u_nm)),
        u_max_abs_nm: window.iter().map(|s| s.u_nm.abs()).fold(0.0, f64::max),
        saturated_fraction: window.iter().filter(|s| s.saturated).count() as f64 / window.len().max(1) as f64,
        flat_output_range_rad: if ymax >= ymin { ymax - ymin } else { 0.0 },
        steady_state_error_nm: is_steps
            .then(|| steps.iter().map(|s| s.steady_state_error_nm).sum::<f64>() / steps.len() as f64),
        settling_time_mean_s: (is_steps && !settled.is_empty())
            .then(|| settled.iter().sum::<f64>() / settled.len() as f64),
        settling_time_max_s: (is_steps && settled.len() == steps.len())
            .then(|| settled.iter().copied().fold(0.0, f64::max)),
        steps,
        stable: finite && max_error_nm < 10.0 * f_scale,
    }
}

/// Third-order high-pass (three cascaded first-order sections) of a signal.
fn high_pass(signal: impl Iterator<Item = f64>, period_s: f64) -> Vec<f64> {
    let mut hp = HighPass3::new(U_NOISE_CUTOFF_HZ, period_s);
    signal.map(|x| hp.step(x)).collect()
}

fn step_metrics(trace: &[Sample], scenario: &Scenario) -> Vec<StepMetrics> {
    let edges = scenario.step_edges();
    let end_t = trace.last().map(|s| s.t_s).unwrap_or(0.0);
    let mut previous = 0.0;
    let mut out = Vec::new();
    for (i, &(t0, level)) in edges.iter().enumerate() {
        let t1 = edges.get(i + 1).map(|e| e.0).unwrap_or(f64::INFINITY).min(end_t + 1e-9);
        if t0 >= end_t {
            break;
        }
        let hold: Vec<&Sample> = trace.iter().filter(|s| s.t_s >= t0 && s.t_s < t1).collect();
        let band = (SETTLE_FRACTION * (level - previous).abs()).max(SETTLE_FLOOR_NM);
        previous = level;
        // Last sample outside the band; settled right after it.
        let last_out = hold.iter().rposition(|s| (s.f_spring_nm - level).abs() > band);
        let settling_time_s = match last_out {
            None => Some(0.0),
            Some(j) if j + 1 < hold.len() => Some(hold[j + 1].t_s - t0),
            Some(_) => None,
        };
        let tail_start = t0 + 0.8 * (t1 - t0);
        let tail: Vec<f64> =
            hold.iter().filter(|s| s.t_s >= tail_start).map(|s| (s.f_spring_nm - level).abs()).collect();
        let steady_state_error_nm = tail.iter().sum::<f64>() / tail.len().max(1) as f64;
        out.push(StepMetrics { t_s: t0, level_nm: level, settling_time_s, steady_state_error_nm });
    }
    out
}
