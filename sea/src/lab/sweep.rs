//! `sea sweep dob-bandwidth`: what each DOb bandwidth g costs and buys, in
//! process on the 5 Hz sine: tracking on the nominal plant, with friction and
//! inertia mismatch (k exact) and on the combined perturbation (m2 +50 %,
//! k -20 %, friction; the sensed error there, since a k error is a
//! calibration error no controller can see), the u noise, the force
//! bandwidth ([`crate::lab::bode`]) and a robustness margin: the smallest command
//! transport delay that destabilises the loop.

use sea_core::Config;
use serde::Serialize;

use crate::lab::bode::{measure, BodeOptions, Runner};
use crate::sim::harness::Harness;
use crate::sim::metrics::summarize;

/// Friction and inertia mismatch with k exact: m2 +50 %, Coulomb 0.5 mN m.
pub const FRICTION_INERTIA: &[&str] =
    &["plant.model.m2_kgm2=6.0e-6", "plant.coulomb_nm=0.0005", "plant.breakaway_nm=0.0008"];
/// The combined perturbation of the report: m2 +50 %, k -20 %, Coulomb 0.5 mN m.
pub const COMBINED: &[&str] = &[
    "plant.model.m2_kgm2=6.0e-6",
    "plant.model.k_nm_per_rad=0.112",
    "plant.coulomb_nm=0.0005",
    "plant.breakaway_nm=0.0008",
];
/// Longest command delay tried for the margin, cycles.
pub const MAX_DELAY_CYCLES: usize = 40;

/// One g of the sweep.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SweepRow {
    /// DOb bandwidth, rad/s.
    pub g_rad_s: f64,
    /// RMS force error on the nominal plant, N m.
    pub rms_nominal_nm: f64,
    /// RMS force error with friction and inertia mismatch (k exact), N m.
    pub rms_friction_inertia_nm: f64,
    /// RMS sensed force error on the combined perturbation, N m.
    pub rms_combined_sensed_nm: f64,
    /// u noise on the nominal plant (high-passed u, RMS), N m.
    pub u_noise_nm: f64,
    /// -3 dB force bandwidth, Hz (None: beyond 200 Hz).
    pub bandwidth_hz: Option<f64>,
    /// Smallest command delay that destabilises the loop, cycles (None: none up to [`MAX_DELAY_CYCLES`]).
    pub delay_margin_cycles: Option<usize>,
}

/// The RMS error (true, or sensed), u noise and whether the run stayed stable and untripped.
fn sine_run(config: &Config, sets: &[&str], delay_cycles: usize) -> anyhow::Result<(f64, f64, f64, bool)> {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    let c = config.with_sets(&sets)?;
    let mut h = Harness::new(&c)?;
    h.set_command_delay(delay_cycles);
    let trace = h.run();
    let m = summarize(&trace, h.scenario(), c.timing.sample_period_s, c.nominal.k_nm_per_rad);
    Ok((m.rms_error_nm, m.rms_error_sensed_nm, m.u_noise_rms_nm, m.stable && h.trip().is_none()))
}

/// The smallest command delay (cycles) at which the nominal 5 Hz sine goes
/// unstable: a trip, a non-finite or unbounded run, or an RMS error 10x the undelayed one.
fn delay_margin(config: &Config, rms_0: f64) -> anyhow::Result<Option<usize>> {
    for d in 1..=MAX_DELAY_CYCLES {
        let (rms, _, _, stable) = sine_run(config, &[], d)?;
        if !stable || !rms.is_finite() || rms > 10.0 * rms_0 {
            return Ok(Some(d));
        }
    }
    Ok(None)
}

/// `base` with DF+DOb at bandwidth `g_rad_s` on the 5 Hz sine.
fn at_bandwidth(base: &Config, g_rad_s: f64) -> anyhow::Result<Config> {
    Ok(base.with_sets(&[
        format!("observer.bandwidth_rad_s={g_rad_s:?}"),
        "controller.kind=\"dfdob\"".to_string(),
        "scenario.name=\"sine-5hz\"".to_string(),
    ])?)
}

