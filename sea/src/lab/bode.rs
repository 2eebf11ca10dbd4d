//! The closed-loop force frequency response F/F_des: stepped sines about an
//! offset, each run in process (the same stages as the stack) or on the
//! stack, and the
//! response at each frequency from a least-squares fit of
//! `c + a sin(w t) + b cos(w t)` to the true spring torque over whole
//! periods after the loop has settled. Gives the magnitude and phase, the
//! -3 dB bandwidth and the frequency where the phase lag reaches 90 degrees.
//! The same sines run on the process stack too ([`Runner::Stack`]: each one
//! a recorded `sea up`), where the stack's own latencies are in the response.

use std::f64::consts::PI;

use anyhow::Context;
use nalgebra::{Matrix3, Vector3};
use sea_core::Config;
use serde::Serialize;

use crate::stack::recorded_run::trace_of;
pub use crate::stack::recorded_run::Runner;

/// One frequency of a response.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BodePoint {
    /// Frequency, Hz.
    pub freq_hz: f64,
    /// |F / F_des|, dB.
    pub mag_db: f64,
    /// Phase of F against F_des, degrees (unwrapped along the frequencies; lag is negative).
    pub phase_deg: f64,
}

/// The response of one controller and DOb bandwidth.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BodeCurve {
    /// Controller name (`controller.kind`).
    pub controller: String,
    /// DOb bandwidth g, rad/s.
    pub g_rad_s: f64,
    /// The points, by increasing frequency.
    pub points: Vec<BodePoint>,
    /// First frequency where the magnitude falls to -3 dB, Hz (None: not within the range).
    pub bandwidth_hz: Option<f64>,
    /// First frequency where the phase lag reaches 90 degrees, Hz (None: not within the range).
    pub phase_lag_90_hz: Option<f64>,
}

/// How the response is measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodeOptions {
    /// Lowest frequency, Hz.
    pub from_hz: f64,
    /// Highest frequency, Hz.
    pub to_hz: f64,
    /// Frequencies, log-spaced from `from_hz` to `to_hz`.
    pub points: usize,
    /// Sine amplitude about the config's `scenario.offset_nm`, N m.
    pub amplitude_nm: f64,
    /// Where the sines run.
    pub runner: Runner,
}

/// `n` log-spaced frequencies from `from` to `to`, Hz (one: `from`).
pub fn frequencies(from_hz: f64, to_hz: f64, n: usize) -> Vec<f64> {
    match n {
        0 => Vec::new(),
        1 => vec![from_hz],
        _ => {
            let (a, b) = (from_hz.ln(), to_hz.ln());
            (0..n).map(|i| (a + (b - a) * i as f64 / (n - 1) as f64).exp()).collect()
        }
    }
}

/// Least-squares `c + a sin(w t) + b cos(w t)` through `(t, y)`: (c, a, b).
pub fn fit_sine(t: &[f64], y: &[f64], w_rad_s: f64) -> Option<(f64, f64, f64)> {
    let mut m = Matrix3::zeros();
    let mut r = Vector3::zeros();
    for (&ti, &yi) in t.iter().zip(y) {
        let (s, c) = (w_rad_s * ti).sin_cos();
        let row = Vector3::new(1.0, s, c);
        m += row * row.transpose();
        r += row * yi;
    }
    let x = m.lu().solve(&r)?;
    Some((x[0], x[1], x[2]))
}

/// Settling after the fade-in before the fit window starts, s.
const SETTLE_S: f64 = 0.3;
/// Whole periods in the fit window (at least [`MIN_WINDOW_S`]).
const PERIODS: f64 = 4.0;
/// Shortest fit window, s.
const MIN_WINDOW_S: f64 = 0.2;

/// The response at `f_hz`: the `sine` scenario at that frequency on `config`
/// (its offset, `amplitude_nm`) run by `runner`, fitted over whole periods.
/// Returns (|H|, phase rad).
pub fn response_at(config: &Config, f_hz: f64, amplitude_nm: f64, runner: Runner) -> anyhow::Result<(f64, f64)> {
    let period_s = 1.0 / f_hz;
    let periods = PERIODS.max((MIN_WINDOW_S / period_s).ceil());
    let window_s = periods * period_s;
    let start_s = config.scenario.onset_s + SETTLE_S;
    let mut c = config.clone();
    c.scenario.name = sea_core::config::ScenarioName::Sine;
    c.scenario.sine_hz = f_hz;
    c.scenario.amplitude_nm = amplitude_nm;
    c.scenario.duration_s = start_s + window_s;
    c.validate()?;
    let trace = trace_of(&c, runner).with_context(|| format!("the {f_hz:.3} Hz sine"))?;
    let (t, y): (Vec<f64>, Vec<f64>) = trace
        .iter()
        .filter(|s| s.t_s >= start_s && s.t_s < start_s + window_s - 0.5 * c.timing.sample_period_s)
        .map(|s| (s.t_s, s.f_spring_nm))
        .unzip();
    let (_, a, b) = fit_sine(&t, &y, 2.0 * PI * f_hz).ok_or_else(|| anyhow::anyhow!("no fit at {f_hz} Hz"))?;
    Ok((a.hypot(b) / amplitude_nm, b.atan2(a)))
}

/// Where `values` (along `freqs`) first falls to `level`, interpolated in log frequency.
fn first_crossing(freqs: &[f64], values: &[f64], level: f64) -> Option<f64> {
    (1..freqs.len()).find_map(|i| {
        let (v0, v1) = (values[i - 1], values[i]);
        (v0 > level && v1 <= level).then(|| {
            let w = (v0 - level) / (v0 - v1);
            (freqs[i - 1].ln() + w * (freqs[i].ln() - freqs[i - 1].ln())).exp()
        })
    })
}

/// Measure the response of `config` (its controller and DOb bandwidth) at the frequencies of `o`.
pub fn measure(config: &Config, o: &BodeOptions) -> anyhow::Result<BodeCurve> {
    let freqs = frequencies(o.from_hz, o.to_hz, o.points);
    let mut points = Vec::with_capacity(freqs.len());
    let mut last_phase: Option<f64> = None;
    for &f in &freqs {
        let (mag, mut phase) = response_at(config, f, o.amplitude_nm, o.runner)?;
        if let Some(p) = last_phase {
            // Unwrap: the phase moves less than half a turn between neighbours.
            phase += (2.0 * PI) * ((p - phase) / (2.0 * PI)).round();
        }
        last_phase = Some(phase);
        points.push(BodePoint { freq_hz: f, mag_db: 20.0 * mag.log10(), phase_deg: phase.to_degrees() });
    }
    let mags: Vec<f64> = points.iter().map(|p| p.mag_db).collect();
    let phases: Vec<f64> = points.iter().map(|p| p.phase_deg).collect();
    Ok(BodeCurve {
        controller: config.controller.kind.name().to_string(),
        g_rad_s: config.observer.bandwidth_rad_s,
        bandwidth_hz: first_crossing(&freqs, &mags, -3.0),
        phase_lag_90_hz: first_crossing(&freqs, &phases, -90.0),
        points,
    })
}

/// `bode.csv`: `controller,g_rad_s,freq_hz,mag_db,phase_deg`, one row per point.
pub fn csv(curves: &[BodeCurve]) -> String {
    let mut s = String::from("controller,g_rad_s,freq_hz,mag_db,phase_deg\n");
    for c in curves {
        for p in &c.points {
            s.push_str(&format!("{},{},{},{},{}\n", c.controller, c.g_rad_s, p.freq_hz, p.mag_db, p.phase_deg));
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fit_recovers_a_sine_and_the_crossings_interpolate() {
        let w = 2.0 * PI * 3.0;
        let t: Vec<f64> = (0..2000).map(|i| i as f64 * 5e-4).collect();
        let y: Vec<f64> = t.iter().map(|&t| 0.007 + 0.002 * (w * t - 0.4).sin()).collect();
        let (c, a, b) = fit_sine(&t, &y, w).unwrap();
        assert!((c - 0.007).abs() < 1e-12 && (a.hypot(b) - 0.002).abs() < 1e-12 && (b.atan2(a) + 0.4).abs() < 1e-9);
        let f = frequencies(1.0, 100.0, 3);
        assert!((f[1] - 10.0).abs() < 1e-9);
        assert_eq!(first_crossing(&f, &[0.0, -3.0, -10.0], -3.0), Some(f[1]));
        assert_eq!(first_crossing(&f, &[0.0, -1.0, -2.0], -3.0), None);
        let mid = first_crossing(&f, &[0.0, -2.0, -4.0], -3.0).unwrap();
        assert!((mid - 10f64.powf(1.5)).abs() < 1e-9, "halfway in log frequency: {mid}");
    }
}