/// The u noise of DF+DOb at `g_rad_s` on the nominal plant, N m (what [`suggest`] compares against).
pub fn u_noise_nm(base: &Config, g_rad_s: f64) -> anyhow::Result<f64> {
    Ok(sine_run(&at_bandwidth(base, g_rad_s)?, &[], 0)?.2)
}

/// Measure `g` on `base` (run as DF+DOb on the 5 Hz sine).
pub fn row(base: &Config, g_rad_s: f64) -> anyhow::Result<SweepRow> {
    let config = at_bandwidth(base, g_rad_s)?;
    let (rms_nominal_nm, _, u_noise_nm, _) = sine_run(&config, &[], 0)?;
    let (rms_friction_inertia_nm, _, _, _) = sine_run(&config, FRICTION_INERTIA, 0)?;
    let (_, rms_combined_sensed_nm, _, _) = sine_run(&config, COMBINED, 0)?;
    let bode = measure(
        &config,
        &BodeOptions { from_hz: 0.5, to_hz: 200.0, points: 13, amplitude_nm: 1e-3, runner: Runner::InProcess },
    )?;
    Ok(SweepRow {
        g_rad_s,
        rms_nominal_nm,
        rms_friction_inertia_nm,
        rms_combined_sensed_nm,
        u_noise_nm,
        bandwidth_hz: bode.bandwidth_hz,
        delay_margin_cycles: delay_margin(&config, rms_nominal_nm)?,
    })
}

/// The rule the suggestion follows, for humans.
pub const RULE: &str = "the lowest RMS on the combined perturbation among the g whose u noise is at most the \
                        configured g's and whose delay margin is at least 2 cycles";

/// The g [`RULE`] picks from `rows`, given the u noise at the configured g (N m).
pub fn suggest(rows: &[SweepRow], reference_noise_nm: f64) -> Option<f64> {
    rows.iter()
        .filter(|r| r.u_noise_nm <= reference_noise_nm * (1.0 + 1e-9))
        .filter(|r| r.delay_margin_cycles.is_none_or(|d| d >= 2))
        .min_by(|a, b| a.rms_combined_sensed_nm.total_cmp(&b.rms_combined_sensed_nm))
        .map(|r| r.g_rad_s)
}

/// `sweep.csv`.
pub fn csv(rows: &[SweepRow]) -> String {
    let mut s = String::from(
        "g_rad_s,rms_nominal_nm,rms_friction_inertia_nm,rms_combined_sensed_nm,u_noise_nm,bandwidth_hz,delay_margin_cycles\n",
    );
    let opt = |v: Option<String>| v.unwrap_or_default();
    for r in rows {
        s.push_str(&format!(
            "{},{},{},{},{},{},{}\n",
            r.g_rad_s,
            r.rms_nominal_nm,
            r.rms_friction_inertia_nm,
            r.rms_combined_sensed_nm,
            r.u_noise_nm,
            opt(r.bandwidth_hz.map(|v| v.to_string())),
            opt(r.delay_margin_cycles.map(|v| v.to_string()))
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn r(g: f64, combined: f64, noise: f64, margin: Option<usize>) -> SweepRow {
        SweepRow {
            g_rad_s: g,
            rms_nominal_nm: 0.0,
            rms_friction_inertia_nm: 0.0,
            rms_combined_sensed_nm: combined,
            u_noise_nm: noise,
            bandwidth_hz: None,
            delay_margin_cycles: margin,
        }
    }

    #[test]
    fn the_rule_takes_the_best_combined_error_within_the_noise_and_margin_limits() {
        let rows = [
            r(100.0, 3.0, 0.1, None),
            r(500.0, 2.0, 0.3, Some(6)),
            r(1000.0, 1.0, 0.6, Some(4)),
            r(2000.0, 0.5, 0.2, Some(1)),
        ];
        assert_eq!(suggest(&rows, 0.3), Some(500.0), "1000 is too noisy, 2000 has no margin");
        assert_eq!(suggest(&rows, 1.0), Some(1000.0));
        assert_eq!(suggest(&rows, 0.05), None);
    }
}
